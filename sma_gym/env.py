"""`SMAArm-v0`: the SMA-wire actuated arm as a Gymnasium environment."""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sma_gym import physics
from sma_gym.params import SMAArmParams, as_params
from sma_gym.rewards import RewardWeights, as_reward_weights, step_reward
from sma_gym.statics import reachable_range
from sma_gym.tasks import TASK_SECONDS, TASKS, Reference, make_reference

__all__ = ["EnvSettings", "Episode", "SMAArmEnv", "new_episode"]

NOISE_CHUNK = 256  # measurement noise is drawn in blocks of this many steps
REFERENCE_MARGIN_RAD = 0.05
RENDER_MODES = ("rgb_array",)


def _check_period(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < math.inf:
        raise ValueError(f"{name} must be a finite number of seconds > 0, got {value!r}")
    return float(value)


def check_randomize(randomize: Mapping[str, Any] | None) -> dict[str, tuple[float, float]]:
    """Validate ``{field: (low, high)}`` uniform ranges of `SMAArmParams` fields."""
    if randomize is None:
        return {}
    if not isinstance(randomize, Mapping):
        raise TypeError(f"randomize must be a dict of field -> (low, high), got {randomize!r}")
    names = {f.name for f in dataclasses.fields(SMAArmParams)}
    ranges = {}
    for name in sorted(randomize):
        if name not in names:
            raise ValueError(f"randomize names unknown SMAArmParams field {name!r}")
        try:
            low, high = (float(v) for v in randomize[name])
        except (TypeError, ValueError):
            raise ValueError(
                f"randomize[{name!r}] must be a (low, high) pair, got {randomize[name]!r}"
            ) from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"randomize[{name!r}] must be finite with low <= high, got {(low, high)}")
        ranges[name] = (low, high)
    return ranges


@dataclasses.dataclass(frozen=True)
class EnvSettings:
    """The validated constructor arguments of `SMAArm-v0` (shared by the scalar and vector envs).

    ``sim_dt`` (s) is ``dt / n_substeps`` exactly; ``max_steps`` = round(episode_seconds / dt).
    """

    params: SMAArmParams
    dt: float
    sim_dt: float
    n_substeps: int
    task: str
    episode_seconds: float
    max_steps: int
    measurement_noise_std: float
    randomize: dict[str, tuple[float, float]]
    reward_weights: RewardWeights
    terminate_on_over_temperature: bool
    render_mode: str | None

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
        terminate_on_over_temperature, render_mode,
    ) -> EnvSettings:  # fmt: skip
        params = as_params(params)
        dt = _check_period("dt", dt)
        sim_dt = _check_period("sim_dt", sim_dt)
        n_sub = round(dt / sim_dt)
        if n_sub < 1 or abs(n_sub * sim_dt - dt) > 1e-9 * dt:
            raise ValueError(f"dt={dt} must be a whole multiple of sim_dt={sim_dt}")
        if sim_dt > 1e-3 + 1e-12:
            raise ValueError(f"sim_dt must be at most 1e-3 s (MODEL.md §2), got {sim_dt}")
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
        seconds = (
            TASK_SECONDS[task]
            if episode_seconds is None
            else _check_period("episode_seconds", episode_seconds)
        )
        noise = measurement_noise_std
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise < math.inf:
            raise ValueError(f"measurement_noise_std must be a finite number >= 0 (rad), got {noise!r}")
        randomize = check_randomize(randomize)
        weights = as_reward_weights(reward)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        return cls(
            params=params,
            dt=dt,
            sim_dt=dt / n_sub,
            n_substeps=n_sub,
            task=task,
            episode_seconds=seconds,
            max_steps=max(1, round(seconds / dt)),
            measurement_noise_std=float(noise),
            randomize=randomize,
            reward_weights=weights,
            terminate_on_over_temperature=bool(terminate_on_over_temperature),
            render_mode=render_mode,
        )


@dataclasses.dataclass(frozen=True)
class Episode:
    """What a reset draws: the episode's parameters, start state and reference, and noise stream.

    ``state`` [θ, ω, T, σ, ξ] and ``memories`` [ξ_M, ξ_A] are fresh arrays owned by the caller;
    ``ref_values[k]`` is θ_ref (rad) at step k = 0 … max_steps.
    """

    params: SMAArmParams
    core: np.ndarray
    reachable: np.ndarray
    state: np.ndarray
    memories: np.ndarray
    reference: Reference
    ref_values: np.ndarray
    noise_rng: np.random.Generator


