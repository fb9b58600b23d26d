"""SMAArm-v0: the Gymnasium contract, determinism, bad input, options, tasks, pictures."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

import sma_gym
from sma_gym import SMAArmEnv, SMAArmParams, env_kernel
from sma_gym.rewards import RewardWeights, step_reward
from sma_gym.statics import constitutive_stress, reachable_range
from sma_gym.tasks import COOLING_HOLD_S, TASKS

# The only warnings we accept from the checkers: the action is a voltage in [0, V_max] by design
# (docs/api.md; RL users rescale it with gymnasium.wrappers.RescaleAction), and gymnasium says of
# every wrapped env (SMAArmEstimated-v0 is an observer wrapper by design) that it is one.
ALLOWED_WARNINGS = (
    "recommend using a symmetric and normalized",
    "recommend you to use a symmetric and normalized",
    "is different from the unwrapped",
)


def run_checked(fn):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert unexpected == []


def made(env_id, **kwargs):
    """The env that the id's entry point builds, without gym.make's own checker wrappers."""
    return gym.make(env_id, disable_env_checker=True, max_episode_steps=-1, **kwargs).env


@pytest.mark.parametrize("env_id", sma_gym.ENV_IDS)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_gymnasium_check_env(env_id, task):
    env = made(env_id, task=task, render_mode="rgb_array")
    assert type(env).__module__.split(".")[0] in ("sma_gym", "observers")
    run_checked(lambda: check_env(env, skip_render_check=False))


@pytest.mark.parametrize("env_id", sma_gym.ENV_IDS)
def test_sb3_check_env(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = made(env_id)
    run_checked(lambda: sb3_checker.check_env(env, warn=True))


def rollout(env, seed, n=400, actions=None):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [np.r_[obs, info["state"]]]
    for k in range(n):
        a = rng.uniform(0, 5, size=1).astype(np.float32) if actions is None else actions[k]
        obs, r, term, trunc, info = env.step(a)
        out.append(np.r_[obs, info["state"], r, info["martensite_rate"]])
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("randomize", [None, {"h0": (15.0, 30.0), "k_s": (0.08, 0.12), "T_amb": (20, 30)}])
def test_same_seed_same_trajectory_bit_for_bit(randomize):
    a = rollout(gym.make("sma_gym:SMAArm-v0", randomize=randomize), seed=7)
    b = rollout(gym.make("sma_gym:SMAArm-v0", randomize=randomize), seed=7)
    assert len(a) == len(b)
    for u, v in zip(a, b, strict=True):
        assert u.tobytes() == v.tobytes()
    c = rollout(gym.make("sma_gym:SMAArm-v0", randomize=randomize), seed=8)
    assert any(u.tobytes() != v.tobytes() for u, v in zip(a, c, strict=False))


def test_reset_without_seed_continues_the_stream():
    env = SMAArmEnv()
    env.reset(seed=3)
    first = env.reference.levels.copy()
    env.reset()
    second = env.reference.levels.copy()
    env2 = SMAArmEnv()
    env2.reset(seed=3)
    env2.reset()
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(second, env2.reference.levels)


def test_randomize_draws_within_ranges_and_uses_them():
    ranges = {"h0": (15.0, 30.0), "m_load": (0.02, 0.04)}
    env = SMAArmEnv(randomize=ranges)
    seen = set()
    for seed in range(5):
        env.reset(seed=seed)
        p = env.episode_params
        assert 15.0 <= p.h0 <= 30.0 and 0.02 <= p.m_load <= 0.04
        seen.add(p.h0)
    assert len(seen) == 5
    assert env.params == SMAArmParams()  # the nominal parameters stay put


@pytest.mark.parametrize(
    "bad",
    [
        {"h0": (1.0,)},
        {"no_such_field": (0.0, 1.0)},
        {"h0": (30.0, 15.0)},
        {"h0": (np.nan, 1.0)},
    ],
)
def test_bad_randomize_is_rejected(bad):
    with pytest.raises(ValueError, match="randomize"):
        SMAArmEnv(randomize=bad)


def test_step_before_reset_is_a_clear_error():
    with pytest.raises(RuntimeError, match="reset"):
        SMAArmEnv().step(np.array([1.0]))


@pytest.mark.parametrize("action", [np.array([np.nan]), np.array([np.inf]), np.array([-np.inf])])
def test_non_finite_action_raises(action):
    env = SMAArmEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite voltage"):
        env.step(action)


@pytest.mark.parametrize("action", [np.array(1.0), np.array([1.0, 2.0]), np.ones((1, 1)), 1.0])
def test_wrong_shape_action_raises(action):
    env = SMAArmEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        env.step(action)


@pytest.mark.parametrize(("action", "applied"), [(-3.0, 0.0), (7.5, 5.0), (2.5, 2.5)])
def test_out_of_box_action_is_clipped(action, applied):
    env = SMAArmEnv()
    env.reset(seed=0)
    *_, info = env.step(np.array([action]))
    assert info["voltage"] == applied


@pytest.mark.parametrize(
    "action", [np.array(["2.0"]), None, {"voltage": 2.0}, "2.0", np.array([True]), [None], np.array([1j])]
)
def test_non_numeric_action_raises_type_error_and_changes_nothing(action):
    env = SMAArmEnv()
    env.reset(seed=0)
    before = env.state
    with pytest.raises(TypeError, match=r"action must be a numeric array of shape \(1,\)"):
        env.step(action)
    np.testing.assert_array_equal(env.state, before)
    *_, info = env.step([2])  # a list of numbers (here an int) is a voltage
    assert info["voltage"] == 2.0 and info["time"] == pytest.approx(env.dt)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"terminate_on_over_temperature": "no"}, TypeError),
        ({"terminate_on_over_temperature": 0}, TypeError),
        ({"terminate_on_over_temperature": None}, TypeError),
        ({"dt": True}, ValueError),
        ({"measurement_noise_std": False}, ValueError),
        ({"task": ["steps"]}, ValueError),
    ],
)
def test_constructor_refuses_bools_as_numbers_and_numbers_as_bools(kwargs, error):
    with pytest.raises(error, match=next(iter(kwargs))):
        SMAArmEnv(**kwargs)


def test_constructor_accepts_numpy_scalars():
    numpy = {"measurement_noise_std": np.float32(0.0), "terminate_on_over_temperature": np.bool_(False)}
    env = SMAArmEnv(dt=np.float64(0.02), **numpy)
    assert env.dt == 0.02 and env.n_substeps == 20 and env.measurement_noise_std == 0.0
    assert env.terminate_on_over_temperature is False


def test_over_stress_flags_stress_above_sigma_max():
    env = SMAArmEnv(params={"sigma_max": 120e6}, task="hold")
    _, info = env.reset(seed=0)
    assert info["over_stress"] is False  # σ_cold ≈ 99.9 MPa
    flags = []
    for _ in range(200):  # 5 V contracts the wire against the spring: σ passes 120 MPa
        *_, info = env.step(np.array([5.0], dtype=np.float32))
        assert type(info["over_stress"]) is bool and info["over_stress"] == (info["state"][3] > 120e6)
        flags.append(info["over_stress"])
    assert not flags[0] and flags[-1]


def test_cost_counts_each_limit_passed_in_the_step():
    """info["cost"] = [T > T_max] + [σ > sigma_max]: 0, then 1 (stress), then 2 (both), in the
    scalar env and, bit for bit, in the native vector env."""
    kwargs = {"params": {"sigma_max": 120e6, "T_max": 90.0}, "task": "hold"}
    kwargs["terminate_on_over_temperature"] = False  # both envs run on past T_max
    env = SMAArmEnv(**kwargs)
    envs = gym.make_vec("sma_gym:SMAArm-v0", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    env.reset(seed=0)
    envs.reset(seed=[0, 0])
    costs = []
    for _ in range(300):
        *_, info = env.step(np.array([5.0], dtype=np.float32))
        *_, infos = envs.step(np.full((2, 1), 5.0, dtype=np.float32))
        assert info["cost"] == float(info["over_temperature"]) + float(info["over_stress"])
        assert infos["cost"].tolist() == [info["cost"]] * 2 and infos["_cost"].all()
        costs.append(info["cost"])
    assert costs[0] == 0.0 and 1.0 in costs and costs[-1] == 2.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0105}, "whole multiple"),
        ({"dt": -1}, "dt"),
        ({"sim_dt": 0.002, "dt": 0.01}, "sim_dt"),
        ({"task": "dance"}, "unknown task"),
        ({"measurement_noise_std": -1e-3}, "measurement_noise_std"),
        ({"episode_seconds": float("inf")}, "episode_seconds"),
        ({"params": {"h0": float("nan")}}, "h0"),
        ({"params": {"bogus": 1.0}}, "bogus"),
        ({"reward": {"power": -1.0}}, "power"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        SMAArmEnv(**kwargs)


def test_info_and_observation_contents():
    env = SMAArmEnv(measurement_noise_std=0.0)
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["state"], SMAArmParams().cold_state())
    assert info["state"].dtype == np.float64
    assert (
        obs.dtype == np.float32
        and obs[0] == np.float32(info["state"][0])
        and obs[1] == np.float32(info["reference"])
    )
    obs, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    assert set(info) == {
        "state", "martensite_rate", "reference", "voltage", "time", "over_temperature", "over_stress", "cost"
    }  # fmt: skip
    assert info["time"] == pytest.approx(0.01) and info["voltage"] == 3.0
    assert obs[0] == np.float32(info["state"][0])


def test_measurement_noise_has_the_requested_spread():
    env = SMAArmEnv(measurement_noise_std=1e-3, task="hold")
    env.reset(seed=0)
    errors = []
    for _ in range(2000):
        obs, *_, info = env.step(np.zeros(1))
        errors.append(obs[0] - info["state"][0])
    assert np.std(errors) == pytest.approx(1e-3, rel=0.1)
    assert abs(np.mean(errors)) < 1e-4


def test_observation_noise_is_the_noise_stream_in_order():
    """Observation k carries draw k of the episode's noise stream (the third child seed of the
    reset's generator), across the noise blocks."""
    env = SMAArmEnv(measurement_noise_std=0.1, task="hold")
    env.reset(seed=3)
    parent, _ = seeding.np_random(3)
    noise_seed = parent.integers(0, 2**63, size=3)[2]
    expected = np.random.default_rng(noise_seed).standard_normal(700)
    draws = []
    for _ in range(699):
        obs, *_, info = env.step(np.zeros(1))
        draws.append((float(obs[0]) - info["state"][0]) / 0.1)
    np.testing.assert_allclose(draws, expected[1:], atol=1e-5)


