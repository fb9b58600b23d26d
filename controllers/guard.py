"""`ThermalGuard`: a safety filter that caps any controller's voltage so that the wire's true
temperature stays at or below T_max, on every plant inside a declared `UncertaintyBox`.

The wire temperature is not measured, and an observer's T̂ can be tens of degrees off on a
plant it does not model. The guard therefore bounds T from what it knows for sure:

1. **The voltage it applied** (propagation). Over the box, the heat balance
   m_w c_p Ṫ = V²/R − h(T) A_s (T − T_amb) has the upper envelope
   f(T, V) = max over the box of its right side / (m_w c_p): the lowest resistance, the weakest
   convection (h0, h2 low, the warmest room) and, where the wire heats, the smallest heat
   capacity (the largest where it cools). The solution of Ṫ_hi = f(T_hi, V) from T_hi(0) =
   T_amb + ambient_rise bounds T from above (the comparison principle). One control period is
   stepped conservatively: f falls with T above T_amb, so an explicit Euler step over-estimates
   a rise, and a fall is shortened by its worst curvature (1 − L dt / 2).
2. **The measured angle** (anchor). A wire that still holds martensite (ξ > 0) is below the
   major heating curve: T ≤ A_s0 + σ/C_A + acos(2ξ − 1)/a_A. The angle gives a lower bound on ξ
   and an upper bound on σ through the static law, taken over the box's load and spring corners
   and an angle error; the arm lags its quasi-static angle by less than ``lag`` seconds, and
   whatever the wire can have gained since then is added (the worst heating at A_s0 summed over
   that window).

T_hi = min(propagated, anchored) each step, and the voltage is capped so that one conservative
step of T_hi stays at or below the limit: V² ≤ R_min (Q_min(T_hi) + m_w c_min (T_lim − T_hi)/dt).
Zero volts always lowers T_hi, so the cap is always feasible. The guard assumes each episode
starts with the wire at ambient (the env's reset), the latent heat of the martensite that the
angle cannot see (ξ < 0.05) added to the anchor.

`ThermalGuardWrapper` puts the guard around an env instead (a Gymnasium ``ActionWrapper``: any
action it is given, an RL agent's during training included, is capped) and `VectorThermalGuard`
is the same guard for the N arms of a vector env (a Gymnasium
``VectorWrapper``: it caps the actions it is given, arm by arm, in a few array operations per
step), equal to N `ThermalGuard` bit for bit, across autoresets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from controllers.base import read_measured_angle, unwrapped_params, voltage_action
from sma_gym.model_terms import SLOT, heating_curve_temperature
from sma_gym.params import SMAArmParams

__all__ = [
    "DEFAULT_GUARD",
    "ThermalGuard",
    "ThermalGuardWrapper",
    "UncertaintyBox",
    "VectorThermalGuard",
    "guarded",
]

DEFAULT_GUARD = "default"  # the ``guard`` value of every builder: the default UncertaintyBox

ANGLE_GRID = 2048  # points of the angle tables (ξ_min(θ), σ_max(θ)) over the stroke
XI_UNSEEN = 0.05  # martensite the anchor may miss (sets the latent-heat allowance)


@dataclass(frozen=True)
class UncertaintyBox:
    """What the guard stays safe against.

    thermal_spread (–): h0, h2, c_p and r_e each within ±spread of the guard's model;
    ambient_rise (°C): the room up to this much warmer than T_amb; load_spread (–): m_load and
    k_s within ±spread; angle_error (rad): the measured angle within this of the true one (noise,
    bias); stress_margin (Pa): the wire's stress above its static value (the arm's damping and
    inertia in motion); lag (s): the arm reaches its quasi-static angle of ``lag`` ago.
    """

    thermal_spread: float = 0.3
    ambient_rise: float = 15.0
    load_spread: float = 0.3
    angle_error: float = math.radians(1.0)
    stress_margin: float = 30e6
    lag: float = 0.2

    def __post_init__(self) -> None:
        for name in ("thermal_spread", "load_spread"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value < 1.0):
                raise ValueError(f"UncertaintyBox.{name} must be a fraction in [0, 1), got {value!r}")
        for name in ("ambient_rise", "angle_error", "stress_margin", "lag"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"UncertaintyBox.{name} must be a finite number >= 0, got {value!r}")


class _Envelope:
    """The worst-case heat balance over a box: Ṫ_hi = f(T, V) (°C/s) and one step of it."""

    def __init__(self, p: SMAArmParams, box: UncertaintyBox, dt: float) -> None:
        s = box.thermal_spread
        self.dt = dt
        self.mass = p.wire_mass
        self.area = p.surface_area
        self.r_min = p.r_e * (1.0 - s) * p.l0 * min(1.0, p.resistivity_ratio)
        self.c_min, self.c_max = p.c_p * (1.0 - s), p.c_p * (1.0 + s)
        self.h0, self.h2 = p.h0 * (1.0 - s), p.h2 * (1.0 - s)
        self.t_amb = p.T_amb + box.ambient_rise
        self.v_max = p.V_max

    def loss(self, T: float) -> float:
        """The weakest convective loss Q_min(T) (W)."""
        return (self.h0 + self.h2 * T * T) * self.area * (T - self.t_amb)

    def rate(self, T: float, V: float) -> float:
        """f(T, V) (°C/s): the fastest temperature change over the box."""
        net = V * V / self.r_min - self.loss(T)
        return net / (self.mass * (self.c_min if net > 0.0 else self.c_max))

    def step(self, T: float, V: float) -> float:
        """An upper bound of T one control period later, from T (°C) under V (V)."""
        f = self.rate(T, V)
        if f >= 0.0:
            return T + self.dt * f
        slope = self.area * (self.h0 + self.h2 * T * (3.0 * T - 2.0 * self.t_amb)) / (self.mass * self.c_max)
        return T + self.dt * f * max(0.0, 1.0 - 0.5 * slope * self.dt)

    def voltage_cap(self, T: float, limit: float) -> float:
        """The largest V (V) whose step from T (°C) stays at or below ``limit`` (°C)."""
        power = self.loss(T) + self.mass * self.c_min * (limit - T) / self.dt
        return math.sqrt(power * self.r_min) if power > 0.0 else 0.0

    # the same three on arrays (N,), operation for operation, for `VectorThermalGuard`
    def rates(self, T: np.ndarray, V: np.ndarray) -> np.ndarray:
        net = V * V / self.r_min - self.loss(T)
        return net / (self.mass * np.where(net > 0.0, self.c_min, self.c_max))

    def steps(self, T: np.ndarray, V: np.ndarray) -> np.ndarray:
        f = self.rates(T, V)
        slope = self.area * (self.h0 + self.h2 * T * (3.0 * T - 2.0 * self.t_amb)) / (self.mass * self.c_max)
        fall = T + self.dt * f * np.maximum(0.0, 1.0 - 0.5 * slope * self.dt)
        return np.where(f >= 0.0, T + self.dt * f, fall)

    def voltage_caps(self, T: np.ndarray, limit: float) -> np.ndarray:
        power = self.loss(T) + self.mass * self.c_min * (limit - T) / self.dt
        return np.sqrt(np.maximum(power, 0.0) * self.r_min)


def _corner_plants(p: SMAArmParams, spread: float) -> list[SMAArmParams]:
    factors = (1.0 - spread, 1.0 + spread)
    return [p.replace(m_load=p.m_load * a, k_s=p.k_s * b) for a in factors for b in factors]


class _Anchor:
    """The temperature bound (°C) that a measured angle gives: ξ_min(θ) and σ_max(θ) tabulated."""

    def __init__(self, p: SMAArmParams, box: UncertaintyBox, envelope: _Envelope) -> None:
        from sma_gym.statics import constitutive_stress, hot_angle

        plants = _corner_plants(p, box.load_spread)
        hot = max(hot_angle(q) for q in plants)
        lo, hi = p.theta_cold - 0.5, hot + 0.5
        theta = np.linspace(lo, hi, ANGLE_GRID)
        xi = np.full(theta.shape, np.inf)
        sigma = np.full(theta.shape, -np.inf)
        for q in plants:
            held = np.array([q.holding_stress(t) for t in theta])  # the static stress (Pa) at θ
            # the constitutive law is affine in ξ; with T − T_amb ≥ 0 (never below the room) the
            # ξ that gives the held stress is at its lowest at T = T_amb
            free = np.array([constitutive_stress(t, 1.0, q.T_amb, q) for t in theta])
            xi, sigma = np.minimum(xi, 1.0 + (held - free) / q.Omega), np.maximum(sigma, held)
        self.theta0, self.step = lo, (hi - lo) / (ANGLE_GRID - 1)
        self.xi, self.sigma = xi.tolist(), sigma.tolist()  # floats: the scalar bound reads them faster
        self.xi_table, self.sigma_table = xi, sigma
        self.angle_error, self.stress_margin = box.angle_error, box.stress_margin
        self.plant = p.plant.tolist()  # floats: the scalar bound reads them faster
        self.A_s0, self.C_A, self.a_A = p.A_s0, p.C_A, float(p.plant[SLOT.A_A])
        self.latent = p.latent_heat * XI_UNSEEN / envelope.c_min
        self.lag_steps = max(1, math.ceil(box.lag / envelope.dt))

    def _index(self, theta: float) -> int:
        return min(max(int((theta - self.theta0) / self.step), 0), ANGLE_GRID - 2)

    def bound(self, theta: float) -> float:
        """T_hi (°C) of the quasi-static state the arm at measured angle θ (rad) has reached; inf
        where the angle cannot rule out a fully austenitic wire."""
        high = self._index(theta + self.angle_error) + 1  # grid point at or above θ + error
        xi = min(self.xi[high], self.xi[high - 1]) if high > 0 else self.xi[0]
        xi = min(xi, 1.0)
        if not xi > 0.0:
            return math.inf
        low = self._index(theta - self.angle_error)
        sigma = max(self.sigma[low], self.sigma[high], self.sigma[min(high + 1, ANGLE_GRID - 1)])
        sigma += self.stress_margin
        return heating_curve_temperature(xi, sigma, self.plant) + self.latent

    def bounds(self, theta: np.ndarray) -> np.ndarray:
        """`bound` of each angle of ``theta`` (N,), operation for operation."""
        xi_table, sigma_table = self.xi_table, self.sigma_table

        def index(angle):
            return np.clip(np.trunc((angle - self.theta0) / self.step), 0, ANGLE_GRID - 2).astype(np.intp)

        high = index(theta + self.angle_error) + 1
        xi = np.minimum(np.minimum(xi_table[high], xi_table[high - 1]), 1.0)
        low = index(theta - self.angle_error)
        top = np.minimum(high + 1, ANGLE_GRID - 1)
        sigma = np.maximum(np.maximum(sigma_table[low], sigma_table[high]), sigma_table[top])
        sigma = sigma + self.stress_margin
        with np.errstate(invalid="ignore"):  # the array form of model_terms.heating_curve_temperature
            bound = self.A_s0 + sigma / self.C_A + np.arccos(2.0 * xi - 1.0) / self.a_A + self.latent
        return np.where(xi > 0.0, bound, np.inf)


def _guard_parts(params: SMAArmParams, dt, box: UncertaintyBox | None, temperature_limit):
    """(box, envelope, anchor, limit °C) of a guard, each checked."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite control period > 0 (s), got {dt!r}")
    box = UncertaintyBox() if box is None else box
    limit = params.T_max if temperature_limit is None else temperature_limit
    if not (isinstance(limit, (int, float)) and math.isfinite(limit)):
        raise ValueError(f"temperature_limit must be a finite temperature (°C), got {limit!r}")
    envelope = _Envelope(params, box, float(dt))
    if not limit > envelope.t_amb:
        raise ValueError(
            f"temperature_limit {limit} °C must be above the box's warmest room, T_amb + ambient_rise = "
            f"{envelope.t_amb} °C"
        )
    return box, envelope, _Anchor(params, box, envelope), float(limit)


