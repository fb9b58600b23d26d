"""Domain randomisation: the ``randomize`` box and the draw of one episode's parameters.

A box ``{field: (low, high)}`` names `SMAArmParams` fields with real bounds, low ≤ high. A draw
is bounded rejection sampling: draw every field of the box uniformly (sorted field order, one
``uniform`` each, from the episode's parameter generator), keep the draw if it is a valid plant
(:func:`episode_plant`), else draw again, at most MAX_DRAWS times. The episode's parameters are
so uniform over the valid part of the box, and the same for the same seed. A box whose valid
part is small is refused at construction: PILOT_DRAWS draws from a fixed seed must find at
least MIN_ACCEPTANCE of them valid, and the message names the rules (and fields) that failed.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from sma_gym._coerce import FieldError, is_real
from sma_gym.params import SMAArmParams
from sma_gym.statics import check_integrable, reachable_range

__all__ = [
    "MAX_DRAWS",
    "MIN_ACCEPTANCE",
    "PILOT_DRAWS",
    "acceptance",
    "check_randomize",
    "draw_params",
    "episode_plant",
]

MAX_DRAWS = 2000  # rejection-sampling attempts per reset; at MIN_ACCEPTANCE all fail with p < 1e-40
PILOT_DRAWS = 200  # draws of the construction-time acceptance estimate
MIN_ACCEPTANCE = 0.05  # the smallest valid share of a box that is accepted
PILOT_SEED = 20240917  # fixed: the verdict on a box never depends on the user's seed
_FIELDS = tuple(f.name for f in dataclasses.fields(SMAArmParams))


def episode_plant(params: SMAArmParams, sim_dt: float, margin: float) -> np.ndarray:
    """The reachable range (rad) of a plant that RK4 at ``sim_dt`` can run, else `FieldError`."""
    check_integrable(params, sim_dt)
    return reachable_range(params, margin)


def _pair(name: str, value: Any) -> tuple[float, float]:
    """``(low, high)`` from a tuple, list or 1-D array of two real numbers, low ≤ high, finite."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (tuple, list)) or not all(is_real(v) for v in value):
        raise TypeError(f"randomize[{name!r}] must be a (low, high) pair of real numbers, got {value!r}")
    if len(value) != 2:
        raise ValueError(f"randomize[{name!r}] must be a (low, high) pair, got {len(value)} values {value!r}")
    low, high = float(value[0]), float(value[1])
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"randomize[{name!r}] must be finite, got {(low, high)}")
    if not low <= high:
        raise ValueError(f"randomize[{name!r}] must have low <= high, got {(low, high)}")
    return low, high


def check_randomize(
    randomize: Mapping[str, Any] | None, params: SMAArmParams, sim_dt: float, margin: float
) -> dict[str, tuple[float, float]]:
    """The validated box ``{field: (low, high)}`` (sorted by field) around ``params``.

    TypeError for a value that is not a pair of real numbers; ValueError for an unknown field,
    a reversed or non-finite pair, or a box of which less than MIN_ACCEPTANCE is a valid plant.
    """
    if randomize is None:
        return {}
    if not isinstance(randomize, Mapping):
        raise TypeError(f"randomize must be a dict of field -> (low, high), got {randomize!r}")
    unknown = [name for name in randomize if name not in _FIELDS]
    if unknown:
        raise ValueError(f"randomize names unknown SMAArmParams field(s) {unknown!r}; expected of {_FIELDS}")
    box = {name: _pair(name, randomize[name]) for name in sorted(randomize)}
    if box:
        share, failures = acceptance(params, tuple(box.items()), sim_dt, margin)
        if share < MIN_ACCEPTANCE:
            why = "; ".join(f"{rule} ({', '.join(f)}) in {n / PILOT_DRAWS:.0%}" for (rule, f), n in failures)
            raise ValueError(
                f"randomize box {box} leaves too few valid parameter sets: {share:.1%} of {PILOT_DRAWS} "
                f"draws are valid, at least {MIN_ACCEPTANCE:.0%} needed. Failing: {why}. Narrow those fields."
            )
    return box


def _draw_once(params: SMAArmParams, box: tuple, sim_dt: float, margin: float, rng: np.random.Generator):
    """One uniform draw of the box: (params, reachable) or the FieldError / TypeError it breaks."""
    draws = {name: rng.uniform(low, high) for name, (low, high) in box}
    try:
        p = params.replace(**draws)
        return p, episode_plant(p, sim_dt, margin)
    except FieldError as err:
        return err


@functools.lru_cache(maxsize=64)
def acceptance(params: SMAArmParams, box: tuple, sim_dt: float, margin: float):
    """(valid share, [((rule, fields), count), ...] most common first) of PILOT_DRAWS draws of
    ``box`` (a tuple of (field, (low, high))) from PILOT_SEED."""
    rng = np.random.default_rng(PILOT_SEED)
    failures: Counter = Counter()
    valid = 0
    for _ in range(PILOT_DRAWS):
        out = _draw_once(params, box, sim_dt, margin, rng)
        if isinstance(out, FieldError):
            failures[(out.rule, out.fields)] += 1
        else:
            valid += 1
    return valid / PILOT_DRAWS, failures.most_common()


def draw_params(
    params: SMAArmParams,
    box: Mapping[str, tuple[float, float]],
    sim_dt: float,
    margin: float,
    rng: np.random.Generator,
) -> tuple[SMAArmParams, np.ndarray]:
    """One episode's (parameters, reachable range) by rejection sampling of ``box`` from ``rng``."""
    items = tuple(box.items())
    last = None
    for _ in range(MAX_DRAWS):
        out = _draw_once(params, items, sim_dt, margin, rng)
        if not isinstance(out, FieldError):
            return out
        last = out
    raise ValueError(f"no valid parameter set in {MAX_DRAWS} draws of randomize box {dict(box)}: {last}")
