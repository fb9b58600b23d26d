"""Observers: the study's accuracy targets, covariance health, bad input, gating, the wrapper."""

from __future__ import annotations

import csv
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import sma_gym  # noqa: F401  (registers the envs)
from observers import EKF, EKFUI, AugmentedEKF, EstimatedStateWrapper, core, make_estimator
from observers.kernel import EVENT_NONE, compiled
from observers.study import (
    STUDY_ROWS,
    StudyConfig,
    d_correlation,
    estimation_metrics,
    run_estimator,
    run_study,
    simulate_plant,
    study_voltage,
)
from sma_gym import SMAArmParams
from sma_gym.env import SMAArmEnv
from sma_gym.model import SLOT
from sma_gym.statics import constitutive_stress

UI, PLAIN = "EKF-UI (paper)", "EKF (d̂ ≡ 0, same Q)"
ALLOWED_WARNINGS = (
    # the [0, 5] V action box is the physical voltage range, by design (docs/api.md)
    "symmetric and normalized",
    # gymnasium's checker says this of every wrapper: the estimated env *is* a wrapper by design
    "is different from the unwrapped",
)


@pytest.fixture(scope="module")
def study():
    return run_study(StudyConfig(seed=0), mismatch=True)


# --- the accuracy targets ------------------------------------------------------------------
def test_ekf_ui_meets_the_accuracy_targets(study):
    m = study.metrics[UI]
    assert m["theta_deg"] < 0.05
    assert m["T"] < 1.0
    assert m["sigma_MPa"] < 2.0
    assert m["d_corr"] >= 0.75  # 0.77: ξ̇ is zero through most of the ripple, where the wire holds
    assert m["events"] == 0 and m["finite"]


def test_unknown_input_beats_the_plain_ekf_on_stress(study):
    assert study.metrics[UI]["sigma_MPa"] < study.metrics[PLAIN]["sigma_MPa"]
    assert study.metrics[UI]["T"] < study.metrics[PLAIN]["T"]


def test_every_estimator_is_in_the_table_and_finite(study):
    assert set(study.metrics) == set(STUDY_ROWS)
    for m in study.metrics.values():
        assert m["finite"] and m["theta_deg"] < 0.5


def test_mismatch_estimates_stay_bounded(study):
    assert set(study.mismatch_metrics) == {0.8, 1.2}
    for factor, rows in study.mismatch_metrics.items():
        for name, m in rows.items():
            assert m["finite"], (factor, name)
            assert m["theta_deg"] < 0.5, (factor, name, m)
            assert m["T_max"] < 15.0, (factor, name, m)
            assert m["sigma_MPa_max"] < 60.0, (factor, name, m)


def test_study_profile_and_start_offset():
    t = np.array([0.0, 1.99, 2.0, 2.99, 3.0, 49.99, 50.0, 79.0])
    v = study_voltage(t)
    assert v[0] == v[1] == 0.0 and v[2] == v[3] == 5.0
    assert v[4] == pytest.approx(1.0 + 0.15 * math.sin(2 * math.pi * 3.0 / 15.0))
    assert v[6] == v[7] == 0.0


def test_study_is_deterministic():
    cfg = StudyConfig(seconds=10.0, seed=3)
    a, b = simulate_plant(None, cfg), simulate_plant(None, cfg)
    np.testing.assert_array_equal(a.measured, b.measured)
    ra, rb = run_estimator("ekf_ui", a), run_estimator("ekf_ui", b)
    np.testing.assert_array_equal(ra["estimate"], rb["estimate"])


def test_d_correlation_detects_unrelated_signals():
    rng = np.random.default_rng(0)
    x = np.sin(np.linspace(0, 20, 2000))
    assert d_correlation(x + 0.01 * rng.standard_normal(2000), x, 5) > 0.99
    assert abs(d_correlation(rng.standard_normal(2000), x, 5)) < 0.2


