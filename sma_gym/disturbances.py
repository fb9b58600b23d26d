"""Disturbances of the SMA arm: an external torque on the joint, a supply sag, a sensor-bias drift
and a change of the room's temperature.

The ``disturbances`` keyword of `SMAArm-v0` is a list of dicts, each with a ``"kind"``:

- ``torque_step``: ``torque`` (N m), ``start`` (s), ``end`` (s, default never): τ_ext += torque
  while start ≤ t < end (a load picked up: torque < 0, it pulls the arm down);
- ``torque_impulse``: ``impulse`` (N m s), ``time`` (s): τ_ext += impulse / dt over the one
  control period at ``time`` (a knock);
- ``torque_noise``: ``std`` (N m), ``start`` (s, default 0), ``end`` (s, never): τ_ext += std w_k,
  w_k ~ N(0, 1) drawn once per control period (white noise on the dynamics);
- ``supply_sag``: ``factor`` (in [0, 1]), ``start`` (s), ``end`` (s, never): the wire sees factor
  times the commanded voltage (``info["voltage"]`` stays the commanded one);
- ``sensor_drift``: ``rate`` (rad/s), ``start`` (s), ``end`` (s, never): the measured angle gains a
  bias b = rate (min(t, end) − start) after start, held after end;
- ``ambient_step``: ``rise`` (°C), ``start`` (s), ``end`` (s, never): the air around the wire is
  ``rise`` warmer while start ≤ t < end (sun, or a heat source switched on; < 0: shade, a draught);
- ``ambient_drift``: ``rate`` (°C/s), ``start`` (s), ``end`` (s, never): the air warms by
  rate (min(t, end) − start) after start, held after end.

Each sets a slot of the plant vector that the model reads (docs/model.md §2):
``EXTERNAL_TORQUE`` τ_ext in ω̇, ``SUPPLY_FACTOR`` s on the wire's voltage s V (`physics.advance`),
``SENSOR_BIAS`` b added to the measured angle, ``T_AMB`` the episode's T_amb plus the rise ΔT_amb
in the convective loss. Times are rounded to the control grid (step k
at t = k dt); τ_ext, s and ΔT_amb are held over the control period [k dt, (k + 1) dt), b is that of the
measurement at the period's end. Several disturbances add up (torques, biases and rises) or
multiply (supply factors). A `DisturbanceDriver` writes the slots of N arms before each step; its
``values`` (N, 4) are ``info["disturbance"]``, in the columns of ``DISTURBANCE``. White noise is
the one random disturbance: each ``torque_noise`` draws from its own generator, seeded from a
child seed the env draws from its ``np_random`` at every reset (after the episode's three).
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sma_gym._coerce import is_real
from sma_gym.env_kernel import NOISE_CHUNK, fill_noise, refill_noise
from sma_gym.model_terms import SLOT
from sma_gym.params import ABSOLUTE_ZERO

__all__ = [
    "DISTURBANCE",
    "KINDS",
    "NOMINAL",
    "Disturbance",
    "DisturbanceDriver",
    "Disturbances",
    "check_disturbances",
]

# info["disturbance"] columns: τ_ext over the last step (N m), supply factor s over it (–), sensor bias of
# this observation (rad), the room's rise over T_amb over the last step (°C); the plant-vector slots the
# first three set (the rise is added to the episode's own T_amb), and the nominal values
DISTURBANCE = namedtuple(
    "DisturbanceColumns", ("external_torque", "supply_factor", "sensor_bias", "ambient_rise")
)(0, 1, 2, 3)
SLOTS = (SLOT.EXTERNAL_TORQUE, SLOT.SUPPLY_FACTOR, SLOT.SENSOR_BIAS)
NOMINAL = (0.0, 1.0, 0.0, 0.0)
NEVER = 2**62  # the end step of a disturbance that never ends

# kind -> (the key of its size, required keys, optional keys with defaults)
KINDS: dict[str, tuple[str, tuple[str, ...], dict[str, float]]] = {
    "torque_step": ("torque", ("torque", "start"), {"end": math.inf}),
    "torque_impulse": ("impulse", ("impulse", "time"), {}),
    "torque_noise": ("std", ("std",), {"start": 0.0, "end": math.inf}),
    "supply_sag": ("factor", ("factor", "start"), {"end": math.inf}),
    "sensor_drift": ("rate", ("rate", "start"), {"end": math.inf}),
    "ambient_step": ("rise", ("rise", "start"), {"end": math.inf}),
    "ambient_drift": ("rate", ("rate", "start"), {"end": math.inf}),
}


@dataclass(frozen=True)
class Disturbance:
    """One disturbance on the control grid: ``kind``, its size ``value`` (the unit of its kind's
    size key), active over the steps ``start_step`` ≤ k < ``end_step`` (an impulse: one step)."""

    kind: str
    value: float
    start_step: int
    end_step: int


@dataclass(frozen=True)
class Disturbances:
    """The validated ``disturbances`` of an env: ``items`` in the order given, control period
    ``dt`` (s); ``random`` the number of components with their own random stream."""

    items: tuple[Disturbance, ...]
    dt: float

    @property
    def random(self) -> int:
        return sum(d.kind == "torque_noise" for d in self.items)

    def torque(self, k: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """τ_ext (N m) over the control periods starting at steps ``k`` (N,); ``noise`` (N,
        random, 2 NOISE_CHUNK): the arms' standard normal draws of each ``torque_noise``."""
        torque = np.zeros(k.shape)
        j = 0
        for d in self.items:
            on = (k >= d.start_step) & (k < d.end_step)
            if d.kind == "torque_step":
                torque = torque + np.where(on, d.value, 0.0)
            elif d.kind == "torque_impulse":
                torque = torque + np.where(on, d.value / self.dt, 0.0)
            elif d.kind == "torque_noise":
                draws = noise[np.arange(k.size), j, k % noise.shape[2]]
                torque = torque + np.where(on, d.value * draws, 0.0)
                j += 1
        return torque

    def supply_factor(self, k: np.ndarray) -> np.ndarray:
        """s (–) over the control periods starting at steps ``k``: the product of the active sags."""
        factor = np.ones(k.shape)
        for d in self.items:
            if d.kind == "supply_sag":
                factor = factor * np.where((k >= d.start_step) & (k < d.end_step), d.value, 1.0)
        return factor

    def _ramp(self, kind: str, k: np.ndarray) -> np.ndarray:
        """The sum over the disturbances of ``kind`` of rate × time since start (held after end)."""
        total = np.zeros(k.shape)
        for d in self.items:
            if d.kind == kind:
                elapsed = (np.minimum(np.maximum(k, d.start_step), d.end_step) - d.start_step) * self.dt
                total = total + d.value * elapsed
        return total

    def sensor_bias(self, k: np.ndarray) -> np.ndarray:
        """b (rad) of the measurements at steps ``k``: each drift's rate times its time so far."""
        return self._ramp("sensor_drift", k)

    def ambient_rise(self, k: np.ndarray) -> np.ndarray:
        """ΔT_amb (°C) over the control periods starting at steps ``k``: the active steps' rises
        plus each drift's rate times its time so far."""
        rise = self._ramp("ambient_drift", k)
        for d in self.items:
            if d.kind == "ambient_step":
                rise = rise + np.where((k >= d.start_step) & (k < d.end_step), d.value, 0.0)
        return rise


