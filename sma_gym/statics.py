"""Static relations of the arm: steady temperatures, equilibrium angles, the reachable range.

They follow from MODEL.md §2 with every rate set to zero. The constitutive law integrates to
σ − σ_c = −E (r/l0)(θ − θ_c) + Ω (ξ − 1) + Θ (T − T_amb), so with the torque balance
A r σ = m g r_load cos θ + k_s (θ − θ_s0) an equilibrium angle follows from (ξ, T) alone.
"""

from __future__ import annotations

import math

import numpy as np

from sma_gym.params import SMAArmParams

__all__ = [
    "equilibrium_angle",
    "equilibrium_stress",
    "holding_voltage",
    "hot_angle",
    "reachable_range",
    "steady_temperature",
]


def steady_temperature(voltage: float, params: SMAArmParams) -> float:
    """T_ss (°C) solving (h0 + h2 T²) A_s (T − T_amb) = V²/R."""
    from scipy.optimize import brentq

    power = voltage**2 / params.resistance

    def balance(T: float) -> float:
        return (params.h0 + params.h2 * T * T) * params.surface_area * (T - params.T_amb) - power

    if power == 0.0:
        return params.T_amb
    hi = params.T_amb + 1.0
    while balance(hi) < 0.0:
        hi = params.T_amb + 2.0 * (hi - params.T_amb)
    return brentq(balance, params.T_amb, hi, xtol=1e-10)


def holding_voltage(temperature: float, params: SMAArmParams) -> float:
    """Voltage (V) whose steady temperature is ``temperature`` (°C); 0 at or below T_amb."""
    dT = max(temperature - params.T_amb, 0.0)
    h = params.h0 + params.h2 * temperature**2
    return math.sqrt(h * params.surface_area * dT * params.resistance)


def _torque_stress(theta: float, params: SMAArmParams) -> float:
    """Wire stress (Pa) that holds the arm still at θ."""
    torque = params.m_load * params.g * params.r_load * math.cos(theta)
    torque += params.k_s * (theta - params.theta_s0)
    return torque / (params.cross_section * params.r)


def _constitutive_stress(theta: float, xi: float, temperature: float, params: SMAArmParams) -> float:
    d_theta = theta - params.theta_cold
    return (
        params.sigma_cold
        - params.E * params.r / params.l0 * d_theta
        + params.Omega * (xi - 1.0)
        + params.Theta * (temperature - params.T_amb)
    )


def equilibrium_angle(xi: float, temperature: float, params: SMAArmParams) -> float:
    """Arm angle (rad) at rest with martensite fraction ξ and wire temperature T (°C)."""

    from scipy.optimize import brentq

    def residual(theta: float) -> float:
        return _constitutive_stress(theta, xi, temperature, params) - _torque_stress(theta, params)

    return brentq(residual, -math.pi / 2, math.pi / 2, xtol=1e-12)


def equilibrium_stress(xi: float, temperature: float, params: SMAArmParams) -> float:
    """Wire stress (Pa) at the equilibrium of :func:`equilibrium_angle`."""
    return _torque_stress(equilibrium_angle(xi, temperature, params), params)


def hot_angle(params: SMAArmParams) -> float:
    """Angle (rad) of the fully austenitic arm (ξ = 0) just past A_f at its stress."""
    theta = equilibrium_angle(0.0, params.A_f, params)
    for _ in range(3):  # A_f shifted by the hot stress, a quickly converging fixed point
        t_finish = params.A_f + _torque_stress(theta, params) / params.C_A
        theta = equilibrium_angle(0.0, t_finish, params)
    return theta


def reachable_range(params: SMAArmParams, margin: float = 0.05) -> np.ndarray:
    """[low, high] (rad): the static stroke from the cold to the hot angle, less ``margin``."""
    low, high = params.theta_cold + margin, hot_angle(params) - margin
    if not low < high:
        raise ValueError(f"margin {margin} rad leaves no reachable range for these parameters")
    return np.array([low, high])
