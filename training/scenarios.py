"""The benchmark's standard scenarios: named, seeded references and plant conditions.

Each `Scenario` fixes its reference profile (a `sma_gym.Reference`), its length, the plant's
parameter overrides (the controllers and the observer keep the nominal model) and the
measurement noise. Steps are held as long as the env's ``steps`` task holds them (upward
``HEATING_HOLD_S``, downward ``COOLING_HOLD_S``), so every level can be reached, cooling (which
cannot be forced) included; levels keep the env's margin ``REFERENCE_MARGIN_RAD`` to the stroke.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sma_gym.env import REFERENCE_MARGIN_RAD
from sma_gym.params import SMAArmParams
from sma_gym.tasks import COOLING_HOLD_S, HEATING_HOLD_S, Reference, make_reference

__all__ = ["MISMATCH_FIELDS", "SCENARIOS", "Scenario", "make_scenario", "scenario_names"]

NOISE_STD = 1e-3  # rad, the env's default measurement noise
# plant fields set ±20 % off the controllers' and observer's model in `mismatch` (the signs are
# drawn from the scenario seed); the transformation temperatures stay: 20 % of A_s would move the
# band by 14 °C, past any hysteresis-based design
MISMATCH_FIELDS = ("h0", "r_e", "c_p", "J", "b", "m_load", "k_s")
MISMATCH = 0.2


@dataclass(frozen=True)
class Scenario:
    """One benchmark case: ``reference`` θ_ref(t) (rad), ``seconds`` (s), ``plant`` overrides of
    `SMAArmParams` fields, ``noise_std`` (rad), ``steps``: the (start time s, level rad) of each
    step of the reference for the per-step metrics (empty for a sine)."""

    name: str
    reference: Reference
    seconds: float
    plant: dict[str, float] = field(default_factory=dict)
    noise_std: float = NOISE_STD
    steps: tuple[tuple[float, float], ...] = ()
    description: str = ""


def _steps_reference(levels, start_hold: float = HEATING_HOLD_S) -> tuple[Reference, tuple, float]:
    times, t = [], 0.0
    for i, level in enumerate(levels):
        times.append(t)
        up = i == 0 or level > levels[i - 1]
        t += start_hold if i == 0 else (HEATING_HOLD_S if up else COOLING_HOLD_S)
    ref = Reference(np.array(times), np.array(levels, dtype=np.float64))
    return ref, tuple(zip(times, (float(v) for v in levels), strict=True)), t


def _stroke(p: SMAArmParams) -> tuple[float, float]:
    from sma_gym.statics import reachable_range

    low, high = reachable_range(p, REFERENCE_MARGIN_RAD)
    return float(low), float(high)


def make_scenario(
    name: str, seed: int = 0, params: SMAArmParams | None = None, scale: float = 1.0
) -> Scenario:
    """Build scenario ``name`` from ``seed`` for the nominal ``params``; ``scale`` (0, 1] shortens
    every hold (tests use it)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {scenario_names()}")
    if not (math.isfinite(scale) and 0 < scale <= 1):
        raise ValueError(f"scale must be in (0, 1], got {scale!r}")
    p = SMAArmParams() if params is None else params
    return SCENARIOS[name](p, np.random.default_rng(seed), scale)


def _step_up(p, rng, scale):
    level = p.theta_cold + math.radians(20.0)
    ref, steps, _ = _steps_reference([level])
    return Scenario("step-up", ref, 10.0 * scale, steps=steps, description="cold angle to 20° above it")


def _staircase_levels(p):
    low, high = _stroke(p)
    span = high - low
    return [low + f * span for f in (0.25, 0.6, 0.4, 0.85, 0.5)]


def _staircase(p, rng, scale, name="staircase", **kw):
    ref, steps, total = _steps_reference(_staircase_levels(p))
    times = np.array([s[0] for s in steps]) * scale
    ref = Reference(times, ref.levels)
    steps = tuple(zip(times.tolist(), ref.levels.tolist(), strict=True))
    desc = kw.pop("description", "up and down steps across the stroke")
    return Scenario(name, ref, total * scale, steps=steps, description=desc, **kw)


def _sine(p, rng, scale):
    low, high = _stroke(p)
    centre, half = 0.5 * (low + high), 0.5 * (high - low)
    ref = Reference(np.zeros(1), np.array([centre]), amplitude=0.7 * half, period=60.0 * scale)
    return Scenario("sine", ref, 60.0 * scale, description="one slow sine (60 s) over 70 % of the stroke")


def _random_setpoints(p, rng, scale):
    seconds = 70.0
    ref = make_reference("steps", rng, np.array(_stroke(p)), p.theta_cold, seconds)
    times = ref.times * scale
    ref = Reference(times, ref.levels)
    steps = tuple((float(t), float(v)) for t, v in zip(times, ref.levels, strict=True) if t < seconds * scale)
    return Scenario("random-setpoints", ref, seconds * scale, steps=steps, description="seeded random steps")


def _mismatch(p, rng, scale):
    signs = rng.choice([-1.0, 1.0], size=len(MISMATCH_FIELDS))
    plant = {
        f: float(getattr(p, f) * (1.0 + MISMATCH * s)) for f, s in zip(MISMATCH_FIELDS, signs, strict=True)
    }
    return _staircase(p, rng, scale, name="mismatch", plant=plant, description="staircase, plant ±20 % off")


def _noisy(p, rng, scale):
    return _staircase(p, rng, scale, name="noisy", noise_std=5 * NOISE_STD, description="staircase, 5× noise")


SCENARIOS = {
    "step-up": _step_up,
    "staircase": _staircase,
    "sine": _sine,
    "random-setpoints": _random_setpoints,
    "mismatch": _mismatch,
    "noisy": _noisy,
}


def scenario_names() -> list[str]:
    """The standard suite, in its order."""
    return list(SCENARIOS)
