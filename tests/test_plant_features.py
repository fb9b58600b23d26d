"""The phase-dependent resistance R(ξ), the latent heat and the datasheet preset (docs/model.md §2, §4)."""

import math

import gymnasium as gym
import numpy as np
import pytest

from sma_gym import SMAArmParams, model, physics
from sma_gym.model_terms import SLOT
from sma_gym.quasi_static import relaxation_time

PRESET = "flexinol-0.020-lt"


def test_resistance_is_linear_in_the_phase():
    p = SMAArmParams(resistivity_ratio=1.25)
    assert p.wire_resistance(1.0) == pytest.approx(p.r_e * p.l0, rel=1e-15)  # martensite: r_M = r_e
    assert p.wire_resistance(0.0) == pytest.approx(1.25 * p.r_e * p.l0, rel=1e-15)
    r_a, r_m = 1.25 * p.r_e, p.r_e
    assert p.wire_resistance(0.4) == pytest.approx(p.l0 * (r_a + 0.4 * (r_m - r_a)), rel=1e-15)
    assert SMAArmParams().wire_resistance(0.3) == SMAArmParams().resistance  # the paper's constant R


@pytest.mark.parametrize("xi", [0.0, 0.5, 1.0])
def test_joule_heating_uses_the_resistance_of_the_present_phase(xi):
    """Below both bands (no transformation) one short step heats at V²/R(ξ) − loss."""
    p = SMAArmParams(resistivity_ratio=1.25)
    plant = p.plant_vector()
    x = np.array([0.0, 0.0, 30.0, 120e6, xi])
    memories = np.array([1.0, 0.0])
    T0, h, V = x[2], 1e-6, 4.0
    physics.advance(x, memories, V, 1, h, plant)
    expected = (V * V / p.wire_resistance(xi) - model.convective_loss(T0, plant)) / p.heat_capacity
    assert (x[2] - T0) / h == pytest.approx(expected, rel=1e-5)
    assert x[4] == xi


def test_latent_heat_enters_the_heat_balance():
    """m_w c_p Ṫ = V²/R − loss + m_w L ξ̇: inside the heating band Ṫ falls short of the latent-free
    rate by exactly (L/c_p)|ξ̇| (heat absorbed M → A), and ξ̇ itself follows the slower Ṫ."""
    base = SMAArmParams()
    hot = base.replace(latent_heat=24e3)
    sigma = 120e6
    T = base.A_s0 + sigma / base.C_A + 0.5 * (base.A_f - base.A_s0)  # mid heating band
    args = (0.1, 0.3, T, sigma, 4.0, model.HEATING, 1.0)  # moving: the stretch enters too
    plain = model.rates(*args, base.plant_vector())
    latent = model.rates(*args, hot.plant_vector())
    assert plain[4] < 0.0 and latent[4] < 0.0
    assert latent[2] - plain[2] == pytest.approx(hot.latent_heat / hot.c_p * latent[4], rel=1e-9)
    assert latent[2] < plain[2] and abs(latent[4]) < abs(plain[4])
    # the mechanical rates are the same, and without a branch nothing changes
    assert latent[:2] == plain[:2]
    none = (0.1, 0.0, T, sigma, 4.0, model.NO_BRANCH, 1.0)
    assert model.rates(*none, hot.plant_vector()) == model.rates(*none, base.plant_vector())


def test_latent_heat_released_on_cooling_slows_the_return():
    base = SMAArmParams()
    assert relaxation_time(base.replace(latent_heat=24e3)) > relaxation_time(base) + 1.0


def test_defaults_are_the_papers_model():
    p = SMAArmParams()
    assert p.resistivity_ratio == 1.0 and p.latent_heat == 0.0
    assert SMAArmParams.preset("paper") == p
    plant = p.plant_vector()
    assert plant[SLOT.RESISTANCE_RATIO] == 1.0 and plant[SLOT.LATENT_HEAT_RISE] == 0.0
    for xi in (0.0, 0.37, 1.0):
        assert model.equivalent_voltage(3.3, xi, plant) == 3.3  # exactly: the same bits as before


def test_default_wire_relaxes_slower_than_the_datasheet_and_the_preset_matches_it():
    """Dynalloy's cooling time of the 0.020" LT wire is 16.8 s; h0 = 20 gives ≈ 27 s."""
    assert relaxation_time(SMAArmParams()) == pytest.approx(27.0, abs=1.0)
    preset = SMAArmParams.preset(PRESET)
    assert relaxation_time(preset) == pytest.approx(16.8, abs=0.3)
    assert preset.V_max / preset.wire_resistance(1.0) == pytest.approx(3.9, abs=0.05)  # ≈ the datasheet's 4 A
    assert preset.r_e == 4.3 and preset.resistivity_ratio == pytest.approx(1.25)
    assert preset.latent_heat == pytest.approx(24.18e3, rel=1e-3)


def test_preset_takes_overrides_and_refuses_unknown_names():
    assert SMAArmParams.preset(PRESET, T_amb=30.0).T_amb == 30.0
    with pytest.raises(ValueError, match=r"unknown SMAArmParams preset 'flexinol'.*flexinol-0\.020-lt"):
        SMAArmParams.preset("flexinol")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("resistivity_ratio", -1.0, "resistivity_ratio must be > 0"),
        ("resistivity_ratio", 0.0, "resistivity_ratio must be > 0"),
        ("resistivity_ratio", math.nan, "resistivity_ratio must be finite"),
        ("latent_heat", -5.0, "latent_heat must be >= 0"),
        ("latent_heat", math.inf, "latent_heat must be finite"),
    ],
)
def test_bad_values_of_the_new_fields_are_refused_by_name(field, value, match):
    with pytest.raises(ValueError, match=match):
        SMAArmParams(**{field: value})


