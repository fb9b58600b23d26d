"""Batched observers and the native vector version of `SMAArmEstimated-v0`.

:class:`BatchedObserver` runs N copies of one estimator (any of ``observers.ESTIMATORS``) in one
numba call, ``prange`` over the filters, each step being the estimator's
:class:`~observers.kernel.FilterKernel` through :func:`observers.kernel.step_observe_into` — the
scalar wrapper's own compiled step (filter step, then its observation), so a batched filter
equals N scalar ones bit for bit.

:class:`SMAArmEstimatedVectorEnv` is ``gym.make_vec("sma_gym:SMAArmEstimated-v0", num_envs=N,
vectorization_mode="vector_entry_point")``: the native plant vector env
(:class:`sma_gym.vector_env.SMAArmVectorEnv`) with a batched observer in place of N
:class:`~observers.wrapper.EstimatedStateWrapper`: the plant's parallel loop
(:func:`sma_gym.env_kernel.step_batch`) steps every arm, then a second one each arm's filter on
its new measurement (:func:`filter_after_plant_batch`; below ``SEPARATE_LOOPS_MIN_ARMS`` arms one
serial loop does both per arm, :func:`plant_and_filter_batch`). It equals a ``SyncVectorEnv`` of
``SMAArmEstimated-v0`` step by step, across autoresets.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numba
import numpy as np
from gymnasium.vector.utils import batch_space

from observers.estimators import Estimator
from observers.kernel import (
    EVENT_BAD_INPUT,
    EVENT_GATED,
    EVENT_NONE,
    EVENT_REINIT,
    N_ESTIMATE,
    N_OBSERVATION,
    N_STD,
    SCALAR_TEMPLATES,
    FilterState,
    specialise,
    step_observe_into,
    write_observation,
)
from observers.wrapper import EstimatedStateWrapper, observer_keywords
from sma_gym import env_kernel
from sma_gym._coerce import is_integer
from sma_gym.env import SMAArmEnv, real_array
from sma_gym.vector_env import INFO_KEYS, PARALLEL_MIN_ENVS, SMAArmVectorEnv

__all__ = [
    "BATCH_TEMPLATES",
    "ESTIMATED_INFO_KEYS",
    "BatchedObserver",
    "SMAArmEstimatedVectorEnv",
    "filter_step_batch",
    "plant_and_filter_batch",
]

# the arrays the fused kernel reads from the arguments of env_kernel.step_batch, by their positions there
PLANT_VOLTAGE, PLANT_ACTIVE = env_kernel.STEP_ARG.voltage, env_kernel.STEP_ARG.active
PLANT_FLAGS, PLANT_OBS = env_kernel.STEP_ARG.step_flags, env_kernel.STEP_ARG.observations
STEP_FLAG, PLANT_OBSERVATION = env_kernel.STEP_FLAG, env_kernel.PLANT_OBSERVATION  # their columns

# From this many arms the plant and the filters run in two parallel loops (one loop with both bodies
# runs ≈ 15 % slower per arm there); below, one serial loop does both per arm, which beats starting
# the thread pool twice a step (at N = 64: 292 k against 233 k env-steps/s; at N = 128 the two
# parallel loops win, 373 k against 331 k).
SEPARATE_LOOPS_MIN_ARMS = 2 * PARALLEL_MIN_ENVS

ESTIMATED_INFO_KEYS = (
    *INFO_KEYS,
    "estimate",
    "estimate_std",
    "measured_angle",
    "observer_gated",
    "observer_reset",
)


@numba.njit(cache=True, fastmath=False, nogil=True)
def _observe_rows(estimate, rows, references, observations):
    """The observations of the filters ``rows`` that all share ``estimate`` (a reset)."""
    for k in range(rows.shape[0]):
        write_observation(estimate, references[k], observations[rows[k]])


# Templates compiled per estimator kernel by observers.kernel.specialise (names bound there).
def _step_one(i, state, y, V, ref, active, constants, out, events):
    if active[i]:
        x, P, memory = state
        observation, estimate, estimate_std = out
        events[i] = step_observe_into(
            x[i],
            P[i],
            memory[i],
            y[i],
            V[i],
            ref[i],
            constants,
            (observation[i], estimate[i], estimate_std[i]),
        )


def filter_step_batch(state, y, V, ref, active, constants, out, events):
    """:func:`observers.kernel.step_observe_into` (the wrapper's compiled step: filter step, then
    the estimated-state observation) for every filter with ``active[i]``, over the cores.

    ``state`` = ``(x (N, n), P (N, n, n), memory (N, m))`` in the estimator's units; y (N,) rad,
    V (N,) volts, ref (N,) rad, active (N,) bool; ``constants`` shared by all filters;
    ``out`` = ``(observations (N, 6) float32, estimates (N, 5), estimate_stds (N, 4))`` SI;
    event codes into events (N,) int64.
    """
    for i in numba.prange(y.shape[0]):
        _step_one(i, state, y, V, ref, active, constants, out, events)


def filter_step_batch_serial(state, y, V, ref, active, constants, out, events):
    """:func:`filter_step_batch` on one core (small batches)."""
    for i in range(y.shape[0]):
        _step_one(i, state, y, V, ref, active, constants, out, events)


def _plant_and_filter_one(i, plant, state, constants, out, events):
    env_kernel.step_env(i, *plant)
    _filter_after_plant_one(i, plant, state, constants, out, events)


def _filter_after_plant_one(i, plant, state, constants, out, events):
    active, V, flags, obs = plant[PLANT_ACTIVE], plant[PLANT_VOLTAGE], plant[PLANT_FLAGS], plant[PLANT_OBS]
    if active[i] and flags[i, STEP_FLAG.finite]:
        x, P, memory = state
        observation, estimate, estimate_std = out
        y = np.float64(obs[i, PLANT_OBSERVATION.measured_angle])
        reference = np.float64(obs[i, PLANT_OBSERVATION.reference])
        events[i] = step_observe_into(
            x[i], P[i], memory[i], y, V[i], reference, constants,
            (observation[i], estimate[i], estimate_std[i]),
        )  # fmt: skip


def plant_and_filter_batch(plant, state, constants, out, events):
    """One step of every arm and then of its filter, in one loop on one core (small batches): per
    arm :func:`sma_gym.env_kernel.step_env` (``plant``: the arguments of ``env_kernel.step_batch``
    as a tuple) and :func:`observers.kernel.step_observe_into` on its new measurement (the other
    arguments as in :func:`filter_step_batch`)."""
    for i in range(plant[0].shape[0]):
        _plant_and_filter_one(i, plant, state, constants, out, events)


def filter_after_plant_batch(plant, state, constants, out, events):
    """The filter half of :func:`plant_and_filter_batch`, after ``env_kernel.step_batch(*plant)``:
    each filter of an arm the plant stepped, on that arm's new measurement, over the cores."""
    for i in numba.prange(plant[0].shape[0]):
        _filter_after_plant_one(i, plant, state, constants, out, events)


