"""The hybrid EKF (observers.hybrid, observers.hybrid_ekf): registered through the seam, deterministic,
honest about its uncertainty, and it reads T from the angle under a thermal mismatch."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import sma_gym
from observers import ESTIMATORS, HybridEKF, hybrid, make_estimator
from observers.hybrid_ekf import hybrid_state
from observers.study import (
    INITIAL_OFFSET,
    StudyConfig,
    coverage,
    estimation_metrics,
    run_estimator,
    simulate_plant,
)
from observers.vector import BatchedObserver
from sma_gym import SMAArmParams

NAME = "hybrid_ekf"
FROZEN_LOSS = {  # the default tuning with the thermal factors κ, λ taken out (no variance, no random walk)
    "Q": (1e-10, 1e-4, 1e-4, 1e10, 1e-9, 0.0, 0.0),
    "P0": (1e-4, 1e-4, 4.0, 1e14, 1e-4, 0.0, 0.0),
}
SHORT = StudyConfig(seconds=30.0, skip=10.0)


@pytest.fixture(scope="module")
def nominal_run():
    return simulate_plant(None, SHORT)


@pytest.fixture(scope="module")
def hotter_run():
    """The paper's profile on a plant whose convection h0 is 20 % below the observer's."""
    return simulate_plant(SMAArmParams().replace(h0=16.0), SHORT)


def test_registered_and_runs_in_the_estimated_env():
    assert ESTIMATORS[NAME] is HybridEKF
    env = gym.make("sma_gym:SMAArmEstimated-v0", observer=NAME, task="sine")
    obs, info = env.reset(seed=0)
    assert obs.shape == (6,) and info["estimate"].shape == (5,) and info["estimate_std"].shape == (4,)
    for _ in range(200):
        obs, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    truth, estimate = info["state"], info["estimate"]
    assert abs(estimate[2] - truth[2]) < 3.0 and abs(estimate[0] - truth[0]) < 0.01
    extra = hybrid_state(env.get_wrapper_attr("observer").state)
    assert set(extra) >= {"martensite", "xi_M", "xi_A", "heat_gain", "loss_gain", "loss_gain_std"}
    assert abs(extra["martensite"] - truth[4]) < 0.05


def test_vector_env_and_batched_observer_equal_the_scalar_ones():
    kw = {"observer": NAME, "task": "sine"}
    vec = gym.make_vec("sma_gym:SMAArmEstimated-v0", 3, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec("sma_gym:SMAArmEstimated-v0", 3, vectorization_mode="sync", **kw)
    np.testing.assert_array_equal(vec.reset(seed=2)[0], sync.reset(seed=2)[0])
    rng = np.random.default_rng(0)
    for _ in range(40):
        actions = rng.uniform(0.0, 5.0, (3, 1)).astype(np.float32)
        a, b = vec.step(actions), sync.step(actions)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[4]["estimate_std"], b[4]["estimate_std"])
    est = HybridEKF()
    batched = BatchedObserver(HybridEKF(), 2)
    ys, volts = np.array([-0.35, -0.34]), np.array([2.0, 4.0])
    batched.advance(volts, ys)
    est.step(4.0, -0.34)
    np.testing.assert_array_equal(batched.estimate[1], est.estimate)
    np.testing.assert_array_equal(hybrid_state(batched.state)["xi_M"][1], est.hybrid_state()["xi_M"])


def test_deterministic_bit_for_bit(nominal_run):
    a = run_estimator(NAME, nominal_run)
    b = run_estimator(NAME, nominal_run)
    np.testing.assert_array_equal(a["estimate"], b["estimate"])
    np.testing.assert_array_equal(a["std"], b["std"])


def test_reported_deviations_cover_the_error(nominal_run):
    out = run_estimator(NAME, nominal_run, offset=INITIAL_OFFSET)
    covered = coverage(out, nominal_run)
    assert covered["cover_T"] >= 0.9 and covered["cover_theta"] >= 0.9 and covered["cover_sigma"] >= 0.9


def test_reads_temperature_from_the_angle_under_a_thermal_mismatch(hotter_run):
    """h0 × 0.8: with the thermal factors the T error after 10 s is ≈ 0.4 °C and inside ±2σ;
    without them (κ = λ = 1 frozen) T̂ stays near the nominal thermal model, 1.7 °C off, 36 % of
    the steps inside ±2σ."""
    nominal = SMAArmParams()
    with_loss = run_estimator(NAME, hotter_run, nominal)
    frozen = run_estimator(NAME, hotter_run, nominal, **FROZEN_LOSS)
    good, bad = (estimation_metrics(r, hotter_run, SHORT) for r in (with_loss, frozen))
    assert good["T"] < 0.6 < 1.2 < bad["T"]
    assert good["theta_deg"] < 0.1 and good["sigma_MPa"] < 1.0
    assert coverage(with_loss, hotter_run)["cover_T"] > 0.95 > 0.5 > coverage(frozen, hotter_run)["cover_T"]
    assert with_loss["estimate"][-1, 2] > frozen["estimate"][-1, 2]  # the hotter plant, seen


def test_reset_puts_martensite_on_the_heating_curve_and_rebases_the_memories():
    est = make_estimator(NAME)
    p = SMAArmParams()
    est.reset()
    cold = est.hybrid_state()
    assert cold["martensite"] == 1.0 and cold["heat_gain"] == cold["loss_gain"] == 1.0
    sigma = p.sigma_cold
    mid_band = p.A_s0 + sigma / p.C_A + 0.5 * (p.A_f - p.A_s0)
    est.reset(x0=[0.0, 0.0, mid_band, sigma])
    state = est.hybrid_state()
    assert state["martensite"] == pytest.approx(0.5, abs=1e-12)
    assert state["xi_M"] == pytest.approx(1.0, abs=1e-9)  # on the major heating curve
    full = est.default_initial_state()
    full[hybrid.MARTENSITE] = 0.3
    est.reset(x0=full)
    assert est.hybrid_state()["martensite"] == 0.3


def test_temperature_is_kept_near_the_major_loop_where_the_band_is_steep():
    p = SMAArmParams()
    vec = p.plant_vector()
    sigma = 130e6
    on_heating = p.A_s0 + sigma / p.C_A + 0.5 * (p.A_f - p.A_s0)  # ξ = 0.5 on the major heating curve
    on_cooling = p.M_f + sigma / p.C_M + 0.5 * (p.M_s - p.M_f)
    margin = hybrid.ENVELOPE_MARGIN
    assert hybrid.inside_major_loop(on_heating + 5.0, sigma, 0.5, vec) == pytest.approx(on_heating + margin)
    assert hybrid.inside_major_loop(on_cooling - 5.0, sigma, 0.5, vec) == pytest.approx(on_cooling - margin)
    assert hybrid.inside_major_loop(70.0, sigma, 0.5, vec) == 70.0  # inside the loop
    assert hybrid.inside_major_loop(150.0, sigma, 0.01, vec) == 150.0  # austenite: the flat end
    assert hybrid.inside_major_loop(25.0, sigma, 0.99, vec) == 25.0  # martensite: the flat end


def test_bad_input_is_refused_and_an_outlier_restarts_the_filter():
    est = HybridEKF(max_rejections=2)
    before = est.estimate
    with pytest.raises(ValueError, match="finite"):
        est.step(1.0, float("nan"))
    np.testing.assert_array_equal(est.estimate, before)
    est.step(1.0, 2.0)
    assert est.gated
    est.step(1.0, 2.0)
    assert est.reinitialised and est.estimate[0] == 2.0 and np.isfinite(est.P).all()


def test_thermal_factors_enter_the_plant_vector():
    p = SMAArmParams().plant_vector()
    out = np.empty_like(p)
    hybrid.thermal_model(p, 1.25, 0.8, out)
    slots = sma_gym.model_terms.SLOT
    assert out[slots.INV_R] == p[slots.INV_R] * 1.25
    assert out[slots.H0] == p[slots.H0] * 0.8 and out[slots.H2] == p[slots.H2] * 0.8
    changed = {slots.INV_R, slots.H0, slots.H2}
    assert all(out[i] == p[i] for i in range(p.size) if i not in changed)


def test_jacobian_of_the_thermal_factors_matches_finite_differences():
    """The κ and λ columns of the filter's A, against central differences of model.rates."""
    from sma_gym import model

    p = SMAArmParams().plant_vector()
    x = np.array([0.0, 0.01, 84.0, 130e6, 0.5])
    A5, B5, A = np.empty((5, 5)), np.empty(5), np.empty((7, 7))
    pw = np.empty_like(p)
    V = 1.1
    hybrid.thermal_model(p, 1.1, 0.9, pw)
    branch = model.select_branch(x[1], x[2], x[3], x[4], V, pw)
    assert branch == model.HEATING
    hybrid.system_matrix(x, V, branch, 1.0, p, pw, A5, B5, A)
    for column, (dk, dl) in ((hybrid.HEAT_GAIN, (1e-6, 0.0)), (hybrid.LOSS_GAIN, (0.0, 1e-6))):
        hi, lo = np.empty_like(p), np.empty_like(p)
        hybrid.thermal_model(p, 1.1 + dk, 0.9 + dl, hi)
        hybrid.thermal_model(p, 1.1 - dk, 0.9 - dl, lo)
        up, down = (np.array(model.rates(*x[:4], V, branch, 1.0, q)) for q in (hi, lo))
        fd = (up - down) / 2e-6
        fd[3] /= hybrid.SIGMA_SCALE
        np.testing.assert_allclose(A[:5, column], fd, rtol=1e-5, atol=1e-9)


