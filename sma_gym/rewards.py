"""The reward of the tracking task, its weights and their defaults."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sma_gym._coerce import check_fields, coerce_dataclass

__all__ = ["RewardWeights", "as_reward_weights", "reward_value", "step_reward"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-step reward (see :func:`step_reward`).

    tracking: weight of the tracking term; tracking_scale: error (rad) at which it reaches 0;
    power: weight of (V/V_max)²; over_temperature: weight of the soft penalty that ramps from 0
    at T_max − warning_band to 1 at T_max (warning_band in °C); termination: one-off penalty
    when the episode ends on over-temperature.
    """

    tracking: float = 1.0
    tracking_scale: float = 0.25
    power: float = 0.05
    over_temperature: float = 1.0
    warning_band: float = 20.0
    termination: float = 100.0

    def __post_init__(self) -> None:
        names = tuple(f.name for f in dataclasses.fields(self))
        check_fields(self, "RewardWeights", positive=("tracking_scale", "warning_band"), nonnegative=names)


def as_reward_weights(value: RewardWeights | Mapping[str, Any] | None) -> RewardWeights:
    """Accept `RewardWeights`, a dict of overrides, or None (defaults)."""
    return coerce_dataclass(RewardWeights, value, "reward")


def step_reward(
    error: float,
    voltage: float,
    temperature: float,
    terminated: bool,
    w: RewardWeights,
    v_max: float,
    t_max: float,
) -> float:
    """r = w_t (1 − min(|e|/scale, 1)) − w_p (V/V_max)² − w_T clip((T − T_max + band)/band, 0, 1)
    − w_term [terminated].

    The tracking term is positive, so ending an episode early never pays.
    """
    return reward_value(
        error, voltage, temperature, terminated, w.tracking, w.tracking_scale, w.power,
        w.over_temperature, w.warning_band, w.termination, v_max, t_max,
    )  # fmt: skip


def reward_value(
    error, voltage, temperature, terminated, tracking, scale, power, over_temperature, band, termination,
    v_max, t_max,
):  # fmt: skip
    """:func:`step_reward` on plain floats: pure Python that `sma_gym.env_kernel` also compiles with
    numba for the vector env, so both envs run one implementation of the reward."""
    track = 1.0 - min(abs(error) / scale, 1.0)
    heat = min(max((temperature - t_max + band) / band, 0.0), 1.0)
    u = voltage / v_max
    r = tracking * track - power * u * u - over_temperature * heat
    return r - termination if terminated else r
