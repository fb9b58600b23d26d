"""The benchmark's standard scenarios: named, seeded references and plant conditions.

Each `Scenario` fixes its reference profile (a `sma_gym.Reference`), its length, the plant's
parameter overrides (the controllers and the observer keep the nominal model) and the
measurement noise. Steps are held as long as the env's ``steps`` task holds them (upward
``HEATING_HOLD_S``, downward ``COOLING_HOLD_S``), so every level can be reached, cooling (which
cannot be forced) included; levels keep the env's margin ``REFERENCE_MARGIN_RAD`` to the stroke.

The ``disturbance`` scenario holds one setpoint while a load is picked up and released (an
external torque step, `sma_gym.disturbances`); each `DisturbanceEvent` is also a step of
``steps``, so the per-step settling time from the event is the recovery time (`recovery`). A
load picked up needs more wire stress, more austenite, so heating (fast: the target is
``RECOVERY_TARGET_S``); a load released needs the wire to cool back through its hysteresis,
which nothing can force (``side`` "cooling": slow whatever the controller).

The ``ambient`` scenario holds the same setpoint while the room changes around the wire: the air
warms by ``SUN_RISE_C`` over 20 s (sun), then falls to ``SHADE_DROP_C`` below the start (shade and
a draught); the controllers' models keep the nominal room, so each must find the voltage anew.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sma_gym.env import REFERENCE_MARGIN_RAD
from sma_gym.params import SMAArmParams
from sma_gym.tasks import COOLING_HOLD_S, HEATING_HOLD_S, Reference, make_reference
from training.metrics import SETTLE_BAND_DEG

__all__ = [
    "MISMATCH_FIELDS",
    "RECOVERY_TARGET_S",
    "SCENARIOS",
    "DisturbanceEvent",
    "Scenario",
    "make_scenario",
    "recovery",
    "recovery_notes",
    "scenario_names",
]

NOISE_STD = 1e-3  # rad, the env's default measurement noise
# plant fields set ±20 % off the controllers' and observer's model in `mismatch` (the signs are
# drawn from the scenario seed); the transformation temperatures stay: 20 % of A_s would move the
# band by 14 °C, past any hysteresis-based design
MISMATCH_FIELDS = ("h0", "r_e", "c_p", "J", "b", "m_load", "k_s")
MISMATCH = 0.2
LOAD_TORQUE_NM = -0.05  # the load of `disturbance`: ≈ 34 g at the 15 cm lever arm (the arm's own is 30 g)
SUN_RISE_C, SHADE_DROP_C = 10.0, 5.0  # °C, the room of `ambient` (within the guard's 15 °C box)
RECOVERY_TARGET_S = 5.0  # back within SETTLE_BAND_DEG of the reference this soon after a heating-side event


@dataclass(frozen=True)
class DisturbanceEvent:
    """A disturbance that starts at ``time`` (s): ``name``, and the ``side`` it needs to recover,
    "heating" (more wire stress: the controller can heat) or "cooling" (less: passive cooling)."""

    name: str
    time: float
    side: str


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
    disturbances: tuple[dict, ...] = ()  # the env's ``disturbances`` keyword (sma_gym.disturbances)
    events: tuple[DisturbanceEvent, ...] = ()  # each also starts a step of ``steps``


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


def load_side(torque_change: float) -> str:
    """The side a held arm recovers on after its external torque changes by ``torque_change``
    (N m): the wire holds load − τ_ext, so a fall (more load) needs more stress: "heating"."""
    return "heating" if torque_change < 0 else "cooling"


def _disturbance(p, rng, scale):
    low, high = _stroke(p)
    level = low + 0.5 * (high - low)
    load, release, end = 15.0 * scale, 30.0 * scale, (30.0 + COOLING_HOLD_S) * scale
    load_step = {"kind": "torque_step", "torque": LOAD_TORQUE_NM, "start": load, "end": release}
    events = (
        DisturbanceEvent(f"load {LOAD_TORQUE_NM:+g} N m", load, load_side(LOAD_TORQUE_NM)),
        DisturbanceEvent("load released", release, load_side(-LOAD_TORQUE_NM)),
    )
    return Scenario(
        "disturbance",
        Reference(np.zeros(1), np.array([level])),
        end,
        steps=((0.0, level), (load, level), (release, level)),
        description=f"mid-stroke hold, a {-LOAD_TORQUE_NM} N m load picked up at {load:g} s, released at "
        f"{release:g} s",
        disturbances=(load_step,),
        events=events,
    )


def _ambient(p, rng, scale):
    low, high = _stroke(p)
    level = low + 0.5 * (high - low)
    sun, sunny, shade, end = 10.0 * scale, 30.0 * scale, 40.0 * scale, 70.0 * scale
    room = (
        {"kind": "ambient_drift", "rate": SUN_RISE_C / (sunny - sun), "start": sun, "end": sunny},
        {"kind": "ambient_step", "rise": -(SUN_RISE_C + SHADE_DROP_C), "start": shade},
    )
    return Scenario(
        "ambient",
        Reference(np.zeros(1), np.array([level])),
        end,
        steps=((0.0, level),),
        description=f"mid-stroke hold, the room {SUN_RISE_C:+g} °C over {sun:g}–{sunny:g} s, then "
        f"{-SHADE_DROP_C:+g} °C from {shade:g} s",
        disturbances=room,
    )


def fastest_return_s(scenario: Scenario, event: DisturbanceEvent, state, params: SMAArmParams) -> float:
    """The earliest time (s) after ``event`` that any controller could bring the arm back within
    SETTLE_BAND_DEG of the reference once the event has pushed it out (the elastic jump is faster
    than any heating), from the true ``state`` [θ, ω, T, σ, ξ] at the event, on the scenario's
    plant (``params`` with its overrides, noise-free): the first return with the extreme voltage
    of the event's side held, V_max on the heating side, 0 on the cooling side (no voltage heats
    or cools faster); 0 if the arm never leaves the band, inf if it is not back before the next
    event or the end."""
    from sma_gym.env import SMAArmEnv

    later = [t for t, _ in scenario.steps if t > event.time]
    window = (later[0] if later else scenario.seconds) - event.time
    after = []  # the scenario's torque steps from the event on, in its time
    for d in scenario.disturbances:
        if d["kind"] != "torque_step" or d.get("end", math.inf) <= event.time:
            continue
        start, end = max(d["start"] - event.time, 0.0), d.get("end", math.inf) - event.time
        after.append({**d, "start": start, "end": end})
    plant = params.replace(**scenario.plant) if scenario.plant else params
    env = SMAArmEnv(
        params=plant, task="hold", episode_seconds=window, measurement_noise_std=0.0,
        terminate_on_over_temperature=False, disturbances=after or None,
    )  # fmt: skip
    level = float(scenario.reference(np.array([event.time]))[0])
    env.reset(seed=0, options={"state": state, "reference": level})
    volts = np.array([plant.V_max if event.side == "heating" else 0.0])
    band, left = math.radians(SETTLE_BAND_DEG), False
    for k in range(env.max_steps):
        *_, info = env.step(volts)
        inside = abs(info["state"][0] - level) <= band
        if inside and left:
            return (k + 1) * env.dt
        left = left or not inside
    return math.inf if left else 0.0


def recovery(scenario: Scenario, metrics: dict, traj=None, params: SMAArmParams | None = None) -> list[dict]:
    """Per event of ``scenario``: its name, time (s), side, ``recovery_s`` (the settling time into
    SETTLE_BAND_DEG of its step in ``metrics["per_step"]``, inf: not by the next event), the
    ``target_s`` (RECOVERY_TARGET_S on the heating side, None on the cooling side), ``met``, and
    with the episode's `Trajectory` ``traj`` ``fastest_s``: `fastest_return_s` from its true
    state at the event, on ``params`` (default nominal) with the scenario's plant."""
    starts = [start for start, _ in scenario.steps]
    per_step = metrics.get("per_step", [])
    if len(per_step) != len(starts):
        raise ValueError(f"{scenario.name}: {len(per_step)} step responses for {len(starts)} steps")
    rows = []
    for event in scenario.events:
        settle = per_step[starts.index(event.time)]["settle_05_s"]
        target = RECOVERY_TARGET_S if event.side == "heating" else None
        met = None if target is None else bool(settle <= target)
        fastest = None
        if traj is not None:
            state = traj.state[int(np.argmin(np.abs(traj.time - event.time)))]
            fastest = fastest_return_s(scenario, event, state, params or SMAArmParams())
        rows.append(
            {"event": event.name, "time_s": event.time, "side": event.side, "recovery_s": settle,
             "target_s": target, "met": met, "fastest_s": fastest}
        )  # fmt: skip
    return rows


