"""Stable-Baselines3 ``VecEnv`` over a native sma-gym vector env (one batched call per step).

`NativeVecEnv.make("sma_gym:SMAArm-v0", num_envs=16, **env_kwargs)` builds the env id's native
vector env (``vectorization_mode="vector_entry_point"``) and presents it with SB3's conventions:
the step that ends an episode returns the next episode's first observation and puts the last one
in ``infos[i]["terminal_observation"]`` (with ``"TimeLimit.truncated"``), and ``infos[i]["episode"]``
holds its return and length, as `stable_baselines3.common.monitor.Monitor` records them.

``repeat`` and ``action_bounds`` do at the vector level what ``training.rl_wrappers.ActionRepeat``
and ``gymnasium.wrappers.RescaleAction`` do to one env: each agent action is held for ``repeat``
control periods (rewards summed) and is read in ``action_bounds``, rescaled onto [0, V_max].
`native_vec_env` builds one from a ``sma-gym train`` wrapper chain when the chain has only those
two wrappers. Its episodes equal those of a ``DummyVecEnv`` of the wrapped scalar envs seeded
alike, bit for bit, except after an episode that terminates inside a repeat: the other periods
of that repeat are not part of it, and the arm starts its next episode afresh at the repeat's
end (one more reset than the scalar env makes, so its later episodes are drawn differently).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.utils import rescale_box
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from controllers.policy import ACTION_REPEAT, RESCALE_ACTION

__all__ = ["NativeVecEnv", "native_vec_env"]


class NativeVecEnv(VecEnv):
    """SB3 view of a native sma-gym ``VectorEnv`` built with ``autoreset_mode=DISABLED``.

    ``repeat``: control periods per agent step (≥ 1); ``action_bounds``: the (low, high) that
    the agent's actions span, mapped linearly onto the env's voltage box (None: volts).
    """

    def __init__(
        self, venv: gym.vector.VectorEnv, repeat: int = 1, action_bounds: tuple[float, float] | None = None
    ) -> None:
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.DISABLED:
            raise ValueError(f"NativeVecEnv needs a vector env with autoreset_mode DISABLED, got {mode!r}")
        if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
            raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
        action_space = venv.single_action_space
        self._to_volts = None
        if action_bounds is not None:  # RescaleAction's own map, float32 bounds as train's chain has them
            low, high = (np.float32(b) for b in action_bounds)
            action_space, _, self._to_volts = rescale_box(action_space, low, high)
        self.venv, self.repeat = venv, repeat
        super().__init__(venv.num_envs, _unseeded(venv.single_observation_space), _unseeded(action_space))
        self._volts: np.ndarray | None = None
        self._episode_return = np.zeros(self.num_envs)
        self._episode_length = np.zeros(self.num_envs, dtype=np.int64)
        self._episode_start = np.full(self.num_envs, time.time())

    @classmethod
    def make(
        cls, env_id: str, num_envs: int, repeat: int = 1, action_bounds=None, **kwargs: Any
    ) -> NativeVecEnv:
        """The native vector env of ``env_id`` with the env keywords ``kwargs`` (an
        ``episode_seconds`` as the time limit, as `controllers.policy.make_env` gives it)."""
        from sma_gym.env import length_as_time_limit  # registers the ids, too

        venv = gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.DISABLED,
            **length_as_time_limit(kwargs),
        )
        return cls(venv, repeat, action_bounds)

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else self._seeds
        options = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        self._episode_start[:] = time.time()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions).reshape(self.num_envs, -1)
        self._volts = actions if self._to_volts is None else self._to_volts(actions)

    def step_wait(self):
        n = self.num_envs
        total = np.zeros(n)
        ended = np.zeros(n, dtype=bool)  # the arm's episode ended in this agent step
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        for period in range(self.repeat):
            obs, reward, terminated, truncated, _ = self.venv.step(self._volts)
            stopped = terminated | truncated
            if not (stopped.any() or ended.any()):  # every arm still in its episode
                total += reward
                continue
            live = ~ended
            total[live] += reward[live]
            for i in np.flatnonzero(stopped & live):
                infos[i]["terminal_observation"] = obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            ended |= stopped
            if period + 1 < self.repeat and stopped.any():  # DISABLED: reset before stepping on
                self.venv.reset(options={"reset_mask": stopped})
        if ended.any():  # a fresh first observation for every arm whose episode ended
            obs, _ = self.venv.reset(options={"reset_mask": ended})
        self._record_episodes(total, ended, infos)
        return obs, total.astype(np.float32), ended, infos

    def _record_episodes(self, total: np.ndarray, ended: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Monitor's ``infos[i]["episode"]`` (return "r", agent steps "l", seconds "t")."""
        self._episode_return += total
        self._episode_length += 1
        now = time.time()
        for i in np.flatnonzero(ended):
            infos[i]["episode"] = {
                "r": round(float(self._episode_return[i]), 6),
                "l": int(self._episode_length[i]),
                "t": round(now - float(self._episode_start[i]), 6),
            }
            self._episode_return[i], self._episode_length[i], self._episode_start[i] = 0.0, 0, now

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.venv.unwrapped, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"NativeVecEnv cannot set {attr_name!r} per env")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"NativeVecEnv has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _unseeded(box: gym.spaces.Box) -> gym.spaces.Box:
    """A copy of ``box`` with no random generator yet: the vector env's may have drawn samples,
    and VecNormalize pickles its observation space (same seed, same file, byte for byte)."""
    return gym.spaces.Box(box.low, box.high, box.shape, box.dtype)


def native_vec_env(
    env_id: str, num_envs: int, env_kwargs: Mapping[str, Any], chain: Sequence[tuple[str, Mapping[str, Any]]]
) -> NativeVecEnv | None:
    """`NativeVecEnv` of ``env_id`` with the wrapper ``chain`` (innermost first), or None when the
    id has no native vector entry point or the chain holds a wrapper other than one
    ``ActionRepeat`` inside one ``RescaleAction``."""
    import sma_gym  # noqa: F401 - registers the ids

    if gym.spec(env_id).vector_entry_point is None:
        return None
    names = [name for name, _ in chain]
    if any(name not in (ACTION_REPEAT, RESCALE_ACTION) for name in names) or len(set(names)) < len(names):
        return None
    kwargs = {name: dict(kw) for name, kw in chain}
    repeat = kwargs.get(ACTION_REPEAT, {}).get("repeat", 1)
    rescale = kwargs.get(RESCALE_ACTION)
    bounds = None if rescale is None else (rescale["min_action"], rescale["max_action"])
    return NativeVecEnv.make(env_id, num_envs, repeat, bounds, **dict(env_kwargs))
