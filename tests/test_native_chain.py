"""The native vector env with the whole td3_integral.yml chain (PrecisionReward, ActionRepeat,
ErrorIntegral, RescaleAction) equals a DummyVecEnv of the wrapped scalar envs, arm for arm."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from training.rl_common import HYPERPARAMS_DIR, ZooConfig, load_hyperparams, make_env
from training.sb3_vec_env import NativeVecEnv, native_vec_env

ENV_ID = "SMAArmEstimated-v0"


def integral_recipe(wide: bool = False):
    """td3_integral.yml's env keywords (1.5 s episodes) and chain; ``wide``: PrecisionReward's band
    and cap widened so that its terms are not 0 under random actions."""
    zoo = ZooConfig.parse(load_hyperparams("td3", ENV_ID, HYPERPARAMS_DIR / "td3_integral.yml"))
    chain = [(name, dict(kw)) for name, kw in zoo.env_wrapper]
    if wide:
        assert chain[0][0] == "training.rl_wrappers.PrecisionReward"
        chain[0][1].update(tolerance_deg=20.0, log_cap_deg=180.0)
    return {**zoo.env_kwargs, "episode_seconds": 1.5}, tuple(chain)


@pytest.mark.parametrize("wide", [False, True])
def test_the_integral_chain_is_native_and_equals_the_scalar_chain(wide):
    env_kwargs, chain = integral_recipe(wide)
    n = 3
    native = native_vec_env(ENV_ID, n, env_kwargs, chain)
    assert isinstance(native, NativeVecEnv)
    dummy = DummyVecEnv([lambda: Monitor(make_env(ENV_ID, env_kwargs, chain))] * n)
    assert native.observation_space == dummy.observation_space
    assert native.action_space == dummy.action_space
    native.seed(7)
    dummy.seed(7)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):  # 15 agent steps per episode: two episode ends per arm, the integral saturated
        actions = rng.uniform(-1.0, 1.0, size=(n, 1)).astype(np.float32)
        obs, reward, done, infos = native.step(actions)
        ref_obs, ref_reward, ref_done, ref_infos = dummy.step(actions)
        np.testing.assert_array_equal(obs, ref_obs)
        np.testing.assert_array_equal(reward, ref_reward)
        np.testing.assert_array_equal(done, ref_done)
        for i in np.flatnonzero(done):
            ends += 1
            np.testing.assert_array_equal(
                infos[i]["terminal_observation"], ref_infos[i]["terminal_observation"]
            )
            assert infos[i]["episode"]["r"] == pytest.approx(ref_infos[i]["episode"]["r"], abs=1e-5)
    assert ends == 2 * n
    assert np.abs(obs[:, -1]).max() > 0.0  # the integral is in the observation


@pytest.mark.parametrize(
    "order",
    [
        ("training.rl_wrappers.ErrorIntegral", "training.rl_wrappers.ActionRepeat"),  # integral inside
        ("training.rl_wrappers.ActionRepeat", "training.rl_wrappers.PrecisionReward"),  # reward outside
        ("training.rl_wrappers.OracleState",),
    ],
)
def test_other_chains_fall_back(order):
    env_kwargs, chain = integral_recipe()
    kwargs = dict(chain)
    other = [(name, kwargs.get(name, {})) for name in order]
    assert native_vec_env(ENV_ID, 2, env_kwargs, other) is None


@pytest.mark.parametrize("n_envs, kind", [(1, "DummyVecEnv"), (2, "NativeVecEnv")])
def test_train_keeps_one_env_of_this_chain_scalar(tmp_path, n_envs, kind):
    """One env of td3_integral.yml's chain stays a DummyVecEnv (its episodes the scalar env's even
    after a termination inside a repeat: the shipped policy's command gives that policy)."""
    from training.train import TrainConfig, _vec_env

    env_kwargs, chain = integral_recipe()
    config = TrainConfig(algo="td3", out=tmp_path, env_id=ENV_ID, env_kwargs=env_kwargs)
    venv = _vec_env(config, chain, n_envs, native=True)
    assert type(venv).__name__ == kind and venv.num_envs == n_envs