def _below_the_heating_band():
    """A heating state 3 °C below the band (the held branch NO_BRANCH, its slope zero) and its
    filter plant vector."""
    from sma_gym import model

    p = SMAArmParams().plant_vector()
    x = np.array([0.0, 0.0, 0.0, 100e6, 1.0])
    x[2] = p[model.SLOT.AS0] + x[3] / p[model.SLOT.C_A] - 3.0
    pw = np.empty_like(p)
    hybrid.thermal_model(p, 1.0, 1.0, pw)
    assert model.select_branch(x[1], x[2], x[3], x[4], 5.0, pw) == model.NO_BRANCH
    return model, p, pw, x


def test_divided_difference_sees_the_band_from_below():
    """With temperature_step δ the T column is the central difference over T ± δ on the branch the
    state moves along: 3 °C below the band, where the analytic ∂ξ̇/∂T is zero, δ = 5 °C sees it."""
    model, p, pw, x = _below_the_heating_band()
    A5, B5, A = np.empty((5, 5)), np.empty(5), np.empty((7, 7))
    memories = np.array([1.0, 1.0])
    branch, memory = hybrid.moving_branch(x, 5.0, memories, pw)
    assert branch == model.HEATING and memory == 1.0
    hybrid.system_matrix(x, 5.0, model.NO_BRANCH, 1.0, p, pw, A5, B5, A)
    assert A[hybrid.MARTENSITE, hybrid.TEMPERATURE] == 0.0
    hybrid.system_matrix(x, 5.0, model.NO_BRANCH, 1.0, p, pw, A5, B5, A, 5.0, branch, memory)
    up, down = (np.array(model.rates(*x[:2], x[2] + d, x[3], 5.0, branch, memory, pw)) for d in (5.0, -5.0))
    fd = (up - down) / 10.0
    fd[3] /= hybrid.SIGMA_SCALE
    np.testing.assert_allclose(A[:5, hybrid.TEMPERATURE], fd, rtol=1e-12)
    assert A[hybrid.MARTENSITE, hybrid.TEMPERATURE] < 0.0  # warmer: faster to austenite


