"""The quasi-static loop of the plant (docs/model.md §5): its hysteresis, driven through the real plant.

The wire temperature is made to follow a slow triangular ramp by choosing the voltage from the
heat balance (feed-forward of the ramp rate plus a stiff proportional correction), so the loop
comes from the same plant model as the environment, not from the algebraic curves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sma_gym import physics
from sma_gym.model_terms import MARTENSITE, STRESS, TEMPERATURE, THETA, convective_loss
from sma_gym.params import SMAArmParams
from sma_gym.statics import supply_voltage

__all__ = ["QuasiStaticLoop", "quasi_static_loop", "relaxation_time", "stroke_crossings", "voltage_for"]


@dataclass(frozen=True)
class QuasiStaticLoop:
    """Samples of a quasi-static loop: heating flags, T (°C), θ (rad), σ (Pa), ξ, each (n,)."""

    heating: np.ndarray
    temperature: np.ndarray
    theta: np.ndarray
    sigma: np.ndarray
    xi: np.ndarray


def voltage_for(T: float, T_dot: float, p: SMAArmParams) -> float:
    """The supply voltage (V) that moves the wire at T (°C) at the rate T_dot (°C/s), capped at V_max."""
    return min(supply_voltage(p.heat_capacity * T_dot + convective_loss(T, p.plant), p), p.V_max)


def quasi_static_loop(
    params: SMAArmParams | None = None,
    T_top: float = 110.0,
    T_bottom: float = 30.0,
    T_reverse: float | None = None,
    rate: float = 0.1,
    dt: float = 0.01,
    sim_dt: float = 0.001,
) -> QuasiStaticLoop:
    """Ramp T from T_amb up to ``T_top`` and down to ``T_bottom`` at ``rate`` (°C/s).

    With ``T_reverse``, the heating ramp turns back at T_reverse instead (a minor loop) and the
    cooling ramp turns up again at T_bottom to T_top (a second heating branch).
    """
    p = SMAArmParams() if params is None else params
    plant = p.plant_vector()
    x = p.cold_state()
    memories = physics.initial_memories(x, plant)
    n_sub = round(dt / sim_dt)
    legs = [T_top, T_bottom] if T_reverse is None else [T_reverse, T_bottom, T_top]
    target, rows = p.T_amb, []
    for end in legs:
        direction = 1.0 if end > target else -1.0
        while (end - target) * direction > 0:
            target += direction * rate * dt
            T_dot = direction * rate + 5.0 * (target - x[TEMPERATURE])
            physics.advance(x, memories, voltage_for(x[TEMPERATURE], T_dot, p), n_sub, dt / n_sub, plant)
            rows.append((direction > 0, x[TEMPERATURE], x[THETA], x[STRESS], x[MARTENSITE]))
    a = np.array(rows)
    return QuasiStaticLoop(a[:, 0].astype(bool), a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def stroke_crossings(loop: QuasiStaticLoop, fractions=(0.1, 0.5, 0.9)) -> dict[str, list[float]]:
    """Temperatures (°C) where each branch first passes the given fractions of the stroke.

    The stroke runs from the first sample's angle (cold) to the largest angle on the loop.
    """
    cold, hot = loop.theta[0], loop.theta.max()
    out = {"heating": [], "cooling": []}
    for branch, sign in (("heating", 1.0), ("cooling", -1.0)):
        mask = loop.heating if branch == "heating" else ~loop.heating
        theta, temperature = loop.theta[mask], loop.temperature[mask]
        for f in fractions:
            level = cold + f * (hot - cold)
            hits = np.flatnonzero(sign * (theta - level) >= 0)
            out[branch].append(float(temperature[hits[0]]) if hits.size else math.nan)
    return out


def relaxation_time(params: SMAArmParams | None = None, heat_seconds: float = 1.0, back: float = 0.95,
                    dt: float = 0.01) -> float:  # fmt: skip
    """The wire's relaxation (cooling) time (s), as a datasheet gives it: from cold, V_max for
    ``heat_seconds`` (a full contraction; ≈ 3.9 A, the datasheet's current for a 1 s contraction of
    the 0.020" wire), then 0 V in still air at T_amb; the time from the current's end until the
    arm has come ``back`` of the way (95 %; a datasheet leaves the slow end of the relaxation out)
    from its most contracted angle to the cold one."""
    p = SMAArmParams() if params is None else params
    plant = p.plant_vector()
    x = p.cold_state()
    memories = physics.initial_memories(x, plant)
    n_sub = round(dt / 1e-3)
    physics.advance(x, memories, p.V_max, round(heat_seconds / dt) * n_sub, dt / n_sub, plant)
    top, cold = x[THETA], p.theta_cold
    target = top - back * (top - cold)
    for k in range(1, round(600.0 / dt) + 1):
        physics.advance(x, memories, 0.0, n_sub, dt / n_sub, plant)
        top = max(top, x[THETA])  # the arm still rises a little after the current ends
        if x[THETA] <= top - back * (top - cold):
            return k * dt
    raise ValueError(f"the arm did not relax within 600 s (target {target:.3f} rad, at {x[THETA]:.3f} rad)")
