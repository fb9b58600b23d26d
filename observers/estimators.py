"""The estimators: thin Python wrappers over the compiled filter step of :mod:`observers.core`.

All share one interface (DESIGN.md): ``Estimator(params=SMAArmParams(), dt=0.01, **tuning)``,
``reset(x0=None, P0=None)``, ``step(voltage, measured_angle) -> [θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` and the
covariance ``P`` (4×4, SI). The tuning keywords are fields of a frozen dataclass
(:class:`KalmanTuning`, :class:`SlidingModeTuning`) whose defaults were tuned for ``dt = 0.01 s``
with ``scripts/tune_observer.py`` on the study of ``sma-gym reproduce``.

- :class:`EKFUI`: the paper's EKF with the sliding-mode unknown input d̂ = −ρ sat(e, ε);
- :class:`EKF`: the same filter with d̂ ≡ 0 (what the unknown-input estimate buys);
- :class:`AugmentedEKF`: beyond the paper, ξ̇ carried as a random-walk fifth state, so the
  Kalman gain (not a fixed sliding-mode gain) decides how much of the innovation is transformation.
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
from sma_gym.params import SMAArmParams, as_params

__all__ = [
    "EKF",
    "EKFUI",
    "EKFUI_CLOSED_LOOP",
    "ESTIMATORS",
    "AugmentedEKF",
    "Estimator",
    "KalmanTuning",
    "SlidingModeTuning",
    "make_estimator",
]

EULER_STEP_MAX = 1e-3  # s: the longest Euler sub-step used by default (stability bound ≈ 15 ms)


def _diagonal(name: str, value: Any, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (n, n):
        if np.any(arr - np.diag(np.diag(arr))):
            raise ValueError(f"{name} must be diagonal (give its {n} diagonal entries), got {value!r}")
        arr = np.diag(arr)
    if arr.shape != (n,) or not np.isfinite(arr).all() or np.any(arr < 0):
        raise ValueError(f"{name} must be {n} finite variances >= 0 (a diagonal), got {value!r}")
    return tuple(float(v) for v in arr)


def _positive(name: str, value: Any, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class KalmanTuning:
    """Tuning of the Kalman part, SI units (σ in Pa, d in 1/s).

    - ``Q``: process-noise variances per control interval, the diagonal of Q (4 entries:
      rad², (rad/s)², °C², Pa²; 5 for the augmented EKF, the last in (1/s)²);
    - ``R``: measurement-noise variance (rad²);
    - ``P0``: the initial covariance diagonal (same units as Q);
    - ``n_substeps``: Euler sub-steps per interval (None: ⌈dt / 1 ms⌉, 10 at dt = 0.01 s);
    - ``gate``: innovations beyond ``gate`` standard deviations √(P_θθ + R) are not used (0: off;
      the default 100 leaves room for the ≈ 28 σ innovations at the end of a 5 V pulse);
    - ``max_rejections``: that many gated steps in a row restart the filter from the measurement.
    """

    Q: Sequence[float] = (1e-10, 1e-3, 1e-10, 1e10)
    R: float = 1e-6
    P0: Sequence[float] = (1e-4, 1e-4, 1.0, 1e14)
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
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))


@dataclass(frozen=True)
class SlidingModeTuning(KalmanTuning):
    """:class:`KalmanTuning` plus the sliding-mode unknown input d̂ = −ρ sat(e, ε):
    ``rho`` (1/s, the bound on |d̂|) and ``epsilon`` (rad, the boundary layer). The slope ρ/ε is
    what matters: on the study 25–40 (s·rad)⁻¹ meets the issue's figures, 50 loses the d̂–ξ̇
    correlation and 100 chatters (σ̂ lost); see ``docs/observers.md``."""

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
    P0: Sequence[float] = (1e-4, 1e-4, 1.0, 1e14, 1e-2)

    N_STATES: ClassVar[int] = 5


class Estimator:
    """Common machinery; subclasses set ``TUNING`` (the dataclass) and ``NAME``."""

    TUNING: ClassVar[type[KalmanTuning]] = KalmanTuning
    NAME: ClassVar[str] = ""
    USES_UNKNOWN_INPUT: ClassVar[bool] = False

    def __init__(
        self,
        params: SMAArmParams | Mapping[str, Any] | None = None,
        dt: float = 0.01,
        **tuning: Any,
    ) -> None:
        self.params = as_params(params)
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt < math.inf:
            raise ValueError(f"dt must be a finite control period in s > 0, got {dt!r}")
        self.dt = float(dt)
        names = {f.name for f in dataclasses.fields(self.TUNING)}
        unknown = sorted(set(tuning) - names)
        if unknown:
            raise ValueError(
                f"unknown {type(self).__name__} tuning keyword(s) {unknown}; expected {sorted(names)}"
            )
        self.tuning = self.TUNING(**tuning)
        t = self.tuning
        self.n_states = t.N_STATES
        self.n_substeps = t.n_substeps or max(1, math.ceil(self.dt / EULER_STEP_MAX - 1e-9))
        self._p = self.params.core_vector()
        self._scale = np.ones(self.n_states)
        self._scale[3] = core.SIGMA_SCALE
        x0 = self.default_initial_state()
        self._cfg = core.make_config(
            self.n_states,
            self.dt,
            self.n_substeps,
            t.R,
            getattr(t, "rho", 0.0),
            getattr(t, "epsilon", 1.0),
            t.gate,
            t.max_rejections,
            np.asarray(t.Q) / self._scale**2,
            np.asarray(t.P0) / self._scale**2,
            x0 / self._scale,
        )
        self._x = np.zeros(self.n_states)
        self._P = np.zeros((self.n_states, self.n_states))
        self._mem = np.zeros(core.N_MEM)
        self.last_event = core.EVENT_NONE
        self.reset()

    # ------------------------------------------------------------------------------------
    def default_initial_state(self) -> np.ndarray:
        """The cold equilibrium of the observer's own parameters ([θ, ω, T, σ(, 0)], SI)."""
        x = self.params.cold_state()[:4]
        return np.append(x, 0.0) if self.n_states == 5 else x

    def reset(self, x0: Sequence[float] | None = None, P0: np.ndarray | None = None) -> np.ndarray:
        """Restart at ``x0`` (SI ``[θ, ω, T, σ]``; default the cold equilibrium of the observer's
        params) with covariance ``P0`` (n×n SI; default the tuning's diagonal ``P0``), d̂ = 0.
        Returns the estimate."""
        x = self.default_initial_state()
        if x0 is not None:
            v = np.asarray(x0, dtype=np.float64)
            if v.shape not in ((4,), (self.n_states,)) or not np.isfinite(v).all():
                raise ValueError(f"x0 must be 4 finite numbers [θ, ω, T, σ (Pa)], got {x0!r}")
            x[: v.shape[0]] = v
        if P0 is None:
            P = np.diag(np.asarray(self.tuning.P0))
        else:
            P = np.array(P0, dtype=np.float64)
            n = self.n_states
            if P.shape != (n, n) or not np.isfinite(P).all() or not np.allclose(P, P.T):
                raise ValueError(f"P0 must be a finite symmetric {n}×{n} matrix (SI), got {P0!r}")
            if not (np.diag(P) > 0).all():
                raise ValueError(f"P0 must be positive definite, got the diagonal {np.diag(P)!r}")
            if np.linalg.eigvalsh(P / np.sqrt(np.outer(np.diag(P), np.diag(P)))).min() <= 0:
                raise ValueError("P0 must be positive definite")
        self._x[:] = x / self._scale
        self._P[:] = P / np.outer(self._scale, self._scale)
        self._mem[:] = 0.0
        self.last_event = core.EVENT_NONE
        return self.estimate

    def step(self, voltage: float, measured_angle: float) -> np.ndarray:
        """One control interval: ``voltage`` (V) applied over it, ``measured_angle`` (rad) at its
        end. Returns ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]``; see ``last_event`` for a gated or re-initialised
        innovation. A non-finite voltage or angle raises ``ValueError``."""
        self.advance(voltage, measured_angle)
        return self.estimate

    def advance(self, voltage: float, measured_angle: float) -> int:
        """:meth:`step` without building the estimate array: returns the event code
        (``core.EVENT_NONE``, ``EVENT_GATED`` or ``EVENT_REINIT``)."""
        event = core.filter_step(
            self._x, self._P, self._mem, float(measured_angle), float(voltage), self._cfg, self._p
        )
        if event == core.EVENT_BAD_INPUT:
            raise ValueError(
                f"measured_angle and voltage must be finite, got measured_angle={measured_angle!r}, "
                f"voltage={voltage!r}"
            )
        self.last_event = event
        return event

    def run(self, voltages: np.ndarray, measurements: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`step` over whole sequences in one compiled loop, from the present state.

        ``voltages[k]`` is applied over interval k and ``measurements[k]`` taken at its end.
        Returns ``estimate`` (N, 5 SI), ``std`` (N, 4 SI) and ``event`` (N,) arrays.
        """
        Vs = np.ascontiguousarray(voltages, dtype=np.float64)
        ys = np.ascontiguousarray(measurements, dtype=np.float64)
        if Vs.shape != ys.shape or Vs.ndim != 1:
            raise ValueError(
                f"voltages and measurements must be 1-D of one length, got {Vs.shape}, {ys.shape}"
            )
        est, std = np.zeros((len(ys), 5)), np.zeros((len(ys), 4))
        events = np.zeros(len(ys), dtype=np.int64)
        done = core.run_filter(self._x, self._P, self._mem, ys, Vs, self._cfg, self._p, est, std, events)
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
        s = self._scale[:4]
        return self._P[:4, :4] * np.outer(s, s)

    @property
    def P_full(self) -> np.ndarray:
        """The whole n×n covariance (SI; n = 5 for the augmented EKF)."""
        return self._P * np.outer(self._scale, self._scale)

    @property
    def estimate(self) -> np.ndarray:
        """The present ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` (a new array)."""
        return core.estimate_arrays(self._x, self._P, self._mem)[0]

    @property
    def estimate_std(self) -> np.ndarray:
        """√diag P (4, SI; a new array)."""
        return core.estimate_arrays(self._x, self._P, self._mem)[1]

    @property
    def gated(self) -> bool:
        """The last innovation was outside the gate and not used."""
        return self.last_event == core.EVENT_GATED

    @property
    def reinitialised(self) -> bool:
        """The last step restarted the filter from the measurement."""
        return self.last_event == core.EVENT_REINIT

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dt={self.dt}, {self.tuning})"


class EKFUI(Estimator):
    """The paper's EKF with sliding-mode unknown input (Quintanar-Guzmán et al., eqs. 5–13).

    Estimates ``[θ, ω, T, σ]`` from the angle alone with ξ̇ as the unknown input d through
    φ = [0, 0, 0, Ω Ts]ᵀ, d̂ = −ρ sat(e₁, ε) from the last innovation, held over the interval.
    Defaults (dt = 0.01 s): Q = diag(1e-10, 1e-3, 1e-10, 1e10), R = 1e-6, P0 = diag(1e-4, 1e-4,
    1, 1e14), ρ = 2 s⁻¹, ε = 0.06 rad, 10 Euler sub-steps, gate 100 σ.
    """

    TUNING = SlidingModeTuning
    NAME = "EKF-UI"
    USES_UNKNOWN_INPUT = True


class EKF(Estimator):
    """The same EKF with d̂ ≡ 0: the transformation is left to the process noise Q_σ."""

    TUNING = KalmanTuning
    NAME = "EKF"


class AugmentedEKF(Estimator):
    """EKF on ``[θ, ω, T, σ, ξ̇]`` with ξ̇ a random walk (variance Q[4] per interval): the unknown
    input is estimated by the Kalman gain instead of a sliding-mode law. ``d̂`` = x̂[4]."""

    TUNING = AugmentedTuning
    NAME = "AEKF"


ESTIMATORS: dict[str, type[Estimator]] = {"ekf_ui": EKFUI, "ekf": EKF, "aekf": AugmentedEKF}

# EKF-UI tuning for closed-loop use (`scripts/tune_observer.py --transformation`): a larger Q_σ and
# a gentler sliding-mode slope keep T̂ within ≈ 0.6 °C through a sustained transformation, where
# the defaults (tuned on the paper's study) let it lag ≈ 4.6 °C, at the price of a slower start
# from a wrong T (study T RMSE 0.77 vs 0.21 °C). Use as ``EKFUI(**EKFUI_CLOSED_LOOP)`` or
# ``gym.make("sma_gym:SMAArmEstimated-v0", **EKFUI_CLOSED_LOOP)``.
EKFUI_CLOSED_LOOP: Mapping[str, Any] = MappingProxyType(
    {"rho": 1.5, "epsilon": 0.08, "Q": (1e-10, 1e-3, 1e-10, 3e11)}
)


def make_estimator(
    name: str, params: SMAArmParams | Mapping[str, Any] | None = None, dt: float = 0.01, **tuning: Any
) -> Estimator:
    """Build an estimator by name (``"ekf_ui"``, ``"ekf"``, ``"aekf"``)."""
    if name not in ESTIMATORS:
        raise ValueError(f"unknown observer {name!r}; expected one of {sorted(ESTIMATORS)}")
    return ESTIMATORS[name](params=params, dt=dt, **tuning)