@pytest.mark.parametrize("compiled", [False, True])
def test_step_rules_by_hand(compiled):
    """The step rules both envs run, as Python and as compiled for the vector env's kernel."""
    name = "_{}" if compiled else "{}"
    flags, observe, index = (getattr(env_kernel, name.format(f)) for f in ("step_flags", "observation_of",
                                                                          "reference_index"))  # fmt: skip
    hot, nan = np.array([0.1, 0.0, 121.0, 1e8, 0.5]), np.array([np.nan, 0.0, 121.0, 1e8, 0.5])
    assert tuple(flags(hot, 5, 120.0, 5, True)) == (True, True, True)
    assert tuple(flags(hot, 4, 120.0, 5, False)) == (True, False, False)
    assert tuple(flags(hot, 4, 121.0, 5, True)) == (True, False, False)
    assert tuple(flags(nan, 6, 120.0, 5, True)) == (False, False, True)
    noise = np.arange(2 * env_kernel.NOISE_CHUNK, dtype=np.float64)  # draw j holds j
    assert observe(0.5, noise, 3, 0.01, 0.2) == (0.5 + 0.01 * 3, 0.2)
    assert observe(0.5, noise, 260, 0.01, 0.2) == (0.5 + 0.01 * 260, 0.2)  # block 1, draw 4
    assert observe(0.5, noise, 520, 0.01, -4.0) == (0.5 + 0.01 * 8, -np.pi)  # block 0 again, draw 8
    assert observe(3.0, noise, 100, 0.01, 4.0) == (np.pi, np.pi)
    assert (index(3, 5), index(7, 5)) == (3, 5)


