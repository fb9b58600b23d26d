"""The estimators: Python wrappers over their compiled :class:`~observers.kernel.FilterKernel`
(the EKF family's arithmetic is :mod:`observers.core`).

All share one interface (docs/api.md): ``Estimator(params=SMAArmParams(), dt=0.01, **tuning)``,
``reset(x0=None, P0=None)``, ``step(voltage, measured_angle) -> [θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` and the
covariance ``P`` (4×4, SI). The tuning keywords are fields of a frozen dataclass
(:class:`KalmanTuning`, :class:`SlidingModeTuning`). The default Q, ρ and ε are the winners of
``scripts/tune_observer.py`` (dt = 0.01 s, on the study of ``sma-gym reproduce``); P0 is not
searched: its default is for a start at the known cold equilibrium, as in the estimated env.

- :class:`EKFUI`: the paper's EKF with the sliding-mode unknown input d̂ = −ρ sat(e, ε);
- :class:`EKF`: the same filter with d̂ ≡ 0 (what the unknown-input estimate buys);
- :class:`AugmentedEKF`: beyond the paper, ξ̇ carried as a random-walk fifth state, so the
  Kalman gain (not a fixed sliding-mode gain) decides how much of the innovation is transformation.

Inputs are checked as the env checks its action: a voltage outside [0, V_max] (of the observer's
params) is clipped to it, a non-finite voltage or angle raises ``ValueError``, one that is not a
number ``TypeError``. A tuning whose prediction is known to diverge is refused at construction
(the rules under ``KalmanTuning.n_substeps`` and :class:`SlidingModeTuning`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from observers import core
from observers.kernel import (
    EVENT_BAD_INPUT,
    EVENT_GATED,
    EVENT_NONE,
    EVENT_REINIT,
    N_ESTIMATE,
    N_STD,
    FilterKernel,
    FilterState,
    compiled,
)
from sma_gym._coerce import check_temperature, is_integer, is_real
from sma_gym.env import real_array
from sma_gym.params import SMAArmParams, as_params

__all__ = [
    "EKF",
    "EKFUI",
    "EKFUI_CLOSED_LOOP",
    "ESTIMATORS",
    "AugmentedEKF",
    "Estimator",
    "KalmanEstimator",
    "KalmanTuning",
    "SlidingModeTuning",
    "make_estimator",
]

EULER_STEP_MAX = 1e-3  # s: the longest Euler sub-step used by default (stability bound ≈ 15 ms)
# The Euler prediction may amplify a mode of the model's linearisation by at most this factor
# per control interval: the measurement update absorbs that much (on the study 1.33 costs 20° of θ̂).
EULER_GROWTH_MAX = 1.1
# The most of the whole transformation (Δξ = 1) that d̂ may claim in one interval, rho·dt.
SLIDING_STEP_MAX = 0.2
MAX_SUBSTEPS = 100_000  # Euler sub-steps per interval: 100 s at 1 ms, ≈ 5 ms of compute per step


def _real(name: str, value: Any) -> float:
    """``value`` as a float: a real number (`sma_gym._coerce.is_real`), else TypeError."""
    if not is_real(value):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    return float(value)


def _diagonal(name: str, value: Any, n: int) -> tuple[float, ...]:
    arr = real_array(value, name, f"{n} finite variances >= 0 (a diagonal)")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be {n} finite variances >= 0 (a diagonal), got {value!r}")
    if arr.shape == (n, n):
        if np.any(arr - np.diag(np.diag(arr))):
            raise ValueError(f"{name} must be diagonal (give its {n} diagonal entries), got {value!r}")
        arr = np.diag(arr)
    if arr.shape != (n,) or np.any(arr < 0):
        raise ValueError(f"{name} must be {n} finite variances >= 0 (a diagonal), got {value!r}")
    return tuple(float(v) for v in arr)


def _positive(name: str, value: Any, allow_zero: bool = False) -> float:
    number = _real(name, value)
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return number


def _input(name: str, value: Any) -> float:
    """A voltage or angle given to ``step``: a real number or a one-element numeric array."""
    if type(value) is float:
        return value
    if isinstance(value, np.ndarray) and value.size == 1 and value.dtype.kind in "iuf":
        return float(value.reshape(-1)[0])
    return _real(name, value)


@dataclass(frozen=True)
class KalmanTuning:
    """Tuning of the Kalman part, SI units (σ in Pa, d in 1/s).

    - ``Q``: process-noise variances per control interval, the diagonal of Q (4 entries:
      rad², (rad/s)², °C², Pa²; 5 for the augmented EKF, the last in (1/s)²);
    - ``R``: measurement-noise variance (rad²);
    - ``P0``: the initial covariance diagonal (same units as Q); its P0_T = 1e-4 °C² is for a
      start at the known cold equilibrium, as in the estimated env (a larger P0_T lets T̂ absorb
      the unmodelled transformation); give a larger one when T̂ starts off the truth;
    - ``n_substeps``: Euler sub-steps per interval, at most 1e5 (None: ⌈dt / 1 ms⌉, 10 at
      dt = 0.01 s, doubled while the rule below fails). The estimator refuses (``ValueError``)
      sub-steps whose prediction amplifies a mode of its model, linearised at the cold
      equilibrium, by more than ``EULER_GROWTH_MAX`` = 1.1 per interval
      (:meth:`KalmanEstimator.euler_growth`): forward Euler is unstable on the wire–arm mode
      (ω_n ≈ 61 rad/s, ζ ≈ 0.47) beyond a 15 ms sub-step; on the study one Euler sub-step per
      interval loses θ̂ by 20° at a growth of 1.33 (24 ms) and by 50–80° from 1.5 (28–30 ms,
      most innovations gated);
    - ``gate``: innovations beyond ``gate`` standard deviations √(P_θθ + R) are not used (0: off;
      the default 100 leaves room for the ≈ 28 σ innovations at the end of a 5 V pulse);
    - ``max_rejections``: that many gated steps in a row restart the filter from the measurement.
    """

    Q: Sequence[float] = (1e-10, 1e-3, 1e-10, 1e10)
    R: float = 1e-6
    P0: Sequence[float] = (1e-4, 1e-4, 1e-4, 1e14)
    n_substeps: int | None = None
    gate: float = 100.0
    max_rejections: int = 5

    N_STATES: ClassVar[int] = 4

    def __post_init__(self) -> None:
        n = self.N_STATES
        object.__setattr__(self, "Q", _diagonal("Q", self.Q, n))
        object.__setattr__(self, "P0", _diagonal("P0", self.P0, n))
        if self.P0[0] <= 0:
            raise ValueError(f"P0[0] (θ variance) must be > 0, got {self.P0[0]!r}")
        object.__setattr__(self, "R", _positive("R", self.R))
        object.__setattr__(self, "gate", _positive("gate", self.gate, allow_zero=True))
        for name in ("n_substeps", "max_rejections"):
            value = getattr(self, name)
            if value is None and name == "n_substeps":
                continue
            if not is_integer(value) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))


@dataclass(frozen=True)
class SlidingModeTuning(KalmanTuning):
    """:class:`KalmanTuning` plus the sliding-mode unknown input d̂ = −ρ sat(e, ε):
    ``rho`` (1/s, the bound on |d̂|) and ``epsilon`` (rad, the boundary layer). The slope ρ/ε is
    what matters for accuracy: on the study 25–40 (s·rad)⁻¹ meets the accuracy targets, 50 loses
    the d̂–ξ̇ correlation and 100 chatters (σ̂ lost); see ``docs/observers.md``.

    ρ decides stability. Held over an interval, d̂ claims ρ·dt of the whole transformation
    (ξ from 1 to 0) and moves σ̂ by up to |Ω| ρ dt (22 MPa at the defaults); the wire's fastest
    transformation, at 5 V, is ≈ 1.5 s⁻¹. The estimator refuses ρ·dt > ``SLIDING_STEP_MAX`` =
    0.2 (ρ ≤ 20 s⁻¹ at dt = 10 ms) with ``ValueError``: on the study the θ̂ error grows with ρ
    once ρ·dt passes ≈ 0.06 (gated innovations, flagged: 19° at 0.2) and reaches the arm's whole
    stroke (≈ 70°) near 0.6 (ρ = 1e9: θ̂ off by 3e8°). ε > 0 is free: a tiny ε (bang-bang
    d̂) costs accuracy, not stability."""

    rho: float = 2.0
    epsilon: float = 0.06

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "rho", _positive("rho", self.rho))
        object.__setattr__(self, "epsilon", _positive("epsilon", self.epsilon))


@dataclass(frozen=True)
class AugmentedTuning(KalmanTuning):
    """:class:`KalmanTuning` of the 5-state augmented EKF ``[θ, ω, T, σ, ξ̇]``."""

    Q: Sequence[float] = (1e-10, 1e-3, 1e-10, 1e8, 1e-4)
    P0: Sequence[float] = (1e-4, 1e-4, 1e-4, 1e14, 1e-2)

    N_STATES: ClassVar[int] = 5


def _cold_state(params: SMAArmParams, n: int) -> np.ndarray:
    """The cold equilibrium [θ, ω, T, σ (Pa)] of ``params``, padded with zeros to n states (SI)."""
    x = np.zeros(n)
    x[:4] = params.cold_state()[:4]
    return x


def substep_count(dt: float, step: float, requested: int | None, kind: str) -> int:
    """``requested`` sub-steps per control interval, else ⌈dt / step⌉; ValueError (naming
    n_substeps or dt) above MAX_SUBSTEPS. ``kind`` names the integrator in the message."""
    n = requested or max(1, math.ceil(dt / step - 1e-9))
    if n > MAX_SUBSTEPS:
        name = "n_substeps" if requested else f"dt={dt} s (⌈dt / {step} s⌉ sub-steps)"
        raise ValueError(f"{name}: at most {MAX_SUBSTEPS} {kind} sub-steps per control interval, got {n}")
    return n


class Estimator:
    """Common machinery of every estimator, built on its :class:`~observers.kernel.FilterKernel`.

    A subclass sets ``TUNING`` (a frozen dataclass of its tuning keywords) and implements
    :meth:`make_kernel`; it may override :meth:`default_covariance` (SI). Register it in
    ``observers.ESTIMATORS`` to use it in ``SMAArmEstimated-v0`` and its vector env.
    """

    TUNING: ClassVar[type] = KalmanTuning

    def __init__(
        self,
        params: SMAArmParams | Mapping[str, Any] | None = None,
        dt: float = 0.01,
        **tuning: Any,
    ) -> None:
        self.params = as_params(params)
        if not 0 < _real("dt", dt) < math.inf:
            raise ValueError(f"dt must be a finite control period in s > 0, got {dt!r}")
        self.dt = float(dt)
        names = {f.name for f in dataclasses.fields(self.TUNING)}
        unknown = sorted(set(tuning) - names)
        if unknown:
            raise ValueError(
                f"unknown {type(self).__name__} tuning keyword(s) {unknown}; expected {sorted(names)}"
            )
        self.tuning = self.TUNING(**tuning)
        self.kernel = self.make_kernel()
        self.n_states = self.kernel.n_states
        self.state = FilterState.zeros(self.kernel)
        self._compiled = compiled(self.kernel)
        # looked up once: `advance` and `estimate` are called every control step
        self._filter = (self.state.x, self.state.P, self.state.memory)
        self._constants = self.kernel.constants
        self.last_event = EVENT_NONE
        self.reset()

    def make_kernel(self) -> FilterKernel:
        """The compiled step, estimate and constants of this estimator (called once, in __init__)."""
        raise NotImplementedError(f"{type(self).__name__} must implement make_kernel")

    def default_initial_state(self) -> np.ndarray:
        """The cold equilibrium of the observer's own parameters ([θ, ω, T, σ(, 0 …)], SI)."""
        return _cold_state(self.params, self.n_states)

    def default_covariance(self) -> np.ndarray:
        """The covariance a reset starts with (n×n SI): diag of the tuning's ``P0``."""
        return np.diag(np.asarray(self.tuning.P0, dtype=np.float64))

    def joule_resistance_factor(self) -> float:
        """R/R_M that this filter's Joule term V²/(R_M · factor) applies at its present state: 1
        for a model without ξ (its Joule term uses R_M); the hybrid EKF's is R(ξ̂)/R_M."""
        return 1.0

    def reset(self, x0: Sequence[float] | None = None, P0: np.ndarray | None = None) -> np.ndarray:
        """Restart at ``x0`` (SI ``[θ, ω, T, σ]``; default the cold equilibrium of the observer's
        params) with covariance ``P0`` (n×n SI; default :meth:`default_covariance`), d̂ = 0.
        Returns the estimate."""
        x = self.default_initial_state()
        if x0 is not None:
            v = real_array(x0, "x0", "4 finite numbers [θ, ω, T, σ (Pa)]")
            if v.shape not in ((4,), (self.n_states,)) or not np.isfinite(v).all():
                raise ValueError(f"x0 must be 4 finite numbers [θ, ω, T, σ (Pa)], got {x0!r}")
            check_temperature("x0 T (°C, x0[2])", v[2])
            x[: v.shape[0]] = v
        if P0 is None:
            P = self.default_covariance()
        else:
            P = real_array(P0, "P0", "a finite symmetric positive definite matrix (SI)").copy()
            n = self.n_states
            if P.shape != (n, n) or not np.isfinite(P).all() or not np.allclose(P, P.T):
                raise ValueError(f"P0 must be a finite symmetric {n}×{n} matrix (SI), got {P0!r}")
            if not (np.diag(P) > 0).all():
                raise ValueError(f"P0 must be positive definite, got the diagonal {np.diag(P)!r}")
            root = np.sqrt(np.diag(P))
            if np.linalg.eigvalsh(P / root[:, None] / root[None, :]).min() <= 0:
                raise ValueError("P0 must be positive definite")
        scale = self.kernel.state_scale
        self.state.x[:] = x / scale
        self.state.P[:] = P / np.outer(scale, scale)
        self.state.memory[:] = 0.0
        self.last_event = EVENT_NONE
        return self.estimate

    def step(self, voltage: float, measured_angle: float) -> np.ndarray:
        """One control interval: ``voltage`` (V) applied over it, ``measured_angle`` (rad) at its
        end. Returns ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]``; see ``last_event`` for a gated or re-initialised
        innovation. The voltage is clipped to [0, V_max] of the observer's params, as the env's
        supply clips its action (the model heats with V², so −5 V would act as +5 V). Each input
        is a real number or a one-element numeric array: others raise ``TypeError``, a non-finite
        voltage or angle ``ValueError`` (the estimate is left as it was)."""
        V, y = _input("voltage", voltage), _input("measured_angle", measured_angle)
        x, P, memory = self._filter
        event, estimate = self._compiled.step_and_estimate(x, P, memory, y, V, self._constants)
        self._record(event, voltage, measured_angle)
        return estimate

    def advance(self, voltage: float, measured_angle: float) -> int:
        """:meth:`step` without building the estimate array: returns the event code
        (``EVENT_NONE``, ``EVENT_GATED`` or ``EVENT_REINIT`` of :mod:`observers.kernel`)."""
        V, y = _input("voltage", voltage), _input("measured_angle", measured_angle)
        x, P, memory = self._filter
        event = self.kernel.step(x, P, memory, y, V, self._constants)
        self._record(event, voltage, measured_angle)
        return event

    def _record(self, event: int, voltage: Any, measured_angle: Any) -> None:
        if event == EVENT_BAD_INPUT:
            raise ValueError(
                f"measured_angle and voltage must be finite, got measured_angle={measured_angle!r}, "
                f"voltage={voltage!r}"
            )
        self.last_event = event

    def run(self, voltages: np.ndarray, measurements: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`step` over whole sequences in one compiled loop, from the present state.

        ``voltages[k]`` is applied over interval k (clipped to [0, V_max] as in :meth:`step`) and
        ``measurements[k]`` taken at its end. Returns ``estimate`` (N, 5 SI), ``std`` (N, 4 SI)
        and ``event`` (N,) arrays.
        """
        Vs = np.ascontiguousarray(real_array(voltages, "voltages", "a 1-D array of volts"))
        ys = np.ascontiguousarray(real_array(measurements, "measurements", "a 1-D array of angles (rad)"))
        if Vs.shape != ys.shape or Vs.ndim != 1:
            raise ValueError(
                f"voltages and measurements must be 1-D of one length, got {Vs.shape}, {ys.shape}"
            )
        est, std = np.zeros((len(ys), N_ESTIMATE)), np.zeros((len(ys), N_STD))
        events = np.zeros(len(ys), dtype=np.int64)
        x, P, memory = self._filter
        done = self._compiled.run_filter(x, P, memory, ys, Vs, self._constants, est, std, events)
        if done < len(ys):
            raise ValueError(
                f"measurements[{done}]={ys[done]!r} and voltages[{done}]={Vs[done]!r} must be finite"
            )
        self.last_event = int(events[-1]) if len(events) else self.last_event
        return {"estimate": est, "std": std, "event": events}

    # ------------------------------------------------------------------------------------
    @property
    def P(self) -> np.ndarray:
        """Covariance of [θ̂, ω̂, T̂, σ̂] (4×4, SI: rad, rad/s, °C, Pa)."""
        s = self.kernel.state_scale[:4]
        return self.state.P[:4, :4] * np.outer(s, s)

    def estimate_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """New ``(estimate (5,), estimate_std (4,))`` arrays of the present state (SI)."""
        x, P, memory = self._filter
        return self._compiled.estimate_arrays(x, P, memory, self._constants)

    @property
    def estimate(self) -> np.ndarray:
        """The present ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` (a new array)."""
        return self.estimate_arrays()[0]

    @property
    def estimate_std(self) -> np.ndarray:
        """√diag P (4, SI; a new array)."""
        return self.estimate_arrays()[1]

    @property
    def gated(self) -> bool:
        """The last innovation was outside the gate and not used."""
        return self.last_event == EVENT_GATED

    @property
    def reinitialised(self) -> bool:
        """The last step restarted the filter from the measurement."""
        return self.last_event == EVENT_REINIT

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt}, {self.tuning})"


class KalmanEstimator(Estimator):
    """The EKF family (:mod:`observers.core`): Euler sub-steps checked for stability, the
    sliding-mode bound checked, σ carried in MPa."""

    TUNING: ClassVar[type[KalmanTuning]] = KalmanTuning
    UNKNOWN_INPUT: ClassVar[int] = core.INPUT_NONE  # where d̂ comes from (observers.core.INPUT_*)

    def make_kernel(self) -> FilterKernel:
        t = self.tuning
        n = t.N_STATES
        model = self.params.plant_vector()
        self.n_substeps = self._stable_substeps(t.n_substeps, n, model)
        rho = getattr(t, "rho", 0.0)
        self._check_sliding_mode(rho)
        scale = core.state_scale(n)
        constants = core.make_constants(
            n,
            self.UNKNOWN_INPUT,
            self.dt,
            self.n_substeps,
            t.R,
            rho,
            getattr(t, "epsilon", 1.0),
            t.gate,
            t.max_rejections,
            np.asarray(t.Q) / scale**2,
            np.asarray(t.P0) / scale**2,
            _cold_state(self.params, n) / scale,
            model,
            self.params.V_max,
        )
        return FilterKernel(core.filter_step, core.write_estimate, constants, n, core.N_MEMORY, scale)

    def euler_growth(self, n_substeps: int) -> float:
        """How much one control interval of the Euler prediction, ``n_substeps`` sub-steps of
        h = dt / n_substeps, amplifies the fastest-growing mode of the model linearised at its
        cold equilibrium: max |eig(I + h A)| ** n_substeps (≤ 1: stable)."""
        return self._euler_growth(n_substeps, self.tuning.N_STATES, self.params.plant_vector())

    def _euler_growth(self, n_substeps: int, n: int, model: np.ndarray) -> float:
        F = np.zeros((n, n))
        core.euler_matrix(_cold_state(self.params, n) / core.state_scale(n), self.dt / n_substeps, model, F)
        log_growth = n_substeps * math.log(max(float(np.abs(np.linalg.eigvals(F)).max()), 1e-300))
        return math.exp(log_growth) if log_growth < 700.0 else math.inf

    def _stable_substeps(self, requested: int | None, n_states: int, model: np.ndarray) -> int:
        """``requested`` if its Euler growth is at most EULER_GROWTH_MAX, else ValueError; None:
        the first of ⌈dt / EULER_STEP_MAX⌉ and its doublings (up to 64×) that is."""

        def growth_of(k: int) -> float:
            return self._euler_growth(k, n_states, model)

        default = max(1, math.ceil(self.dt / EULER_STEP_MAX - 1e-9))
        n = substep_count(self.dt, EULER_STEP_MAX, requested, "Euler")
        while requested is None and growth_of(n) > EULER_GROWTH_MAX and n < 64 * default:
            n *= 2
        growth = growth_of(n)
        if growth <= EULER_GROWTH_MAX:
            return n
        enough = n
        while growth_of(enough) > EULER_GROWTH_MAX and enough < 2**20:
            enough *= 2
        raise ValueError(
            f"n_substeps={n} at dt={self.dt} s: the Euler prediction (sub-steps of {self.dt / n:.3g} s) "
            f"amplifies a mode of the observer's model by {growth:.4g} per control interval "
            f"(max |eig(I + h A)|^n_substeps at the cold equilibrium); above {EULER_GROWTH_MAX} the "
            f"estimate diverges: use more sub-steps (n_substeps={enough} gives "
            f"{growth_of(enough):.4g}), a shorter dt or more damping (params b, c_s)"
        )

    def _check_sliding_mode(self, rho: float) -> None:
        """Refuse a sliding-mode bound that lets d̂ claim more than SLIDING_STEP_MAX of the whole
        transformation in one control interval (``rho · dt``)."""
        if rho * self.dt > SLIDING_STEP_MAX:
            kick = abs(self.params.Omega) * rho * self.dt / 1e6
            raise ValueError(
                f"rho={rho} 1/s at dt={self.dt} s lets d̂ claim rho·dt = {rho * self.dt:.3g} of the whole "
                f"transformation in one control interval (σ̂ moved by up to |Omega|·rho·dt = {kick:.3g} MPa); "
                f"it must be at most {SLIDING_STEP_MAX} (rho <= {SLIDING_STEP_MAX / self.dt:.4g} 1/s at this "
                "dt): beyond it the sliding mode chatters and the estimate is lost"
            )


class EKFUI(KalmanEstimator):
    """The paper's EKF with sliding-mode unknown input (Quintanar-Guzmán et al., eqs. 5–13).

    Estimates ``[θ, ω, T, σ]`` from the angle alone with ξ̇ as the unknown input d through
    φ = [0, 0, 0, Ω Ts]ᵀ, d̂ = −ρ sat(e₁, ε) from the last innovation, held over the interval.
    Defaults (dt = 0.01 s): Q = diag(1e-10, 1e-3, 1e-10, 1e10), R = 1e-6, P0 = diag(1e-4, 1e-4,
    1e-4, 1e14), ρ = 2 s⁻¹, ε = 0.06 rad, 10 Euler sub-steps, gate 100 σ.
    """

    TUNING = SlidingModeTuning
    UNKNOWN_INPUT = core.INPUT_SLIDING


class EKF(KalmanEstimator):
    """The same EKF with d̂ ≡ 0: the transformation is left to the process noise Q_σ."""

    TUNING = KalmanTuning


class AugmentedEKF(KalmanEstimator):
    """EKF on ``[θ, ω, T, σ, ξ̇]`` with ξ̇ a random walk (variance Q[4] per interval): the unknown
    input is estimated by the Kalman gain instead of a sliding-mode law. ``d̂`` = x̂[4]."""

    TUNING = AugmentedTuning
    UNKNOWN_INPUT = core.INPUT_STATE


ESTIMATORS: dict[str, type[Estimator]] = {"ekf_ui": EKFUI, "ekf": EKF, "aekf": AugmentedEKF}

# EKF-UI tuning for closed-loop use with a free T̂ (`scripts/tune_observer.py --transformation`).
# With the study's P0_T = 1 °C² (observers.study.STUDY_P0, for a start off the true T), a larger
# Q_σ and a gentler sliding-mode slope keep T̂ within ≈ 0.6 °C through a sustained transformation,
# where the default Q, ρ and ε let it lag ≈ 4.6 °C, at the price of a slower start from a wrong T
# (study T RMSE 0.77 vs 0.21 °C). With the default P0 (P0_T = 1e-4 °C²) T̂ stays on the thermal
# model under either tuning. Use as ``EKFUI(**EKFUI_CLOSED_LOOP)`` or
# ``gym.make("sma_gym:SMAArmEstimated-v0", **EKFUI_CLOSED_LOOP)``.
EKFUI_CLOSED_LOOP: Mapping[str, Any] = MappingProxyType(
    {"rho": 1.5, "epsilon": 0.08, "Q": (1e-10, 1e-3, 1e-10, 3e11)}
)


def make_estimator(
    name: str, params: SMAArmParams | Mapping[str, Any] | None = None, dt: float = 0.01, **tuning: Any
) -> Estimator:
    """Build an estimator by name (``"ekf_ui"``, ``"ekf"``, ``"aekf"``)."""
    if not isinstance(name, str) or name not in ESTIMATORS:
        raise ValueError(f"unknown observer {name!r}; expected one of {sorted(ESTIMATORS)}")
    return ESTIMATORS[name](params=params, dt=dt, **tuning)