# --- filter arithmetic -------------------------------------------------------------------------
def test_jacobian_matches_finite_differences():
    p = SMAArmParams().plant_vector()
    h = 1e-3
    x = np.array([0.1, 0.3, 70.0, 130.0, -0.2])  # scaled: σ in MPa, then d (1/s)

    def euler(z):
        r = core.scaled_rates(z[0], z[1], z[2], z[3], 1.1, p)
        unknown_input = p[SLOT.TRANSFORMATION] * z[4] / core.SIGMA_SCALE
        return z + h * np.array([r[0], r[1], r[2], r[3] + unknown_input, 0.0])

    F = np.zeros((5, 5))
    core.euler_matrix(x, h, p, F)
    for j in range(5):
        dz = np.zeros(5)
        dz[j] = 1e-6 * max(1.0, abs(x[j]))
        col = (euler(x + dz) - euler(x - dz)) / (2 * dz[j])
        np.testing.assert_allclose(F[:, j], col, rtol=1e-6, atol=1e-9)


def test_a_slack_wire_pulls_nothing_in_the_observers_model():
    """σ̂ < 0: the plant's slack clamp, so ω̇ is that of σ = 0 and ∂ω̇/∂σ vanishes."""
    p = SMAArmParams().plant_vector()
    slack = core.scaled_rates(0.1, 0.3, 40.0, -50.0, 1.0, p)
    unloaded = core.scaled_rates(0.1, 0.3, 40.0, 0.0, 1.0, p)
    assert slack[1] == unloaded[1] and slack[3] == unloaded[3]
    F = np.zeros((4, 4))
    core.euler_matrix(np.array([0.1, 0.3, 40.0, -50.0]), 1e-3, p, F)
    assert F[1, 3] == 0.0
    core.euler_matrix(np.array([0.1, 0.3, 40.0, 50.0]), 1e-3, p, F)
    assert F[1, 3] > 0.0


def test_single_euler_step_is_unstable_at_long_periods_so_the_filter_substeps():
    p = SMAArmParams().plant_vector()
    x = SMAArmParams().cold_state()[:4] / core.state_scale(4)
    F = np.zeros((4, 4))

    def mechanical_mode(h):  # |λ| of the complex pair (the wire–arm mode, ω_n ≈ 61 rad/s)
        core.euler_matrix(x, h, p, F)
        lam = np.linalg.eigvals(F)
        return np.abs(lam[np.abs(lam.imag) > 0]).max()

    assert mechanical_mode(0.02) > 1.0
    assert mechanical_mode(1e-3) < 1.0
    assert EKFUI(dt=0.02).n_substeps == 20
    assert EKFUI(dt=0.01).n_substeps == 10
    tr = simulate_plant(None, StudyConfig(dt=0.02, seconds=20.0))
    assert estimation_metrics(run_estimator("ekf_ui", tr), tr, StudyConfig(dt=0.02))["finite"]


