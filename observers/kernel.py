"""The estimator seam: what the estimated envs need of an estimator, and the one observation.

An estimator provides a :class:`FilterKernel`: two numba-compiled functions with these signatures,

- ``step(x, P, memory, y, V, constants) -> event``: one control interval in place, voltage V (V)
  applied over it, measured angle y (rad) at its end; returns an ``EVENT_*`` code
  (``EVENT_BAD_INPUT`` for a non-finite y or V, which must change nothing);
- ``estimate(x, P, memory, constants, estimate, estimate_std)``: the SI estimate
  ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` (5,) and the standard deviations of its first four entries (4,),

and the arrays they read: ``constants`` (a tuple of arrays, the same for every filter) and the
shapes of a filter's state (:class:`FilterState`: ``x`` (n,), ``P`` (n, n), ``memory``
(n_memory,), or the same with a leading batch axis). The wrapper, the batched observer and the
fused estimated vector env use nothing else: their compiled loops are templates
(:func:`step_observe_into`, :func:`step_and_observe`, ...) that :func:`specialise` compiles for
each kernel. The estimated-state observation is written by :func:`write_observation` alone.
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numba
import numpy as np

# event codes returned by a filter step
EVENT_NONE, EVENT_GATED, EVENT_REINIT, EVENT_BAD_INPUT = 0, 1, 2, -1

N_ESTIMATE, N_STD, N_OBSERVATION = 5, 4, 6  # [θ̂, ω̂, T̂, σ̂, d̂], √diag P of θ..σ, + θ_ref

# bounds of the observation [θ̂, ω̂, T̂, σ̂ (MPa), d̂, θ_ref]; it is clipped to them
OBS_LOW = np.array([-np.pi, -100.0, -50.0, -1000.0, -100.0, -np.pi], dtype=np.float32)
OBS_HIGH = np.array([np.pi, 100.0, 500.0, 1000.0, 100.0, np.pi], dtype=np.float32)
_LOW, _HIGH = OBS_LOW.astype(np.float64), OBS_HIGH.astype(np.float64)
PA_PER_MPA = 1e6  # σ̂ is observed in MPa

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@dataclass(frozen=True, eq=False)
class FilterKernel:
    """An estimator's compiled step and estimate (signatures in the module docstring), the
    ``constants`` tuple they read, the sizes of one filter's state and its units."""

    step: Callable[..., int]
    estimate: Callable[..., None]
    constants: tuple[np.ndarray, ...]
    n_states: int
    n_memory: int
    state_scale: np.ndarray  # SI units per unit of each state, (n_states,): x_SI = state_scale · x


@dataclass(frozen=True, eq=False)
class FilterState:
    """The state of one filter (``x`` (n,), ``P`` (n, n), ``memory`` (m,)) or of a batch (a
    leading axis of N), in the estimator's own units; the arrays are updated in place."""

    x: np.ndarray
    P: np.ndarray
    memory: np.ndarray

    @classmethod
    def zeros(cls, kernel: FilterKernel, batch: tuple[int, ...] = ()) -> FilterState:
        n = kernel.n_states
        return cls(np.zeros((*batch, n)), np.zeros((*batch, n, n)), np.zeros((*batch, kernel.n_memory)))


@_jit
def write_observation(estimate, reference, observation):
    """float32 ``[θ̂, ω̂, T̂, σ̂ (MPa), d̂, θ_ref]`` from the SI ``estimate`` and ``reference`` (rad)
    into ``observation`` (6,), clipped to ``OBS_LOW``/``OBS_HIGH``."""
    for i in range(N_OBSERVATION):
        v = reference if i == 5 else (estimate[i] / PA_PER_MPA if i == 3 else estimate[i])
        observation[i] = min(max(v, _LOW[i]), _HIGH[i])


# Templates: pure-Python functions compiled once per kernel by `specialise`, with the bare names
# `kernel_step` and `kernel_estimate` bound to that kernel's compiled functions.
def kernel_step(x, P, memory, y, V, constants):
    """Placeholder of a template's filter step (bound by :func:`specialise`)."""
    raise TypeError("a template's kernel_step: call the copy compiled by observers.kernel.specialise")


def kernel_estimate(x, P, memory, constants, estimate, estimate_std):
    """Placeholder of a template's estimate (bound by :func:`specialise`)."""
    raise TypeError("a template's kernel_estimate: call the copy compiled by observers.kernel.specialise")


def step_observe_into(x, P, memory, y, V, reference, constants, out):
    """One filter step, then its estimate and observation into ``out`` = ``(observation (6,)
    float32, estimate (5,), estimate_std (4,))``; returns the event code."""
    observation, estimate, estimate_std = out
    event = kernel_step(x, P, memory, y, V, constants)
    kernel_estimate(x, P, memory, constants, estimate, estimate_std)
    write_observation(estimate, reference, observation)
    return event


def step_and_observe(x, P, memory, plant_observation, V, constants):
    """:func:`step_observe_into` on the plant's observation ``[θ_measured, θ_ref]`` (rad), into
    new arrays: returns ``(event, observation, estimate, estimate_std)`` (the wrapper's step)."""
    out = (np.empty(N_OBSERVATION, dtype=np.float32), np.empty(N_ESTIMATE), np.empty(N_STD))
    y, reference = np.float64(plant_observation[0]), np.float64(plant_observation[1])
    event = step_observe_into(x, P, memory, y, V, reference, constants, out)
    return event, out[0], out[1], out[2]