def test_reset_options_state_and_reference():
    env = SMAArmEnv()
    x0 = [0.1, 0.0, 90.0, constitutive_stress(0.1, 0.3, 90.0, SMAArmParams()), 0.3]
    _, info = env.reset(seed=0, options={"state": x0, "reference": 0.2})
    np.testing.assert_array_equal(info["state"], x0)
    for _ in range(10):
        *_, info = env.step(np.array([1.0]))
        assert info["reference"] == 0.2
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": [0.0, 0.0, 25.0]})
    with pytest.raises(ValueError, match="state"):
        env.reset(options={"state": [0.0, 0.0, 25.0, 1e8, 1.5]})
    with pytest.raises(ValueError, match="reference"):
        env.reset(options={"reference": float("nan")})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"temperature": 30.0})


def test_hold_task_defaults_to_the_cold_angle():
    env = SMAArmEnv(task="hold")
    _, info = env.reset(seed=0)
    assert info["reference"] == SMAArmParams().theta_cold


@pytest.mark.parametrize("task", sorted(TASKS))
def test_references_stay_reachable(task):
    env = SMAArmEnv(task=task)
    low, high = reachable_range(SMAArmParams(), 0.05)
    for seed in range(20):
        env.reset(seed=seed)
        values = env._ref_values
        if task != "hold":
            assert values.min() >= low - 1e-12 and values.max() <= high + 1e-12


