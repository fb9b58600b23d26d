"""`VectorThermalGuard`: N arms under one batched guard equal N scalar `ThermalGuard`s bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from controllers.guard import ThermalGuard, ThermalGuardWrapper, UncertaintyBox, VectorThermalGuard


class Replay:
    """A controller that requests the voltages it is given, one per act."""

    def __init__(self) -> None:
        self.next = 0.0

    def reset(self, seed=None) -> None:
        pass

    def act(self, observation, info):
        return np.array([self.next], dtype=np.float32)


@pytest.mark.parametrize("env_id", ["sma_gym:SMAArm-v0", "sma_gym:SMAArmEstimated-v0"])
def test_vector_guard_equals_scalar_guards_across_autoresets(env_id):
    n, steps = 3, 1000
    kw = {"task": "steps", "max_episode_steps": 400, "terminate_on_over_temperature": False}
    vec = VectorThermalGuard(gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw))
    obs_v, info_v = vec.reset(seed=5)
    scalars = [gym.make(env_id, **kw) for _ in range(n)]
    guards = [ThermalGuard.from_env(Replay(), env) for env in scalars]
    pairs = [env.reset(seed=5 + i) for i, env in enumerate(scalars)]
    for guard in guards:
        guard.reset()
    requests = np.random.default_rng(1).uniform(2.0, 6.0, (steps, n)).astype(np.float32)
    acted_any, ended = False, np.zeros(n, dtype=bool)
    for k in range(steps):
        obs_v, _, term_v, trunc_v, info_v = vec.step(requests[k].reshape(n, 1))
        for i, env in enumerate(scalars):
            if ended[i]:  # next-step autoreset: this step resets arm i, its action ignored
                pairs[i] = env.reset()
                guards[i].reset()
                np.testing.assert_array_equal(obs_v[i], pairs[i][0])
                assert info_v["guard_bound"][i] == guards[i].envelope.t_amb and not info_v["guard_acted"][i]
                continue
            guards[i].controller.next = float(requests[k, i])
            action = guards[i].act(*pairs[i])
            obs, _, _, _, info = env.step(action)
            pairs[i] = (obs, info)
            assert vec.applied[i] == guards[i].applied, (k, i)
            assert info_v["guard_bound"][i] == guards[i].bound and info_v["guard_acted"][i] == guards[i].acted
            np.testing.assert_array_equal(obs_v[i], obs)
            np.testing.assert_array_equal(info_v["state"][i], info["state"])
            acted_any |= guards[i].acted
        ended = np.logical_or(term_v, trunc_v)
    assert acted_any and ended.dtype == bool


def test_vector_guard_holds_every_arm_under_t_max_at_full_power():
    arms = gym.make_vec("sma_gym:SMAArm-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        terminate_on_over_temperature=False, max_episode_steps=3000)  # fmt: skip
    vec = VectorThermalGuard(arms, box=UncertaintyBox(ambient_rise=5.0))
    vec.reset(seed=0)
    peak = -np.inf
    for _ in range(3000):
        *_, info = vec.step(np.full((4, 1), 5.0, np.float32))
        peak = max(peak, info["state"][:, 2].max())
    assert peak <= vec.params.T_max and info["guard_acted"].all()


def test_vector_guard_refuses_what_the_scalar_guard_refuses():
    vec = gym.make_vec("sma_gym:SMAArm-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="warmest room"):
        VectorThermalGuard(vec, temperature_limit=30.0)


def test_guard_wrapper_caps_any_action_and_reports_it():
    """Around the env, full power requested every step: the wire stays at or below T_max, the
    info says the guard acted and with which bound; the applied voltages are those of a
    ThermalGuard around a controller that requests the same."""
    kw = {"task": "hold", "terminate_on_over_temperature": False, "max_episode_steps": 1500}
    wrapped = ThermalGuardWrapper(gym.make("sma_gym:SMAArm-v0", **kw))
    plain = gym.make("sma_gym:SMAArm-v0", **kw)
    guard = ThermalGuard.from_env(Replay(), plain)
    _, info = wrapped.reset(seed=2)
    pair = plain.reset(seed=2)
    guard.reset()
    full = np.array([5.0], dtype=np.float32)
    acted, peak = 0, -np.inf
    for _ in range(1500):
        _, _, _, _, info = wrapped.step(full)
        guard.controller.next = 5.0
        obs, _, _, _, plain_info = plain.step(guard.act(*pair))
        pair = (obs, plain_info)
        assert info["voltage"] == plain_info["voltage"] and info["guard_bound"] == guard.bound
        acted += info["guard_acted"]
        peak = max(peak, info["state"][2])
    assert peak <= plain.unwrapped.params.T_max and acted > 100 and info["guard_requested"] == 5.0
    with pytest.raises(RuntimeError, match="before reset"):
        ThermalGuardWrapper(gym.make("sma_gym:SMAArm-v0")).step(full)
