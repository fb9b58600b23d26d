"""`SMAArm-v0`: the SMA-wire actuated arm as a Gymnasium environment."""

from __future__ import annotations

import dataclasses
import inspect
import math
import sys
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sma_gym import physics
from sma_gym._coerce import checked_real, is_integer, is_real
from sma_gym.disturbances import DisturbanceDriver, Disturbances, check_disturbances
from sma_gym.env_kernel import (
    NOISE_CHUNK,
    WEIGHT,
    fill_noise,
    measured_resistance,
    observation_of,
    reference_index,
    refill_noise,
    step_flags,
)
from sma_gym.model_terms import SLOT
from sma_gym.params import SMAArmParams, as_params
from sma_gym.randomization import check_randomize, draw_params, episode_plant
from sma_gym.reach import steady_range
from sma_gym.rewards import RewardWeights, as_reward_weights, reward_value
from sma_gym.statics import check_state, reachable_range
from sma_gym.tasks import DEFAULT_EPISODE_STEPS, TASKS, Reference, make_reference

__all__ = ["EnvSettings", "Episode", "SMAArmEnv", "length_as_time_limit", "new_episode"]

REFERENCE_MARGIN_RAD = 0.05
MAX_SUBSTEPS = 1_000_000  # RK4 steps per control step (≈ 0.1 s of compute)
NO_TRUNCATION = sys.maxsize  # the step count of an episode only gym.make's TimeLimit ends
MAX_EPISODE_STEPS = 10_000_000  # an episode's reference table is 8 bytes a step (80 MB here)
RENDER_MODES = ("rgb_array",)


def _check_period(name: str, value: Any) -> float:
    if not is_real(value) or not 0 < value < math.inf:
        raise ValueError(f"{name} must be a finite number of seconds > 0, got {value!r}")
    return float(value)


def check_steps(name: str, value: Any) -> int:
    """``value`` as an int, or ValueError naming ``name`` unless it is an integer >= 1."""
    if not is_integer(value) or not 1 <= value <= MAX_EPISODE_STEPS:
        raise ValueError(f"{name} must be a whole number of steps in [1, {MAX_EPISODE_STEPS}], got {value!r}")
    return int(value)


def _episode_length(episode_seconds: Any, max_episode_steps: Any, dt: float) -> tuple[float, int]:
    """(seconds, steps): the episode length, given in seconds or in steps of ``dt`` (default
    DEFAULT_EPISODE_STEPS); ValueError when both are given and disagree."""
    steps = None if max_episode_steps is None else check_steps("max_episode_steps", max_episode_steps)
    if episode_seconds is None:
        steps = DEFAULT_EPISODE_STEPS if steps is None else steps
        return steps * dt, steps
    seconds = _check_period("episode_seconds", episode_seconds)
    from_seconds = max(1, round(seconds / dt)) if seconds / dt <= MAX_EPISODE_STEPS else None
    if from_seconds is None:
        raise ValueError(
            f"episode_seconds={seconds} is more than {MAX_EPISODE_STEPS} control steps of dt={dt} s"
        )
    if steps is not None and steps != from_seconds:
        raise ValueError(
            f"episode_seconds={seconds} ({from_seconds} steps of dt={dt} s) and max_episode_steps={steps} "
            "are the same episode length and disagree: give one of them"
        )
    return seconds, from_seconds


def real_array(value: Any, label: str, expected: str) -> np.ndarray:
    """``value`` as a float64 array; TypeError naming ``label`` and what was ``expected`` unless
    it holds real numbers (not strings, bools, None, dicts or other objects)."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # a ragged sequence
        array = np.empty(0, dtype=object)
    if array.dtype.kind not in "iuf":
        raise TypeError(f"{label} must be {expected}, got {value!r} (dtype {array.dtype})")
    return array.astype(np.float64, copy=False)


def length_as_time_limit(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` of `SMAArm-v0` with an ``episode_seconds`` turned into ``max_episode_steps``
    (round(seconds / dt) steps), the length gym.make's TimeLimit and make_vec understand, so
    that the episode length is given once."""
    kwargs = dict(kwargs)
    if kwargs.get("episode_seconds") is not None:
        length = {k: kwargs.pop(k) for k in ("episode_seconds", "max_episode_steps") if k in kwargs}
        periods = {k: kwargs[k] for k in ("dt", "sim_dt") if k in kwargs}
        kwargs["max_episode_steps"] = EnvSettings.create(**length, **periods).max_steps
    return kwargs


