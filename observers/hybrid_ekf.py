""":class:`HybridEKF`, the estimator of :mod:`observers.hybrid`: the full plant model, branch and
memories inside the filter, with the thermal factors κ (heating power) and λ (loss) estimated.

Registered as ``observers.ESTIMATORS["hybrid_ekf"]``: ``gym.make("sma_gym:SMAArmEstimated-v0",
observer="hybrid_ekf")``. Its estimate keeps the layout of every estimator
(``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]``, d̂ the predicted mean ξ̇ over the last interval); what only it
knows, ξ̂, the memories [ξ_M, ξ_A] and κ̂, λ̂ with their standard deviations, is
:meth:`HybridEKF.hybrid_state` or, for any filter state (one filter or a batch, e.g.
``env.get_wrapper_attr("observer").state`` or a ``BatchedObserver``'s ``state``),
:func:`hybrid_state`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from observers import hybrid
from observers.estimators import Estimator, KalmanTuning, _positive, substep_count
from observers.kernel import FilterKernel, FilterState
from sma_gym import model
from sma_gym.model import rebase_memories
from sma_gym.model_terms import resistance_factor

__all__ = ["HYBRID_FIELDS", "HybridEKF", "HybridTuning", "hybrid_state"]

SUBSTEP = 1e-3  # s: the plant's own RK4 step (sim_dt), the default prediction sub-step


@dataclass(frozen=True)
class HybridTuning(KalmanTuning):
    """Tuning of :class:`HybridEKF`, SI per 10 ms interval, states
    ``[θ (rad), ω (rad/s), T (°C), σ (Pa), ξ, κ, λ]``: ``Q`` (7 variances per interval; Q_T is an
    unmodelled heat flow, entering T, σ and ξ as the rates move them, Q_ξ an unmodelled
    transformation, entering σ as Ω δξ), ``R`` (rad²), ``P0`` (7; P0_T = 4 °C² covers a start
    3 °C off at 1.5 σ; κ and λ start at 1 ± 0.2), ``heating_noise`` (the relative standard
    deviation of the Joule heating rate, white per sub-step, entering like Q_T: 0.2 lets T̂ move
    by ≈ 0.37 °C/√s at 5 V, 0.015 °C/√s at 1 V), ``temperature_step`` (the divided-difference step
    of the T, σ and ξ columns of the system matrix, in standard deviations of each, the memories
    re-based at each point; 0: the analytic Jacobian on held memories, zero across a band edge),
    ``curvature_noise`` (the factor on the second-order divided-difference term, the variance of
    what those secants leave out, largest at a band edge: 10 keeps T̂'s deviation from collapsing
    where the wire sits just outside a band; 0: none), ``edge_floor`` (while T̂ stands at the start of a
    band and no transformation is seen, :func:`observers.hybrid.at_band_edge`, P_TT is kept at no
    less than this times its value on arriving there: the one-sided fact "T is not past the edge"
    removes no variance; 0: off), ``n_substeps`` (RK4 sub-steps per interval,
    default ⌈dt / 1 ms⌉, the plant's own step), ``gate`` and ``max_rejections`` as in
    :class:`~observers.KalmanTuning`.

    Both thermal factors are estimated: κ is read during the 5 V pulses (the heat flow is then
    mostly Joule heating), λ during the holds. Q_σ = 1e8 Pa² and Q_ξ = 1e-11 are small so that
    the Θ Ṫ drift of a wrong T̂ outside the bands stays visible (docs/observers.md, "The hybrid
    EKF")."""

    Q: Sequence[float] = (1e-10, 1e-4, 1e-4, 1e8, 1e-11, 1e-6, 1e-5)
    R: float = 1e-6
    P0: Sequence[float] = (1e-4, 1e-4, 4.0, 1e14, 1e-8, 0.04, 0.04)
    heating_noise: float = 0.2
    temperature_step: float = 1.4
    curvature_noise: float = 10.0
    edge_floor: float = 1.0

    N_STATES: ClassVar[int] = hybrid.N_STATES

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("heating_noise", "temperature_step", "curvature_noise", "edge_floor"):
            object.__setattr__(self, name, _positive(name, getattr(self, name), allow_zero=True))


HYBRID_FIELDS = ("martensite", "xi_M", "xi_A", "heat_gain", "loss_gain")


def hybrid_state(state: FilterState) -> dict[str, np.ndarray]:
    """What a hybrid filter knows beyond the common estimate, from its :class:`FilterState`
    (one filter or a leading batch axis): ``martensite`` ξ̂, the memories ``xi_M`` and ``xi_A``,
    the factors ``heat_gain`` κ̂ and ``loss_gain`` λ̂, and ``<name>_std`` (√diag P) of ξ̂, κ̂, λ̂."""
    x, P, memory = np.asarray(state.x), np.asarray(state.P), np.asarray(state.memory)
    if x.shape[-1] != hybrid.N_STATES or memory.shape[-1] != hybrid.N_MEMORY:
        raise ValueError(f"not a hybrid filter state: x {x.shape}, memory {memory.shape}")
    out = {
        "martensite": x[..., hybrid.MARTENSITE].copy(),
        "xi_M": memory[..., hybrid.MEMORY_XI_M].copy(),
        "xi_A": memory[..., hybrid.MEMORY_XI_A].copy(),
        "heat_gain": x[..., hybrid.HEAT_GAIN].copy(),
        "loss_gain": x[..., hybrid.LOSS_GAIN].copy(),
    }
    for name, i in (("martensite", hybrid.MARTENSITE), ("heat_gain", hybrid.HEAT_GAIN),
                    ("loss_gain", hybrid.LOSS_GAIN)):  # fmt: skip
        out[f"{name}_std"] = np.sqrt(np.maximum(P[..., i, i], 0.0))
    return out


class HybridEKF(Estimator):
    """EKF on the full hybrid model (docs/observers.md, "The hybrid EKF"): the plant's RK4 with
    the branch selected at the estimate and held per sub-step, the Liang–Rogers memories re-based
    as the plant re-bases them, the Jacobian of :func:`sma_gym.model.jacobian`, and the heating
    and loss factors κ, λ as random-walk states. Defaults: :class:`HybridTuning`."""

    TUNING: ClassVar[type] = HybridTuning

    def make_kernel(self) -> FilterKernel:
        t = self.tuning
        self.n_substeps = substep_count(self.dt, SUBSTEP, t.n_substeps, "RK4")
        scale = hybrid.state_scale()
        model = self.params.plant_vector()
        constants = hybrid.make_constants(
            self.dt,
            self.n_substeps,
            t.R,
            t.gate,
            t.max_rejections,
            np.asarray(t.Q) / scale**2,
            np.asarray(t.P0) / scale**2,
            self.default_initial_state() / scale,
            model,
            self.params.V_max,
            t.heating_noise,
            t.temperature_step,
            t.curvature_noise,
            t.edge_floor,
        )
        return FilterKernel(
            hybrid.hybrid_step, hybrid.hybrid_estimate, constants, hybrid.N_STATES, hybrid.N_MEMORY, scale
        )

    def default_initial_state(self) -> np.ndarray:
        """The cold equilibrium of the observer's params, ξ = 1, κ = λ = 1 (SI)."""
        x = np.zeros(hybrid.N_STATES)
        x[: hybrid.N_PLANT_STATES] = self.params.cold_state()
        x[hybrid.HEAT_GAIN] = x[hybrid.LOSS_GAIN] = 1.0
        return x

    def joule_resistance_factor(self) -> float:
        """R(ξ̂)/R_M at the present ξ̂ (clipped to [0, 1]), as the filter's Joule term applies it."""
        xi = float(self.state.x[hybrid.MARTENSITE] * self.kernel.state_scale[hybrid.MARTENSITE])
        return float(resistance_factor(min(max(xi, 0.0), 1.0), self.kernel.constants[2]))

    def martensite_at(self, temperature: float, stress: float) -> float:
        """ξ on the major heating curve (docs/model.md §2, ξ_M = 1) at T (°C) and σ (Pa): the
        fraction of a wire heated from cold to there (1 below the band, 0 above it)."""
        return float(model.heating_curve(temperature, stress, 1.0, self.params.plant))

    def reset(self, x0: Sequence[float] | None = None, P0: np.ndarray | None = None) -> np.ndarray:
        """As :meth:`Estimator.reset`; ``x0`` is ``[θ, ω, T, σ (Pa)]`` (ξ̂ on the major heating
        curve, :meth:`martensite_at`, κ = λ = 1) or all 7 states. The memories start re-based at the point."""
        given = None if x0 is None else np.asarray(x0, dtype=np.float64).reshape(-1)
        if given is not None and given.shape == (4,) and np.isfinite(given).all():
            full = self.default_initial_state()
            full[:4] = given
            full[hybrid.MARTENSITE] = self.martensite_at(given[2], given[3])
            x0 = full
        super().reset(x0=x0, P0=P0)
        x, memory = self.state.x, self.state.memory
        memory[hybrid.MEMORY_XI_M], memory[hybrid.MEMORY_XI_A] = rebase_memories(
            float(x[hybrid.TEMPERATURE]),
            float(x[hybrid.STRESS] * hybrid.SIGMA_SCALE),
            float(x[hybrid.MARTENSITE]),
            self.kernel.constants[hybrid.MODEL],
        )
        return self.estimate

    def hybrid_state(self) -> dict[str, Any]:
        """:func:`hybrid_state` of this filter (floats)."""
        return {k: float(v) for k, v in hybrid_state(self.state).items()}