def _random_voltage_run(n_steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    env = SMAArmEnv(task="hold", episode_seconds=n_steps * 0.01, terminate_on_over_temperature=False)
    env.reset(seed=seed)
    volts = rng.uniform(0.0, 1.6, n_steps)
    volts[rng.random(n_steps) < 0.02] = 5.0  # occasional full-voltage kicks
    ys = np.zeros(n_steps)
    a = np.zeros(1, dtype=np.float32)
    for k in range(n_steps):
        a[0] = volts[k]
        obs, *_ = env.step(a)
        ys[k] = obs[0]
    return volts.astype(np.float32).astype(np.float64), ys


@pytest.fixture(scope="module")
def random_run():
    return _random_voltage_run(100_000)


@pytest.mark.parametrize("cls", [EKFUI, EKF, AugmentedEKF])
def test_covariance_stays_symmetric_positive_definite_over_1e5_steps(cls, random_run):
    volts, ys = random_run
    est = cls()
    n = est.n_states
    covs = np.zeros((len(ys), n, n))
    s, k = est.state, est.kernel
    flagged = compiled(k).run_filter_covariances(s.x, s.P, s.memory, ys, volts, k.constants, covs)
    assert flagged == 0  # no gating and no re-initialisation (which would reset P to P0)
    np.testing.assert_array_equal(covs, np.swapaxes(covs, 1, 2))
    d = np.sqrt(np.einsum("kii->ki", covs))
    corr = covs / (d[:, :, None] * d[:, None, :])
    assert np.isfinite(corr).all()
    assert np.linalg.eigvalsh(corr).min() > 0.0
    np.linalg.cholesky(covs)  # raises LinAlgError if any is not positive definite
    assert np.isfinite(est.estimate).all()


def test_run_equals_step_loop_bit_for_bit():
    volts, ys = _random_voltage_run(500, seed=1)
    a, b = EKFUI(), EKFUI()
    out = a.run(volts, ys)["estimate"]
    loop = np.array([b.step(v, y) for v, y in zip(volts, ys, strict=True)])
    np.testing.assert_array_equal(out, loop)
    np.testing.assert_array_equal(a.P, b.P)


# --- interface, bad input, gating ----------------------------------------------------------
def test_reset_defaults_to_the_observers_own_cold_equilibrium():
    params = SMAArmParams(k_s=0.12)
    est = EKFUI(params=params)
    x = est.reset()
    np.testing.assert_allclose(x[:4], params.cold_state()[:4])
    assert x[4] == 0.0
    np.testing.assert_allclose(np.diag(est.P), est.tuning.P0)
    assert est.P.shape == (4, 4) and AugmentedEKF().P.shape == (4, 4)
    x = est.reset(x0=[0.1, 0.0, 60.0, 1.2e8])
    np.testing.assert_allclose(x[:4], [0.1, 0.0, 60.0, 1.2e8])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_measurement_or_voltage_raises(bad):
    est = EKFUI()
    before = est.estimate
    with pytest.raises(ValueError, match="finite"):
        est.step(1.0, bad)
    with pytest.raises(ValueError, match="finite"):
        est.step(bad, -0.35)
    np.testing.assert_array_equal(est.estimate, before)
    with pytest.raises(ValueError, match=r"measurements\[2\]"):
        est.run(np.ones(4), np.array([-0.35, -0.35, bad, -0.35]))


def test_outlier_is_gated_then_filter_reinitialises_never_nan():
    est = EKFUI()
    for _ in range(50):
        est.step(0.0, -0.35)
    before = est.estimate
    est.step(0.0, 1.0)  # a 1.35 rad glitch
    assert est.gated and not est.reinitialised
    assert abs(est.estimate[0] - before[0]) < 1e-3
    for _ in range(est.tuning.max_rejections - 1):
        est.step(0.0, 1.0)
    assert est.reinitialised
    assert est.estimate[0] == 1.0 and np.isfinite(est.estimate).all()
    est.step(0.0, 1.0)
    assert not est.gated and not est.reinitialised


def test_diverging_prediction_reinitialises_to_the_reset_guess():
    est = EKFUI()
    est.reset(x0=[0.0, 0.0, 1e160, 1e8])  # T so large that the heat rate overflows
    x = est.step(0.0, -0.3)
    assert est.reinitialised and np.isfinite(x).all() and np.isfinite(est.P).all()
    assert x[0] == -0.3 and x[2] == SMAArmParams().T_amb


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"Q": (1.0, 2.0)}, "Q must be 4"),
        ({"R": -1.0}, "R must be"),
        ({"rho": 0.0}, "rho must be"),
        ({"P0": np.diag([1.0, 1.0, 1.0, 1.0]) + 0.1}, "diagonal"),
        ({"n_substeps": 0}, "n_substeps"),
        ({"bogus": 1}, "unknown EKFUI tuning"),
    ],
)
def test_bad_tuning_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EKFUI(**kwargs)


def test_ekf_rejects_sliding_mode_keywords_and_make_estimator_names():
    with pytest.raises(ValueError, match="unknown EKF tuning"):
        EKF(rho=1.0)
    with pytest.raises(ValueError, match="unknown observer"):
        make_estimator("kalman")
    assert isinstance(make_estimator("aekf"), AugmentedEKF)


# --- the estimated-state env ---------------------------------------------------------------------
def _checked(fn, env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(env)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ALLOWED_WARNINGS)]
    assert not unexpected