@dataclasses.dataclass(frozen=True)
class EnvSettings:
    """The validated constructor arguments of `SMAArm-v0` (shared by the scalar and vector envs).

    ``sim_dt`` (s) is ``dt / n_substeps`` exactly; the episode length is ``max_steps`` =
    round(episode_seconds / dt) steps; ``explicit_length``: a length keyword set it (else it is
    the default, DEFAULT_EPISODE_STEPS).
    """

    params: SMAArmParams
    dt: float
    sim_dt: float
    n_substeps: int
    task: str
    episode_seconds: float
    max_steps: int
    explicit_length: bool
    measurement_noise_std: float
    randomize: dict[str, tuple[float, float]]
    reward_weights: RewardWeights
    terminate_on_over_temperature: bool
    render_mode: str | None
    disturbances: Disturbances | None = None
    observe_resistance: bool = False
    resistance_noise_std: float = 2e-3
    reference_governor: bool = False

    @classmethod
    def create(cls, **kwargs: Any) -> EnvSettings:
        """Validate the keywords of `SMAArmEnv` (its defaults where one is missing); raises
        TypeError for an unknown keyword, ValueError for a bad value."""
        bound = inspect.signature(SMAArmEnv.__init__).bind(None, **kwargs)
        bound.apply_defaults()
        return cls._validate(**{k: v for k, v in bound.arguments.items() if k != "self"})

    @classmethod
    def _validate(
        cls, params, dt, sim_dt, task, episode_seconds, measurement_noise_std, randomize, reward,
        terminate_on_over_temperature, render_mode, max_episode_steps=None, disturbances=None,
        observe_resistance=False, resistance_noise_std=2e-3, reference_governor=False,
    ) -> EnvSettings:  # fmt: skip
        params = as_params(params)
        dt = _check_period("dt", dt)
        sim_dt = _check_period("sim_dt", sim_dt)
        if not dt / sim_dt <= MAX_SUBSTEPS:  # also an infinite ratio (sim_dt below 1e-308)
            raise ValueError(f"dt={dt} may be at most {MAX_SUBSTEPS} steps of sim_dt={sim_dt}")
        n_sub = round(dt / sim_dt)
        if n_sub < 1 or abs(n_sub * sim_dt - dt) > 1e-9 * dt:
            raise ValueError(f"dt={dt} must be a whole multiple of sim_dt={sim_dt}")
        if sim_dt > 1e-3 + 1e-12:
            raise ValueError(f"sim_dt must be at most 1e-3 s (docs/model.md §2), got {sim_dt}")
        episode_plant(params, dt / n_sub, REFERENCE_MARGIN_RAD)  # RK4-stable, with a stroke: else ValueError
        if not isinstance(task, str) or task not in TASKS:
            raise ValueError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
        seconds, steps = _episode_length(episode_seconds, max_episode_steps, dt)
        noise = measurement_noise_std
        if not is_real(noise) or not 0 <= noise < math.inf:
            raise ValueError(f"measurement_noise_std must be a finite number >= 0 (rad), got {noise!r}")
        flags = (("observe_resistance", observe_resistance), ("reference_governor", reference_governor))
        for name, flag in flags:
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"{name} must be True or False, got {flag!r}")
        r_noise = resistance_noise_std
        if not is_real(r_noise) or not 0 <= r_noise < math.inf:
            raise ValueError(f"resistance_noise_std must be a finite number >= 0 (Ω), got {r_noise!r}")
        randomize = check_randomize(randomize, params, dt / n_sub, REFERENCE_MARGIN_RAD)
        weights = as_reward_weights(reward)
        if render_mode is not None and not (isinstance(render_mode, str) and render_mode in RENDER_MODES):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(terminate_on_over_temperature, (bool, np.bool_)):
            raise TypeError(
                f"terminate_on_over_temperature must be True or False, got {terminate_on_over_temperature!r}"
            )
        return cls(
            params=params,
            dt=dt,
            sim_dt=dt / n_sub,
            n_substeps=n_sub,
            task=task,
            episode_seconds=seconds,
            max_steps=steps,
            explicit_length=episode_seconds is not None or max_episode_steps is not None,
            measurement_noise_std=float(noise),
            randomize=randomize,
            reward_weights=weights,
            terminate_on_over_temperature=bool(terminate_on_over_temperature),
            render_mode=render_mode,
            disturbances=check_disturbances(disturbances, dt, params.T_amb),
            observe_resistance=bool(observe_resistance),
            resistance_noise_std=float(r_noise),
            reference_governor=bool(reference_governor),
        )

    def with_time_limit(self, max_episode_steps: int | None) -> EnvSettings:
        """These settings with episodes also ended after ``max_episode_steps`` (None: unchanged),
        as gymnasium's TimeLimit ends them: the shorter of it and an explicit length, else it."""
        if max_episode_steps is None:
            return self
        limit = check_steps("max_episode_steps", max_episode_steps)
        if self.explicit_length and self.max_steps <= limit:
            return self
        seconds = limit * self.dt
        return dataclasses.replace(self, episode_seconds=seconds, max_steps=limit, explicit_length=True)


