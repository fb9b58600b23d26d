"""Gymnasium wrappers of the RL pipeline, and the observation transforms they share with
`controllers.PolicyController` (which replays them at the plant period).

- `ActionRepeat`: the agent acts every ``repeat`` control periods (rewards summed).
- `OracleState`: the observation is the true state from ``info["state"]`` (the oracle).
- `AngleHistory`: the observation is a short history of measured angles and applied voltages.
- `ErrorIntegral`: appends the leaky, clipped integral of θ_ref − θ (rad·s): integral action.
- `ResidualPID`: the action is a residual voltage added to the benchmark's PID (residual RL).
- `PrecisionReward`: adds terms that pay for the last degree to the env's reward (training only:
  the saved policy does not record it, the benchmark's metrics decide).

Only numpy and gymnasium are imported here (no torch, no SB3).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.policy import (
    INTEGRAL_OUTSIDE_HISTORY,
    ErrorIntegrator,
    HistoryBuffer,
    PIDResidual,
    check_count,
    oracle_observation,
)

__all__ = [
    "PRECISION_REWARD",
    "ActionRepeat",
    "AngleHistory",
    "ErrorIntegral",
    "ErrorIntegrator",
    "HistoryBuffer",
    "OracleState",
    "PrecisionReward",
    "ResidualPID",
    "integral_space",
    "oracle_observation",
    "precision_settings",
    "precision_terms",
]

PRECISION_REWARD = "training.rl_wrappers.PrecisionReward"
RAD_PER_DEG = math.pi / 180.0


class ActionRepeat(gym.Wrapper):
    """Hold each agent action for ``repeat`` steps of the wrapped env; the reward is their sum.

    The episode stops inside a repeat as soon as the env terminates or truncates; the returned
    observation and info are those of the last inner step. Agent period = repeat × env dt.
    """

    def __init__(self, env: gym.Env, repeat: int = 1) -> None:
        super().__init__(env)
        self.repeat = check_count("repeat", repeat)

    def step(self, action):
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class OracleState(gym.Wrapper):
    """Replace the observation by the true plant state of ``info["state"]`` and the reference
    (see `oracle_observation`): what an agent could do with a perfect observer."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        return oracle_observation(info), info

    def step(self, action):
        _, reward, terminated, truncated, info = self.env.step(action)
        return oracle_observation(info), reward, terminated, truncated, info