def test_gymnasium_and_sb3_check_env():
    from gymnasium.utils.env_checker import check_env

    sb3_check_env = pytest.importorskip("stable_baselines3.common.env_checker").check_env

    _checked(check_env, gym.make("sma_gym:SMAArmEstimated-v0", task="sine", render_mode="rgb_array"))
    _checked(sb3_check_env, gym.make("sma_gym:SMAArmEstimated-v0", task="setpoint"))


def test_make_rebuilds_from_spec_with_its_keywords():
    kw = {"task": "sine", "dt": 0.02, "observer": "aekf", "gate": 50.0, "observer_params": {"h0": 25.0}}
    env = gym.make("sma_gym:SMAArmEstimated-v0", **kw)
    again = gym.make(env.spec)
    wrapper = env.get_wrapper_attr("observer")
    assert isinstance(wrapper, AugmentedEKF) and wrapper.params.h0 == 25.0 and wrapper.dt == 0.02
    (o1, _), (o2, _) = env.reset(seed=4), again.reset(seed=4)
    for _ in range(30):
        a = np.array([1.5], dtype=np.float32)
        o1, *_ = env.step(a)
        o2, *_ = again.step(a)
    np.testing.assert_array_equal(o1, o2)


def test_wrapper_observation_info_and_initial_guess():
    params = SMAArmParams()
    env = gym.make("sma_gym:SMAArmEstimated-v0", task="hold")
    true_start = [0.1, 0.0, 70.0, constitutive_stress(0.1, 0.4, 70.0, params), 0.4]
    obs, info = env.reset(seed=0, options={"state": true_start})
    np.testing.assert_allclose(info["estimate"][:4], params.cold_state()[:4])  # not the truth
    assert obs.dtype == np.float32 and obs.shape == (6,) and env.observation_space.contains(obs)
    for _ in range(200):
        obs, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
        assert env.observation_space.contains(obs)
    est = info["estimate"]
    assert est.dtype == np.float64 and est.shape == (5,) and info["estimate_std"].shape == (4,)
    np.testing.assert_allclose(obs[:5], est * [1, 1, 1, 1e-6, 1], rtol=1e-6)
    assert obs[5] == np.float32(info["reference"])
    assert abs(info["measured_angle"] - info["state"][0]) < 0.01
    assert info["observer_reset"] is False and info["observer_gated"] is False
    assert abs(est[0] - info["state"][0]) < 0.01  # converged onto the true start
    obs, info = env.reset(seed=0, options={"observer_state": [0.0, 0.0, 40.0, 1.1e8]})
    np.testing.assert_allclose(info["estimate"][:4], [0.0, 0.0, 40.0, 1.1e8])


def test_wrapper_flags_gated_and_reinitialised_innovations():
    env = EstimatedStateWrapper(SMAArmEnv(task="hold"), gate=1e-6, max_rejections=2)
    env.reset(seed=0)
    flags = []
    for _ in range(6):
        obs, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
        flags.append((info["observer_gated"], info["observer_reset"]))
        assert np.isfinite(obs).all()
    assert (True, False) in flags and (False, True) in flags


def test_wrapper_rejects_bad_observer_and_non_arm_envs():
    with pytest.raises(ValueError, match="unknown observer"):
        EstimatedStateWrapper(SMAArmEnv(), observer="ukf")
    with pytest.raises(TypeError, match="SMAArmEnv"):
        EstimatedStateWrapper(gym.make("Pendulum-v1"))


def test_reproduce_writes_figures_and_tables(tmp_path):
    from training.cli import main

    assert main(["reproduce", "--out", str(tmp_path), "--no-mismatch", "--no-sweep", "--no-resistance"]) == 0
    for name in ("fig3_states.png", "fig4_errors.png", "fig5_unknown_input.png", "rmse.md", "rmse.csv"):
        assert (tmp_path / name).stat().st_size > 0
    rows = list(csv.DictReader((tmp_path / "rmse.csv").open(encoding="utf-8")))
    assert [r["estimator"] for r in rows] == list(STUDY_ROWS)
    assert float(rows[0]["theta_deg"]) < 0.05
    calibration = (tmp_path / "calibration.md").read_text(encoding="utf-8")
    assert calibration.count("| yes |") + calibration.count("| no |") == len(STUDY_ROWS)


