"""Gain-scheduled state feedback with integral action: `LQR` (``dlqr``) and `PolePlacement` (``place``).

Design (per branch, per scheduled reference angle θ*): the plant is linearised on its active
transformation branch at the rest point of θ* (:mod:`controllers.model`), in the design state
``[θ (rad), ω (rad/s), T (°C)]`` (σ eliminated: on a held branch it is an algebraic function
of θ and T, see :func:`controllers.model.reduce_stress`) and the power ``u = V²`` (V²);
python-control discretises it with a zero-order hold at the control period (``c2d``), an integrator of the
angle error ``z_{k+1} = z_k + dt (θ_k − θ*)`` (rad·s) is appended, and the gain K (1×4) comes
from ``dlqr(..., method='scipy')`` or ``place``. On line, with the estimate x̂ and θ_ref,

    u = u_hold(θ_ref, branch) − K(θ_ref, branch) · [θ̂ − θ_ref, ω̂, T̂ − T*, z],   V = √clip(u, 0, V_max²)

where u_hold is the holding power of the quasi-static loop (feed-forward), and K, T* are
interpolated over the schedule. The branch is "heating" while the arm must rise and "cooling"
while it must fall, switched with a hysteresis of ``switch_band`` on the error. Anti-windup:
the integrator runs only inside ``integral_band`` of the reference and never while the output
sits on a limit in the direction that the error pushes (at V = 0 the wire cools as fast as it
can, so winding further down there only delays the rise that follows).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import BranchSelector, read_estimate, read_reference, unwrapped_params, voltage_action
from controllers.model import BRANCHES, branch_curve, linearise, operating_point, reduce_stress
from sma_gym.params import SMAArmParams

__all__ = ["LQR", "DesignPoint", "PolePlacement", "ScheduledStateFeedback", "design_matrices"]

N_SCHEDULE = 9  # scheduled reference angles per branch
# Bryson-rule defaults: θ 0.17°, ω 0.03 rad/s, T 3 °C, ∫e 0.005 rad·s; u 0.3 V²
DEFAULT_Q = (1.0 / 0.003**2, 1.0 / 0.03**2, 1.0 / 3.0**2, 1.0 / 0.005**2)
DEFAULT_R = 1.0 / 0.3**2
# continuous-time closed-loop poles (1/s) of the pole-placement default
DEFAULT_POLES = (-0.8, -8.0, -12.0, -45.0)
N_DESIGN = 4  # design states [θ − θ*, ω, T − T*, z]


def design_matrices(params: SMAArmParams, theta: float, branch: str, dt: float):
    """(Φ (4×4), Γ (4×1), OperatingPoint): the discrete augmented design model at angle θ (rad).

    State ``[θ − θ*, ω, T − T*, z]``, input u = V² (V²), ZOH over ``dt`` (s).
    """
    import control

    op = operating_point(params, theta, branch)
    A, B = reduce_stress(*linearise(params, op))
    sysd = control.c2d(control.ss(A, B, np.eye(3), np.zeros((3, 1))), dt, method="zoh")
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    Phi = np.zeros((N_DESIGN, N_DESIGN))
    Phi[:3, :3] = Ad
    Phi[3, 0] = dt
    Phi[3, 3] = 1.0
    Gamma = np.vstack([Bd, [[0.0]]])
    return Phi, Gamma, op


@dataclass(frozen=True)
class DesignPoint:
    """One scheduled design: branch, angle θ* (rad), Φ, Γ, gain K (1×4) and the closed-loop eigenvalues."""

    branch: str
    theta: float
    Phi: np.ndarray
    Gamma: np.ndarray
    K: np.ndarray
    eigenvalues: np.ndarray


class ScheduledStateFeedback:
    """The on-line law shared by `LQR` and `PolePlacement`; build them with ``from_env``."""

    def __init__(
        self,
        params: SMAArmParams,
        designs: Sequence[DesignPoint],
        dt: float,
        state_key: str = "estimate",
        switch_band: float = math.radians(1.5),
        integral_band: float = math.radians(3.0),
        approach_margin: float = math.radians(0.3),
    ) -> None:
        checks = (("dt", dt), ("integral_band", integral_band))
        for name, value in checks:
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(approach_margin) and 0 <= approach_margin < switch_band):
            raise ValueError(f"approach_margin must be in [0, switch_band) rad, got {approach_margin!r}")
        self.approach_margin = float(approach_margin)
        self.params, self.dt, self.state_key = params, float(dt), state_key
        self.selector = BranchSelector(switch_band)
        self.integral_band = float(integral_band)
        self.designs = tuple(designs)
        self._schedule = {}
        for branch in BRANCHES:
            pts = sorted((d for d in self.designs if d.branch == branch), key=lambda d: d.theta)
            if not pts:
                raise ValueError(f"no design point on the {branch} branch")
            self._schedule[branch] = (np.array([d.theta for d in pts]), np.vstack([d.K for d in pts]))
        self.u_max = params.V_max**2
        self.reset()

    @classmethod
    def _design(cls, env, gain, dt: float | None, n_schedule: int, **kwargs):
        params = unwrapped_params(env)
        dt = float(getattr(env.unwrapped, "dt", 0.01) if dt is None else dt)
        if n_schedule < 2:
            raise ValueError(f"n_schedule must be >= 2, got {n_schedule}")
        designs = []
        for branch in BRANCHES:
            curve = branch_curve(params, branch)
            span = curve.theta[-1] - curve.theta[0]
            for theta in np.linspace(curve.theta[0] + 0.03 * span, curve.theta[-1] - 0.03 * span, n_schedule):
                Phi, Gamma, _ = design_matrices(params, float(theta), branch, dt)
                K = np.asarray(gain(Phi, Gamma), dtype=np.float64).reshape(1, N_DESIGN)
                eig = np.linalg.eigvals(Phi - Gamma @ K)
                designs.append(DesignPoint(branch, float(theta), Phi, Gamma, K, eig))
        return cls(params, designs, dt, **kwargs)

    def gain(self, theta_ref: float, branch: str) -> np.ndarray:
        """K (4,) interpolated over the schedule at θ_ref (rad) on ``branch``."""
        thetas, gains = self._schedule[branch]
        return np.array([np.interp(theta_ref, thetas, gains[:, j]) for j in range(N_DESIGN)])

    def reset(self, seed: int | None = None) -> None:
        """Clear the integrator and restart on the heating branch (the arm starts cold)."""
        self.integral = 0.0
        self.selector.reset()

    @property
    def branch(self) -> str:
        """The branch the law is scheduled on now."""
        return self.selector.branch

    def act(self, observation: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        x = read_estimate(info, self.state_key)
        ref = read_reference(observation, info)
        error = ref - x[0]
        if self.selector.update(error):
            self.integral = 0.0
        K = self.gain(ref, self.branch)
        # aim the proportional part short of θ_ref, on the side the arm comes from: an overshoot
        # on a branch stays until the wire crosses the hysteresis; the integrator closes the gap
        aim = ref - self.approach_margin if self.branch == "heating" else ref + self.approach_margin
        op = operating_point(self.params, aim, self.branch)
        dx = np.array([x[0] - aim, x[1], x[2] - op.temperature, self.integral])
        u = op.power - float(K @ dx)
        saturated_high, saturated_low = u >= self.u_max, u <= 0.0
        if abs(error) < self.integral_band and not (
            (saturated_high and error > 0) or (saturated_low and error < 0)
        ):
            self.integral -= self.dt * error
        u = min(max(u, 0.0), self.u_max)
        return voltage_action(math.sqrt(u))


class LQR(ScheduledStateFeedback):
    """Discrete LQR with integral action on the angle error, gain-scheduled (see the module doc)."""

    @classmethod
    def from_env(
        cls,
        env,
        Q: Sequence[float] | np.ndarray | None = None,
        R: float | None = None,
        dt: float | None = None,
        n_schedule: int = N_SCHEDULE,
        **kwargs,
    ) -> LQR:
        """Design from ``env.unwrapped.params``.

        Q: weights (4,) or (4×4) of ``[θ (rad), ω (rad/s), T (°C), z (rad·s)]``,
        default ``DEFAULT_Q`` (Bryson: 0.17°, 0.03 rad/s, 3 °C, 0.005 rad·s); R: weight of
        u = V² (1/V⁴), default 1/0.09. ``dt`` defaults to the env's control period; further
        keywords (``state_key``, ``switch_band``, ``integral_band``) go to the controller.
        """
        import control

        Qm = np.diag(DEFAULT_Q) if Q is None else np.asarray(Q, dtype=np.float64)
        if Qm.shape == (N_DESIGN,):
            Qm = np.diag(Qm)
        if (
            Qm.shape != (N_DESIGN, N_DESIGN)
            or not np.isfinite(Qm).all()
            or np.linalg.eigvalsh((Qm + Qm.T) / 2).min() < 0
        ):
            raise ValueError(f"Q must be 4 non-negative weights or a 5×5 PSD matrix, got {Q!r}")
        Rm = DEFAULT_R if R is None else R
        if not (isinstance(Rm, (int, float)) and math.isfinite(Rm) and Rm > 0):
            raise ValueError(f"R must be a finite number > 0 (1/V⁴), got {R!r}")

        def gain(Phi, Gamma):
            K, _, _ = control.dlqr(Phi, Gamma, Qm, np.array([[float(Rm)]]), method="scipy")
            return K

        return cls._design(env, gain, dt, n_schedule, **kwargs)


class PolePlacement(ScheduledStateFeedback):
    """The same structure as `LQR` with K from pole placement (python-control ``place``)."""

    @classmethod
    def from_env(
        cls,
        env,
        poles: Sequence[float] = DEFAULT_POLES,
        dt: float | None = None,
        n_schedule: int = N_SCHEDULE,
        **kwargs,
    ) -> PolePlacement:
        """Design from ``env.unwrapped.params``; ``poles``: 4 distinct continuous-time closed-loop
        poles (1/s, negative real parts), mapped to z = exp(s·dt)."""
        import control

        s = np.asarray(poles, dtype=np.complex128)
        if s.shape != (N_DESIGN,) or not np.isfinite(s).all() or (s.real >= 0).any():
            raise ValueError(f"poles must be 4 finite continuous-time poles with Re < 0 (1/s), got {poles!r}")
        dt_ = float(getattr(env.unwrapped, "dt", 0.01) if dt is None else dt)
        z = np.exp(s * dt_)

        def gain(Phi, Gamma):
            return control.place(Phi, Gamma, z)

        return cls._design(env, gain, dt_, n_schedule, **kwargs)