class AngleHistory(gym.Wrapper):
    """Observation: a `HistoryBuffer` of ``length`` agent periods over an env whose observation
    is ``[θ_measured, θ_ref]`` (``SMAArm-v0``); the applied voltage comes from ``info["voltage"]``.

    Put it outside `ActionRepeat` so that the history spans agent periods, not control periods.
    """

    def __init__(self, env: gym.Env, length: int = 8) -> None:
        super().__init__(env)
        shape = env.observation_space.shape
        if shape != (2,):
            raise ValueError(f"AngleHistory expects an observation [θ_measured, θ_ref], got shape {shape}")
        self.buffer = HistoryBuffer(length)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(2 * self.buffer.length + 1,), dtype=np.float32
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.buffer.reset(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.buffer.push(obs, info["voltage"]), reward, terminated, truncated, info


class ErrorIntegral(gym.Wrapper):
    """Observation: the wrapped one with the integral I (rad·s) of θ_ref − θ appended, θ its first
    entry (θ̂ on ``SMAArmEstimated-v0``, θ_measured on ``SMAArm-v0``, the true θ after
    `OracleState`) and θ_ref its last; see `ErrorIntegrator` (leak ``time_constant_s`` in s, None:
    none; anti-windup clips ``error_clip_rad`` on the integrand, rad, and ``limit_rad_s`` on I,
    rad·s). I = 0 at reset; the time step is read from
    ``info["time"]``. Outside `ActionRepeat` it is updated once per agent step (Δt = agent period),
    inside it once per control period. It cannot wrap an `AngleHistory` (its first entry is old).
    """

    def __init__(
        self, env: gym.Env, limit_rad_s: float = 0.2, time_constant_s: float | None = None,
        error_clip_rad: float | None = None,
    ) -> None:  # fmt: skip
        super().__init__(env)
        inner = env
        while isinstance(inner, gym.Wrapper):
            if isinstance(inner, AngleHistory):
                raise ValueError(INTEGRAL_OUTSIDE_HISTORY)
            inner = inner.env
        self.integrator = ErrorIntegrator(limit_rad_s, time_constant_s, error_clip_rad)
        self.observation_space = integral_space(env.observation_space, self.integrator)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.integrator.reset(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.integrator.push(obs, info), reward, terminated, truncated, info


def integral_space(space: spaces.Space, integrator: ErrorIntegrator) -> spaces.Box:
    """The observation box of `ErrorIntegral` over ``space`` (a flat Box [θ, …, θ_ref]): one more
    entry, bounded by ``integrator.limit_rad_s``."""
    if not isinstance(space, spaces.Box) or len(space.shape) != 1 or space.shape[0] < 2:
        raise ValueError(f"ErrorIntegral expects a flat Box observation [θ, …, θ_ref], got {space}")
    bound = np.float32(integrator.limit_rad_s)
    return spaces.Box(
        np.append(space.low, -bound).astype(np.float32),
        np.append(space.high, bound).astype(np.float32),
        dtype=np.float32,
    )


class ResidualPID(gym.Wrapper):
    """Action: a residual r in [−residual_V, residual_V] (V) on `controllers.PID` (gains ``kp``,
    ``ki``, ``kd``), which acts on the wrapped env's last observation and info every control
    period: the env gets `PIDResidual`'s clip(PID + r, 0, V_max). Put it inside `ActionRepeat`
    (the PID acts every period, r is held) and on the plant-rate env's own observation.
    """

    def __init__(
        self, env: gym.Env, residual_V: float = 1.0, kp: float = 20.0, ki: float = 3.0, kd: float = 3.0
    ) -> None:
        super().__init__(env)
        v_max = float(env.action_space.high[0])
        self.stage = PIDResidual(env.unwrapped.dt, v_max, residual_V=residual_V, kp=kp, ki=ki, kd=kd)
        bound = np.float32(self.stage.residual_V)
        self.action_space = spaces.Box(-bound, bound, shape=(1,), dtype=np.float32)
        self._last = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.stage.reset()
        self._last = (obs, info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.stage.volts(*self._last, action))
        self._last = (obs, info)
        return obs, reward, terminated, truncated, info


def precision_terms(
    error_rad: float, bonus: float, tolerance_deg: float, log_weight: float, log_scale_deg: float,
    log_cap_deg: float, hot_side_factor: float = 1.0,
) -> tuple[float, float]:  # fmt: skip
    """(tolerance bonus, log-shaped term) of one control period for the angle error ``error_rad``
    = θ − θ_ref (rad).

    bonus · [|e| ≤ tolerance] and log_weight · (1 − min(ln(1 + |e|/e₀) / ln(1 + e_cap/e₀), 1)),
    e₀ = log_scale_deg, e_cap = log_cap_deg (both °). Both are ≥ 0, so ending early never pays;
    the log term's slope at |e| → 0 is log_weight / (e₀ ln(1 + e_cap/e₀)) per degree, steep where
    the env's linear term (its full scale ≈ 14°) hardly changes. An error on the hot side (θ >
    θ_ref: the wire heated past the reference, which only its slow cooling can undo) counts
    ``hot_side_factor`` (≥ 1) times its size in both terms.
    """
    e_deg = abs(error_rad) / RAD_PER_DEG * (hot_side_factor if error_rad > 0.0 else 1.0)
    inside = bonus if e_deg <= tolerance_deg else 0.0
    shaped = math.log1p(e_deg / log_scale_deg) / math.log1p(log_cap_deg / log_scale_deg)
    return inside, log_weight * (1.0 - min(shaped, 1.0))


def precision_settings(
    bonus: float = 0.5, tolerance_deg: float = 0.5, log_weight: float = 0.5, log_scale_deg: float = 0.5,
    log_cap_deg: float = 10.0, hot_side_factor: float = 1.0,
) -> tuple[float, ...]:  # fmt: skip
    """`PrecisionReward`'s keywords checked, as the tuple of floats that `precision_terms` takes
    after the error (a `ValueError` names a bad value)."""
    factor = hot_side_factor
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not 1.0 <= factor < math.inf:
        raise ValueError(f"PrecisionReward hot_side_factor must be a finite number >= 1, got {factor!r}")
    weights = {"bonus": bonus, "log_weight": log_weight}  # >= 0
    scales = {"tolerance_deg": tolerance_deg, "log_scale_deg": log_scale_deg, "log_cap_deg": log_cap_deg}
    for name, value in {**weights, **scales}.items():
        number = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        if not number or value < 0.0 or (name in scales and value == 0.0):
            bound = ">= 0" if name in weights else "> 0"
            raise ValueError(f"PrecisionReward {name} must be a finite number {bound}, got {value!r}")
    terms = (bonus, tolerance_deg, log_weight, log_scale_deg, log_cap_deg, hot_side_factor)
    return tuple(float(v) for v in terms)


class PrecisionReward(gym.Wrapper):
    """The env's reward plus `precision_terms` of the true angle error θ − θ_ref (``info["state"]``,
    ``info["reference"]``) after the step: a ``bonus`` inside ±``tolerance_deg`` and a log-shaped
    error term, an error on the hot side weighted by ``hot_side_factor``. Put it innermost (inside
    `ActionRepeat`), so each control period adds its terms. ``info["reward_terms"]`` holds the
    env's reward and the two added terms of the step.
    """

    def __init__(
        self, env: gym.Env, bonus: float = 0.5, tolerance_deg: float = 0.5, log_weight: float = 0.5,
        log_scale_deg: float = 0.5, log_cap_deg: float = 10.0, hot_side_factor: float = 1.0,
    ) -> None:  # fmt: skip
        super().__init__(env)
        self.terms = precision_settings(
            bonus, tolerance_deg, log_weight, log_scale_deg, log_cap_deg, hot_side_factor
        )

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        inside, shaped = precision_terms(float(info["state"][0]) - float(info["reference"]), *self.terms)
        terms = {"env": float(reward), "tolerance_bonus": inside, "log_error": shaped}
        info = {**info, "reward_terms": terms}
        return obs, float(reward) + inside + shaped, terminated, truncated, info