def test_only_the_hybrid_ekf_band_holds_the_true_temperature_under_thermal_mismatch():
    """Under h0, r_e, c_p × 0.7 / × 1.3, EKF-UI's ±2σ_T holds the true T a few % of the time
    (its σ_T reflects the tuning, not the model error), the hybrid EKF's ≥ 90 %."""
    from observers.study import calibration_summary, run_calibration

    rows = {"ekf-ui": ("ekf_ui", {}), "hybrid": ("hybrid_ekf", {})}
    records = run_calibration(profiles=("paper",), rows=rows)
    summary = {s["estimator"]: s for s in calibration_summary(records)}
    assert not summary["ekf-ui"]["calibrated"] and summary["ekf-ui"]["worst_cover_T"] < 0.2
    assert summary["ekf-ui"]["worst_nees_T"] > 100.0
    assert summary["hybrid"]["calibrated"] and summary["hybrid"]["worst_nees_T"] < 2.0
    assert summary["hybrid"]["worst_cover_T"] < 1.0  # an honest 2σ band misses some steps


@pytest.mark.parametrize("n", [4, 5])
def test_sparse_covariance_propagation_equals_dense_F_P_Ft(n):
    p = SMAArmParams().plant_vector()
    rng = np.random.default_rng(n)
    x = np.array([0.1, 0.3, 70.0, 130.0, -0.2][:n])
    L = rng.standard_normal((n, n))
    P = L @ L.T + n * np.eye(n)
    q = rng.uniform(0.0, 1.0, n)
    settings, counts, _ = core.make_constants(
        n,
        core.INPUT_STATE if n == 5 else core.INPUT_NONE,
        1e-3,
        1,
        1e-6,
        0.0,
        1.0,
        0.0,
        5,
        q,
        np.ones(n),
        x,
        p,
    )
    F = np.zeros((n, n))
    core.euler_matrix(x, 1e-3, p, F)
    expected = F @ P @ F.T + np.diag(q)
    x1, P1 = x.copy(), P.copy()
    core.predict(x1, P1, 0.0, 1.2, settings, counts, p)
    np.testing.assert_allclose(P1, expected, rtol=1e-12, atol=1e-12)


def test_mismatch_stress_error_is_the_torque_model_bias(study):
    """Under mismatch σ̂ is off by what the observer's torque model misses. The load torque is linear
    in k_s and m_load, so a plant with both × f holds f × the nominal holding stress at every θ while
    the observer, on the nominal model, reads the nominal one: σ̂ − σ = (1 − f) σ_hold(θ). At θ_cold
    and f = 1.2 that is −0.2 · 99.918 MPa = −19.98 MPa."""
    nominal = SMAArmParams()
    assert study.mismatch, "the study ran no mismatch plants"
    for factor, tr in study.mismatch.items():
        holding = np.array([nominal.holding_stress(theta) for theta in tr.state[:, 0]])
        predicted = (1.0 - factor) * holding
        err = study.mismatch_outputs[factor][UI]["estimate"][:, 3] - tr.state[:, 3]
        late = tr.t > 5.0
        assert np.sqrt(np.mean((err[late] - predicted[late]) ** 2)) < 2e6, factor


def test_closed_loop_preset_keeps_temperature_through_a_sustained_transformation(study):
    from observers.study import TRANSFORMATION

    preset, aekf = "EKF-UI (closed-loop preset)", "AEKF (ξ̇ random-walk state)"
    m = study.metrics[preset]  # still within the accuracy targets on the paper's study
    assert m["theta_deg"] < 0.05 and m["T"] < 1.0 and m["sigma_MPa"] < 2.0 and m["d_corr"] >= 0.7
    run = run_study(TRANSFORMATION, mismatch=False)
    assert run.metrics[preset]["T_max"] < 1.0
    assert run.metrics[aekf]["T_max"] < 1.0
    # the paper's tuning lets T̂ lag: the transformation it cannot follow goes to T through the gain
    assert run.metrics[UI]["T_max"] > 2.0 * run.metrics[preset]["T_max"]
    for row in run.metrics.values():
        assert row["finite"] and row["events"] == 0


