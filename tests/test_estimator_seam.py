"""The estimator seam: an estimator written here and registered by name runs in
`SMAArmEstimated-v0`, its vector env, the batched observer and the observer benchmark, with no
other edit."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np
import pytest

import sma_gym  # noqa: F401  (registers the envs)
from observers import ESTIMATORS, Estimator
from observers.kernel import EVENT_BAD_INPUT, EVENT_NONE, FilterKernel
from observers.vector import BatchedObserver
from sma_gym import SMAArmParams

NAME = "alpha_beta"
DT = 0.01


@numba.njit(cache=False)
def alpha_beta_step(x, P, memory, y, V, constants):
    """θ̂, ω̂ by an α-β filter on the measured angle; T̂, σ̂ held; V unused."""
    gains = constants[0]
    if not (math.isfinite(y) and math.isfinite(V)):
        return EVENT_BAD_INPUT
    predicted = x[0] + gains[2] * x[1]
    residual = y - predicted
    x[0] = predicted + gains[0] * residual
    x[1] += gains[1] * residual / gains[2]
    memory[0] += 1.0  # steps since the reset
    return EVENT_NONE


@numba.njit(cache=False)
def alpha_beta_estimate(x, P, memory, constants, estimate, estimate_std):
    for i in range(4):
        estimate[i] = x[i]
        estimate_std[i] = math.sqrt(P[i, i])
    estimate[4] = 0.0


@dataclass(frozen=True)
class AlphaBetaTuning:
    alpha: float = 0.5
    beta: float = 0.1


class AlphaBeta(Estimator):
    TUNING = AlphaBetaTuning

    def make_kernel(self) -> FilterKernel:
        gains = np.array([self.tuning.alpha, self.tuning.beta, self.dt])
        return FilterKernel(alpha_beta_step, alpha_beta_estimate, (gains,), 4, 1, np.ones(4))

    def default_covariance(self) -> np.ndarray:
        return np.zeros((4, 4))


@pytest.fixture
def registered():
    ESTIMATORS[NAME] = AlphaBeta
    try:
        yield
    finally:
        del ESTIMATORS[NAME]


def alpha_beta_by_hand(measured: list[float], start: float, alpha: float, beta: float) -> np.ndarray:
    """The α-β recursion in plain Python: θ̂ after each measurement."""
    theta, omega, out = start, 0.0, []
    for y in measured:
        predicted = theta + DT * omega
        theta = predicted + alpha * (y - predicted)
        omega += beta * (y - predicted) / DT
        out.append(theta)
    return np.array(out)


def test_a_registered_estimator_runs_through_gym_make(registered):
    env = gym.make("sma_gym:SMAArmEstimated-v0", observer=NAME, alpha=0.3, task="sine")
    ekf_env = gym.make("sma_gym:SMAArmEstimated-v0", task="sine")  # the built-in one, side by side
    ekf_env.reset(seed=1)
    obs, info = env.reset(seed=1)
    cold = SMAArmParams().cold_state()
    np.testing.assert_allclose(obs[:5], np.float32([cold[0], 0.0, cold[2], cold[3] / 1e6, 0.0]))
    assert obs[5] == np.float32(info["reference"]) and env.unwrapped.dt == DT
    measured, observed = [], []
    for _ in range(40):
        obs, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
        ekf_obs, *_ = ekf_env.step(np.array([3.0], dtype=np.float32))
        measured.append(info["measured_angle"])
        observed.append(obs)
        assert info["estimate"][0] == pytest.approx(obs[0], abs=1e-6) and not info["observer_gated"]
    observed = np.array(observed)
    expected = alpha_beta_by_hand(measured, cold[0], 0.3, 0.1)
    np.testing.assert_allclose(observed[:, 0], expected.astype(np.float32), rtol=0, atol=1e-6)
    assert np.ptp(observed[:, 0]) > 1e-3  # the arm moved and θ̂ followed it
    np.testing.assert_array_equal(observed[:, 2:4], np.float32([[cold[2], cold[3] / 1e6]] * 40))
    assert ekf_obs[2] > cold[2] + 0.5  # the EKF-UI's own model heats T̂ under 3 V
    assert env.unwrapped is not env and env.get_wrapper_attr("observer").state.memory[0] == 40.0


def test_its_vector_env_equals_the_scalar_envs(registered):
    n = 3
    vec = gym.make_vec(
        "sma_gym:SMAArmEstimated-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        observer=NAME,
        beta=0.2,
    )
    sync = gym.make_vec(
        "sma_gym:SMAArmEstimated-v0", num_envs=n, vectorization_mode="sync", observer=NAME, beta=0.2
    )
    np.testing.assert_array_equal(vec.reset(seed=2)[0], sync.reset(seed=2)[0])
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = rng.uniform(0.0, 5.0, (n, 1)).astype(np.float32)
        a, b = vec.step(actions), sync.step(actions)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[4]["estimate"], b[4]["estimate"])
    assert np.ptp(a[0][:, 0]) > 0.0  # different arms, different estimates


def test_batched_observer_and_benchmark_pick_it_up(registered):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "speed"))
    import bench_observer

    batched = BatchedObserver(AlphaBeta(alpha=1.0), 4)
    batched.advance(np.zeros(4), np.array([0.1, 0.2, 0.3, 0.4]))
    np.testing.assert_allclose(batched.estimate[:, 0], [0.1, 0.2, 0.3, 0.4], rtol=1e-15)  # α = 1: θ̂ = y
    costs = bench_observer.estimator_costs(20, 1)
    assert NAME in costs and all(us > 0 for us in costs[NAME])


def test_unregistered_names_are_refused_after_the_fixture():
    assert NAME not in ESTIMATORS
    with pytest.raises(ValueError, match="unknown observer"):
        gym.make("sma_gym:SMAArmEstimated-v0", observer=NAME)


def test_each_kernel_gets_its_own_compiled_copies():
    """The templates are compiled per kernel and named apart (numba's disk cache keys on names)."""
    from observers import EKFUI
    from observers.kernel import SCALAR_TEMPLATES, specialise

    ours = specialise(AlphaBeta().kernel, SCALAR_TEMPLATES).step_and_observe
    ekf = specialise(EKFUI().kernel, SCALAR_TEMPLATES).step_and_observe
    assert ours is not ekf
    assert "alpha_beta_step" in ours.py_func.__qualname__ and "filter_step" in ekf.py_func.__qualname__
    assert ours.py_func.__qualname__ != ekf.py_func.__qualname__
