"""Gain-scheduled state feedback with integral action: `LQR` (``dlqr``) and `PolePlacement` (``place``).

Design (per branch, per scheduled reference angle θ*): the plant is linearised on its active
transformation branch at the rest point of θ* (:mod:`controllers.design_model`), in the design state
``[θ (rad), ω (rad/s), T (°C)]`` (σ eliminated: on a held branch it is an algebraic function
of θ and T, see :func:`controllers.design_model.reduce_stress`) and the power ``u = V²`` (V²);
python-control discretises it with a zero-order hold at the control period (``c2d``), an
integrator of the angle error ``z_{k+1} = z_k + dt (θ_k − θ*)`` (rad·s) is appended, and the
gain K (1×4) comes from ``dlqr(..., method='scipy')`` or ``place``. On line, with the estimate
x̂ and θ_ref,

    u = u_hold(a) − K(a) · [θ̂ − a, ω̂, T̂ − T*(a) − b, z],   V = √clip(u, 0, u_cap)

where u_hold is the holding power of the quasi-static loop (feed-forward), K and T* are
interpolated over the schedule of the present branch, and:

- **branch**: "heating" while the arm must rise, "cooling" while it must fall, switched with a
  hysteresis of ``switch_band`` on the error (an overshoot inside it is held, not answered by
  a trip of ≈ 26 °C across the hysteresis);
- **aim** a = θ_ref − ``approach_margin`` on heating, θ_ref + ``cooling_margin`` on cooling:
  the proportional part stops short, on the side the arm comes from, because a step past the
  reference stays there; the integrator closes the gap;
- **offset** b (°C): where a branch is entered from inside the loop (a minor loop) or the
  plant is off the model, the model's T* is off by a few °C, which the T-gain (≈ 5 V²/°C)
  would turn into a large power error; b is learnt (low pass, ``offset_tau``) while the arm
  moves slowly along its branch, as T̂ − T_model(θ̂ + lag·ω̂);
- **heating cap** u_cap: inside the transformation band the heating rate is held to
  ``band_heating_rate`` (°C/s) above the loss, so the arm does not outrun the observer;
  below the band the wire heats at V_max;
- **anti-windup**: the integrator stops while the output sits on a limit that the error pushes
  into (at V = 0 the wire already cools as fast as it can) and outside ``integral_band``.

`PolePlacement.from_env` refuses poles whose gains leave a closed-loop |z| ≥ 1 at a vertex of a
±20 % box on the non-temperature plant fields (`perturbed_spectral_radius`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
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
from controllers.design_model import (
    BRANCHES,
    band_entry_temperature,
    branch_curve,
    linearise,
    operating_point,
    reduce_stress,
)
from controllers.guard import DEFAULT_GUARD, guarded
from sma_gym._coerce import is_finite_real
from sma_gym.params import SMAArmParams
from sma_gym.statics import holding_voltage

__all__ = [
    "LQR",
    "DesignPoint",
    "PolePlacement",
    "ScheduledStateFeedback",
    "StateFeedbackTuning",
    "design_matrices",
    "perturbed_spectral_radius",
]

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


@dataclass(frozen=True)
class StateFeedbackTuning:
    """The on-line parts of the scheduled law (see the module doc); angles in rad.

    switch_band: error that switches the branch; integral_band: |error| beyond which the
    integrator stops; approach_margin / cooling_margin: how far short of θ_ref the proportional
    part aims on heating / cooling (each < switch_band); band_heating_rate (°C/s): the heating cap
    inside the band; offset_tau (s): time constant of the learnt branch offset (None: off);
    lag (s): the arm's lag behind the quasi-static angle; offset_max_rate (rad/s): the offset is
    learnt only below this speed.
    """

    switch_band: float = SWITCH_BAND
    integral_band: float = 1.0
    approach_margin: float = math.radians(0.3)
    cooling_margin: float = math.radians(1.0)
    band_heating_rate: float = 5.0
    offset_tau: float | None = 0.3
    lag: float = ARM_LAG
    offset_max_rate: float = math.radians(3.0)

    def __post_init__(self) -> None:
        for name in ("switch_band", "integral_band", "band_heating_rate", "offset_max_rate"):
            value = getattr(self, name)
            if not (is_finite_real(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("approach_margin", "cooling_margin"):
            value = getattr(self, name)
            if not (is_finite_real(value) and 0 <= value < self.switch_band):
                raise ValueError(f"{name} must be in [0, switch_band={self.switch_band}) rad, got {value!r}")
        if self.offset_tau is not None and not (is_finite_real(self.offset_tau) and self.offset_tau > 0):
            raise ValueError(f"offset_tau must be None or a time constant > 0 (s), got {self.offset_tau!r}")
        if not (is_finite_real(self.lag) and self.lag >= 0):
            raise ValueError(f"lag must be a finite time >= 0 (s), got {self.lag!r}")


class ScheduledStateFeedback:
    """The on-line law shared by `LQR` and `PolePlacement`; build them with ``from_env``.

    ``tuning`` (a `StateFeedbackTuning`) or its fields as keywords set the on-line parts;
    ``state_key`` names the info entry of the estimate ("estimate", or "state" for full state).
    """

    def __init__(
        self,
        params: SMAArmParams,
        designs: Sequence[DesignPoint],
        dt: float,
        state_key: str = "estimate",
        tuning: StateFeedbackTuning | None = None,
        **overrides: Any,
    ) -> None:
        if not (is_finite_real(dt) and dt > 0):
            raise ValueError(f"dt must be a finite control period > 0 (s), got {dt!r}")
        tuning = StateFeedbackTuning() if tuning is None else tuning
        known = {f.name for f in dataclasses.fields(StateFeedbackTuning)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown tuning keyword(s) {unknown}; expected some of {sorted(known)}")
        self.tuning = dataclasses.replace(tuning, **overrides)
        self._band_start_temperature = band_entry_temperature(params)
        self._power_per_heating_rate = params.squared_voltage_per_heating_rate
        self.params, self.dt, self.state_key = params, float(dt), state_key
        self.selector = BranchSelector(self.tuning.switch_band)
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
        self._branch_entry_angle: float | None = None  # θ̂ (rad) when the present branch was chosen
        self.offset = 0.0  # °C: the plant's branch minus the model's, learnt while it transforms
        self.limit_active = False  # a state limit binds the power (`controllers.mpc.MPC`): hold ∫e
        self._design_key = None  # (θ_ref, branch) of the cached `_design_at`

    def _learn_offset(self, x: np.ndarray) -> None:
        """Low-pass T̂ − T_model(θ̂ + lag·ω̂) once the arm has moved 0.5° along the present branch.

        The major loop of the model misplaces minor loops (a branch entered from inside the
        hysteresis) and a mismatched plant by a few °C, which the T-term of the gain (≈ 5 V²/°C)
        would turn into a large power error. Only while the arm moves on its branch do T̂ and θ̂
        lie on the same branch curve; in the hysteresis gap the offset is held.
        """
        curve = branch_curve(self.params, self.branch)
        if self._branch_entry_angle is None:
            self._branch_entry_angle = x[0]
        sign = 1.0 if self.branch == "heating" else -1.0
        # a branch entered from its own end (cold for heating, hot for cooling) is the major
        # loop, which the model holds exactly: nothing to learn there
        end = curve.theta[0] if self.branch == "heating" else curve.theta[-1]
        if self.tuning.offset_tau is None or sign * (self._branch_entry_angle - end) < math.radians(1.0):
            return
        if sign * (x[0] - self._branch_entry_angle) < math.radians(0.5):
            return
        if not math.radians(0.3) < sign * x[1] < self.tuning.offset_max_rate:
            return  # at rest the arm may sit in the hysteresis gap; fast, T leads θ by more than the lag
        t_model = curve.at(x[0] + self.tuning.lag * x[1])[0]
        if curve.slope(t_model) < math.radians(1.0):  # the flat ends: T_model(θ) is ill-conditioned
            return
        alpha = self.dt / (self.tuning.offset_tau + self.dt)
        self.offset += alpha * (x[2] - t_model - self.offset)

    @property
    def branch(self) -> str:
        """The branch the law is scheduled on now."""
        return self.selector.branch

    def _design_at(self, ref: float, branch: str):
        """(K, aim, operating point) for θ_ref on ``branch``, kept while neither changes (a
        held reference costs no interpolation)."""
        if self._design_key != (ref, branch):
            # aim the proportional part short of θ_ref, on the side the arm comes from: an overshoot
            # on a branch stays until the wire crosses the hysteresis; the integrator closes the gap
            t = self.tuning
            aim = ref - t.approach_margin if branch == "heating" else ref + t.cooling_margin
            self._design_key = (ref, branch)
            self._design_cache = self.gain(ref, branch), aim, operating_point(self.params, aim, branch)
        return self._design_cache

    def _reachable_reference(self, ref: float) -> float:
        """The reference the law tracks (rad): θ_ref itself (MPC clips it to its limits' range)."""
        return ref

    def _power(self, K: np.ndarray, dx: np.ndarray, op, u_max: float, ref: float) -> float:
        """The power u = V² (V²) before clipping to [0, u_max]: u_hold − K·dx (MPC overrides it)."""
        return op.power - float(K @ dx)

    def act(self, observation: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        x = read_estimate(info, self.state_key)
        ref = self._reachable_reference(read_reference(observation, info))
        error = ref - x[0]
        if self.selector.update(error):
            self.integral, self.offset, self._branch_entry_angle = 0.0, 0.0, None
        self._learn_offset(x)
        t = self.tuning
        K, aim, op = self._design_at(ref, self.branch)
        dx = np.array([x[0] - aim, x[1], x[2] - op.temperature - self.offset, self.integral])
        u_max = self.u_max
        if x[2] > self._band_start_temperature:  # inside the band: cap the heating rate (see the module doc)
            heating_power = self._power_per_heating_rate * t.band_heating_rate
            u_max = min(u_max, holding_voltage(x[2], self.params) ** 2 + heating_power)
        u = self._power(K, dx, op, u_max, ref)
        saturated_high, saturated_low = u >= u_max, u <= 0.0
        if abs(error) < t.integral_band and not (
            ((saturated_high or self.limit_active) and error > 0) or (saturated_low and error < 0)
        ):
            self.integral -= self.dt * error
        u = min(max(u, 0.0), u_max)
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
        guard=DEFAULT_GUARD,
        **kwargs,
    ) -> LQR:
        """Design from ``env.unwrapped.params``.

        Q: weights (4,) or (4×4) of ``[θ (rad), ω (rad/s), T (°C), z (rad·s)]``,
        default ``DEFAULT_Q`` (Bryson: 0.17°, 0.03 rad/s, 3 °C, 0.005 rad·s); R: weight of
        u = V² (1/V⁴), default 1/0.09. ``dt`` defaults to the env's control period; further
        keywords (``state_key``, ``tuning`` or `StateFeedbackTuning` fields) go to the controller.
        Under a `controllers.guard.ThermalGuard` (``guard=None``: bare, no thermal protection).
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
            n = N_DESIGN
            raise ValueError(f"Q must be {n} non-negative weights or a {n}×{n} PSD matrix, got {Q!r}")
        Rm = DEFAULT_R if R is None else R
        if not (isinstance(Rm, (int, float)) and math.isfinite(Rm) and Rm > 0):
            raise ValueError(f"R must be a finite number > 0 (1/V⁴), got {R!r}")

        def gain(Phi, Gamma):
            K, _, _ = control.dlqr(Phi, Gamma, Qm, np.array([[float(Rm)]]), method="scipy")
            return K

        return guarded(cls._design(env, gain, dt, n_schedule, **kwargs), env, guard)


# plant fields whose ±spread box `PolePlacement` checks its gains on (the transformation
# temperatures excluded: they move the operating points themselves, not the loop around them)
ROBUSTNESS_FIELDS = ("h0", "r_e", "c_p", "J", "b", "m_load", "k_s")


def _expm_small(M: np.ndarray) -> np.ndarray:
    """e^M of a small matrix by scaling and squaring a 16-term Taylor series (to ≈ 1e-15 relative);
    scipy's Padé path costs milliseconds per 4×4 call under BLAS thread contention."""
    squarings = max(0, int(np.ceil(np.log2(max(np.abs(M).sum(axis=1).max(), 1e-300)))) + 1)
    X = M / 2.0**squarings
    term, result = np.eye(M.shape[0]), np.eye(M.shape[0])
    for k in range(1, 17):
        term = term @ X / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


@functools.lru_cache(maxsize=64)
def _perturbed_models(params: SMAArmParams, branch: str, theta: float, dt: float, spread: float):
    """[(vertex factors, Φ', Γ')] of the augmented design model at every vertex of the box."""
    import itertools

    op = operating_point(params, theta, branch)
    models = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(ROBUSTNESS_FIELDS)):
        factors = {f: 1.0 + spread * sign for f, sign in zip(ROBUSTNESS_FIELDS, signs, strict=True)}
        plant = params.replace(**{f: getattr(params, f) * k for f, k in factors.items()})
        A, B = reduce_stress(*linearise(plant, op))
        zoh = _expm_small(np.block([[A, B], [np.zeros((1, 4))]]) * dt)  # ZOH of (A, B) over dt
        Phi = np.zeros((N_DESIGN, N_DESIGN))
        Phi[:3, :3], Phi[3, 0], Phi[3, 3] = zoh[:3, :3], dt, 1.0
        models.append((factors, Phi, np.vstack([zoh[:3, 3:], [[0.0]]])))
    return models