# --- input checks and the tunings known to diverge --------------------------------------------
@pytest.mark.parametrize("cls", [EKFUI, EKF, AugmentedEKF])
def test_voltage_outside_the_supply_range_is_clipped_as_the_env_does(cls):
    a, b = cls(), cls()
    a.step(1e6, -0.35)  # once a silent re-initialisation (the prediction overflowed)
    b.step(5.0, -0.35)
    assert a.last_event == EVENT_NONE
    for _ in range(60):  # −5 V would heat like +5 V in the V² model
        a.step(-5.0, -0.35)
        b.step(0.0, -0.35)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    np.testing.assert_array_equal(a.P, b.P)
    y = np.full(3, -0.35)
    out = cls().run(np.array([-5.0, 1e6, 7.0]), y)["estimate"]
    np.testing.assert_array_equal(out, cls().run(np.array([0.0, 5.0, 5.0]), y)["estimate"])


def test_batched_observer_clips_and_checks_inputs_before_moving_any_filter():
    from observers.vector import BatchedObserver

    batched = BatchedObserver(EKFUI(), 3)
    before = batched.estimate
    with pytest.raises(ValueError, match="filter 1 must be finite"):
        batched.advance(np.array([1.0, np.inf, 1.0]), np.full(3, -0.35))
    np.testing.assert_array_equal(batched.estimate, before)
    with pytest.raises(TypeError, match="voltages"):
        batched.advance(np.array(["1", "1", "1"]), np.full(3, -0.35))
    with pytest.raises(ValueError, match="active"):
        batched.advance(np.ones(3), np.full(3, -0.35), active=[1, 1, 1])
    batched.advance(np.array([-5.0, 1e6, 2.0]), np.full(3, -0.35))
    scalars = [EKFUI() for _ in range(3)]
    for est, volts in zip(scalars, (0.0, 5.0, 2.0), strict=True):
        est.step(volts, -0.35)
    np.testing.assert_array_equal(batched.estimate, np.array([est.estimate for est in scalars]))