@dataclasses.dataclass(frozen=True)
class Episode:
    """What a reset draws: the episode's parameters, start state and reference, and noise stream.

    ``state`` [θ, ω, T, σ, ξ] and ``memories`` [ξ_M, ξ_A] are fresh arrays owned by the caller;
    ``ref_values[k]`` is θ_ref (rad) at step k = 0 … max_steps; ``task_seed`` drew the task's
    reference (None for a reference from the reset options); ``requested_values``, with the
    reference governor, is θ_ref before its clip (None without).
    """

    params: SMAArmParams
    core: np.ndarray
    reachable: np.ndarray
    state: np.ndarray
    memories: np.ndarray
    reference: Reference
    ref_values: np.ndarray
    noise_rng: np.random.Generator
    task_seed: int | None = None
    requested_values: np.ndarray | None = None


def _time_limit_around(env: gym.Env) -> int | None:
    """The ``max_episode_steps`` of the gymnasium TimeLimit whose call (its reset or step) is on the
    stack around ``env``'s, the one gym.make put around it (None: no TimeLimit wraps this call).
    A wrapper cannot be seen from the env it wraps, but its frame can."""
    frame = sys._getframe(1)
    while frame is not None:
        caller = frame.f_locals.get("self")
        if isinstance(caller, gym.wrappers.TimeLimit) and caller.unwrapped is env:
            return int(caller._max_episode_steps)
        frame = frame.f_back
    return None