def perturbed_spectral_radius(params: SMAArmParams, design: DesignPoint, dt: float, spread: float):
    """(max |z|, the worst vertex) of Φ' − Γ' K over the vertices of the ±``spread`` box on
    ``ROBUSTNESS_FIELDS``: each vertex's plant linearised at ``design``'s nominal rest point, the
    gain K kept. The vertex is a dict of field → factor."""
    worst, worst_vertex = 0.0, {}
    for factors, Phi, Gamma in _perturbed_models(params, design.branch, design.theta, dt, spread):
        radius = float(np.abs(np.linalg.eigvals(Phi - Gamma @ design.K)).max())
        if radius > worst:
            worst, worst_vertex = radius, factors
    return worst, worst_vertex


class PolePlacement(ScheduledStateFeedback):
    """The same structure as `LQR` with K from pole placement (python-control ``place``).

    Placed poles guarantee nothing off the design model, so ``from_env`` checks every scheduled
    gain on the vertices of a ±``robustness`` box of the plant (`perturbed_spectral_radius`) and
    refuses, naming the design point, the vertex and |z|, poles it cannot keep stable there.
    """

    @classmethod
    def from_env(
        cls,
        env,
        poles: Sequence[float] = DEFAULT_POLES,
        dt: float | None = None,
        n_schedule: int = N_SCHEDULE,
        robustness: float | None = 0.2,
        guard=DEFAULT_GUARD,
        **kwargs,
    ) -> PolePlacement:
        """Design from ``env.unwrapped.params``; ``poles``: 4 distinct continuous-time closed-loop
        poles (1/s, negative real parts), mapped to z = exp(s·dt). ``robustness``: the relative
        spread of ``ROBUSTNESS_FIELDS`` on which every gain must keep |z| < 1 (None: no check).
        Under a `controllers.guard.ThermalGuard` (``guard=None``: bare, no thermal protection)."""
        import control

        s = np.asarray(poles, dtype=np.complex128)
        if s.shape != (N_DESIGN,) or not np.isfinite(s).all() or (s.real >= 0).any():
            raise ValueError(f"poles must be 4 finite continuous-time poles with Re < 0 (1/s), got {poles!r}")
        dt_ = float(getattr(env.unwrapped, "dt", 0.01) if dt is None else dt)
        z = np.exp(s * dt_)

        if robustness is not None and not (is_finite_real(robustness) and 0 < robustness < 1):
            raise ValueError(f"robustness must be None or a relative spread in (0, 1), got {robustness!r}")

        def gain(Phi, Gamma):
            return control.place(Phi, Gamma, z)

        controller = cls._design(env, gain, dt_, n_schedule, **kwargs)
        if robustness is not None:
            for d in controller.designs:
                radius, vertex = perturbed_spectral_radius(controller.params, d, controller.dt, robustness)
                if radius >= 1.0:
                    factors = ", ".join(f"{f}×{k:g}" for f, k in vertex.items())
                    raise ValueError(
                        f"poles {tuple(poles)} are not robust: at the {d.branch} design point "
                        f"θ* = {d.theta:.3f} rad the plant with {factors} (a vertex of the "
                        f"±{robustness:g} box) has a closed-loop |z| = {radius:.4f} >= 1; choose "
                        "faster poles for the arm's wire–arm mode (the defaults pass) or pass robustness=None"
                    )
        return guarded(controller, env, guard)