# --- self-sensing: the measured resistance -------------------------------------------------------
def _resistance_run(env, steps=700, seed=4):
    obs, info = env.reset(seed=seed)
    rows, states = [obs], [info["state"]]
    volts = np.random.default_rng(0).uniform(0.0, 5.0, (steps, 1)).astype(np.float32)
    for a in volts:
        obs, _, terminated, truncated, info = env.step(a)
        rows.append(obs)
        states.append(info["state"])
        if terminated or truncated:
            break
    return np.array(rows), np.array(states)


def test_observed_resistance_is_the_phase_resistance_plus_its_own_noise():
    import gymnasium as gym

    p = SMAArmParams.preset(PRESET)
    kw = {"params": p, "task": "steps", "max_episode_steps": 2000}
    env = gym.make("sma_gym:SMAArm-v0", observe_resistance=True, resistance_noise_std=2e-3, **kw)
    assert env.observation_space.shape == (3,)
    obs, states = _resistance_run(env)
    plain, _ = _resistance_run(gym.make("sma_gym:SMAArm-v0", **kw))
    np.testing.assert_array_equal(obs[:, :2], plain)  # the angle's stream is untouched
    truth = np.array([p.wire_resistance(xi) for xi in states[:, 4]])
    error = obs[:, 2] - truth
    assert abs(error.mean()) < 3e-4 and 1.7e-3 < error.std() < 2.3e-3
    assert np.ptp(truth) > 0.2  # the transformation moved R by a quarter
    exact = gym.make("sma_gym:SMAArm-v0", observe_resistance=True, resistance_noise_std=0.0, **kw)
    np.testing.assert_allclose(_resistance_run(exact)[0][:, 2], truth.astype(np.float32), rtol=1e-6)


def test_vector_env_observes_resistance_bit_for_bit_as_the_scalar_env():
    import gymnasium as gym

    kw = {"params": SMAArmParams.preset(PRESET), "observe_resistance": True, "max_episode_steps": 600}
    vec = gym.make_vec("sma_gym:SMAArm-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    scalars = [gym.make("sma_gym:SMAArm-v0", **kw) for _ in range(2)]
    obs, _ = vec.reset(seed=7)
    assert vec.single_observation_space.shape == (3,)
    for i, env in enumerate(scalars):
        np.testing.assert_array_equal(obs[i], env.reset(seed=7 + i)[0])
    volts = np.random.default_rng(1).uniform(0.0, 3.0, (590, 2, 1)).astype(np.float32)
    for a in volts:  # past two noise blocks of 256 steps
        obs, *_ = vec.step(a)
        for i, env in enumerate(scalars):
            np.testing.assert_array_equal(obs[i], env.step(a[i])[0])


@pytest.mark.parametrize(
    ("keyword", "value", "error"),
    [("observe_resistance", 1, TypeError), ("resistance_noise_std", -1e-3, ValueError),
     ("resistance_noise_std", math.inf, ValueError), ("resistance_noise_std", "0.1", ValueError)],
)  # fmt: skip
def test_bad_resistance_sensor_keywords_are_refused(keyword, value, error):
    from sma_gym import SMAArmEnv

    with pytest.raises(error, match=keyword):
        SMAArmEnv(**{keyword: value})


def test_the_measured_resistance_gives_the_observer_the_true_joule_power():
    """With resistance_power, EKF-UI on a plant whose resistance is 20 % off its model tracks T
    (its thermal error came from the wrong power); a convection mismatch, which the resistance
    does not see, is left as it was; the hybrid EKF, which estimates its heat gain, stays good."""
    from observers.study import run_resistance_study

    rows = {"ekf-ui": "ekf_ui", "hybrid": "hybrid_ekf"}
    records = run_resistance_study(profiles=("paper",), rows=rows, factors=(1.2,))
    by = {(r["case"], r["estimator"]): r for r in records}
    ui = by[("r_e × 1.2", "ekf-ui")]
    assert ui["T"] > 5.0 and ui["T_resistance"] < 0.1
    convection = by[("h0 × 1.2", "ekf-ui")]
    assert convection["T_resistance"] == pytest.approx(convection["T"], rel=1e-3)
    assert by[("r_e × 1.2", "hybrid")]["T_resistance"] < 1.0


def test_resistance_power_needs_a_resistance_and_the_scalar_wrapper():
    with pytest.raises(ValueError, match="observe_resistance"):
        gym.make("sma_gym:SMAArmEstimated-v0", resistance_power=True)
    with pytest.raises(TypeError, match="resistance_power"):
        gym.make("sma_gym:SMAArmEstimated-v0", observe_resistance=True, resistance_power="yes")
    with pytest.raises(ValueError, match="SyncVectorEnv"):
        gym.make_vec("sma_gym:SMAArmEstimated-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     observe_resistance=True, resistance_power=True)  # fmt: skip
    # off, the observer and its observation are those without a resistance sensor, bit for bit
    plain = gym.make("sma_gym:SMAArmEstimated-v0", measurement_noise_std=0.0)
    sensed = gym.make("sma_gym:SMAArmEstimated-v0", measurement_noise_std=0.0, observe_resistance=True)
    a, _ = plain.reset(seed=1)
    b, _ = sensed.reset(seed=1)
    for _ in range(300):
        assert a.tobytes() == b.tobytes()
        a, *_ = plain.step(np.array([3.0], np.float32))
        b, *_ = sensed.step(np.array([3.0], np.float32))