def test_heat_flow_noise_moves_stress_with_temperature():
    """An unmodelled heat flow enters P along ∂rates/∂V², not on T alone: σ moves with T by Θ (the
    truth's σ integrates Θ Ṫ), so a T error is seen in the angle."""
    model, p, pw, x = _below_the_heating_band()
    A5, B5, A = np.empty((5, 5)), np.empty(5), np.zeros((7, 7))
    model.jacobian(x, 5.0, model.NO_BRANCH, 1.0, pw, A5, B5)
    direction = np.empty(7)
    hybrid.heat_flow_direction(B5, direction)
    P = np.zeros((7, 7))
    hybrid.propagate_covariance(P, A, 1e-3, np.zeros(7), -1.0, 0.25, direction)
    assert P[2, 2] == pytest.approx(0.25)
    theta_mpa = p[model.SLOT.THETA_TH] / hybrid.SIGMA_SCALE  # MPa/°C
    assert P[hybrid.STRESS, 2] == pytest.approx(0.25 * theta_mpa) and theta_mpa > 0.0
    assert np.all(np.linalg.eigvalsh(P) > -1e-15)


# --- the targets on the full study (slow) ---------------------------------------------------------
@pytest.fixture(scope="module")
def paper_sweep():
    from observers.study import run_sweep

    return {r["case"]: r for r in run_sweep(("paper",), rows={"hybrid": (NAME, {})})}


