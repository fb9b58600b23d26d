"""Reference generators: what the arm is asked to track.

A task draws a :class:`Reference` for one episode from its own random generator. References
ask only for what the physics can deliver: levels inside the static stroke less a margin
(:func:`sma_gym.statics.reachable_range`) and downward steps held long enough for natural
cooling, which cannot be forced (about 20 s from the hot end back to mid-stroke at 0 V).

Every task draws from its generator in time order, so a reference drawn for a longer horizon
from the same seed extends a shorter one: both agree for every t up to the shorter horizon,
that horizon included. An episode that outgrows its horizon redraws for a longer one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sma_gym._coerce import is_real

__all__ = ["DEFAULT_EPISODE_STEPS", "TASKS", "Reference", "make_reference"]

HEATING_HOLD_S = 10.0  # an upward step: heating is fast (5 V heats at ≈ 50 °C/s)
COOLING_HOLD_S = 30.0  # a downward step: cool through the ≈ 26 °C hysteresis, then move
MIN_STEP_RAD = 0.1
DEFAULT_EPISODE_STEPS = 5000  # every task's default episode length: 50 s at the default dt = 0.01 s


@dataclass(frozen=True)
class Reference:
    """θ_ref(t) = levels[k] for times[k] ≤ t < times[k+1], plus amplitude·(−cos(2π t/period)),
    clipped to [low, high] (rad).

    times (s) start at 0 and increase; levels in rad. A zero amplitude gives pure steps. The
    clip bounds (default ±inf, none) are a reference governor's: :meth:`clipped` sets them
    and :meth:`requested` gives the profile before the clip.
    """

    times: np.ndarray
    levels: np.ndarray
    amplitude: float = 0.0
    period: float = 1.0
    low: float = -math.inf
    high: float = math.inf

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=np.float64, ndmin=1)
        levels = np.array(self.levels, dtype=np.float64, ndmin=1)
        if times.ndim != 1 or not times.size or not np.isfinite(times).all() or times[0] != 0.0:
            raise ValueError(f"Reference times must be finite, in s, starting at 0, got {self.times!r}")
        if (np.diff(times) <= 0).any():
            raise ValueError(f"Reference times must increase, got {self.times!r}")
        if levels.shape != times.shape or not np.isfinite(levels).all():
            raise ValueError(
                f"Reference levels must be {times.size} finite angles (rad), one a time, got {self.levels!r}"
            )
        if not (isinstance(self.amplitude, (int, float, np.floating)) and math.isfinite(self.amplitude)):
            raise ValueError(f"Reference amplitude must be a finite angle (rad), got {self.amplitude!r}")
        period = self.period
        if not (isinstance(period, (int, float, np.floating)) and math.isfinite(period) and period > 0):
            raise ValueError(f"Reference period must be a finite time > 0 (s), got {period!r}")
        low, high = self.low, self.high
        if not (is_real(low) and is_real(high) and low < high and low < math.inf and high > -math.inf):
            raise ValueError(
                f"Reference bounds must be angles (rad) with low < high, got low={low!r}, high={high!r}"
            )
        object.__setattr__(self, "low", float(low))
        object.__setattr__(self, "high", float(high))
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "levels", levels)
        object.__setattr__(self, "amplitude", float(self.amplitude))
        object.__setattr__(self, "period", float(period))

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        value = self.requested(t)
        if self.low > -math.inf or self.high < math.inf:
            value = np.clip(value, self.low, self.high)
        return value

    def requested(self, t: np.ndarray | float) -> np.ndarray:
        """θ_ref(t) (rad) before the clip to [low, high]."""
        t = np.asarray(t, dtype=np.float64)
        k = np.searchsorted(self.times, t, side="right") - 1
        value = self.levels[np.maximum(k, 0)]  # k <= len - 1 always; -1 only before times[0]
        if self.amplitude:
            value = value - self.amplitude * np.cos(2.0 * np.pi * t / self.period)
        return value

    @classmethod
    def constant(cls, value: float) -> Reference:
        return cls(np.zeros(1), np.array([float(value)]))

    def clipped(self, low: float, high: float) -> Reference:
        """This profile clipped to [low, high] (rad), e.g. a plant's `sma_gym.reach.steady_range`."""
        return dataclasses.replace(self, low=low, high=high)


def _setpoint(rng: np.random.Generator, low: float, high: float, cold: float, seconds: float) -> Reference:
    return Reference.constant(rng.uniform(low, high))


def _steps(rng: np.random.Generator, low: float, high: float, cold: float, seconds: float) -> Reference:
    """Alternating steps, the first up from the cold start; up held 10 s, down held 30 s; every
    step that starts at or before ``seconds``."""
    times, levels = [0.0], [rng.uniform(low + MIN_STEP_RAD, high)]
    t, down = HEATING_HOLD_S, True
    while t <= seconds:
        prev = levels[-1]
        if down and prev - MIN_STEP_RAD <= low:
            down = False
        elif not down and prev + MIN_STEP_RAD >= high:
            down = True
        level = rng.uniform(low, prev - MIN_STEP_RAD) if down else rng.uniform(prev + MIN_STEP_RAD, high)
        times.append(t)
        levels.append(level)
        t += COOLING_HOLD_S if down else HEATING_HOLD_S
        down = not down
    return Reference(np.array(times), np.array(levels))


def _sine(rng: np.random.Generator, low: float, high: float, cold: float, seconds: float) -> Reference:
    """A slow sine that starts at its bottom: period 45–75 s, within the reachable range."""
    centre, half = 0.5 * (low + high), 0.5 * (high - low)
    amplitude = rng.uniform(0.5, 1.0) * half
    return Reference(np.zeros(1), np.array([centre]), amplitude=amplitude, period=rng.uniform(45.0, 75.0))


def _hold(rng: np.random.Generator, low: float, high: float, cold: float, seconds: float) -> Reference:
    """Stay at the cold angle, where the arm starts (reset's ``reference`` option overrides)."""
    return Reference.constant(cold)


TASKS: dict[str, Callable[..., Reference]] = {
    "setpoint": _setpoint,
    "steps": _steps,
    "sine": _sine,
    "hold": _hold,
}


def make_reference(
    task: str, rng: np.random.Generator, reachable: np.ndarray, cold: float, seconds: float
) -> Reference:
    """Draw one episode's reference for ``task`` inside ``reachable`` = [low, high] (rad) for
    0 ≤ t ≤ ``seconds`` (s); after it a "steps" reference holds its last level."""
    return TASKS[task](rng, float(reachable[0]), float(reachable[1]), cold, seconds)
