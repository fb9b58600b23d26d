"""The native vector env equals N scalar envs (a SyncVectorEnv of them), step by step."""

from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import sma_gym  # noqa: F401  (registers the ids)
from sma_gym import SMAArmParams, vector_env
from sma_gym.statics import constitutive_stress
from sma_gym.vector_env import SMAArmVectorEnv

RANDOMIZE = {"h0": (15.0, 30.0), "m_load": (0.02, 0.04), "A_s0": (66.0, 70.0)}


def assert_same(a, b, path="") -> None:
    """Bit-identical nested results (dicts, tuples, arrays), dtypes included."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert b.dtype == object and a.shape == b.shape, path
        for x, y in zip(a, b, strict=True):
            assert (x is None and y is None) or np.array_equal(x, y), path
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype, (path, a.dtype, b.dtype)
        np.testing.assert_array_equal(a, b, err_msg=path, strict=True)


def make_pair(n: int, mode: AutoresetMode, env_id: str = "sma_gym:SMAArm-v0", **kwargs):
    """The native vector env and a SyncVectorEnv of the scalar env, same keywords."""
    native = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kwargs
    )
    sync = gym.make_vec(
        env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kwargs
    )
    return native, sync


def run_pair(native, sync, steps: int, seed: int = 7) -> int:
    """Step both with the same random actions (some out of range); returns the episode ends."""
    rng = np.random.default_rng(seed)
    assert_same(native.reset(seed=seed), sync.reset(seed=seed), "reset")
    ends = 0
    for t in range(steps):
        actions = rng.uniform(-1.0, 6.0, size=(native.num_envs, 1)).astype(np.float32)
        out_native, out_sync = native.step(actions), sync.step(actions)
        assert_same(out_native, out_sync, f"step {t}")
        ends += int(np.sum(out_native[2] | out_native[3]))
    return ends


def test_step_args_name_the_kernel_parameters_in_order():
    """`StepArgs` (whose positions `STEP_ARG` gives observers.vector) is the kernels' signature."""
    kernel = vector_env.env_kernel

    def parameters(function):
        return tuple(inspect.signature(getattr(function, "py_func", function)).parameters)

    assert parameters(kernel.step_batch) == parameters(kernel.step_batch_serial) == kernel.StepArgs._fields
    assert parameters(kernel.step_env) == ("i", *kernel.StepArgs._fields)
    assert kernel.STEP_ARG.voltage == kernel.StepArgs._fields.index("voltage")


@pytest.mark.parametrize("n", [3, 70])  # 70 ≥ PARALLEL_MIN_ENVS runs the parallel kernel
def test_equals_sync_vector_env_across_autoresets(n):
    native, sync = make_pair(
        n, AutoresetMode.NEXT_STEP, episode_seconds=0.7, randomize=RANDOMIZE, task="setpoint"
    )
    assert (n >= vector_env.PARALLEL_MIN_ENVS) == (
        native.unwrapped._kernel is vector_env.env_kernel.step_batch
    )
    assert run_pair(native, sync, 300) >= 4 * n


def test_equals_sync_with_terminations():
    # T_max = 60 °C ends episodes early (terminated, with the termination penalty).
    native, sync = make_pair(4, AutoresetMode.NEXT_STEP, params={"T_max": 60.0}, task="steps")
    rng = np.random.default_rng(3)
    assert_same(native.reset(seed=11), sync.reset(seed=11))
    terminated = 0
    for _ in range(300):
        actions = rng.uniform(0.0, 5.0, size=(4, 1)).astype(np.float32)
        a, b = native.step(actions), sync.step(actions)
        assert_same(a, b)
        terminated += int(a[2].sum())
    assert terminated > 0


def test_equals_sync_across_measurement_noise_blocks():
    # 1100 steps of one episode cross four blocks of NOISE_CHUNK = 256 noise draws.
    native, sync = make_pair(2, AutoresetMode.NEXT_STEP, measurement_noise_std=0.05)
    assert_same(native.reset(seed=5), sync.reset(seed=5))
    actions = np.full((2, 1), 1.5, dtype=np.float32)
    for _ in range(1100):
        out = native.step(actions)
        assert_same(out, sync.step(actions))
    assert out[4]["time"][0] == pytest.approx(11.0) and not (out[2] | out[3]).any()


def test_same_step_autoreset_equals_sync():
    native, sync = make_pair(
        3, AutoresetMode.SAME_STEP, episode_seconds=0.5, randomize=RANDOMIZE, task="sine"
    )
    assert run_pair(native, sync, 160) >= 9


