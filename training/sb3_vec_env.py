"""Stable-Baselines3 ``VecEnv`` over a native sma-gym vector env (one batched call per step).

`NativeVecEnv.make("sma_gym:SMAArm-v0", num_envs=16, **env_kwargs)` builds the env id's native
vector env (``vectorization_mode="vector_entry_point"``) and presents it with SB3's conventions:
the step that ends an episode returns the next episode's first observation and puts the last one
in ``infos[i]["terminal_observation"]`` (with ``"TimeLimit.truncated"``), and ``infos[i]["episode"]``
holds its return and length, as `stable_baselines3.common.monitor.Monitor` records them.

``repeat`` and ``action_bounds`` do at the vector level what ``training.rl_wrappers.ActionRepeat``
and ``gymnasium.wrappers.RescaleAction`` do to one env: each agent action is held for ``repeat``
control periods (rewards summed) and is read in ``action_bounds``, rescaled onto [0, V_max].
``precision`` adds ``training.rl_wrappers.PrecisionReward``'s terms to each control period's
reward (inside the repeat), ``integral`` appends ``training.rl_wrappers.ErrorIntegral``'s integral
to each agent step's observation (outside the repeat), with the scalar wrappers' own code per
arm. `native_vec_env` builds one from a ``sma-gym train`` wrapper chain when the chain has only
those wrappers, in that order (PrecisionReward, ActionRepeat, ErrorIntegral, RescaleAction, each
optional). Its episodes equal those of a ``DummyVecEnv`` of the wrapped scalar envs seeded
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

from controllers.policy import ACTION_REPEAT, ERROR_INTEGRAL, RESCALE_ACTION, ErrorIntegrator
from training.rl_wrappers import PRECISION_REWARD, integral_space, precision_settings, precision_terms

__all__ = ["NATIVE_CHAIN", "NativeVecEnv", "native_vec_env"]

# the wrappers NativeVecEnv does itself, innermost first (a chain holds each at most once, in this order)
NATIVE_CHAIN = (PRECISION_REWARD, ACTION_REPEAT, ERROR_INTEGRAL, RESCALE_ACTION)


class NativeVecEnv(VecEnv):
    """SB3 view of a native sma-gym ``VectorEnv`` built with ``autoreset_mode=DISABLED``.

    ``repeat``: control periods per agent step (≥ 1); ``action_bounds``: the (low, high) that
    the agent's actions span, mapped linearly onto the env's voltage box (None: volts);
    ``precision``: `PrecisionReward`'s keywords (None: the env's reward alone); ``integral``:
    `ErrorIntegral`'s keywords (None: no integral in the observation).
    """

    def __init__(
        self,
        venv: gym.vector.VectorEnv,
        repeat: int = 1,
        action_bounds: tuple[float, float] | None = None,
        precision: Mapping[str, Any] | None = None,
        integral: Mapping[str, Any] | None = None,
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
        self._precision = None if precision is None else precision_settings(**precision)
        observation_space = venv.single_observation_space
        self._integrators: list[ErrorIntegrator] | None = None
        if integral is not None:  # one scalar integrator per arm: the wrapper's arithmetic exactly
            self._integrators = [ErrorIntegrator.of(integral) for _ in range(venv.num_envs)]
            observation_space = integral_space(observation_space, self._integrators[0])
        super().__init__(venv.num_envs, _unseeded(observation_space), _unseeded(action_space))
        self._volts: np.ndarray | None = None
        self._episode_return = np.zeros(self.num_envs)
        self._episode_length = np.zeros(self.num_envs, dtype=np.int64)
        self._episode_start = np.full(self.num_envs, time.time())

    @classmethod
    def make(
        cls, env_id: str, num_envs: int, repeat: int = 1, action_bounds=None, precision=None, integral=None,
        **kwargs: Any,
    ) -> NativeVecEnv:  # fmt: skip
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
        return cls(venv, repeat, action_bounds, precision, integral)

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else self._seeds
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        self._episode_start[:] = time.time()
        return self._integrate("reset", obs, info["time"], np.ones(self.num_envs, dtype=bool))

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions).reshape(self.num_envs, -1)
        self._volts = actions if self._to_volts is None else self._to_volts(actions)

    def step_wait(self):
        n = self.num_envs
        total = np.zeros(n)
        ended = np.zeros(n, dtype=bool)  # the arm's episode ended in this agent step
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        for period in range(self.repeat):
            obs, reward, terminated, truncated, info = self.venv.step(self._volts)
            if self._precision is not None:
                reward = self._with_precision(reward, info, ~ended)
            stopped = terminated | truncated
            if not (stopped.any() or ended.any()):  # every arm still in its episode
                total += reward
                continue
            live = ~ended
            total[live] += reward[live]
            for i in np.flatnonzero(stopped & live):
                last = obs[i]
                if self._integrators is not None:  # ErrorIntegral's step on the episode's last observation
                    last = self._integrators[i].push(last, {"time": info["time"][i]})
                infos[i]["terminal_observation"] = last
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            ended |= stopped
            if period + 1 < self.repeat and stopped.any():  # DISABLED: reset before stepping on
                self.venv.reset(options={"reset_mask": stopped})
        obs = self._integrate("push", obs, info["time"], ~ended)
        if ended.any():  # a fresh first observation for every arm whose episode ended
            fresh, reset_info = self.venv.reset(options={"reset_mask": ended})
            obs = np.where(ended[:, None], self._integrate("reset", fresh, reset_info["time"], ended), obs)
        self._record_episodes(total, ended, infos)
        return obs, total.astype(np.float32), ended, infos

    def _with_precision(self, reward: np.ndarray, info: Mapping[str, np.ndarray], rows: np.ndarray):
        """``reward`` plus `PrecisionReward`'s two terms for the arms ``rows`` (float arithmetic as
        the wrapper's: reward + bonus + log term)."""
        inside, shaped = np.zeros(self.num_envs), np.zeros(self.num_envs)
        state, reference = info["state"], info["reference"]
        for i in np.flatnonzero(rows):
            inside[i], shaped[i] = precision_terms(float(state[i, 0]) - float(reference[i]), *self._precision)
        return reward + inside + shaped

    def _integrate(self, stage: str, obs: np.ndarray, times: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``obs`` with `ErrorIntegral`'s integral appended for the arms ``rows`` (``stage``: "reset"
        for arms that have just started an episode, "push" after an agent step; the other rows 0)."""
        if self._integrators is None:
            return obs
        out = np.zeros((self.num_envs, obs.shape[1] + 1), dtype=np.float32)
        for i in np.flatnonzero(rows):
            out[i] = getattr(self._integrators[i], stage)(obs[i], {"time": times[i]})
        return out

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
    id has no native vector entry point or the chain is not made of `NATIVE_CHAIN`'s wrappers, each
    at most once and in that order."""
    import sma_gym  # noqa: F401 - registers the ids

    if gym.spec(env_id).vector_entry_point is None:
        return None
    names = [name for name, _ in chain]
    if any(name not in NATIVE_CHAIN for name in names) or names != sorted(names, key=NATIVE_CHAIN.index):
        return None
    if len(set(names)) < len(names):
        return None
    kwargs = {name: dict(kw) for name, kw in chain}
    repeat = kwargs.get(ACTION_REPEAT, {}).get("repeat", 1)
    rescale = kwargs.get(RESCALE_ACTION)
    bounds = None if rescale is None else (rescale["min_action"], rescale["max_action"])
    precision, integral = kwargs.get(PRECISION_REWARD), kwargs.get(ERROR_INTEGRAL)
    return NativeVecEnv.make(env_id, num_envs, repeat, bounds, precision, integral, **dict(env_kwargs))