@pytest.mark.parametrize("bad", ["2.0", None, True, {"volts": 1.0}, np.array(["2.0"]), [1.0, 2.0]])
def test_non_numeric_observer_input_raises_type_error_naming_it(bad):
    est = EKFUI()
    before = est.estimate
    with pytest.raises(TypeError, match="voltage must be a real number"):
        est.step(bad, -0.35)
    with pytest.raises(TypeError, match="measured_angle must be a real number"):
        est.step(1.0, bad)
    np.testing.assert_array_equal(est.estimate, before)
    with pytest.raises(TypeError, match="voltages"):
        est.run(np.array(["1.0"] * 3), np.zeros(3))
    est.step(np.float32(1.0), np.array([-0.35]))  # numpy scalars and one-element arrays are numbers


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rho": 1e9}, r"rho=1000000000.0 1/s at dt=0.01 s .* at most 0.2 \(rho <= 20 1/s"),
        ({"rho": 20.5}, "rho=20.5"),
        ({"dt": 0.1, "rho": 2.5}, "rho=2.5"),
        ({"dt": 0.03, "n_substeps": 1}, r"n_substeps=1 at dt=0.03 s.* by 1.623 .*\(n_substeps=2 gives"),
        ({"Q": ("1e-10", 1e-3, 1e-10, 1e10)}, "Q must be"),
        ({"rho": "2"}, "rho must be a real number"),
        ({"dt": True}, "dt must be a real number"),
    ],
)
def test_tunings_known_to_diverge_or_not_numbers_are_refused(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        EKFUI(**kwargs)
    EKFUI(rho=20.0), EKFUI(dt=0.1), EKFUI(dt=0.03, n_substeps=2)  # the bounds themselves pass


def test_default_substeps_double_until_the_prediction_stops_growing():
    est = EKF(params={"b": 0.0}, dt=0.1)  # undamped: Euler grows the wire–arm mode at any step
    assert est.n_substeps == 200
    assert est.euler_growth(100) > 1.1 >= est.euler_growth(200)
    assert EKF(dt=0.1).n_substeps == 100  # the damped default arm keeps ⌈dt / 1 ms⌉


def test_the_refused_tunings_do_diverge(monkeypatch):
    """The rules are not arbitrary: without them these tunings lose the arm, at the bounds they do not."""
    from observers import estimators

    monkeypatch.setattr(estimators, "SLIDING_STEP_MAX", math.inf)
    monkeypatch.setattr(estimators, "EULER_GROWTH_MAX", math.inf)

    def max_theta_error_deg(dt: float, **tuning) -> float:
        tr = simulate_plant(None, StudyConfig(seconds=20.0, dt=dt))
        out = EKFUI(dt=dt, **tuning).run(tr.voltage, tr.measured)["estimate"]
        return float(np.degrees(np.abs(out[:, 0] - tr.state[:, 0])).max())

    assert max_theta_error_deg(0.01, rho=20.0) < 30.0  # rho·dt = 0.2: degraded, inside the stroke
    assert max_theta_error_deg(0.01, rho=100.0) > 100.0  # rho·dt = 1: beyond the arm's whole stroke (≈ 70°)
    assert max_theta_error_deg(0.03, n_substeps=2) < 5.0
    assert max_theta_error_deg(0.03, n_substeps=1) > 30.0  # growth 1.62 per interval: the arm is lost


def test_estimated_envs_pass_the_over_stress_flag_through():
    env_id, kw = "sma_gym:SMAArmEstimated-v0", {"params": {"sigma_max": 1.2e8}, "task": "hold"}
    env = gym.make(env_id, **kw)
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert env.reset(seed=0)[1]["over_stress"] is False and not vec.reset(seed=0)[1]["over_stress"].any()
    for _ in range(110):  # 5 V contracts the wire: σ passes 120 MPa after ≈ 1 s, below T_max
        *_, info = env.step(np.array([5.0], dtype=np.float32))
        *_, vector_info = vec.step(np.full((2, 1), 5.0, dtype=np.float32))
    assert info["over_stress"] is True and info["state"][2] < 120.0
    assert vector_info["over_stress"].all() and vector_info["_over_stress"].all()


def test_estimation_metrics_on_hand_made_errors():
    """Known errors in, known figures out: RMSE and max over t > skip only, in deg, rad/s, °C, MPa."""
    from observers.study import StudyRun

    n, dt = 1000, 0.01
    t = np.arange(1, n + 1) * dt  # 0.01 … 10 s; skip = 5 s leaves the 500 samples after 5 s
    truth = np.tile([0.1, 0.0, 25.0, 100e6, 0.0], (n, 1))
    xi_rate = np.sin(t)
    error = np.zeros((n, 4))
    error[:, 0] = 0.01  # rad: 0.01 · 180/π = 0.5729578 °
    error[:, 1] = np.where(np.arange(n) % 2, 0.2, -0.2)  # rad/s: RMSE 0.2
    error[:, 2] = np.where(t > 5.0, 3.0, 100.0)  # °C: the 100 °C before the skip must not count
    error[:, 3] = np.where(np.arange(n) % 2, 3e6, -4e6)  # Pa: RMSE √((9 + 16)/2) = 3.5355339 MPa, max 4
    estimate = np.column_stack([truth[:, :4] + error, xi_rate])  # d̂ = ξ̇: correlation 1
    event = np.zeros(n, dtype=np.int64)
    event[[600, 700]] = 1
    trajectory = StudyRun(t, np.zeros(n), truth[:, 0], truth, xi_rate)
    m = estimation_metrics({"estimate": estimate, "event": event}, trajectory, StudyConfig(skip=5.0, dt=dt))
    assert m["theta_deg"] == pytest.approx(0.5729578, rel=1e-6)
    assert m["omega"] == pytest.approx(0.2, rel=1e-12)
    assert m["T"] == pytest.approx(3.0, rel=1e-12) and m["T_max"] == pytest.approx(3.0, rel=1e-12)
    assert m["sigma_MPa"] == pytest.approx(3.5355339, rel=1e-6)
    assert m["sigma_MPa_max"] == pytest.approx(4.0, rel=1e-12)
    assert m["theta_deg_max"] == pytest.approx(0.5729578, rel=1e-6)
    assert m["d_corr"] == pytest.approx(1.0, abs=1e-3)
    assert m["events"] == 2 and m["finite"]


def test_pwm_profile_steps_through_its_duty_cycles():
    from observers.study import PWM_PERIOD, pwm_voltage

    t = np.arange(0.0, 80.0, 0.01)
    v = pwm_voltage(t)
    assert set(np.unique(v)) == {0.0, 5.0}
    for start, end, duty in ((1.0, 2.5, 0.5), (3.0, 25.0, 0.04), (25.0, 35.0, 0.06), (45.0, 65.0, 0.02)):
        window = (t >= start) & (t < end - 1e-9)
        assert np.mean(v[window] == 5.0) == pytest.approx(duty, abs=0.01), (start, duty)
    assert not v[t < 1.0].any() and not v[(t >= 35.0) & (t < 45.0)].any() and not v[t >= 65.0].any()
    assert PWM_PERIOD == 0.5


def test_sweep_cases_and_tables():
    from observers.study import SWEEP_FIELDS, sweep_cases
    from training.reproduce import sweep_tables

    cases = sweep_cases()
    assert [c[2] for c in cases[:3]] == [-3.0, 0.0, 3.0] and len(cases) == 3 + 2 * len(SWEEP_FIELDS)
    assert {name for _, factors, _ in cases for name in factors} == set(SWEEP_FIELDS)
    metric = {"theta_deg": 0.1, "T": 1.25, "sigma_MPa": 2.0, "cover_theta": 0.9, "cover_T": 0.95,
              "cover_sigma": 1.0, "events": 0}  # fmt: skip
    records = [
        {"profile": p, "case": c, "estimator": e, **metric, "T": t}
        for p in ("paper", "pwm") for c, t in (("a", 1.0), ("b", 2.5)) for e in ("X", "Y")
    ]  # fmt: skip
    md, csv_text, summary = sweep_tables(records)
    assert md.count("\n") == 2 + len(records) and csv_text.count("\n") == 1 + len(records)
    assert "| b | 2.50 | 2.50 |" in summary and summary.count("pwm profile") == 2


def test_coverage_counts_errors_inside_two_deviations():
    from observers.study import coverage

    t = np.array([0.5, 1.5, 2.5, 3.5])
    state = np.zeros((4, 5))
    estimate = np.zeros((4, 5))
    estimate[:, 2] = [0.0, 1.9, 2.1, -3.0]  # T errors against std 1 °C: inside, inside, out, out
    run = type("Run", (), {"t": t, "state": state})()
    out = coverage({"estimate": estimate, "std": np.ones((4, 4))}, run)
    assert out == {"cover_theta": 1.0, "cover_T": 0.5, "cover_sigma": 1.0}
    assert coverage({"estimate": estimate, "std": np.ones((4, 4))}, run, skip=2.0)["cover_T"] == 0.0


@pytest.mark.slow
def test_reproduce_writes_the_sweep(tmp_path):
    from observers.study import SWEEP_PROFILES, sweep_cases
    from training.cli import main

    assert main(["reproduce", "--out", str(tmp_path), "--no-mismatch"]) == 0
    resistance = (tmp_path / "resistance.md").read_text(encoding="utf-8")
    assert resistance.count("| paper | r_e × 1.2 |") == 4
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open(encoding="utf-8")))
    assert len(rows) == len(SWEEP_PROFILES) * len(sweep_cases()) * len(STUDY_ROWS)
    ui = {r["case"]: float(r["T"]) for r in rows if r["estimator"] == UI and r["profile"] == "paper"}
    # the +3 °C start cancels EKF-UI's in-band drag of T̂; from the true T or −3 °C it is worse
    assert ui["nominal, T̂ start +3 °C"] < ui["nominal, T̂ start +0 °C"] < ui["nominal, T̂ start -3 °C"]
    assert (tmp_path / "sweep_summary.md").read_text(encoding="utf-8").count("profile:") == 4