def test_steps_task_has_both_directions_and_long_cooling_holds():
    env = SMAArmEnv(task="steps")
    for seed in range(20):
        env.reset(seed=seed)
        ref = env.reference
        levels, times = ref.levels, np.r_[ref.times, env.episode_seconds]
        assert levels[0] > SMAArmParams().theta_cold
        downs = np.flatnonzero(np.diff(levels) < 0) + 1
        assert downs.size >= 1 and np.any(np.diff(levels) > 0)
        for i in downs:
            assert times[i + 1] - times[i] >= min(COOLING_HOLD_S, env.episode_seconds - times[i]) - 1e-9


def test_episode_lengths_and_truncation():
    env = SMAArmEnv(task="setpoint", episode_seconds=0.5)
    env.reset(seed=0)
    for k in range(50):
        *_, terminated, truncated, _ = env.step(np.zeros(1))
        assert not terminated
        assert truncated == (k == 49)


def test_over_temperature_terminates_with_penalty():
    env = SMAArmEnv(task="hold")
    env.reset(seed=0)
    for _ in range(2000):
        _, reward, terminated, _, info = env.step(np.array([5.0]))
        if terminated:
            break
    assert terminated and info["over_temperature"] and info["state"][2] > 120.0
    assert reward < -90.0
    env = SMAArmEnv(task="hold", terminate_on_over_temperature=False)
    env.reset(seed=0)
    for _ in range(300):
        _, _, terminated, _, info = env.step(np.array([5.0]))
        assert not terminated
    assert info["over_temperature"]


def test_reward_reads_each_weight_by_name():
    """The env's reward equals `step_reward`, which reads the weights by name, with every weight
    distinct and every term active (heating above T_max − band from the first steps)."""
    weights = RewardWeights(1.3, 0.4, 0.07, 1.9, 95.0, 55.0)
    env = SMAArmEnv(reward=weights, task="setpoint", measurement_noise_std=0.0)
    env.reset(seed=1)
    p = env.episode_params
    for _ in range(300):
        _, reward, terminated, _, info = env.step(np.array([4.0], dtype=np.float32))
        error, state = info["state"][0] - info["reference"], info["state"]
        assert reward == step_reward(error, info["voltage"], state[2], terminated, weights, p.V_max, p.T_max)
    assert state[2] > p.T_max - 95.0


