"""`AdaptiveSlidingMode`: adaptive sliding mode on the estimate that does not trust T̂ blindly.

The law of :mod:`controllers.sliding` inverts the thermal model at the estimated temperature. Under
a thermal mismatch the EKF-UI's T̂ is the open-loop nominal model, ≈ 14 °C off, so that inversion
is biased twice: through the branch slope g'(T̂) and the band logic, and through the model's
holding power. This law corrects both on line from what the angle measures (derivation and
figures: docs/controllers.md, "Adaptive sliding mode"):

- **temperature offset b̂** (°C): the law works with T_c = T̂ + b̂. Inside a transformation band
  the angle pins the temperature on the branch curve, T = T_branch(θ + lag·ω). While the
  unknown-input estimate d̂ (ξ̇, 1/s) says the wire transforms in the present branch's direction
  (heating d̂ < −``transform_rate``, cooling d̂ > +``transform_rate``), b̂ tracks
  T_branch(θ̂ + lag·ω̂) − T̂ (time constant ``offset_tau``). When it does not transform, the wire
  sits in the hysteresis gap: at or below the heating branch (T ≤ T_heat(θ)) on heating, at or
  above the cooling branch on cooling, so b̂ is only clamped, one-sidedly, to that bound.
- **holding-power factor â** per branch: the true holding power is (1 + a) u_hold(T) (R, h0, c_p
  off the model). With s = e − λ_ω ω̂ (e = θ_ref − θ̂), ẏ = b (u − (1 + a) u_hold) for
  y = θ + λ_ω ω (b = g'/(m_w c_p R) > 0) and u = (1 + â) u_hold(T_c) + m_w c_p R [θ̇_ref + η sat(s/Φ)]/g',
  the Lyapunov function V = s²/2 + b u_hold (â − a)²/(2γ) has V̇ = −η s sat(s/Φ) ≤ 0 under the
  adaptation law â̇ = γ s, projected to [``factor_min``, ``factor_max``] and frozen outside
  ``adaptation_band`` and on a saturated output (anti-windup). At rest s = e: â integrates the
  measured angle error, the law's offset-free core.
- **reaching**: on heating, while s > Φ and nothing transforms, the wire heats at V_max only while
  T_c + margin lies below the temperature where the arm moves on (the heating branch at θ̂, at
  least the band's start); the margin grows with the temperature change the model integrated
  since b̂ was last pinned (``heating_uncertainty`` per °C: R and c_p ±20 % make the model's
  heating rate up to ≈ 45 % off). Inside the margin the heating rate is capped at
  ``band_heating_rate`` above the loss until the wire transforms.
- **held-setpoint recovery**: once the arm has stayed within ``settle_band`` of an unchanged
  reference for ``held_after`` s, â holds the model error of that point; an excursion out of the
  band then comes from a disturbance (a load picked up changes the stress, so the wire must heat
  to a new point of the branch), not from the approach. While it is out, on heating, nothing
  transforms and the surface on θ_ref (e − λ_ω ω̂) lies above ``settle_band`` (the arm is not
  yet rising back), the law heats at the capped rate, instead of the sliding term's few °C/s
  from inside the boundary layer: too slow, and â, adapting on the excursion meanwhile, winds
  up and the arm overshoots on the heating side, which only cooling through the hysteresis undoes.

The branch follows the error with the same hysteresis as the other model-based laws
(``SWITCH_BAND``), and the surface aims ``approach_margin`` (heating) or ``cooling_margin``
(cooling) short of θ_ref, on the side the arm comes from (a step past the reference stays there
until the wire crosses the hysteresis); â's surface is on θ_ref itself, so it closes that gap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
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
from controllers.design_model import BRANCHES, branch_curve, heating_band_start
from controllers.guard import DEFAULT_GUARD, guarded
from sma_gym._coerce import is_real
from sma_gym.params import SMAArmParams
from sma_gym.statics import holding_voltage

__all__ = ["AdaptiveSlidingMode", "AdaptiveTuning"]

UNKNOWN_INPUT = 4  # index of d̂ (the EKF-UI's estimate of ξ̇, 1/s) in info["estimate"]


@dataclass(frozen=True)
class AdaptiveTuning:
    """Gains of `AdaptiveSlidingMode` (angles in rad, temperatures in °C).

    eta (rad/s) reaching rate; boundary Φ (rad) boundary-layer half width; lag (s) the arm's lag
    behind the branch; surface_lag λ_ω (s) the rate weight of the surface; min_slope (rad/°C)
    floor of g'; gamma (1/(rad·s)) adaptation rate of â; adaptation_band (rad) |s| below which â
    adapts; factor_min / factor_max the projection of â; transform_rate (1/s) |d̂| that counts as
    transforming; offset_tau (s) time constant of b̂; reach_margin (°C) the least margin below
    where the arm moves on at which full power stops; heating_uncertainty (–) the margin's growth
    per °C the model integrates; band_heating_rate (°C/s) the heating cap inside the margin and while
    recovering a held setpoint; settle_band (rad) the error band of a held setpoint; held_after (s)
    how long the arm must stay in it before an excursion counts as a disturbance (inf: never);
    approach_margin / cooling_margin (rad) how far short the law aims on heating / cooling;
    switch_band (rad) the branch hysteresis.
    """

    eta: float = 0.3
    boundary: float = 0.06
    lag: float = ARM_LAG
    surface_lag: float = 0.3
    min_slope: float = math.radians(1.0)
    gamma: float = 80.0
    adaptation_band: float = 0.035
    factor_min: float = -0.6
    factor_max: float = 1.5
    transform_rate: float = 0.1
    offset_tau: float = 0.05
    reach_margin: float = 3.0
    heating_uncertainty: float = 0.45
    band_heating_rate: float = 20.0
    settle_band: float = math.radians(0.5)
    held_after: float = 1.0
    approach_margin: float = math.radians(0.2)
    cooling_margin: float = math.radians(0.6)
    switch_band: float = SWITCH_BAND

    def __post_init__(self) -> None:
        positive = ("eta", "boundary", "adaptation_band", "min_slope", "transform_rate", "offset_tau")
        positive += ("band_heating_rate", "settle_band")
        nonnegative = ("lag", "surface_lag", "gamma", "reach_margin", "heating_uncertainty")
        nonnegative += ("approach_margin", "cooling_margin")
        for name in positive + nonnegative:
            value = getattr(self, name)
            ok = is_real(value) and math.isfinite(value)
            if not ok or value < 0 or (name in positive and value == 0):
                bound = "> 0" if name in positive else ">= 0"
                raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
        if not (-1.0 < self.factor_min <= 0.0 <= self.factor_max):
            raise ValueError(
                f"need -1 < factor_min <= 0 <= factor_max, got {self.factor_min!r}, {self.factor_max!r}"
            )
        if not (is_real(self.held_after) and self.held_after > 0):  # inf: no held-setpoint recovery
            raise ValueError(f"held_after must be a number > 0 (s, inf for never), got {self.held_after!r}")
        margins = max(self.approach_margin, self.cooling_margin)
        if not (math.isfinite(self.switch_band) and margins < self.switch_band):
            raise ValueError(
                f"need approach_margin, cooling_margin < switch_band (rad), got {self.approach_margin!r}, "
                f"{self.cooling_margin!r}, {self.switch_band!r}"
            )


class AdaptiveSlidingMode:
    """Adaptive sliding mode with a learnt temperature offset (see the module doc).

    ``params``: the design model; ``dt`` (s) the control period; ``tuning`` an `AdaptiveTuning`
    (or its fields as keywords); ``state_key`` the info entry of the estimate, which must carry d̂
    as its fifth entry (`observers.EstimatedStateWrapper`'s ``info["estimate"]``).
    """

    def __init__(
        self,
        params: SMAArmParams,
        dt: float,
        tuning: AdaptiveTuning | None = None,
        state_key: str = "estimate",
        **overrides: Any,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 (s), got {dt!r}")
        import dataclasses

        self.tuning = dataclasses.replace(AdaptiveTuning() if tuning is None else tuning, **overrides)
        self.params, self.dt, self.state_key = params, float(dt), state_key
        self.selector = BranchSelector(self.tuning.switch_band)
        self.u_max = params.V_max**2
        self._power_per_heating_rate = params.squared_voltage_per_heating_rate
        self._band_start = heating_band_start(params)  # °C
        self.reset()

    @classmethod
    def from_env(cls, env, guard=DEFAULT_GUARD, **kwargs) -> AdaptiveSlidingMode:
        """Build from ``env.unwrapped.params`` and the env's control period, under a
        `controllers.guard.ThermalGuard` (``guard=None``: bare, no thermal protection)."""
        return guarded(cls(unwrapped_params(env), float(env.unwrapped.dt), **kwargs), env, guard)

    def reset(self, seed: int | None = None) -> None:
        """Back to the heating branch; b̂ = 0 °C and â = 0 (the nominal model)."""
        self.selector.reset()
        self.offset = 0.0  # b̂, °C
        self.factors = dict.fromkeys(BRANCHES, 0.0)  # â per branch: b̂ is pinned differently on each
        self._drift = 0.0  # °C: how far T̂ has moved since b̂ was last pinned by a transformation
        self._last_temperature: float | None = None
        self.transforming = False  # d̂ says ξ moves in the present branch's direction
        self._last_ref: float | None = None
        self._held = 0.0  # s the arm has stayed within settle_band of the present reference
        self.recovering = False  # the arm left a held setpoint and is not back in its band yet

    @property
    def branch(self) -> str:
        """The branch the law works on now ("heating" or "cooling")."""
        return self.selector.branch

    @property
    def factor(self) -> float:
        """â of the present branch."""
        return self.factors[self.branch]

    def _learn_offset(self, x: np.ndarray) -> None:
        """Track or clamp b̂ from the branch temperature at θ̂ + lag·ω̂ (see the module doc)."""
        t = self.tuning
        heating = self.branch == "heating"
        target = branch_curve(self.params, self.branch).at(x[0] + t.lag * x[1])[0] - x[2]
        d_hat = x[UNKNOWN_INPUT]
        self.transforming = (-d_hat if heating else d_hat) > t.transform_rate  # ξ moves the branch's way
        if self._last_temperature is not None:
            self._drift += abs(x[2] - self._last_temperature)
        self._last_temperature = x[2]
        if self.transforming:
            self.offset += self.dt / (t.offset_tau + self.dt) * (target - self.offset)
            self._drift = 0.0
        elif heating:
            self.offset = min(self.offset, target)
        else:
            self.offset = max(self.offset, target)

    def _track_hold(self, ref_changed: bool, error: float) -> None:
        """Update the time (s) the arm has held the present reference within settle_band and the
        recovery flag: set when it leaves the band after a hold of ``held_after``, cleared when it is
        back in the band or the reference changes (see the module doc)."""
        t = self.tuning
        if ref_changed:
            self._held, self.recovering = 0.0, False
        elif abs(error) < t.settle_band:
            self._held += self.dt
            self.recovering = False
        else:
            self.recovering = self.recovering or self._held >= t.held_after
            self._held = 0.0

    def act(self, observation: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        x = read_estimate(info, self.state_key)
        if x.size <= UNKNOWN_INPUT:
            raise ValueError(
                f"info[{self.state_key!r}] must carry the unknown-input estimate d̂ as entry "
                f"{UNKNOWN_INPUT} (EKF-UI's [θ̂, ω̂, T̂, σ̂, d̂]), got {x.size} entries"
            )
        t = self.tuning
        ref = read_reference(observation, info)
        ref_rate = 0.0 if self._last_ref is None else (ref - self._last_ref) / self.dt
        if abs(ref_rate) * self.dt > t.boundary:  # a step, not a slope: no feed-forward
            ref_rate = 0.0
        self._track_hold(self._last_ref is not None and ref != self._last_ref, ref - x[0])
        self._last_ref = ref
        error = ref - x[0]
        self.selector.update(error)
        self._learn_offset(x)
        heating = self.branch == "heating"
        temperature = x[2] + self.offset  # T_c, °C
        aim = ref - t.approach_margin if heating else ref + t.cooling_margin
        s = aim - x[0] - t.surface_lag * x[1]
        slope = max(branch_curve(self.params, self.branch).slope(temperature), t.min_slope)
        sat = min(max(s / t.boundary, -1.0), 1.0)
        hold = holding_voltage(temperature, self.params) ** 2
        u = (1.0 + self.factor) * hold + self._power_per_heating_rate * (ref_rate + t.eta * sat) / slope
        u_max = self.u_max
        s_ref = error - t.surface_lag * x[1]  # the surface on θ_ref itself (no aim offset)
        if heating:
            # T_c's uncertainty grows with the temperature change the model integrated since b̂ was
            # pinned (R and c_p ±20 %: the model's heating rate is up to ≈ 45 % off)
            margin = t.reach_margin + t.heating_uncertainty * self._drift
            # °C where the arm moves on: the heating branch at θ̂, at least where its band begins
            resume = max(branch_curve(self.params, "heating").at(x[0])[0], self._band_start)
            if temperature + margin < resume and s > t.boundary and not self.transforming:
                u = u_max  # reaching, surely below the band: nothing moves yet, heat at full power
            elif not self.transforming:
                heat = self._power_per_heating_rate * t.band_heating_rate
                u_max = min(u_max, max(1.0 + self.factor, 1.0) * hold + heat)
                if self.recovering and s_ref > t.settle_band:
                    u = u_max  # a disturbance pushed the arm off a held point: heat at the cap
        # the adaptation integrates the surface on θ_ref itself, so the aim's offset is taken out too
        saturated = (u >= u_max and s_ref > 0) or (u <= 0.0 and s_ref < 0)
        if abs(s_ref) < t.adaptation_band and not saturated:
            factor = self.factor + self.dt * t.gamma * s_ref
            self.factors[self.branch] = min(max(factor, t.factor_min), t.factor_max)
        return voltage_action(math.sqrt(min(max(u, 0.0), u_max)))
