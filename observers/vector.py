"""Batched observers and the native vector version of `SMAArmEstimated-v0`.

:class:`BatchedObserver` runs N copies of one estimator (EKF-UI, EKF or augmented EKF) in one
numba call, ``prange`` over the filters, each step being :func:`observers.core.step_and_observe`
— the scalar wrapper's own compiled step (filter step, then its observation), so a batched
filter equals N scalar ones bit for bit.

:class:`SMAArmEstimatedVectorEnv` is ``gym.make_vec("sma_gym:SMAArmEstimated-v0", num_envs=N,
vectorization_mode="vector_entry_point")``: the native plant vector env
(:class:`sma_gym.vector_env.SMAArmVectorEnv`) with a batched observer in place of N
:class:`~observers.wrapper.EstimatedStateWrapper`; one parallel loop steps each arm
(:func:`sma_gym.physics.step_env`) and then its filter on the new measurement. It equals a
``SyncVectorEnv`` of ``SMAArmEstimated-v0`` step by step, across autoresets.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from gymnasium.vector.utils import batch_space

from observers import core
from observers.estimators import Estimator
from observers.wrapper import (
    _HIGH,
    _LOW,
    _TO_OBS,
    OBS_HIGH,
    OBS_LOW,
    OBSERVER_KEYWORDS,
    EstimatedStateWrapper,
)
from sma_gym import physics
from sma_gym.env import SMAArmEnv, real_array
from sma_gym.vector_env import INFO_KEYS, PARALLEL_MIN_ENVS, SMAArmVectorEnv

__all__ = [
    "ESTIMATED_INFO_KEYS",
    "BatchedObserver",
    "SMAArmEstimatedVectorEnv",
    "filter_step_batch",
    "plant_and_filter_batch",
]

ESTIMATED_INFO_KEYS = (
    *INFO_KEYS,
    "estimate",
    "estimate_std",
    "measured_angle",
    "observer_gated",
    "observer_reset",
)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _step_one(i, x, P, mem, y, V, ref, active, cfg, p, low, high, obs, est, std, events):
    if active[i]:
        ev, o, e, s = core.step_and_observe(x[i], P[i], mem[i], y[i], V[i], ref[i], cfg, p, low, high)
        events[i] = ev
        obs[i] = o
        est[i] = e
        std[i] = s


@numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)
def filter_step_batch(x, P, mem, y, V, ref, active, cfg, p, low, high, obs, est, std, events):
    """:func:`observers.core.step_and_observe` (the wrapper's compiled step: filter step, then
    the estimated-state observation) for every filter with ``active[i]``, over the cores.

    Shapes: x (N, n), P (N, n, n), mem (N, N_MEM) in the filter's internal units; y (N,) rad,
    V (N,) volts, ref (N,) rad, active (N,) bool; cfg, p, low, high shared by all filters;
    float32 observations into obs (N, 6), SI estimates into est (N, 5) and std (N, 4), event
    codes into events (N,) int64.
    """
    for i in numba.prange(x.shape[0]):
        _step_one(i, x, P, mem, y, V, ref, active, cfg, p, low, high, obs, est, std, events)


@numba.njit(cache=True, fastmath=False, nogil=True)
def filter_step_batch_serial(x, P, mem, y, V, ref, active, cfg, p, low, high, obs, est, std, events):
    """:func:`filter_step_batch` on one core (small batches)."""
    for i in range(x.shape[0]):
        _step_one(i, x, P, mem, y, V, ref, active, cfg, p, low, high, obs, est, std, events)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _plant_and_filter_one(i, plant, fx, fP, fmem, cfg, p, low, high, eobs, est, std, events):
    physics.step_env(i, *plant)
    active, V, flags, obs = plant[3], plant[2], plant[15], plant[16]
    if active[i] and flags[i, 0]:
        ev, o, e, s = core.step_and_observe(
            fx[i], fP[i], fmem[i], np.float64(obs[i, 0]), V[i], np.float64(obs[i, 1]), cfg, p, low, high
        )
        events[i] = ev
        eobs[i] = o
        est[i] = e
        std[i] = s


@numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)
def plant_and_filter_batch(plant, fx, fP, fmem, cfg, p, low, high, eobs, est, std, events):
    """One step of every arm and then of its filter, in one parallel loop: per arm
    :func:`sma_gym.physics.step_env` (``plant``: the arguments of ``physics.step_batch`` as a
    tuple) and :func:`observers.core.step_and_observe` on its new measurement (arrays as in
    :func:`filter_step_batch`)."""
    for i in numba.prange(plant[0].shape[0]):
        _plant_and_filter_one(i, plant, fx, fP, fmem, cfg, p, low, high, eobs, est, std, events)


@numba.njit(cache=True, fastmath=False, nogil=True)
def plant_and_filter_batch_serial(plant, fx, fP, fmem, cfg, p, low, high, eobs, est, std, events):
    """:func:`plant_and_filter_batch` on one core (small batches)."""
    for i in range(plant[0].shape[0]):
        _plant_and_filter_one(i, plant, fx, fP, fmem, cfg, p, low, high, eobs, est, std, events)


class BatchedObserver:
    """N filters of one estimator's model and tuning, stepped together.

    Built from a scalar :class:`~observers.estimators.Estimator` (its compiled configuration
    and its initial guess are shared by all filters): ``BatchedObserver(EKFUI(params), 4096)``.
    Besides the estimates it keeps each filter's observation of `SMAArmEstimated-v0`
    (:attr:`observation`), built as :class:`~observers.wrapper.EstimatedStateWrapper` does.
    """

    def __init__(self, estimator: Estimator, num_filters: int) -> None:
        if not isinstance(estimator, Estimator):
            raise TypeError(f"estimator must be an observers Estimator, got {estimator!r}")
        if isinstance(num_filters, bool) or not isinstance(num_filters, (int, np.integer)) or num_filters < 1:
            raise ValueError(f"num_filters must be an integer >= 1, got {num_filters!r}")
        n, m = int(num_filters), estimator.n_states
        self.estimator, self.num_filters = estimator, n
        self._cfg, self._p = estimator._cfg, estimator._p
        self._x = np.zeros((n, m))
        self._P = np.zeros((n, m, m))
        self._mem = np.zeros((n, core.N_MEM))
        self._obs = np.zeros((n, 6), dtype=np.float32)
        self._est = np.zeros((n, 5))
        self._std = np.zeros((n, 4))
        self.events = np.zeros(n, dtype=np.int64)
        self._kernel = filter_step_batch if n >= PARALLEL_MIN_ENVS else filter_step_batch_serial
        self.default_start = self.initial_state(None)
        self.reset(np.arange(n))

    def initial_state(self, x0: Sequence[float] | None) -> tuple[np.ndarray, ...]:
        """The filter start (internal units) of the scalar estimator's ``reset(x0=x0)``:
        ``(x, P, estimate, estimate_std)``; raises its ValueError for a bad ``x0``."""
        e = self.estimator
        e.reset(x0=x0)
        est, std = core.estimate_arrays(e._x, e._P, e._mem)
        return e._x.copy(), e._P.copy(), est, std

    def reset(
        self,
        rows: np.ndarray | Sequence[int],
        references: np.ndarray | Sequence[float] | None = None,
        start: tuple[np.ndarray, ...] | None = None,
    ) -> None:
        """Restart the filters ``rows`` at ``start`` (from :meth:`initial_state`; default the
        estimator's own initial guess) with d̂ = 0; ``references`` (rad, one per row) complete
        their observations, as the wrapper's reset builds them (default 0)."""
        x, P, est, std = self.default_start if start is None else start
        self._x[rows], self._P[rows], self._mem[rows] = x, P, 0.0
        self._est[rows], self._std[rows], self.events[rows] = est, std, core.EVENT_NONE
        n_rows = len(np.arange(self.num_filters)[rows])
        ref = (
            np.zeros((n_rows, 1)) if references is None else np.asarray(references, np.float64).reshape(-1, 1)
        )
        full = np.concatenate([np.broadcast_to(est * _TO_OBS, (len(ref), 5)), ref], axis=1)
        self._obs[rows] = np.clip(full.astype(np.float32), OBS_LOW, OBS_HIGH)

    def advance(
        self,
        voltages: np.ndarray,
        measurements: np.ndarray,
        references: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> np.ndarray:
        """One control interval of every filter of ``active`` (default all): ``voltages`` (N,) V
        applied over it, ``measurements`` (N,) rad at its end, ``references`` (N,) rad for the
        observations (default 0). Returns the event codes (N,). Voltages are clipped to [0, V_max]
        as in :meth:`Estimator.step`; a non-finite voltage or measurement of an active filter
        raises ``ValueError`` before any filter moves, an input that is not numbers ``TypeError``."""
        n = self.num_filters
        V = np.ascontiguousarray(real_array(voltages, "voltages", f"({n},) volts"))
        y = np.ascontiguousarray(real_array(measurements, "measurements", f"({n},) angles (rad)"))
        ref = np.zeros(n) if references is None else real_array(references, "references", f"({n},) rad")
        ref = np.ascontiguousarray(ref)
        if V.shape != (n,) or y.shape != (n,) or ref.shape != (n,):
            raise ValueError(
                f"voltages, measurements and references must have shape ({n},), got {V.shape}, {y.shape}, "
                f"{ref.shape}"
            )
        if active is None:
            active = np.ones(n, dtype=np.bool_)
        elif not (isinstance(active, np.ndarray) and active.dtype == np.bool_ and active.shape == (n,)):
            raise ValueError(f"active must be a bool numpy array of shape ({n},), got {active!r}")
        bad = np.flatnonzero(active & ~(np.isfinite(V) & np.isfinite(y)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"measured_angle and voltage of filter {i} must be finite, got measured_angle={y[i]!r}, "
                f"voltage={V[i]!r}"
            )
        self._kernel(
            self._x, self._P, self._mem, y, V, ref, active, self._cfg, self._p, _LOW, _HIGH,
            self._obs, self._est, self._std, self.events,
        )  # fmt: skip
        return self.events

    @property
    def estimate(self) -> np.ndarray:
        """``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` of every filter, (N, 5) SI (a copy)."""
        return self._est.copy()

    @property
    def estimate_std(self) -> np.ndarray:
        """√diag P of every filter, (N, 4) SI (a copy)."""
        return self._std.copy()

    @property
    def observation(self) -> np.ndarray:
        """The `SMAArmEstimated-v0` observations, (N, 6) float32 (a copy)."""
        return self._obs.copy()


class SMAArmEstimatedVectorEnv(SMAArmVectorEnv):
    """N arms seen through N observers: the vector version of `SMAArmEstimated-v0`.

    Takes the keywords of :class:`~sma_gym.vector_env.SMAArmVectorEnv` and those of
    :class:`~observers.wrapper.EstimatedStateWrapper` (``observer``, ``observer_params`` and the
    tuning). Observation (N, 6) float32 ``[θ̂, ω̂, T̂, σ̂ (MPa), d̂, θ_ref]``; info adds
    ``"estimate"`` (N, 5), ``"estimate_std"`` (N, 4), ``"measured_angle"``, ``"observer_gated"``
    and ``"observer_reset"`` (N,), with their ``_key`` masks. Reset option
    ``{"observer_state": [θ, ω, T, σ (Pa)]}`` starts every reset filter there.
    """

    def __init__(self, num_envs: int, *args: Any, **kwargs: Any) -> None:
        observer_kw = {key: kwargs.pop(key) for key in OBSERVER_KEYWORDS if key in kwargs}
        super().__init__(num_envs, *args, **kwargs)
        # The scalar wrapper validates the observer keywords and builds the estimator.
        env_kw = {k: v for k, v in kwargs.items() if k not in ("autoreset_mode", "max_episode_steps")}
        template = EstimatedStateWrapper(SMAArmEnv(**env_kw), **observer_kw)
        self.observer_name = template.observer_name
        self.observer = BatchedObserver(template.observer, self.num_envs)
        big = self.num_envs >= PARALLEL_MIN_ENVS
        self._fused = plant_and_filter_batch if big else plant_and_filter_batch_serial
        self.single_observation_space = template.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._start: tuple[np.ndarray, ...] | None = None

    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        """As :meth:`SMAArmVectorEnv.reset`, plus ``options["observer_state"]``."""
        options = dict(options) if options else {}
        x0 = options.pop("observer_state", None)
        self._start = None if x0 is None else self.observer.initial_state(x0)
        try:
            return super().reset(seed=seed, options=options)
        finally:
            self._start = None

    def _after_resets(self, rows: np.ndarray) -> None:
        self.observer.reset(rows, self._plant_observations(rows)[:, 1], self._start)

    def _advance_arms(self, active: np.ndarray) -> None:
        o = self.observer
        self._fused(
            self._plant_args(active), o._x, o._P, o._mem, o._cfg, o._p, _LOW, _HIGH, o._obs, o._est, o._std,
            o.events,
        )  # fmt: skip
        if (o.events == core.EVENT_BAD_INPUT).any():  # cannot happen: obs and voltages are finite
            raise RuntimeError(f"observer input not finite at arms {np.flatnonzero(o.events < 0).tolist()}")

    def _observations(self) -> np.ndarray:
        return self.observer.observation

    def _infos(self) -> dict[str, Any]:
        info = super()._infos()
        events = self.observer.events
        info["estimate"] = self.observer.estimate
        info["estimate_std"] = self.observer.estimate_std
        info["measured_angle"] = self._plant_observations()[:, 0].astype(np.float64)
        info["observer_gated"] = events == core.EVENT_GATED
        info["observer_reset"] = events == core.EVENT_REINIT
        for key in ESTIMATED_INFO_KEYS[len(INFO_KEYS) :]:
            info[f"_{key}"] = np.ones(self.num_envs, dtype=np.bool_)
        return info