def estimate_arrays(x, P, memory, constants):
    """``(estimate (5,), estimate_std (4,))`` of a filter as it is, in new arrays (SI)."""
    estimate, estimate_std = np.empty(N_ESTIMATE), np.empty(N_STD)
    kernel_estimate(x, P, memory, constants, estimate, estimate_std)
    return estimate, estimate_std


def step_and_estimate(x, P, memory, y, V, constants):
    """The filter step, then ``(event, estimate (5,))`` in a new array (the estimator's step)."""
    event = kernel_step(x, P, memory, y, V, constants)
    estimate, estimate_std = np.empty(N_ESTIMATE), np.empty(N_STD)
    kernel_estimate(x, P, memory, constants, estimate, estimate_std)
    return event, estimate


def estimate_and_observe(x, P, memory, reference, constants):
    """``(observation, estimate, estimate_std)`` of a filter as it is, in new arrays (a reset)."""
    out = (np.empty(N_OBSERVATION, dtype=np.float32), np.empty(N_ESTIMATE), np.empty(N_STD))
    kernel_estimate(x, P, memory, constants, out[1], out[2])
    write_observation(out[1], reference, out[0])
    return out


def run_filter(x, P, memory, ys, Vs, constants, estimates, stds, events):
    """The step over ``Vs[k]`` (applied over interval k) and ``ys[k]`` (measured at its end);
    SI estimates into ``estimates`` (N, 5), ``stds`` (N, 4), event codes into ``events`` (N,).
    Stops at the first non-finite input and returns its index (N if none)."""
    for k in range(ys.shape[0]):
        event = kernel_step(x, P, memory, ys[k], Vs[k], constants)
        if event == EVENT_BAD_INPUT:
            return k
        events[k] = event
        kernel_estimate(x, P, memory, constants, estimates[k], stds[k])
    return ys.shape[0]


def run_filter_covariances(x, P, memory, ys, Vs, constants, covariances):
    """Like :func:`run_filter` but keeps every posterior ``P`` (the estimator's units) in
    ``covariances`` (N, n, n); returns the number of gated or re-initialised steps (-1 on a
    non-finite input)."""
    flagged = 0
    for k in range(ys.shape[0]):
        event = kernel_step(x, P, memory, ys[k], Vs[k], constants)
        if event == EVENT_BAD_INPUT:
            return -1
        if event != EVENT_NONE:
            flagged += 1
        covariances[k] = P
    return flagged


SCALAR_TEMPLATES = {
    f.__name__: (f, {})
    for f in (
        step_observe_into,
        step_and_observe,
        step_and_estimate,
        estimate_arrays,
        estimate_and_observe,
        run_filter,
        run_filter_covariances,
    )
}

_SPECIALISED: dict[tuple[Callable, Callable], tuple[dict[str, dict], dict[str, Any]]] = {}


def _tag(kernel: FilterKernel) -> str:
    """Names the kernel's two functions and hashes their code and their modules' source, so that
    each kernel, and each edit of its functions or of their module, gets its own entries in
    numba's on-disk cache."""
    digest = hashlib.sha256()
    for fn in (kernel.step, kernel.estimate):
        py = getattr(fn, "py_func", fn)
        code = py.__code__
        digest.update(f"{py.__module__}.{py.__qualname__}".encode())
        digest.update(code.co_code + repr(code.co_consts).encode())
        source = Path(code.co_filename)  # the functions a kernel calls live in its module too
        if source.is_file():
            digest.update(source.read_bytes())
    return f"{getattr(kernel.step, '__name__', 'step')}:{digest.hexdigest()[:12]}"


def specialise(kernel: FilterKernel, templates: dict[str, tuple[Callable, dict]]) -> SimpleNamespace:
    """The ``templates`` (``{name: (pure-Python function, extra numba.njit options)}``) compiled
    for ``kernel``: copies whose bare names ``kernel_step``, ``kernel_estimate`` and the other
    templates' names are bound to the kernel's functions and to one another. Compiled once per
    kernel and process (lazily, at first call) and cached on disk by numba, one entry per kernel.

    Taking the kernel's functions as arguments instead would key numba's cache on the
    dispatchers themselves, which it cannot save again in a later process."""
    key = (kernel.step, kernel.estimate)
    if key not in _SPECIALISED:
        _SPECIALISED[key] = ({}, {})
    spaces, functions = _SPECIALISED[key]
    tag = _tag(kernel)
    for name, (template, options) in templates.items():
        if name in functions:
            continue
        space = spaces.setdefault(template.__module__, dict(template.__globals__))
        copy = types.FunctionType(template.__code__, space, template.__name__, template.__defaults__)
        copy.__qualname__ = f"{template.__qualname__}[{tag}]"
        copy.__doc__ = template.__doc__
        functions[name] = numba.njit(cache=True, fastmath=False, nogil=True, **options)(copy)
    for space in spaces.values():
        space.update(functions, kernel_step=kernel.step, kernel_estimate=kernel.estimate)
    return SimpleNamespace(**{name: functions[name] for name in templates})


def compiled(kernel: FilterKernel) -> SimpleNamespace:
    """:data:`SCALAR_TEMPLATES` compiled for ``kernel`` (:func:`specialise`)."""
    return specialise(kernel, SCALAR_TEMPLATES)