def test_disabled_autoreset_with_reset_mask_equals_sync():
    native, sync = make_pair(3, AutoresetMode.DISABLED, episode_seconds=0.2, randomize=RANDOMIZE)
    rng = np.random.default_rng(0)
    assert_same(native.reset(seed=1), sync.reset(seed=1))
    for _ in range(60):
        actions = rng.uniform(0.0, 5.0, size=(3, 1)).astype(np.float32)
        out = native.step(actions)
        assert_same(out, sync.step(actions))
        ended = out[2] | out[3]
        if ended.any():
            assert_same(
                native.reset(options={"reset_mask": ended.copy()}),
                sync.reset(options={"reset_mask": ended.copy()}),
            )


def test_reset_options_and_seed_list_match_scalar_env():
    state = [0.1, 0.0, 70.0, constitutive_stress(0.1, 0.5, 70.0, SMAArmParams()), 0.5]
    native, sync = make_pair(2, AutoresetMode.NEXT_STEP)
    for kwargs in ({"options": {"state": state, "reference": 0.3}}, {"options": {"reference": 0.2}}):
        assert_same(native.reset(seed=[5, 9], **kwargs), sync.reset(seed=[5, 9], **kwargs))
        actions = np.full((2, 1), 3.0, dtype=np.float32)
        for _ in range(20):
            assert_same(native.step(actions), sync.step(actions))


def test_vector_conventions():
    env = gym.make_vec("sma_gym:SMAArm-v0", num_envs=5, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, SMAArmVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert env.single_observation_space == gym.spaces.Box(-np.pi, np.pi, (2,), np.float32)
    assert env.single_action_space == gym.spaces.Box(0.0, 5.0, (1,), np.float32)
    assert env.observation_space.shape == (5, 2) and env.action_space.shape == (5, 1)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert info["state"].shape == (5, 5) and info["over_temperature"].dtype == np.bool_
    assert all(info[f"_{key}"].all() for key in vector_env.INFO_KEYS)
    assert env.np_random_seed == tuple(range(5))
    obs2, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs2)
    # without a vectorization_mode, make_vec picks the native vector env
    assert isinstance(gym.make_vec("sma_gym:SMAArm-v0", num_envs=2).unwrapped, SMAArmVectorEnv)


def test_same_seed_same_results_and_seeds_differ_between_arms():
    a = SMAArmVectorEnv(4, randomize=RANDOMIZE)
    b = SMAArmVectorEnv(4, randomize=RANDOMIZE)
    obs_a, info_a = a.reset(seed=42)
    obs_b, info_b = b.reset(seed=42)
    assert_same((obs_a, info_a), (obs_b, info_b))
    assert len({float(p.h0) for p in a.episode_params}) == 4  # each arm drew its own parameters
    actions = np.full((4, 1), 4.0, dtype=np.float32)
    for _ in range(30):
        assert_same(a.step(actions), b.step(actions))


def test_over_stress_equals_sync_and_follows_each_arms_sigma_max():
    # T_max = 60 °C ends episodes within a second at 5 V: autoresets redraw sigma_max per arm.
    native, sync = make_pair(
        3, AutoresetMode.NEXT_STEP, params={"T_max": 60.0}, randomize={"sigma_max": (1.0e8, 1.6e8)}
    )
    assert_same(native.reset(seed=2), sync.reset(seed=2))
    actions = np.full((3, 1), 5.0, dtype=np.float32)
    flagged, limits = 0, set()
    for _ in range(300):
        out = native.step(actions)
        assert_same(out, sync.step(actions))
        info, env = out[4], native.unwrapped
        sigma_max = np.array([p.sigma_max for p in env.episode_params])
        np.testing.assert_array_equal(info["over_stress"], info["state"][:, 3] > sigma_max)
        flagged += int(info["over_stress"].sum())
        limits.update(sigma_max.tolist())
    assert 0 < flagged < 900 and len(limits) > 3


def test_non_numeric_actions_raise_type_error():
    env = SMAArmVectorEnv(2)
    env.reset(seed=0)
    for bad in (np.array([["2.0"], ["1.0"]]), None, [[True], [False]], {"a": 1}):
        with pytest.raises(TypeError, match=r"actions must be a numeric array of shape \(2, 1\)"):
            env.step(bad)
    env.step([[1], [2]])  # integers are volts


def test_errors():
    with pytest.raises(ValueError, match="num_envs"):
        SMAArmVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        SMAArmVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="unknown task"):
        SMAArmVectorEnv(2, task="dance")
    env = SMAArmVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 1)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 1\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="arm 1 must be a finite voltage"):
        env.step(np.array([[1.0], [np.nan]]))
    with pytest.raises(ValueError, match="num_envs=2 entries"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"colour": "red"})
    disabled = SMAArmVectorEnv(1, autoreset_mode=AutoresetMode.DISABLED, episode_seconds=0.02)
    disabled.reset(seed=0)
    disabled.step(np.zeros((1, 1)))
    *_, truncated, _ = disabled.step(np.zeros((1, 1)))
    assert truncated[0]
    with pytest.raises(RuntimeError, match="DISABLED"):
        disabled.step(np.zeros((1, 1)))