@pytest.mark.parametrize(
    ("error", "voltage", "temperature", "terminated", "power", "expected"),
    [
        # 1 − 0.05/0.25 = 0.8; 0.05 (2.5/5)² = 0.0125; (110 − 120 + 20)/20 = 0.5
        (0.05, 2.5, 110.0, False, 0.05, 0.2875),
        # 1 − 0.1/0.25 = 0.6; 0.05 (5/5)² = 0.05; below the band: 0
        (-0.1, 5.0, 25.0, False, 0.05, 0.55),
        # on target; a power weight of 0.5: 0.5 (4/5)² = 0.32
        (0.0, 4.0, 60.0, False, 0.5, 0.68),
        # tracking term 0 beyond the scale; heat penalty capped at 1; −100 on termination
        (0.3, 0.0, 130.0, True, 0.05, -101.0),
        # 1 − 0.125/0.25 = 0.5; 0.05 (1/5)² = 0.002; (105 − 100)/20 = 0.25
        (0.125, 1.0, 105.0, False, 0.05, 0.248),
    ],
)
def test_reward_against_hand_values(error, voltage, temperature, terminated, power, expected):
    """The docstring's r = w_t (1 − min(|e|/scale, 1)) − w_p (V/V_max)² − w_T clip((T − T_max +
    band)/band, 0, 1) − w_term [terminated], worked by hand at the default weights (w_t = 1,
    scale = 0.25 rad, band = 20 °C, w_T = 1, w_term = 100), V_max = 5 V, T_max = 120 °C; in
    Python (the scalar env) and compiled (the vector env's kernel)."""
    from sma_gym.env_kernel import _reward_value

    w = RewardWeights(power=power)
    args = (error, voltage, temperature, terminated)
    assert step_reward(*args, w, 5.0, 120.0) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    terms = (w.tracking, w.tracking_scale, w.power, w.over_temperature, w.warning_band, w.termination)
    assert _reward_value(*args, *terms, 5.0, 120.0) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_reward_prefers_tracking():
    env = SMAArmEnv(measurement_noise_std=0.0)
    env.reset(seed=0, options={"reference": -0.35})
    _, on_target, *_ = env.step(np.zeros(1))
    env.reset(seed=0, options={"reference": 0.3})
    _, off_target, *_ = env.step(np.zeros(1))
    assert on_target == pytest.approx(1.0, abs=1e-3)
    assert off_target == pytest.approx(0.0, abs=1e-9)


def test_render_rgb_array_shows_temperature():
    env = SMAArmEnv(render_mode="rgb_array")
    env.reset(seed=0)
    cold = env.render()
    assert cold.shape == (400, 400, 3) and cold.dtype == np.uint8
    for _ in range(100):
        env.step(np.array([5.0]))
    hot = env.render()
    assert not np.array_equal(cold, hot)
    # the hot wire is redder than the cold one
    assert hot[..., 0].astype(int).sum() > cold[..., 0].astype(int).sum()
    assert SMAArmEnv().render() is None


def test_plot_episode_writes_a_png(tmp_path):
    env = SMAArmEnv(task="setpoint", episode_seconds=1.0)
    _, info = env.reset(seed=0)
    infos = [info]
    for _ in range(100):
        *_, info = env.step(np.array([2.0]))
        infos.append(info)
    path = tmp_path / "ep.png"
    fig = sma_gym.plot_episode(infos, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(fig.axes) == 5
    with pytest.raises(ValueError, match="at least one"):
        sma_gym.plot_episode([])


def test_import_is_light_and_make_needs_no_prior_import():
    code = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('sma_gym:SMAArm-v0'); env.reset(seed=0)\n"
        "import sma_gym\n"
        "heavy = [m for m in ('torch', 'control', 'stable_baselines3') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    code = "import sys, sma_gym; assert not {'torch','control','numba','scipy'} & set(sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)