BATCH_TEMPLATES = {
    **SCALAR_TEMPLATES,
    "_step_one": (_step_one, {}),
    "filter_step_batch": (filter_step_batch, {"parallel": True}),
    "filter_step_batch_serial": (filter_step_batch_serial, {}),
    "_plant_and_filter_one": (_plant_and_filter_one, {}),
    "_filter_after_plant_one": (_filter_after_plant_one, {}),
    "filter_after_plant_batch": (filter_after_plant_batch, {"parallel": True}),
    "plant_and_filter_batch": (plant_and_filter_batch, {}),
}


class BatchedObserver:
    """N filters of one estimator's model and tuning, stepped together.

    Built from a scalar :class:`~observers.estimators.Estimator` through its
    :class:`~observers.kernel.FilterKernel` (its compiled step and constants, shared by all
    filters) and its initial guess: ``BatchedObserver(EKFUI(params), 4096)``. Besides the
    estimates it keeps each filter's observation of `SMAArmEstimated-v0` (:attr:`observation`),
    written by :func:`observers.kernel.write_observation` as in the wrapper.
    """

    def __init__(self, estimator: Estimator, num_filters: int) -> None:
        if not isinstance(estimator, Estimator):
            raise TypeError(f"estimator must be an observers Estimator, got {estimator!r}")
        if not is_integer(num_filters) or num_filters < 1:
            raise ValueError(f"num_filters must be an integer >= 1, got {num_filters!r}")
        n = int(num_filters)
        self.estimator, self.num_filters = estimator, n
        self.kernel = estimator.kernel
        self.state = FilterState.zeros(self.kernel, (n,))
        self._state_arrays = (self.state.x, self.state.P, self.state.memory)
        self._out = (
            np.zeros((n, N_OBSERVATION), dtype=np.float32),
            np.zeros((n, N_ESTIMATE)),
            np.zeros((n, N_STD)),
        )
        self.events = np.zeros(n, dtype=np.int64)
        functions = specialise(self.kernel, BATCH_TEMPLATES)
        big = n >= PARALLEL_MIN_ENVS
        self._batch = functions.filter_step_batch if big else functions.filter_step_batch_serial
        self._one_loop = functions.plant_and_filter_batch
        self._after_plant = functions.filter_after_plant_batch
        self._separate_loops = n >= SEPARATE_LOOPS_MIN_ARMS
        self.default_start = self.initial_state(None)
        self.reset(np.arange(n))

    def initial_state(self, x0: Sequence[float] | None) -> tuple[np.ndarray, ...]:
        """The filter start of the scalar estimator's ``reset(x0=x0)``: ``(x, P, memory,
        estimate, estimate_std)``; raises its ValueError for a bad ``x0``."""
        e = self.estimator
        e.reset(x0=x0)
        est, std = e.estimate_arrays()
        return e.state.x.copy(), e.state.P.copy(), e.state.memory.copy(), est, std

    def reset(
        self,
        rows: np.ndarray | Sequence[int],
        references: np.ndarray | Sequence[float] | None = None,
        start: tuple[np.ndarray, ...] | None = None,
    ) -> None:
        """Restart the filters ``rows`` at ``start`` (from :meth:`initial_state`; default the
        estimator's own initial guess); ``references`` (rad, one per row) complete their
        observations, as the wrapper's reset builds them (default 0)."""
        x, P, memory, est, std = self.default_start if start is None else start
        s = self.state
        s.x[rows], s.P[rows], s.memory[rows] = x, P, memory
        observations, estimates, stds = self._out
        estimates[rows], stds[rows], self.events[rows] = est, std, EVENT_NONE
        indices = np.arange(self.num_filters)[rows]
        refs = np.zeros(len(indices)) if references is None else np.asarray(references, np.float64)
        _observe_rows(est, indices, np.ascontiguousarray(refs.reshape(-1)), observations)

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
        self._batch(self._state_arrays, y, V, ref, active, self.kernel.constants, self._out, self.events)
        return self.events

    def advance_with_plant(self, plant: tuple, plant_kernel: Callable[..., None]) -> None:
        """One step of every arm (``plant``: the arguments of ``env_kernel.step_batch``) and then of
        its filter on the arm's new measurement, for the arms the plant stepped. From
        ``SEPARATE_LOOPS_MIN_ARMS`` filters on, ``plant_kernel(*plant)`` (``env_kernel.step_batch``)
        steps every arm first and a second parallel loop every filter (the same arithmetic per arm,
        so the same bits); below, one serial loop does both."""
        if self._separate_loops:
            plant_kernel(*plant)
            self._after_plant(plant, self._state_arrays, self.kernel.constants, self._out, self.events)
        else:
            self._one_loop(plant, self._state_arrays, self.kernel.constants, self._out, self.events)
        if (self.events == EVENT_BAD_INPUT).any():  # cannot happen: obs and voltages are finite
            bad = np.flatnonzero(self.events < 0).tolist()
            raise RuntimeError(f"observer input not finite at arms {bad}")

    @property
    def estimate(self) -> np.ndarray:
        """``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` of every filter, (N, 5) SI (a copy)."""
        return self._out[1].copy()

    @property
    def estimate_std(self) -> np.ndarray:
        """√diag P of every filter, (N, 4) SI (a copy)."""
        return self._out[2].copy()

    @property
    def observation(self) -> np.ndarray:
        """The `SMAArmEstimated-v0` observations, (N, 6) float32 (a copy)."""
        return self._out[0].copy()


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
        observer_kw = {key: kwargs.pop(key) for key in observer_keywords() if key in kwargs}
        if observer_kw.get("resistance_power"):
            raise ValueError(
                "resistance_power is not available in the native vector env (its filters step inside the "
                "plant's compiled loop, before the resistance is measured); use gymnasium's SyncVectorEnv"
            )
        super().__init__(num_envs, *args, **kwargs)
        # The scalar wrapper validates the observer keywords and builds the estimator.
        env_kw = {k: v for k, v in kwargs.items() if k not in ("autoreset_mode", "max_episode_steps")}
        template = EstimatedStateWrapper(SMAArmEnv(**env_kw), **observer_kw)
        self.observer_name = template.observer_name
        self.observer = BatchedObserver(template.observer, self.num_envs)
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
        self.observer.reset(rows, self._obs[rows, PLANT_OBSERVATION.reference], self._start)

    def _advance_arms(self, active: np.ndarray) -> None:
        self.observer.advance_with_plant(self._plant_args(active), self._kernel)

    def _observations(self) -> np.ndarray:
        return self.observer.observation

    def _infos(self) -> dict[str, Any]:
        info = super()._infos()
        observer = self.observer
        events = observer.events
        info["estimate"] = observer.estimate
        info["estimate_std"] = observer.estimate_std
        info["measured_angle"] = self._obs[:, PLANT_OBSERVATION.measured_angle].astype(np.float64)
        info["observer_gated"] = events == EVENT_GATED
        info["observer_reset"] = events == EVENT_REINIT
        keys = ESTIMATED_INFO_KEYS[len(INFO_KEYS) :]
        masks = np.ones((len(keys), self.num_envs), dtype=np.bool_)  # one all-True row per key
        for key, mask in zip(keys, masks, strict=True):
            info[f"_{key}"] = mask
        return info