def check_reset_options(options: dict[str, Any] | None) -> dict[str, Any]:
    """``options`` (or {}) after checking that it names only 'state' and 'reference'."""
    options = {} if options is None else options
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
        draws = {name: rng.uniform(lo, hi) for name, (lo, hi) in settings.randomize.items()}
        p = settings.params.replace(**draws)
        core = p.core_vector()
        reachable = reachable_range(p, REFERENCE_MARGIN_RAD)

    if "state" in options:
        x = np.array(options["state"], dtype=np.float64)
        if x.shape != (5,) or not np.isfinite(x).all() or not 0.0 <= x[4] <= 1.0:
            raise ValueError(
                f"options['state'] must be 5 finite numbers [θ, ω, T, σ, ξ] with ξ in [0, 1], "
                f"got {options['state']!r}"
            )
    else:
        x = p.cold_state()
    mem = physics.initial_memories(x, core)

    if "reference" in options and isinstance(options["reference"], Reference):
        reference = options["reference"]  # a whole profile θ_ref(t)
    elif "reference" in options:
        ref = options["reference"]
        if isinstance(ref, bool) or not isinstance(ref, (int, float, np.floating)) or not math.isfinite(ref):
            raise ValueError(f"options['reference'] must be a finite angle in rad, got {ref!r}")
        reference = Reference.constant(float(ref))
    else:
        rng = np.random.default_rng(task_seed)
        reference = make_reference(settings.task, rng, reachable, p.theta_cold, settings.episode_seconds)
    ref_values = reference(np.arange(settings.max_steps + 1) * settings.dt)
    return Episode(p, core, reachable, x, mem, reference, ref_values, np.random.default_rng(noise_seed))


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
    `MODEL.md` §2 (Liang–Rogers kinetics, RK4 at `sim_dt`).

    ## Action Space

    `Box(0, V_max, (1,), float32)`: the wire voltage (V). Values outside are clipped (see
    `info["voltage"]`); NaN/inf or a shape other than (1,) raise `ValueError`.

    | Num | Action  | Min | Max         |
    |-----|---------|-----|-------------|
    | 0   | voltage | 0.0 | V_max = 5.0 |

    ## Observation Space

    `Box(-π, π, (2,), float32)`:

    | Num | Observation                                 | Unit |
    |-----|---------------------------------------------|------|
    | 0   | measured angle θ + w, w ~ N(0, noise_std²)  | rad  |
    | 1   | reference angle θ_ref                       | rad  |

    `info` holds the true state `"state"` = [θ (rad), ω (rad/s), T (°C), σ (Pa), ξ],
    `"martensite_rate"` (mean ξ̇ over the step, 1/s), `"reference"`, `"voltage"` (applied),
    `"time"` (s) and `"over_temperature"` (T > T_max).

    ## Rewards

    r = w_t (1 − min(|θ − θ_ref| / scale, 1)) − w_p (V/V_max)²
        − w_T clip((T − T_max + band)/band, 0, 1) − w_term·[terminated],
    with `RewardWeights` defaults w_t = 1, scale = 0.25 rad, w_p = 0.05, w_T = 1, band = 20 °C,
    w_term = 100. The tracking term is positive, so ending early never pays.

    ## Starting State

    The cold equilibrium: θ = −0.35 rad, ω = 0, T = T_amb, σ ≈ 99.9 MPa, ξ = 1; or
    `options["state"]`. With `randomize`, the parameters are drawn first.

    ## Episode End

    Terminated when T > T_max (120 °C) if `terminate_on_over_temperature`; truncated after
    `episode_seconds`.

    ## Arguments

    `params` (SMAArmParams or dict of overrides), `dt` (control period, 0.01 s), `sim_dt`
    (RK4 step, 0.001 s; dt must be a whole multiple), `task` ("steps", "setpoint", "sine",
    "hold"), `episode_seconds` (None: the task's default, steps 50 s, sine 60 s, setpoint and
    hold 20 s), `measurement_noise_std` (1e-3 rad), `randomize` ({field: (low, high)} drawn
    uniformly at each reset), `reward` (RewardWeights or dict), `terminate_on_over_temperature`
    (True), `render_mode` ("rgb_array"). Reset options: `{"state": [θ, ω, T, σ, ξ]}`,
    `{"reference": θ_ref}` (a constant reference for the episode, or a `sma_gym.Reference` profile).

    Random streams: each reset draws three child seeds from `self.np_random`, one for the
    parameter draw, one for the reference and one for the measurement noise.

    ## Version History

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 30}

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
    ) -> None:
        s = EnvSettings._validate(
            params, dt, sim_dt, task, episode_seconds, measurement_noise_std, randomize, reward,
            terminate_on_over_temperature, render_mode,
        )  # fmt: skip
        self.settings = s
        self.params, self.dt, self.sim_dt, self.n_substeps = s.params, s.dt, s.sim_dt, s.n_substeps
        self.task, self.episode_seconds, self.max_steps = s.task, s.episode_seconds, s.max_steps
        self.measurement_noise_std, self.randomize = s.measurement_noise_std, s.randomize
        self.reward_weights = s.reward_weights
        self.terminate_on_over_temperature = s.terminate_on_over_temperature
        self.render_mode = s.render_mode

        v_max = self.params.V_max
        self.action_space = spaces.Box(0.0, v_max, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.pi, np.pi, shape=(2,), dtype=np.float32)

        self.episode_params = self.params
        self._base_core = self._core = self.params.core_vector()
        self._base_reachable = self._reachable = reachable_range(self.params, REFERENCE_MARGIN_RAD)
        self._x = self.params.cold_state()
        self._mem = physics.initial_memories(self._x, self._core)
        self._noise_rng: np.random.Generator | None = None
        self._noise = np.zeros(NOISE_CHUNK)
        self._k = 0
        self._reference = Reference.constant(self.params.theta_cold)
        self._ref_values = np.zeros(1)
        self._voltage = 0.0
        self._xi_rate = 0.0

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
        episode = new_episode(self.settings, self.np_random, self._base_core, self._base_reachable, options)
        self.episode_params, self._core, self._reachable = episode.params, episode.core, episode.reachable
        self._x, self._mem = episode.state, episode.memories
        self._reference, self._ref_values = episode.reference, episode.ref_values
        self._noise_rng = episode.noise_rng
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
        self._xi_rate = physics.advance(self._x, self._mem, voltage, self.n_substeps, self.sim_dt, self._core)
        self._k += 1
        x = self._x
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2]) and math.isfinite(x[3])):
            raise RuntimeError(f"the plant state became non-finite: {x!r} after V={voltage}")
        p = self.episode_params
        over = x[2] > p.T_max
        terminated = bool(over and self.terminate_on_over_temperature)
        truncated = self._k >= self.max_steps
        ref = self._reference_now()
        error = x[0] - ref
        reward = step_reward(error, voltage, x[2], terminated, self.reward_weights, p.V_max, p.T_max)
        return self._observation(ref), reward, terminated, truncated, self._info(ref)

    # ------------------------------------------------------------------------------------
    def _applied_voltage(self, action) -> float:
        if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
            v = float(action[0])  # the common case, without the float64 copy (same value)
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.shape != (1,):
                raise ValueError(
                    f"action must have shape (1,) (voltage in V), got shape {a.shape}: {action!r}"
                )
            v = float(a[0])
        if not math.isfinite(v):
            raise ValueError(
                f"action must be a finite voltage in [0, {self.episode_params.V_max}] V, got {v}"
            )
        return min(max(v, 0.0), self.episode_params.V_max)

    def _measurement_noise(self) -> float:
        i = self._k % NOISE_CHUNK
        if i == 0:
            self._noise = self._noise_rng.standard_normal(NOISE_CHUNK)
        return self.measurement_noise_std * self._noise[i]

    def _reference_now(self) -> float:
        """θ_ref (rad) at the present step (held at the last value past truncation)."""
        return float(self._ref_values[min(self._k, self.max_steps)])

    def _observation(self, ref: float) -> np.ndarray:
        theta = self._x[0] + self._measurement_noise()
        # Clipping to [-π, π] before the float32 cast gives the same float32 as clipping after.
        pi = math.pi
        return np.array([min(max(theta, -pi), pi), min(max(ref, -pi), pi)], dtype=np.float32)

    def _info(self, ref: float) -> dict[str, Any]:
        return {
            "state": self._x.copy(),
            "martensite_rate": self._xi_rate,
            "reference": ref,
            "voltage": self._voltage,
            "time": self._k * self.dt,
            "over_temperature": bool(self._x[2] > self.episode_params.T_max),
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sma_gym.render import render_arm

        ref = self._reference_now()
        return render_arm(self._x[0], ref, self._x[2], self.episode_params)
