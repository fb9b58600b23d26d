"""`SMAArm-v0`: the SMA-wire actuated arm as a Gymnasium environment."""

from __future__ import annotations

import dataclasses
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

__all__ = ["SMAArmEnv"]

NOISE_CHUNK = 256  # measurement noise is drawn in blocks of this many steps
REFERENCE_MARGIN_RAD = 0.05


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
    `{"reference": θ_ref}` (a constant reference for the episode).

    Random streams: each reset draws three child seeds from `self.np_random`, one for the
    parameter draw, one for the reference and one for the measurement noise.

    ## Version History

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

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
        self.params = as_params(params)
        self.dt = _check_period("dt", dt)
        sim_dt = _check_period("sim_dt", sim_dt)
        n_sub = round(self.dt / sim_dt)
        if n_sub < 1 or abs(n_sub * sim_dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(f"dt={dt} must be a whole multiple of sim_dt={sim_dt}")
        if sim_dt > 1e-3 + 1e-12:
            raise ValueError(f"sim_dt must be at most 1e-3 s (MODEL.md §2), got {sim_dt}")
        self.sim_dt, self.n_substeps = self.dt / n_sub, n_sub
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; expected one of {sorted(TASKS)}")
        self.task = task
        seconds = (
            TASK_SECONDS[task]
            if episode_seconds is None
            else _check_period("episode_seconds", episode_seconds)
        )
        self.episode_seconds = seconds
        self.max_steps = max(1, round(seconds / self.dt))
        noise = measurement_noise_std
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise < math.inf:
            raise ValueError(f"measurement_noise_std must be a finite number >= 0 (rad), got {noise!r}")
        self.measurement_noise_std = float(noise)
        self.randomize = check_randomize(randomize)
        self.reward_weights = as_reward_weights(reward)
        self.terminate_on_over_temperature = bool(terminate_on_over_temperature)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode

        v_max = self.params.V_max
        self.action_space = spaces.Box(0.0, v_max, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.pi, np.pi, shape=(2,), dtype=np.float32)

        self.episode_params = self.params
        self._core = self.params.core_vector()
        self._reachable = reachable_range(self.params, REFERENCE_MARGIN_RAD)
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
        options = {} if options is None else options
        unknown = sorted(set(options) - {"state", "reference"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; expected 'state' and/or 'reference'")
        param_seed, task_seed, noise_seed = self.np_random.integers(0, 2**63, size=3)
        if self.randomize:
            rng = np.random.default_rng(param_seed)
            draws = {name: rng.uniform(lo, hi) for name, (lo, hi) in self.randomize.items()}
            self.episode_params = self.params.replace(**draws)
            self._core = self.episode_params.core_vector()
            self._reachable = reachable_range(self.episode_params, REFERENCE_MARGIN_RAD)
        p = self.episode_params

        if "state" in options:
            x = np.array(options["state"], dtype=np.float64)
            if x.shape != (5,) or not np.isfinite(x).all() or not 0.0 <= x[4] <= 1.0:
                raise ValueError(
                    f"options['state'] must be 5 finite numbers [θ, ω, T, σ, ξ] with ξ in [0, 1], "
                    f"got {options['state']!r}"
                )
        else:
            x = p.cold_state()
        self._x = x
        self._mem = physics.initial_memories(x, self._core)

        if "reference" in options:
            ref = options["reference"]
            if (
                isinstance(ref, bool)
                or not isinstance(ref, (int, float, np.floating))
                or not math.isfinite(ref)
            ):
                raise ValueError(f"options['reference'] must be a finite angle in rad, got {ref!r}")
            self._reference = Reference.constant(float(ref))
        else:
            rng = np.random.default_rng(task_seed)
            self._reference = make_reference(
                self.task, rng, self._reachable, p.theta_cold, self.episode_seconds
            )
        self._ref_values = self._reference(np.arange(self.max_steps + 1) * self.dt)

        self._noise_rng = np.random.default_rng(noise_seed)
        self._k = 0
        self._voltage = 0.0
        self._xi_rate = 0.0
        return self._observation(), self._info()

    def step(self, action):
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
        error = x[0] - self._ref_values[min(self._k, self.max_steps)]
        reward = step_reward(error, voltage, x[2], terminated, self.reward_weights, p.V_max, p.T_max)
        return self._observation(), reward, terminated, truncated, self._info()

    # ------------------------------------------------------------------------------------
    def _applied_voltage(self, action) -> float:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (1,):
            raise ValueError(f"action must have shape (1,) (voltage in V), got shape {a.shape}: {action!r}")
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

    def _observation(self) -> np.ndarray:
        theta = self._x[0] + self._measurement_noise()
        ref = self._ref_values[min(self._k, self.max_steps)]
        return np.clip(np.array([theta, ref], dtype=np.float32), -np.pi, np.pi)

    def _info(self) -> dict[str, Any]:
        return {
            "state": self._x.copy(),
            "martensite_rate": self._xi_rate,
            "reference": float(self._ref_values[min(self._k, self.max_steps)]),
            "voltage": self._voltage,
            "time": self._k * self.dt,
            "over_temperature": bool(self._x[2] > self.episode_params.T_max),
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from sma_gym.render import render_arm

        ref = float(self._ref_values[min(self._k, self.max_steps)])
        return render_arm(self._x[0], ref, self._x[2], self.episode_params)