def _time(label: str, value: Any, allow_never: bool) -> float:
    if not is_real(value) or math.isnan(value) or value < 0 or (math.isinf(value) and not allow_never):
        never = " or math.inf (never)" if allow_never else ""
        raise ValueError(f"{label} must be a finite time >= 0 in s{never}, got {value!r}")
    return float(value)


def _size(label: str, kind: str, value: Any) -> float:
    if not is_real(value) or not math.isfinite(value):
        raise ValueError(f"{label} must be a finite real number, got {value!r}")
    value = float(value)
    if kind == "supply_sag" and not 0.0 <= value <= 1.0:
        raise ValueError(f"{label} must be in [0, 1] (the share of the commanded voltage), got {value!r}")
    if kind == "torque_noise" and value < 0.0:
        raise ValueError(f"{label} must be >= 0 (a standard deviation in N m), got {value!r}")
    return value


def _one(i: int, spec: Any, dt: float) -> Disturbance:
    label = f"disturbances[{i}]"
    if not isinstance(spec, Mapping):
        raise TypeError(f"{label} must be a dict with a 'kind', got {spec!r}")
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"{label}['kind'] must be one of {list(KINDS)}, got {kind!r}")
    size_key, required, optional = KINDS[kind]
    allowed = {"kind", *required, *optional}
    unknown = sorted(map(str, set(spec) - allowed))
    missing = [key for key in required if key not in spec]
    if unknown or missing:
        raise ValueError(
            f"{label} of kind {kind!r} takes the keys {sorted(allowed)}: unknown {unknown}, missing {missing}"
        )
    value = _size(f"{label}[{size_key!r}]", kind, spec[size_key])
    if kind == "torque_impulse":
        step = round(_time(f"{label}['time']", spec["time"], False) / dt)
        return Disturbance(kind, value, step, step + 1)
    start = _time(f"{label}['start']", spec.get("start", optional.get("start")), False)
    end = _time(f"{label}['end']", spec.get("end", optional["end"]), True)
    start_step = round(start / dt)
    end_step = NEVER if math.isinf(end) else round(end / dt)
    if end_step <= start_step:
        raise ValueError(
            f"{label} must end at least one control period (dt={dt} s) after it starts, got start={start}, "
            f"end={end}"
        )
    return Disturbance(kind, value, start_step, end_step)


