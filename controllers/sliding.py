"""`SlidingMode`: sliding-mode control of the arm on the estimated state, with a boundary layer.

After Elahinia & Ashrafiuon (2002), who drove an SMA manipulator by a sliding surface on the
angle error with the heat input as control. Here, on the active branch the arm follows the
quasi-static angle g(T) of the branch with the lag of its slow mechanical mode (≈ ``lag`` s),
so θ + lag·ω ≈ g(T) and d/dt(θ + lag·ω) ≈ g'(T) Ṫ with Ṫ = [u/R − h(T) A_s (T − T_amb)]/(m_w c_p)
affine in the power u = V². With the sliding variable

    s = (θ_ref − θ̂) − lag·ω̂ + λ ∫(θ_ref − θ̂) dt          (rad)

the law makes ṡ = −η sat(s/Φ):

    u = u_hold(T̂) + m_w c_p R [θ̇_ref + λ e + η sat(s/Φ)] / g'(T̂),      V = √clip(u, 0, V_max²)

where u_hold(T̂) is the power that holds the estimated temperature (the convective loss, from
:func:`sma_gym.statics.holding_voltage`) and g' the slope of the branch of the quasi-static loop
(:mod:`controllers.design_model`), floored at ``min_slope`` (1°/°C, a third of the band's slope: a
smaller floor makes the gain so large where T̂ is off the band, as under model mismatch, that
the voltage chatters). While the arm must rise, the wire is below the band and s is outside the
boundary layer, the law heats at V_max (the reaching phase: nothing moves there yet); where the
arm must fall the power clips at 0 V and the wire cools. The branch follows the error with the
same hysteresis as the state-feedback laws (``SWITCH_BAND``); the integral term (λ, small) takes
out the offset of a wrong loss model and stops while the output sits on a limit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from controllers.base import (
    ARM_LAG,
    SWITCH_BAND,
    BranchSelector,
    read_estimate,
    read_reference,
    unwrapped_params,
    voltage_action,
)
from controllers.design_model import band_entry_temperature, branch_curve
from controllers.guard import DEFAULT_GUARD, guarded
from sma_gym.params import SMAArmParams
from sma_gym.statics import holding_voltage

__all__ = ["SlidingMode"]


class SlidingMode:
    """Boundary-layer sliding-mode law on the estimate (see the module doc for the law).

    ``eta`` (rad/s): reaching rate; ``boundary`` Φ (rad): boundary-layer half width; ``lag`` (s):
    the arm's lag behind g(T); ``lam`` λ (1/s): integral weight; ``min_slope`` (rad/°C);
    ``switch_band`` (rad): branch hysteresis; ``state_key``: the info entry of the estimate.
    """

    def __init__(
        self,
        params: SMAArmParams,
        dt: float,
        eta: float = 0.25,
        boundary: float = 0.05,
        lag: float = ARM_LAG,
        lam: float = 0.5,
        min_slope: float = math.radians(1.0),
        switch_band: float = SWITCH_BAND,
        state_key: str = "estimate",
    ) -> None:
        for name, value in (("dt", dt), ("eta", eta), ("boundary", boundary), ("min_slope", min_slope)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name, value in (("lag", lag), ("lam", lam)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.params, self.dt, self.state_key = params, float(dt), state_key
        self.eta, self.boundary, self.lag, self.lam = float(eta), float(boundary), float(lag), float(lam)
        self.min_slope = float(min_slope)
        self._band_start_temperature = band_entry_temperature(params)  # °C
        self.selector = BranchSelector(switch_band)
        self.u_max = params.V_max**2
        self._power_per_heating_rate = params.squared_voltage_per_heating_rate
        self.reset()

    @classmethod
    def from_env(cls, env, guard=DEFAULT_GUARD, **kwargs) -> SlidingMode:
        """Build from ``env.unwrapped.params`` and the env's control period, under a
        `controllers.guard.ThermalGuard` (``guard=None``: bare, no thermal protection)."""
        return guarded(cls(unwrapped_params(env), float(env.unwrapped.dt), **kwargs), env, guard)

    def linear_gain(self, op) -> np.ndarray:
        """K (4,) of the law inside its boundary layer near the rest point ``op``
        (a `controllers.design_model.OperatingPoint`): du = −K · [θ − θ*, ω, T − T*, z], z = ∫(θ − θ*) dt,
        u = V², for stability checks on the linearisation."""
        slope = max(branch_curve(self.params, op.branch).slope(op.temperature), self.min_slope)
        c = self._power_per_heating_rate / slope
        dT = 1e-4
        hold = [holding_voltage(op.temperature + s * dT, self.params) ** 2 for s in (1.0, -1.0)]
        loss_slope = (hold[0] - hold[1]) / (2 * dT)
        k = self.eta / self.boundary
        return np.array([c * (self.lam + k), c * k * self.lag, -loss_slope, c * k * self.lam])

    def reset(self, seed: int | None = None) -> None:
        """Clear the integral and the reference-rate memory; back to the heating branch."""
        self.integral = 0.0
        self._last_ref: float | None = None
        self.selector.reset()

    def act(self, observation: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        x = read_estimate(info, self.state_key)
        ref = read_reference(observation, info)
        ref_rate = 0.0 if self._last_ref is None else (ref - self._last_ref) / self.dt
        if abs(ref_rate) * self.dt > self.boundary:  # a step, not a slope: no feed-forward
            ref_rate = 0.0
        self._last_ref = ref
        error = ref - x[0]
        if self.selector.update(error):
            self.integral = 0.0
        s = error - self.lag * x[1] + self.lam * self.integral
        slope = max(branch_curve(self.params, self.selector.branch).slope(x[2]), self.min_slope)
        sat = min(max(s / self.boundary, -1.0), 1.0)
        wanted = ref_rate + self.lam * error + self.eta * sat  # d/dt(θ + lag ω), rad/s
        u = holding_voltage(x[2], self.params) ** 2 + self._power_per_heating_rate * wanted / slope
        if self.selector.branch == "heating" and s > self.boundary and x[2] < self._band_start_temperature:
            u = self.u_max  # reaching, below the band: nothing moves yet, heat at full power
        if abs(error) < self.boundary and not ((u >= self.u_max and error > 0) or (u <= 0 and error < 0)):
            self.integral += self.dt * error
        return voltage_action(math.sqrt(min(max(u, 0.0), self.u_max)))