@pytest.mark.slow
def test_start_offsets_on_the_paper_profile(paper_sweep):
    """Nominal plant, T̂ started −3, 0 and +3 °C off: T RMSE after 20 s ≤ 0.5 °C (0.19–0.25)."""
    for dT in ("-3", "+0", "+3"):
        m = paper_sweep[f"nominal, T̂ start {dT} °C"]
        assert m["T"] <= 0.5 and m["theta_deg"] <= 0.25 and m["sigma_MPa"] <= 3.0, (dT, m)
        assert m["cover_T"] >= 0.95 and m["cover_theta"] >= 0.95 and m["cover_sigma"] >= 0.95, (dT, m)


@pytest.mark.slow
def test_convection_mismatch_on_the_paper_profile(paper_sweep):
    """h0 × 0.8 and × 1.2: T RMSE after 20 s ≤ 1.5 °C (0.93, 0.25), θ ≤ 0.25°, σ ≤ 3 MPa, where every
    ξ-free estimator is 5–8 °C off."""
    for f in ("0.8", "1.2"):
        m = paper_sweep[f"h0 × {f}"]
        assert m["T"] <= 1.5 and m["theta_deg"] <= 0.25 and m["sigma_MPa"] <= 3.0, (f, m)


@pytest.mark.slow
def test_heat_capacity_mismatch_on_the_paper_profile(paper_sweep):
    """c_p × 0.8 and × 1.2 (both heat rates off by 1/s): T RMSE after 20 s ≤ 1.5 °C (0.81, 0.55),
    θ ≤ 0.25°, σ ≤ 3 MPa; with the analytic T column (temperature_step 0) c_p × 0.8 is 3.2 °C."""
    for f in ("0.8", "1.2"):
        m = paper_sweep[f"c_p × {f}"]
        assert m["T"] <= 1.5 and m["theta_deg"] <= 0.25 and m["sigma_MPa"] <= 3.0, (f, m)


@pytest.mark.slow
def test_real_time_on_one_core_and_batched():
    """≤ 1 ms per 10 ms step: the compiled loop, and the estimated vector env per arm."""
    import time

    tr = simulate_plant(None, StudyConfig(seconds=20.0))
    est = HybridEKF()
    est.run(tr.voltage[:10], tr.measured[:10])  # compiled
    est.reset()
    start = time.perf_counter()
    est.run(tr.voltage, tr.measured)
    assert (time.perf_counter() - start) / len(tr.t) < 1e-3
    envs = gym.make_vec(
        "sma_gym:SMAArmEstimated-v0", 16, vectorization_mode="vector_entry_point", observer=NAME
    )
    envs.reset(seed=0)
    actions = np.full((16, 1), 1.0, dtype=np.float32)
    envs.step(actions)
    start = time.perf_counter()
    for _ in range(200):
        envs.step(actions)
    assert (time.perf_counter() - start) / 200 / 16 < 1e-3