def _coldest_room(items: tuple[Disturbance, ...], dt: float) -> float:
    """The lowest ΔT_amb (°C) the room disturbances of ``items`` can reach (−inf: an endless fall)."""
    total = 0.0
    for d in items:
        if d.kind == "ambient_step":
            total += min(d.value, 0.0)
        elif d.kind == "ambient_drift" and d.value < 0.0:
            total += -math.inf if d.end_step == NEVER else d.value * (d.end_step - d.start_step) * dt
    return total


def check_disturbances(disturbances: Any, dt: float, t_amb: float | None = None) -> Disturbances | None:
    """The validated ``disturbances`` (a list of dicts, see the module) on the grid of ``dt``
    (s); None for None or an empty list. TypeError for a value that is not a list of dicts,
    ValueError for an unknown kind or key, a missing key or a bad value, or, given the room
    ``t_amb`` (°C), room disturbances that could take it to absolute zero."""
    if disturbances is None:
        return None
    if isinstance(disturbances, (str, bytes, Mapping)) or not isinstance(disturbances, Sequence):
        raise TypeError(
            f"disturbances must be a list of dicts with a 'kind' (one of {list(KINDS)}), got {disturbances!r}"
        )
    items = tuple(_one(i, spec, dt) for i, spec in enumerate(disturbances))
    if t_amb is not None and not t_amb + _coldest_room(items, dt) > ABSOLUTE_ZERO:
        raise ValueError(
            f"the ambient_step and ambient_drift disturbances would take the room (T_amb = {t_amb} °C) "
            f"to {t_amb + _coldest_room(items, dt)} °C, at or below absolute zero ({ABSOLUTE_ZERO} °C); "
            "expected smaller falls, or an 'end' for a falling drift"
        )
    return Disturbances(items, dt) if items else None


class DisturbanceDriver:
    """The disturbances of N arms: their noise streams and the plant-vector slots per step."""

    def __init__(self, schedule: Disturbances, num_arms: int) -> None:
        self.schedule = schedule
        self.values = np.tile(np.array(NOMINAL), (num_arms, 1))  # (N, 4): info["disturbance"]
        self._ambient = np.zeros(num_arms)  # each arm's episode T_amb (°C), before any rise
        self._noise = np.zeros((num_arms, schedule.random, 2 * NOISE_CHUNK))
        self._rngs: list[list[np.random.Generator]] = [[] for _ in range(num_arms)]

    def reset_arm(self, i: int, np_random: np.random.Generator, plant_row: np.ndarray) -> None:
        """Start arm ``i``'s episode: one child seed per random disturbance from ``np_random``,
        the nominal torque, supply factor and room, the sensor bias of step 0 into ``plant_row``
        (whose T_amb is the episode's own)."""
        seeds = np_random.integers(0, 2**63, size=self.schedule.random) if self.schedule.random else ()
        self._rngs[i] = [np.random.default_rng(int(seed)) for seed in seeds]
        for j, rng in enumerate(self._rngs[i]):
            fill_noise(self._noise[i, j], rng)
        bias = self.schedule.sensor_bias(np.zeros(1, dtype=np.int64))[0]
        self.values[i] = NOMINAL[0], NOMINAL[1], bias, NOMINAL[3]
        plant_row[SLOT.SENSOR_BIAS] = bias
        self._ambient[i] = plant_row[SLOT.T_AMB]

    def before_step(self, k: np.ndarray, plant: np.ndarray) -> None:
        """Write the slots of every arm for the step from its step ``k`` (N,) to k + 1 into
        ``plant`` (N, N_PLANT): τ_ext, s and T_amb over the period, b of the measurement at k + 1."""
        values = self.values
        values[:, DISTURBANCE.external_torque] = self.schedule.torque(k, self._noise)
        values[:, DISTURBANCE.supply_factor] = self.schedule.supply_factor(k)
        values[:, DISTURBANCE.sensor_bias] = self.schedule.sensor_bias(k + 1)
        values[:, DISTURBANCE.ambient_rise] = self.schedule.ambient_rise(k)
        plant[:, SLOTS] = values[:, : len(SLOTS)]
        plant[:, SLOT.T_AMB] = self._ambient + values[:, DISTURBANCE.ambient_rise]

    def after_step(self, k: np.ndarray, stepped: np.ndarray) -> None:
        """Refill, for each arm of ``stepped`` whose new step ``k`` enters a new block of
        NOISE_CHUNK draws, the other block of its noise buffers (as the measurement noise)."""
        if self.schedule.random:
            for i in np.flatnonzero(stepped & (k % NOISE_CHUNK == 0)):
                for j, rng in enumerate(self._rngs[i]):
                    refill_noise(self._noise[i, j], rng, int(k[i]))
