"""Which references the arm can hold under a temperature limit, and how fast it moves between them.

The steady range runs from the cold angle (0 V, ξ = 1) up to the rest angle of the heating branch
at the limit: from the cold start the wire heats along the major heating branch
ξ = ½ (cos φ_A + 1), φ_A = a_A (T − A_s° − σ/C_A) clipped to [0, π] (docs/model.md §2), and at rest
σ is the holding stress of the angle, so the angle at T follows from one root of the torque and
constitutive balance (:func:`heating_rest_angle`). A wire that cannot be held at the limit (the
steady temperature at V_max is lower) is held at that temperature instead. Every angle in between
is held at a lower temperature on one branch or the other, so the range is the whole interval.

:func:`reach` adds the speeds, driven through the plant model itself: heating at V_max, capped
so that the wire ends each control period at the limit, and cooling at 0 V from the top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sma_gym import model, physics
from sma_gym._coerce import is_real
from sma_gym.model_terms import TEMPERATURE, THETA
from sma_gym.params import SMAArmParams
from sma_gym.quasi_static import voltage_for
from sma_gym.statics import constitutive_stress, equilibrium_angle, steady_temperature

__all__ = ["Reach", "heating_rest_angle", "reach", "steady_range"]

RISE, FALL = (0.1, 0.9), (0.9, 0.1)  # the fractions of the steady range a rise and a fall time span
HOLD_S = 30.0  # s: the hold at the top between the rise and the fall
HORIZON_S = 600.0  # s: the longest move simulated (the slowest cooling of the ±30 % plants is ≈ 60 s)


def _limit(params: SMAArmParams, temperature_limit: float | None) -> float:
    """The temperature (°C) the wire can be held at: the limit (None: T_max), or lower where V_max
    cannot hold it."""
    limit = params.T_max if temperature_limit is None else temperature_limit
    if not (is_real(limit) and math.isfinite(limit) and limit > params.T_amb):
        raise ValueError(
            f"temperature_limit must be a finite temperature above T_amb = {params.T_amb} °C, got {limit!r}"
        )
    return min(float(limit), steady_temperature(params.V_max, params))


def heating_rest_angle(temperature: float, params: SMAArmParams) -> float:
    """The rest angle (rad) of the arm heated from cold along the major heating branch to
    ``temperature`` (°C) and held there."""
    from scipy.optimize import brentq

    def residual(theta: float) -> float:
        held = params.holding_stress(theta)
        xi = model.heating_curve(temperature, held, 1.0, params.plant)
        return constitutive_stress(theta, xi, temperature, params) - held

    # ξ in [0, 1] brackets the root: the residual falls with θ and its ξ term with ξ (Ω < 0)
    lo, hi = equilibrium_angle(1.0, temperature, params), equilibrium_angle(0.0, temperature, params)
    pad = 1e-9 * (1.0 + abs(lo) + abs(hi))
    return brentq(residual, lo - pad, hi + pad, xtol=1e-12)


def steady_range(params: SMAArmParams, temperature_limit: float | None = None) -> np.ndarray:
    """[low, high] (rad): the angles the arm holds at rest with the wire at or below
    ``temperature_limit`` (°C, None: T_max)."""
    high = heating_rest_angle(_limit(params, temperature_limit), params)
    return np.array([params.theta_cold, max(high, params.theta_cold)])


@dataclass(frozen=True)
class Reach:
    """The steady range and the speeds of a plant under a temperature limit.

    ``low``, ``high`` (rad): :func:`steady_range`; ``temperature_limit`` (°C): the temperature the
    top is held at; ``rise_time`` (s): heating from cold, the time from 10 % to 90 % of the range;
    ``fall_time`` (s): cooling at 0 V from the top, from 90 % back to 10 %.
    """

    low: float
    high: float
    temperature_limit: float
    rise_time: float
    fall_time: float

    @property
    def rise_speed(self) -> float:
        """Mean angular speed (rad/s) of the rise between 10 % and 90 % of the range."""
        return 0.8 * (self.high - self.low) / self.rise_time

    @property
    def fall_speed(self) -> float:
        """Mean angular speed (rad/s) of the fall between 90 % and 10 % of the range."""
        return 0.8 * (self.high - self.low) / self.fall_time

    def clip(self, reference):
        """``reference`` (rad, scalar or array) clipped to [low, high]."""
        return np.clip(reference, self.low, self.high)


def _crossing_times(x, memories, plant, voltage, fractions, low, high, dt, n_sub) -> list[float]:
    """Times (s) at which θ first crosses ``low + f (high − low)`` for each fraction f, in order,
    driving the plant state ``x`` with ``voltage(x)`` each control period of ``dt`` (s)."""
    levels = [low + f * (high - low) for f in fractions]
    rising = fractions[-1] > fractions[0]
    times, k = [], 0
    while len(times) < len(levels):
        if k * dt > HORIZON_S:
            raise ValueError(
                f"the arm did not cross {levels[len(times)]:.4f} rad within {HORIZON_S:g} s "
                f"(at {x[THETA]:.4f} rad, T = {x[TEMPERATURE]:.2f} °C)"
            )
        physics.advance(x, memories, voltage(x), n_sub, dt / n_sub, plant)
        k += 1
        while len(times) < len(levels) and (x[THETA] >= levels[len(times)]) == rising:
            times.append(k * dt)
    return times


def reach(params: SMAArmParams, temperature_limit: float | None = None, dt: float = 0.01) -> Reach:
    """The `Reach` of ``params`` under ``temperature_limit`` (°C, None: T_max), simulated at the
    control period ``dt`` (s) with RK4 at 1 ms."""
    limit = _limit(params, temperature_limit)
    low, high = steady_range(params, limit)
    if not high > low:
        raise ValueError(f"the wire moves no angle below {limit:.2f} °C: the steady range is empty")
    plant, n_sub = params.plant_vector(), max(1, round(dt / 1e-3))
    x = params.cold_state()
    memories = physics.initial_memories(x, plant)

    def heat(state) -> float:  # V_max, capped to end the period at the limit
        return voltage_for(state[TEMPERATURE], (limit - state[TEMPERATURE]) / dt, params)

    t10, t90 = _crossing_times(x, memories, plant, heat, RISE, low, high, dt, n_sub)
    for _ in range(round(HOLD_S / dt)):  # settle at the top before the fall
        physics.advance(x, memories, heat(x), n_sub, dt / n_sub, plant)
    f90, f10 = _crossing_times(x, memories, plant, lambda state: 0.0, FALL, low, high, dt, n_sub)
    return Reach(float(low), float(high), limit, t90 - t10, f10 - f90)