class ThermalGuard:
    """Caps ``controller``'s voltage so that the wire stays at or below ``temperature_limit``
    (°C, default T_max) on every plant of ``box`` (see the module).

    A `Controller` itself: ``reset`` and ``act`` wrap the inner controller's; every other attribute
    is the inner controller's. After each ``act``: ``bound`` (°C), the certified upper bound of
    the wire temperature at the end of this control period; ``acted``, whether the voltage was capped;
    ``requested`` and ``applied`` (V). ``params`` is the guard's nominal model, ``dt`` (s) the
    control period. The measured angle is ``info["measured_angle"]`` (`EstimatedStateWrapper`),
    else the observation's first entry (the raw `SMAArm-v0` observation).
    """

    def __init__(
        self,
        controller,
        params: SMAArmParams,
        dt: float,
        box: UncertaintyBox | None = None,
        temperature_limit: float | None = None,
    ) -> None:
        self.controller, self.params = controller, params
        self.dt = float(dt) if isinstance(dt, (int, float)) else dt
        self.box, self.envelope, self._anchor, self.temperature_limit = _guard_parts(
            params, dt, box, temperature_limit
        )
        self.reset()

    @classmethod
    def from_env(cls, controller, env, **kwargs) -> ThermalGuard:
        """The guard of ``controller`` on ``env``'s nominal parameters and control period."""
        return cls(controller, unwrapped_params(env), env.unwrapped.dt, **kwargs)

    def __getattr__(self, name: str):
        if name == "controller":  # not yet set (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.controller, name)

    def reset(self, seed: int | None = None) -> None:
        """Reset the inner controller; the wire at the warmest room, no heating in the lag window."""
        self.controller.reset(seed=seed)
        self.bound = self.envelope.t_amb
        self._window = [0.0] * self._anchor.lag_steps
        self._slot = 0
        self.acted, self.requested, self.applied = False, 0.0, 0.0

    def act(self, observation: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        requested = float(np.asarray(self.controller.act(observation, info)).ravel()[0])
        env = self.envelope
        anchored = self._anchor.bound(read_measured_angle(observation, info)) + sum(self._window)
        bound = min(self.bound, anchored)
        applied = min(max(requested, 0.0), env.v_max)
        cap = env.voltage_cap(bound, self.temperature_limit)
        self.acted = applied > cap
        if self.acted:
            applied = cap
        self.requested, self.applied = requested, applied
        self.bound = env.step(bound, applied)  # the bound of the next step, before its anchor
        self._record_gain(applied)
        return voltage_action(applied)

    def _record_gain(self, voltage: float) -> None:
        """Into the lag window: the worst heating (°C) at A_s0 over this period under ``voltage``."""
        env = self.envelope
        self._window[self._slot] = env.dt * max(0.0, env.rate(self._anchor.A_s0, voltage))
        self._slot = (self._slot + 1) % len(self._window)


def guarded(controller, env, guard: UncertaintyBox | str | None = "default", temperature_limit=None) -> Any:
    """``controller`` under a `ThermalGuard` on ``env`` up to ``temperature_limit`` (°C, None:
    T_max). ``guard``: "default", the default `UncertaintyBox`; an `UncertaintyBox`; or None, the
    controller bare, with no thermal protection."""
    if guard is None:
        return controller
    box = None if isinstance(guard, str) and guard == DEFAULT_GUARD else guard
    if not (box is None or isinstance(box, UncertaintyBox)):
        raise TypeError(f"guard must be {DEFAULT_GUARD!r}, an UncertaintyBox or None, got {guard!r}")
    return ThermalGuard.from_env(controller, env, box=box, temperature_limit=temperature_limit)


class VectorThermalGuard(gym.vector.VectorWrapper):
    """`ThermalGuard` for every arm of a vector env of the `SMAArm-v0` family: ``step`` caps the
    actions it is given, arm by arm, as N guards would (bit for bit, across autoresets).

    ``env``: a vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) whose
    ``unwrapped`` has the nominal ``params`` and ``dt``; ``box`` and ``temperature_limit`` as
    `ThermalGuard`. The measured angle is ``info["measured_angle"]`` where the env reports it
    (the estimated env), else the observation's first column. Each step's info gains
    ``"guard_bound"`` (°C, the certified bound of each arm at the end of the period) and
    ``"guard_acted"`` (whether its voltage was capped); ``requested`` and ``applied`` (V, (N,))
    hold the last step's voltages.
    """

    def __init__(self, env, box: UncertaintyBox | None = None, temperature_limit: float | None = None):
        super().__init__(env)
        base = env.unwrapped
        self.params = base.params
        self.box, self.envelope, self._anchor, self.temperature_limit = _guard_parts(
            base.params, base.dt, box, temperature_limit
        )
        n, lag = self.num_envs, self._anchor.lag_steps
        self._window, self._slot = np.zeros((n, lag)), np.zeros(n, dtype=np.intp)
        self.bound = np.full(n, self.envelope.t_amb)
        self.requested, self.applied = np.zeros(n), np.zeros(n)
        self._angle, self._ended = np.zeros(n), np.zeros(n, dtype=bool)
        self._next_step = getattr(base, "autoreset_mode", AutoresetMode.NEXT_STEP) == AutoresetMode.NEXT_STEP

    def _restart(self, rows) -> None:
        self.bound[rows], self._window[rows], self._slot[rows] = self.envelope.t_amb, 0.0, 0

    @staticmethod
    def _measured(obs, info) -> np.ndarray:
        angle = info["measured_angle"] if "measured_angle" in info else np.asarray(obs)[:, 0]
        return np.asarray(angle, dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._restart(slice(None))
        self._angle, self._ended = self._measured(obs, info), np.zeros(self.num_envs, dtype=bool)
        return obs, info

    def step(self, actions):
        env, n = self.envelope, self.num_envs
        requested = np.asarray(actions, dtype=np.float64).reshape(n)
        # the lag window summed in order, as the scalar guard's sum()
        window = self._window[:, 0].copy()
        for j in range(1, self._window.shape[1]):
            window += self._window[:, j]
        bound = np.minimum(self.bound, self._anchor.bounds(self._angle) + window)
        applied = np.minimum(np.maximum(requested, 0.0), env.v_max)
        cap = env.voltage_caps(bound, self.temperature_limit)
        acted = applied > cap
        applied = np.where(acted, cap, applied)
        resetting = self._ended if self._next_step else np.zeros(n, dtype=bool)
        acted &= ~resetting  # an arm that resets ignores its action: the guard starts again
        self.bound = env.steps(bound, applied)
        rows = np.arange(n)
        self._window[rows, self._slot] = env.dt * np.maximum(0.0, env.rates(self._anchor.A_s0, applied))
        self._slot = (self._slot + 1) % self._window.shape[1]
        self._restart(resetting)
        self.requested, self.applied = requested, applied
        obs, reward, terminated, truncated, info = self.env.step(applied.astype(np.float32).reshape(n, 1))
        self._ended = np.logical_or(terminated, truncated)
        if not self._next_step:
            self._restart(self._ended)  # the arm has reset within this step
        self._angle = self._measured(obs, info)
        info = dict(info)
        info["guard_bound"], info["guard_acted"] = self.bound.copy(), acted
        info["_guard_bound"] = info["_guard_acted"] = np.ones(n, dtype=bool)
        return obs, reward, terminated, truncated, info


class _Requested:
    """The controller inside `ThermalGuardWrapper`'s guard: it requests the action it was given."""

    def __init__(self) -> None:
        self.action = np.zeros(1, dtype=np.float32)

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observation, info) -> np.ndarray:
        return self.action


class ThermalGuardWrapper(gym.Wrapper):
    """The thermal guard around an env of the `SMAArm-v0` family: ``step`` caps the action it is
    given as `ThermalGuard` caps a controller's (the same object inside, ``guard``), so that an
    RL agent trains and acts under it. ``box`` and ``temperature_limit`` as `ThermalGuard`. Each
    step's info gains ``"guard_bound"`` (°C, the certified bound at the end of the period),
    ``"guard_acted"`` (whether the action was capped) and ``"guard_requested"`` (V)."""

    def __init__(self, env, box: UncertaintyBox | None = None, temperature_limit: float | None = None):
        super().__init__(env)
        self.guard = ThermalGuard.from_env(_Requested(), env, box=box, temperature_limit=temperature_limit)
        self._last = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.guard.reset(seed=seed)
        self._last = (obs, info)
        return obs, info

    def step(self, action):
        if self._last is None:
            raise RuntimeError("ThermalGuardWrapper.step() called before reset(); call reset() first")
        self.guard.controller.action = action
        applied = self.guard.act(*self._last)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["guard_bound"], info["guard_acted"] = self.guard.bound, self.guard.acted
        info["guard_requested"] = self.guard.requested
        self._last = (obs, info)
        return obs, reward, terminated, truncated, info