# --- the estimated-state vector env and the batched observer -----------------------------------
def make_estimated_pair(n: int, mode: AutoresetMode, **kwargs):
    return make_pair(n, mode, "sma_gym:SMAArmEstimated-v0", **kwargs)


@pytest.mark.parametrize("n", [3, 70, 130])  # one plant-and-filter loop (serial); two parallel loops
def test_estimated_equals_sync_vector_env_across_autoresets(n):
    from observers.vector import SMAArmEstimatedVectorEnv

    native, sync = make_estimated_pair(
        n, AutoresetMode.NEXT_STEP, episode_seconds=0.6, randomize=RANDOMIZE, observer_params={"h0": 25.0}
    )
    assert isinstance(native.unwrapped, SMAArmEstimatedVectorEnv)
    assert native.single_observation_space == sync.single_observation_space
    assert run_pair(native, sync, 200) >= 3 * n


def test_estimated_same_step_and_observer_options_equal_sync():
    native, sync = make_estimated_pair(
        2, AutoresetMode.SAME_STEP, episode_seconds=0.4, observer="ekf", task="sine"
    )
    assert run_pair(native, sync, 90) >= 4
    options = {"observer_state": [0.0, 0.0, 60.0, 1.1e8], "reference": 0.1}
    assert_same(native.reset(seed=3, options=options), sync.reset(seed=3, options=options))
    actions = np.full((2, 1), 2.0, dtype=np.float32)
    for _ in range(30):
        assert_same(native.step(actions), sync.step(actions))
    with pytest.raises(ValueError, match="x0"):
        native.reset(options={"observer_state": [0.0, 1.0]})


@pytest.mark.parametrize("name", ["ekf_ui", "aekf"])
def test_batched_observer_equals_scalar_estimators(name):
    from observers import make_estimator
    from observers.vector import BatchedObserver

    n = 65  # ≥ PARALLEL_MIN_ENVS: the parallel kernel
    batched = BatchedObserver(make_estimator(name), n)
    scalars = [make_estimator(name) for _ in range(n)]
    rng = np.random.default_rng(0)
    for k in range(120):
        V = rng.uniform(0.0, 5.0, n)
        y = -0.35 + 0.002 * k * rng.uniform(0.5, 1.5, n)
        active = rng.uniform(size=n) < 0.9
        batched.advance(V, y, active=active)
        for i in np.flatnonzero(active):
            scalars[i].advance(V[i], y[i])
        if k == 60:
            batched.reset([3, 7])
            scalars[3].reset()
            scalars[7].reset()
    np.testing.assert_array_equal(batched.estimate, np.array([s.estimate for s in scalars]), strict=True)
    np.testing.assert_array_equal(batched.estimate_std, np.array([s.estimate_std for s in scalars]))
    with pytest.raises(ValueError, match="filter 2 must be finite"):
        batched.advance(np.zeros(n), np.where(np.arange(n) == 2, np.nan, 0.0))


def _allocations_of_filter_steps(name: str, n: int, steps: int) -> int:
    """numba's allocation count over ``steps`` serial batched steps of ``n`` filters."""
    from numba.core.runtime import _nrt_python, rtsys

    from observers import make_estimator
    from observers.vector import BatchedObserver

    batched = BatchedObserver(make_estimator(name), n)
    V, y = np.full(n, 2.0), np.full(n, -0.3)
    batched.advance(V, y)  # compiled and warm
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats().alloc
        for _ in range(steps):
            batched.advance(V, y)
        return rtsys.get_allocation_stats().alloc - before
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()


@pytest.mark.parametrize("name", ["ekf_ui", "aekf"])
def test_the_filter_step_allocates_no_arrays(name):
    """Four times the filters, the same allocations (those of passing the arrays in, per call): a work
    array per filter step in the EKF's prediction or update would add one per filter and step."""
    n = 8  # 8 and 32 < PARALLEL_MIN_ENVS: the serial loop
    assert _allocations_of_filter_steps(name, 4 * n, 20) == _allocations_of_filter_steps(name, n, 20)


def test_render_gives_the_scalar_frames():
    native, sync = make_pair(2, AutoresetMode.NEXT_STEP, render_mode="rgb_array")
    native.reset(seed=0)
    sync.reset(seed=0)
    actions = np.full((2, 1), 4.0, dtype=np.float32)
    for _ in range(30):
        native.step(actions)
        sync.step(actions)
    frames, expected = native.render(), sync.render()
    assert len(frames) == 2 and frames[0].shape == expected[0].shape
    for got, want in zip(frames, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    assert SMAArmVectorEnv(1).render() is None