def _seconds(value: float) -> str:
    return "never" if math.isinf(value) else f"{value:.1f} s"


def recovery_notes(rows: list[dict]) -> list[str]:
    """One phrase per row of `recovery` for the results' status column."""
    notes = []
    for r in rows:
        back = "not back" if math.isinf(r["recovery_s"]) else f"back in {r['recovery_s']:.1f} s"
        fastest = r.get("fastest_s")
        if r["side"] == "heating":
            verdict = f"{'within' if r['met'] else 'over'} {r['target_s']:g} s"
            if fastest is not None and fastest > r["target_s"]:
                verdict += f"; out of reach: {_seconds(fastest)} at V_max"
            notes.append(f"{r['event']}: {back} ({verdict})")
        else:
            bound = "" if fastest is None else f", {_seconds(fastest)} at best (V = 0)"
            notes.append(f"{r['event']}: {back} (needs passive cooling{bound})")
    return notes


SCENARIOS = {
    "step-up": _step_up,
    "staircase": _staircase,
    "sine": _sine,
    "random-setpoints": _random_setpoints,
    "mismatch": _mismatch,
    "noisy": _noisy,
    "disturbance": _disturbance,
    "ambient": _ambient,
}


def scenario_names() -> list[str]:
    """The standard suite, in its order."""
    return list(SCENARIOS)