def observation_space(observe_resistance: bool) -> spaces.Box:
    """The env's observation space: [θ_measured, θ_ref] (rad), and the measured resistance (Ω)
    with ``observe_resistance``."""
    if not observe_resistance:
        return spaces.Box(-np.pi, np.pi, shape=(2,), dtype=np.float32)
    low = np.array([-np.pi, -np.pi, 0.0], dtype=np.float32)
    high = np.array([np.pi, np.pi, np.inf], dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def resistance_stream(noise_rng: np.random.Generator) -> np.random.Generator:
    """The resistance sensor's noise stream of an episode: a child of its measurement-noise stream
    (spawned: the angle's draws stay as they are)."""
    return noise_rng.spawn(1)[0]


def check_reset_options(options: dict[str, Any] | None) -> dict[str, Any]:
    """``options`` (or {}) after checking that it is a dict naming only 'state' and 'reference'."""
    options = {} if options is None else options
    if not isinstance(options, Mapping):
        raise TypeError(f"reset options must be a dict (or None), got {options!r}")
    unknown = sorted(set(options) - {"state", "reference"})
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; expected 'state' and/or 'reference'")
    return options


def new_episode(
    settings: EnvSettings,
    np_random: np.random.Generator,
    base_core: np.ndarray,
    base_reachable: np.ndarray,
    options: dict[str, Any] | None,
) -> Episode:
    """Draw one episode from ``np_random``: three child seeds, for the parameter draw, the
    reference and the measurement noise. Without ``settings.randomize`` the episode runs on
    ``settings.params`` with their precomputed ``base_core`` and ``base_reachable``.
    """
    options = check_reset_options(options)
    param_seed, task_seed, noise_seed = np_random.integers(0, 2**63, size=3)
    p, core, reachable = settings.params, base_core, base_reachable
    if settings.randomize:
        rng = np.random.default_rng(param_seed)
        box, margin = settings.randomize, REFERENCE_MARGIN_RAD
        p, reachable = draw_params(settings.params, box, settings.sim_dt, margin, rng)
        core = p.plant_vector()

    x = check_state(options["state"], p, settings.sim_dt) if "state" in options else p.cold_state()
    mem = physics.initial_memories(x, core)

    if "reference" in options and isinstance(options["reference"], Reference):
        reference = options["reference"]  # a whole profile θ_ref(t)
    elif "reference" in options:
        expected = "a finite angle in [-pi, pi] rad (the bounds of the observation space)"
        ref = checked_real(
            "options['reference']", options["reference"], lambda r: abs(r) <= math.pi, expected
        )
        reference = Reference.constant(ref)
    else:
        rng = np.random.default_rng(task_seed)
        reference = make_reference(settings.task, rng, reachable, p.theta_cold, settings.episode_seconds)
    times = np.arange(settings.max_steps + 1) * settings.dt
    requested = None
    if settings.reference_governor:
        reference = reference.clipped(*steady_range(p))
        requested = reference.requested(times)
    ref_values = reference(times)
    drawn = None if "reference" in options else int(task_seed)
    noise_rng = np.random.default_rng(noise_seed)
    return Episode(p, core, reachable, x, mem, reference, ref_values, noise_rng, drawn, requested)


class SMAArmEnv(gym.Env):
    """
    ## Description

    A lightweight 1-DOF arm turned by one biased Shape Memory Alloy (Nitinol, Flexinol 0.020" LT)
    wire against a torsion spring and gravity (Quintanar-Guzmán et al., *Observer design for
    Lightweight Robotic arm actuated by SMA wire*). Joule heating makes the wire contract
    (martensite → austenite) and lift the arm; it falls back as the wire cools by natural
    convection, which is slow (≈ 20 s from the top to mid-stroke) and cannot be forced. The
    transformation is hysteretic (≈ 26 °C wide) with minor loops. Only the angle is measured;
    wire temperature T, stress σ and martensite fraction ξ are hidden. The plant follows
    `docs/model.md` §2 (Liang–Rogers kinetics, RK4 at `sim_dt`).

    ## Action Space

    `Box(0, V_max, (1,), float32)`: the wire voltage (V). Values outside are clipped (see
    `info["voltage"]`); any real dtype is read as a float64 (np.longdouble too); NaN/inf or a
    shape other than (1,) raise `ValueError`, an action that is not numbers (strings, bools,
    None, a dict) `TypeError`.

    | Num | Action  | Min | Max         |
    |-----|---------|-----|-------------|
    | 0   | voltage | 0.0 | V_max = 5.0 |

    ## Observation Space

    `Box(-π, π, (2,), float32)`:

    | Num | Observation                                 | Unit |
    |-----|---------------------------------------------|------|
    | 0   | measured angle θ + w, w ~ N(0, noise_std²)  | rad  |
    | 1   | reference angle θ_ref                       | rad  |

    With `observe_resistance=True`, `Box([-π, -π, 0], [π, π, inf], (3,), float32)`: a third
    entry, the wire's measured resistance R(ξ) + v, v ~ N(0, resistance_noise_std²) (Ω, at least
    0; R(ξ) = l0 (r_A + ξ (r_M − r_A)), constant unless `params.resistivity_ratio` ≠ 1, e.g.
    `SMAArmParams.preset("flexinol-0.020-lt")`), as self-sensing SMA loops feed it back.

    `info` holds the true state `"state"` = [θ (rad), ω (rad/s), T (°C), σ (Pa), ξ],
    `"martensite_rate"` (mean ξ̇ over the step, 1/s), `"reference"`, `"voltage"` (applied),
    `"time"` (s), `"over_temperature"` (T > T_max), `"over_stress"` (σ > sigma_max, the
    episode's recommended maximum wire stress) and `"cost"`, the step's constraint cost in
    Safety-Gymnasium's convention: [T > T_max] + [σ > sigma_max] (0, 1 or 2), for constrained RL
    (a Lagrangian method keeps its episode sum under a budget).

    ## Rewards

    r = w_t (1 − min(|θ − θ_ref| / scale, 1)) − w_p (V/V_max)²
        − w_T clip((T − T_max + band)/band, 0, 1) − w_term·[terminated],
    with `RewardWeights` defaults w_t = 1, scale = 0.25 rad, w_p = 0.05, w_T = 1, band = 20 °C,
    w_term = 100. The tracking term is positive, so ending early never pays.

    ## Starting State

    The cold equilibrium: θ = −0.35 rad, ω = 0, T = T_amb, σ ≈ 99.9 MPa, ξ = 1; or
    `options["state"]`: θ in [−π, π], |ω| ≤ 2π/sim_dt, T above −273.15 °C, ξ in [0, 1] and σ on
    the integrated constitutive law σ_c − E (r/l0)(θ − θ_c) + Ω (ξ − 1) + Θ (T − T_amb) of the
    episode's parameters (`sma_gym.statics.constitutive_stress`) within 1 kPa, else `ValueError`.

    With `randomize`, the parameters are drawn first, by bounded rejection sampling: every field
    of the box uniformly (sorted field order, one draw each, from the parameter seed), redrawn
    until the set is a valid plant (`SMAArmParams` accepts it, RK4 at `sim_dt` is stable on it,
    its stroke is non-empty), at most 2000 times. The episode parameters are thus uniform over the
    valid part of the box and the same for the same seed. The constructor refuses a box of which
    fewer than 5 % of 200 fixed-seed draws are valid, naming the failing conditions and fields.

    ## Episode End

    Terminated when T > T_max (120 °C) if `terminate_on_over_temperature`. Truncated at the
    episode length, one for every task: 5000 steps (50 s at dt = 0.01 s) by default, which the
    registered spec carries (`env.spec.max_episode_steps`). Through `gym.make`, give another
    length as `gym.make(id, max_episode_steps=N)`: gym.make's TimeLimit then ends the episode, and
    the env, given no length keyword, does not truncate by itself (its reference is drawn as far
    as the episode runs; `max_episode_steps=-1` gives endless episodes). A length keyword passed
    through `gym.make` also truncates the env there; a TimeLimit shorter than it ends the episode
    first (a warning says so on the first reset: `gym.make(id, episode_seconds=150)` keeps the
    spec's 5000 steps, `gym.make(id, episode_seconds=150, max_episode_steps=15000)` runs 150 s).

    ## Arguments

    `params` (SMAArmParams or dict of overrides), `dt` (control period, 0.01 s), `sim_dt`
    (RK4 step, 0.001 s; dt must be a whole multiple; every plant mode must satisfy
    |λ| ≤ 2.785/(2 sim_dt), see `sma_gym.statics.check_integrable`), `task` ("steps",
    "setpoint", "sine", "hold"), `max_episode_steps` and `episode_seconds` (the episode length
    in steps of dt or in s: one length, give one or two that agree, else ValueError; default
    5000 steps, see Episode End), `measurement_noise_std` (1e-3 rad), `randomize` ({field:
    (low, high)} pairs of real numbers, low ≤ high, drawn at each reset as in Starting State),
    `reward` (RewardWeights or dict), `terminate_on_over_temperature` (True), `render_mode`
    ("rgb_array", 400×400 px frames at `metadata["render_fps"]` = 1/dt, so videos play in real
    time; `gym.make` adds "human" and "rgb_array_list"), `disturbances` (a list of dicts: an
    external torque step, impulse or white noise on the joint, a supply sag, a sensor-bias drift,
    a step or a drift of the room's temperature, see `sma_gym.disturbances`; then
    `info["disturbance"]` = [τ_ext over the last step (N m), supply factor over it, sensor bias of
    this observation (rad), the room's rise over T_amb over it (°C)]), `reference_governor`
    (False; True clips every reference to the angles the episode's plant holds at rest with the
    wire at or below T_max, `sma_gym.reach.steady_range`; then `info["reference_requested"]`,
    the reference before the clip (rad), and `info["reference_governed"]`, whether it was
    clipped; the observation and the reward carry the clipped one). Reset options:
    `{"state": [θ, ω, T, σ, ξ]}`, `{"reference": θ_ref}` (a constant reference in [−π, π] rad
    for the episode, or a `sma_gym.Reference` profile). `observe_resistance` (False) and
    `resistance_noise_std` (2e-3 Ω): the resistance sensor of the Observation Space.

    Random streams: each reset draws three child seeds from `self.np_random`, one for the
    parameter draw, one for the reference and one for the measurement noise, then one per
    white-noise disturbance; the resistance sensor's noise is a child spawned from the
    measurement noise's stream, so observing it leaves every other draw as it was.

    ## Version History

    * v0: initial version. Its default episode became one length for every task, 5000 steps
      carried by the spec, with the `max_episode_steps` keyword (it had been per task, steps
      50 s, sine 60 s, setpoint and hold 20 s, and the spec had none). The hysteresis then gained
      return-point memory (docs/model.md §2): trajectories that close no minor loop are unchanged,
      those that do differ (a ripple holds the arm instead of walking it); `observe_resistance`,
      `resistivity_ratio` and `latent_heat` were added, off by default, and `info["cost"]`.
    """

    # render_fps: one frame per control period (1/dt; the instance's copy has its own dt)
    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 100.0}

    def __init__(
        self,
        params: SMAArmParams | Mapping[str, Any] | None = None,
        dt: float = 0.01,
        sim_dt: float = 0.001,
        task: str = "steps",
        episode_seconds: float | None = None,
        measurement_noise_std: float = 1e-3,
        randomize: Mapping[str, Any] | None = None,
        reward: RewardWeights | Mapping[str, Any] | None = None,
        terminate_on_over_temperature: bool = True,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        disturbances: list[Mapping[str, Any]] | None = None,
        observe_resistance: bool = False,
        resistance_noise_std: float = 2e-3,
        reference_governor: bool = False,
    ) -> None:
        s = EnvSettings._validate(
            params, dt, sim_dt, task, episode_seconds, measurement_noise_std, randomize, reward,
            terminate_on_over_temperature, render_mode, max_episode_steps=max_episode_steps,
            disturbances=disturbances, observe_resistance=observe_resistance,
            resistance_noise_std=resistance_noise_std, reference_governor=reference_governor,
        )  # fmt: skip
        self.settings = s
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / s.dt}
        self.params, self.dt, self.sim_dt, self.n_substeps = s.params, s.dt, s.sim_dt, s.n_substeps
        self.task, self.episode_seconds, self.max_steps = s.task, s.episode_seconds, s.max_steps
        self.measurement_noise_std, self.randomize = s.measurement_noise_std, s.randomize
        self.reward_weights = s.reward_weights
        self._reward_terms = tuple(getattr(s.reward_weights, name) for name in WEIGHT._fields)
        self.terminate_on_over_temperature = s.terminate_on_over_temperature
        self.render_mode = s.render_mode

        v_max = self.params.V_max
        self.action_space = spaces.Box(0.0, v_max, shape=(1,), dtype=np.float32)
        self.observation_space = observation_space(s.observe_resistance)

        self.episode_params = self.params
        self._base_core = self._core = self.params.plant_vector()
        self._base_reachable = self._reachable = reachable_range(self.params, REFERENCE_MARGIN_RAD)
        self._x = self.params.cold_state()
        self._mem = physics.initial_memories(self._x, self._core)
        self._noise_rng: np.random.Generator | None = None
        self._noise = np.zeros(2 * NOISE_CHUNK)  # two blocks of draws (sma_gym.env_kernel)
        self._noise_draws = self._noise.tolist()  # the same as floats, which the step reads faster
        self._resistance_rng: np.random.Generator | None = None  # with observe_resistance
        self._resistance_noise = np.zeros(2 * NOISE_CHUNK)
        self._k = 0
        self._reference = Reference.constant(self.params.theta_cold)
        self._ref_values = np.zeros(1)
        self._requested_values: np.ndarray | None = None  # with the reference governor
        self._ref_row = 0  # the reference table's row of the present step
        self._task_seed: int | None = None
        self._truncate_at = s.max_steps  # the step this env truncates at (NO_TRUNCATION: TimeLimit's)
        self._voltage = 0.0
        self._xi_rate = 0.0
        self._disturbance = None if s.disturbances is None else DisturbanceDriver(s.disturbances, 1)

    # ------------------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The true plant state [θ, ω, T, σ, ξ] (a copy)."""
        return self._x.copy()

    @property
    def reference(self) -> Reference:
        """This episode's reference θ_ref(t)."""
        return self._reference

    @property
    def reachable(self) -> np.ndarray:
        """[low, high] (rad): the reference range of this episode's parameters."""
        return self._reachable.copy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._truncate_at = self._own_limit(first_reset=self._noise_rng is None)
        episode = new_episode(self.settings, self.np_random, self._base_core, self._base_reachable, options)
        self.episode_params, self._core, self._reachable = episode.params, episode.core, episode.reachable
        self._x, self._mem = episode.state, episode.memories
        self._reference, self._ref_values = episode.reference, episode.ref_values
        self._requested_values = episode.requested_values
        self._noise_rng, self._task_seed = episode.noise_rng, episode.task_seed
        fill_noise(self._noise, self._noise_rng)
        self._noise_draws = self._noise.tolist()
        if self.settings.observe_resistance:
            self._resistance_rng = resistance_stream(self._noise_rng)
            fill_noise(self._resistance_noise, self._resistance_rng)
        if self._disturbance is not None:  # its child seeds after the episode's three
            self._core = self._core.copy()  # the slots change per step: never the shared nominal vector
            self._disturbance.reset_arm(0, self.np_random, self._core)
        self._k = 0
        self._voltage = 0.0
        self._xi_rate = 0.0
        ref = self._reference_now()
        return self._observation(ref), self._info(ref)

    def step(self, action):
        if self._noise_rng is None:
            raise RuntimeError("SMAArmEnv.step() called before reset(); call reset() first")
        voltage = self._applied_voltage(action)
        self._voltage = voltage
        x, p = self._x, self.episode_params
        if self._disturbance is not None:
            self._disturbance.before_step(np.array([self._k]), self._core[None])
        self._xi_rate = physics.advance(x, self._mem, voltage, self.n_substeps, self.sim_dt, self._core)
        self._k = k = self._k + 1
        state = x.tolist()  # plain floats: the rules below run faster on them than on numpy scalars
        finite, terminated, truncated = step_flags(
            state, k, p.T_max, self._truncate_at, self.terminate_on_over_temperature
        )
        if not finite:
            raise RuntimeError(f"the plant state became non-finite: {x!r} after V={voltage}")
        if k % NOISE_CHUNK == 0:
            refill_noise(self._noise, self._noise_rng, k)
            self._noise_draws = self._noise.tolist()
            if self._resistance_rng is not None:
                refill_noise(self._resistance_noise, self._resistance_rng, k)
        if self._disturbance is not None:
            self._disturbance.after_step(np.array([k]), np.ones(1, dtype=np.bool_))
        terminated = bool(terminated)
        ref = self._reference_now()
        error = state[0] - ref
        reward = reward_value(error, voltage, state[2], terminated, *self._reward_terms, p.V_max, p.T_max)
        return self._observation(ref), reward, terminated, truncated, self._info(ref)

    # ------------------------------------------------------------------------------------
    def _applied_voltage(self, action) -> float:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.char in "efd":
            v = action.item(0)  # float16/32/64, the common case: a float without the float64 copy
        else:
            expected = f"a numeric array of shape (1,): the voltage in V, in [0, {self.episode_params.V_max}]"
            a = real_array(action, "action", expected)
            if a.shape != (1,):
                raise ValueError(f"action must be {expected}; got shape {a.shape}: {action!r}")
            v = float(a[0])
        if not math.isfinite(v):
            raise ValueError(
                f"action must be a finite voltage in [0, {self.episode_params.V_max}] V, got {v}"
            )
        return min(max(v, 0.0), self.episode_params.V_max)

    def _own_limit(self, first_reset: bool) -> int:
        """The step this env truncates at: its episode length, or NO_TRUNCATION when gym.make built it
        (``spec`` set) without a length keyword, so that gym.make's TimeLimit alone ends episodes.
        Warns on the first reset when a TimeLimit around it (`_time_limit_around`) ends episodes
        before its own length."""
        s = self.settings
        if self.spec is None:
            return s.max_steps
        if not s.explicit_length:
            return NO_TRUNCATION
        limit = _time_limit_around(self) if first_reset else None
        if limit is not None and s.max_steps > limit:
            gym.logger.warn(
                f"{self.spec.id}: the env's episode_seconds / max_episode_steps ask for {s.max_steps} "
                f"steps ({s.episode_seconds:g} s), but the TimeLimit around it ends episodes after {limit}; "
                f"give the length once, as gym.make(..., max_episode_steps={s.max_steps})"
            )
        return s.max_steps

    def _reference_now(self) -> float:
        """θ_ref (rad) at the present step: held at its last value past the env's own truncation,
        drawn further when an episode that TimeLimit ends outgrows the drawn horizon."""
        k = self._k
        if k >= len(self._ref_values):
            if self._truncate_at == NO_TRUNCATION:
                self._extend_reference(k)
            else:
                k = reference_index(k, len(self._ref_values) - 1)
        self._ref_row = k
        return self._ref_values.item(k)

    def _extend_reference(self, k: int) -> None:
        """Redraw the task's reference from its seed for a horizon doubled until it covers step
        ``k``; it extends the shorter draw (sma_gym.tasks). A reset-option reference is a
        function of t already."""
        steps = len(self._ref_values) - 1
        while steps < k:
            steps *= 2
        if self._task_seed is not None:
            rng = np.random.default_rng(self._task_seed)
            cold = self.episode_params.theta_cold
            drawn = make_reference(self.task, rng, self._reachable, cold, steps * self.dt)
            self._reference = drawn.clipped(self._reference.low, self._reference.high)
        times = np.arange(steps + 1) * self.dt
        self._ref_values = self._reference(times)
        if self._requested_values is not None:
            self._requested_values = self._reference.requested(times)

    def _observation(self, ref: float) -> np.ndarray:
        theta, bias = self._x.item(0), self._core.item(SLOT.SENSOR_BIAS)  # floats
        measured = observation_of(theta, self._noise_draws, self._k, self.measurement_noise_std, ref, bias)
        if self.settings.observe_resistance:
            std, noise = self.settings.resistance_noise_std, self._resistance_noise
            resistance = measured_resistance(self._x.item(4), noise, self._k, std, self._core)
            return np.array((*measured, resistance), np.float32)
        return np.array(measured, np.float32)

    def _info(self, ref: float) -> dict[str, Any]:
        x, p = self._x, self.episode_params
        hot, stressed = x.item(2) > p.T_max, x.item(3) > p.sigma_max
        info = {
            "state": x.copy(),
            "martensite_rate": self._xi_rate,
            "reference": ref,
            "voltage": self._voltage,
            "time": self._k * self.dt,
            "over_temperature": hot,
            "over_stress": stressed,
            "cost": float(hot) + float(stressed),
        }
        if self._disturbance is not None:
            info["disturbance"] = self._disturbance.values[0].copy()
        if self._requested_values is not None:
            requested = self._requested_values.item(self._ref_row)
            info["reference_requested"], info["reference_governed"] = requested, requested != ref
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sma_gym.render import render_arm

        ref = self._reference_now()
        return render_arm(self._x[0], ref, self._x[2], self.episode_params)
