"""The native vector version of `SMAArm-v0`: N arms stepped in one numba call.

``gym.make_vec("sma_gym:SMAArm-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds a :class:`SMAArmVectorEnv`. Arm i behaves exactly like a scalar `SMAArmEnv` with the
same keywords reset with seed ``seed + i``: the episode set-up is the scalar env's own
(:func:`sma_gym.env.new_episode`) and the step runs the same physics and step rules
(:func:`sma_gym.env_kernel.step_batch`: per arm :func:`sma_gym.physics.advance`, then the rules
that `SMAArmEnv` calls as Python), so observations, rewards and infos are bit-identical to a
``SyncVectorEnv`` of scalar envs, across autoresets and with randomised parameters.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sma_gym import env_kernel, physics
from sma_gym._coerce import is_integer
from sma_gym.disturbances import DisturbanceDriver
from sma_gym.env import (
    REFERENCE_MARGIN_RAD,
    RENDER_MODES,
    EnvSettings,
    new_episode,
    observation_space,
    real_array,
    resistance_stream,
)
from sma_gym.model_terms import SLOT, STATE
from sma_gym.statics import reachable_range

__all__ = ["PARALLEL_MIN_ENVS", "SMAArmVectorEnv"]

# Numba's OpenMP pool: sleep rather than spin between kernels, else two processes sharing the
# cores slow each other down several-fold. Set before the pool starts; a user's setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

PARALLEL_MIN_ENVS = 64  # below this many arms one core is faster than starting the thread pool
MAX_REFERENCE_BYTES = 4 * 2**30  # the arms' reference tables: num_envs × (episode steps + 1) float64

LIMIT, OUTPUT, FLAG = env_kernel.EPISODE_LIMIT, env_kernel.STEP_OUTPUT, env_kernel.STEP_FLAG

INFO_KEYS = (
    "state", "martensite_rate", "reference", "voltage", "time", "over_temperature", "over_stress", "cost"
)  # fmt: skip


class SMAArmVectorEnv(VectorEnv):
    """N independent SMA arms (see `SMAArmEnv` for the model, spaces, reward and keywords).

    Args:
        num_envs: number of arms N ≥ 1.
        autoreset_mode: Gymnasium's ``AutoresetMode`` (or its string): ``NEXT_STEP`` (default,
            like ``SyncVectorEnv``: the step after an episode ends resets that arm and returns
            reward 0), ``SAME_STEP`` (the ending step returns the new episode's first
            observation, with ``info["final_obs"]`` / ``info["final_info"]``) or ``DISABLED``
            (reset ended arms yourself with ``options={"reset_mask": mask}``).
        max_episode_steps: what ``gym.make_vec(..., max_episode_steps=N)`` passes (the spec's
            5000 steps when not given): episodes end after N steps, or after the length of
            ``episode_seconds`` if that is shorter, exactly as gym.make's TimeLimit ends each
            scalar env of a ``SyncVectorEnv``; None: the keywords' length (default 5000 steps).
        **kwargs: the keywords of `SMAArmEnv` (params, dt, sim_dt, task, episode_seconds,
            measurement_noise_std, randomize, reward, terminate_on_over_temperature,
            render_mode), the same for every arm; with ``randomize`` each arm draws its own
            parameters at each of its resets.

    ``reset(seed=s)`` seeds arm i with s + i (a list gives one seed per arm); ``options`` are
    those of `SMAArmEnv.reset`, applied to every arm, plus ``"reset_mask"`` (bool (N,)).
    ``info`` holds the scalar env's keys as arrays over the arms — ``"state"`` (N, 5) float64,
    ``"martensite_rate"``, ``"reference"``, ``"voltage"``, ``"time"`` (N,) float64,
    ``"over_temperature"``, ``"over_stress"`` (N,) bool, ``"cost"`` (N,) float64 — each with its
    ``"_key"`` mask, as
    ``SyncVectorEnv`` gives them.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 100.0}

    def __init__(
        self,
        num_envs: int,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not is_integer(num_envs) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        self.settings = s = EnvSettings.create(**kwargs).with_time_limit(max_episode_steps)
        self.num_envs = n = int(num_envs)
        table_bytes = n * (s.max_steps + 1) * 8 * (2 if s.reference_governor else 1)
        if table_bytes > MAX_REFERENCE_BYTES:
            raise ValueError(
                f"num_envs={n} arms of {s.max_steps}-step episodes need {table_bytes / 2**30:.1f} GiB of "
                f"reference tables, more than {MAX_REFERENCE_BYTES / 2**30:g} GiB: use fewer arms "
                "or shorter episodes (max_episode_steps / episode_seconds)"
            )
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode, "render_fps": 1.0 / s.dt}
        self.render_mode = s.render_mode
        self.params, self.dt, self.sim_dt, self.n_substeps = s.params, s.dt, s.sim_dt, s.n_substeps
        self.max_steps = s.max_steps

        self.single_action_space = spaces.Box(0.0, s.params.V_max, shape=(1,), dtype=np.float32)
        self.single_observation_space = observation_space(s.observe_resistance)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)

        self._base_core = s.params.plant_vector()
        self._base_reachable = reachable_range(s.params, REFERENCE_MARGIN_RAD)
        w = s.reward_weights
        self._weights = np.array([getattr(w, name) for name in env_kernel.WEIGHT._fields])
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        self.episode_params = [s.params] * n
        self._x = np.tile(s.params.cold_state(), (n, 1))
        self._mem = np.tile(physics.initial_memories(self._x[0], self._base_core), (n, 1))
        self._core = np.tile(self._base_core, (n, 1))
        self._episode_limits = np.zeros((n, len(LIMIT)))  # per arm: V_max (V), T_max (°C), max_steps
        self._episode_limits[:, LIMIT.v_max] = s.params.V_max
        self._episode_limits[:, LIMIT.t_max] = s.params.T_max
        self._episode_limits[:, LIMIT.max_steps] = s.max_steps
        self._sigma_max = np.full(n, s.params.sigma_max)  # Pa, of each arm's episode (info["over_stress"])
        self._ref_values = np.zeros((n, s.max_steps + 1))
        # with the reference governor: the references before the clip, row for row
        self._requested_values = np.zeros((n, s.max_steps + 1)) if s.reference_governor else None
        self._noise_rngs: list[np.random.Generator | None] = [None] * n
        self._noise = np.zeros((n, 2 * env_kernel.NOISE_CHUNK))  # two blocks: see sma_gym.env_kernel
        self._resistance_rngs: list[np.random.Generator | None] = [None] * n  # with observe_resistance
        self._resistance_noise = np.zeros((n, 2 * env_kernel.NOISE_CHUNK))
        self._obs = np.zeros((n, 2), dtype=np.float32)  # the observations of the present step
        self._ref_now = np.zeros(n)  # θ_ref of the present step (rad)
        self._k = np.zeros(n, dtype=np.int64)
        self._voltage = np.zeros(n)
        self._step_outputs = np.zeros((n, len(OUTPUT)))  # OUTPUT columns: mean ξ̇ (1/s), reward
        self._step_flags = np.zeros((n, len(FLAG)), dtype=np.bool_)  # FLAG: finite, terminated, truncated
        self._ended = np.zeros(n, dtype=np.bool_)  # the episode of arm i is over
        self._started = np.zeros(n, dtype=np.bool_)  # arm i has had a first reset
        self._all_started = False
        self._rows = np.arange(n)
        self._everyone = np.ones(n, dtype=np.bool_)  # read-only: the kernels' mask when all step
        self._no_one = np.zeros(n, dtype=np.bool_)  # read-only
        self._kernel = env_kernel.step_batch if n >= PARALLEL_MIN_ENVS else env_kernel.step_batch_serial
        self._step_args: tuple | None = None  # the kernel's arguments when every arm steps (_plant_args)
        self._disturbance = None if s.disturbances is None else DisturbanceDriver(s.disturbances, n)

    # ------------------------------------------------------------------------------------
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The random generators of the arms (created unseeded on first use)."""
        return tuple(self._rng(i) for i in range(self.num_envs))

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seed each arm's generator was made from (None before its first reset)."""
        return tuple(self._seeds)

    @property
    def state(self) -> np.ndarray:
        """The true states [θ, ω, T, σ, ξ] of the arms, (N, 5) (a copy)."""
        return self._x.copy()

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], self._seeds[i] = seeding.np_random()
        return self._rngs[i]

    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"a list of seeds must have num_envs={self.num_envs} entries, got {len(seeds)}")
        return seeds

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every arm, or those of ``options["reset_mask"]``; arm i seeded with seed + i."""
        seeds = self._seed_list(seed)
        options = {} if options is None else dict(options)
        mask = options.pop("reset_mask", None)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},), "
                    f"got {mask!r}"
                )
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None:
                self._rngs[i], self._seeds[i] = seeding.np_random(seeds[i])
            self._reset_arm(int(i), options)
        self._observe(rows)
        self._after_resets(rows)
        self._all_started = bool(self._started.all())
        obs = self._observations()
        info = self._infos()
        if mask is not None:
            info = {key: value for key, value in info.items() if not key.startswith("_")}
            info = _masked(info, mask)
        return obs, info

    def _reset_arm(self, i: int, options: dict[str, Any]) -> None:
        ep = new_episode(self.settings, self._rng(i), self._base_core, self._base_reachable, options)
        self.episode_params[i] = ep.params
        self._core[i] = ep.core
        self._episode_limits[i, LIMIT.v_max] = ep.params.V_max
        self._episode_limits[i, LIMIT.t_max] = ep.params.T_max
        self._sigma_max[i] = ep.params.sigma_max
        self._x[i], self._mem[i] = ep.state, ep.memories
        self._ref_values[i] = ep.ref_values
        if self._requested_values is not None:
            self._requested_values[i] = ep.requested_values
        self._noise_rngs[i] = ep.noise_rng
        env_kernel.fill_noise(self._noise[i], ep.noise_rng)
        if self.settings.observe_resistance:
            self._resistance_rngs[i] = resistance_stream(ep.noise_rng)
            env_kernel.fill_noise(self._resistance_noise[i], self._resistance_rngs[i])
        if self._disturbance is not None:  # its child seeds after the episode's (as SMAArmEnv.reset)
            self._disturbance.reset_arm(i, self._rng(i), self._core[i])
        self._k[i] = 0
        self._voltage[i] = 0.0
        self._step_outputs[i] = 0.0
        self._ended[i] = False
        self._started[i] = True

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every arm by one control period (``actions``: (N, 1) volts, clipped to [0, V_max])."""
        if not self._all_started:
            raise RuntimeError(
                f"arms {np.flatnonzero(~self._started).tolist()} were never reset: call reset() before step()"
            )
        voltage = self._applied_voltages(actions)
        mode = self.autoreset_mode
        any_ended = bool(self._ended.any())
        if mode == AutoresetMode.DISABLED and any_ended:
            raise RuntimeError(
                f"arms {np.flatnonzero(self._ended).tolist()} ended their episode and autoreset_mode is "
                "DISABLED: reset them with options={'reset_mask': mask} first"
            )
        if mode == AutoresetMode.NEXT_STEP and any_ended:
            restart, active = self._ended.copy(), ~self._ended
            np.copyto(self._voltage, voltage, where=active)
        else:
            restart, active = self._no_one, self._everyone
            self._voltage[:] = voltage
        if self._disturbance is not None:
            self._disturbance.before_step(self._k, self._core)
        self._advance_arms(active)
        finite = self._step_flags[:, FLAG.finite]
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            raise RuntimeError(
                f"the plant state of arm {i} became non-finite: {self._x[i]!r} after V={self._voltage[i]}"
            )
        reward = self._step_outputs[:, OUTPUT.reward].copy()
        terminated = self._step_flags[:, FLAG.terminated].copy()
        truncated = self._step_flags[:, FLAG.truncated].copy()
        ended = terminated | truncated
        self._refresh_noise(active)
        if self._disturbance is not None:
            self._disturbance.after_step(self._k, active)

        final = None
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final = ended, self._observations(), self._infos()
        starting = restart | ended if mode == AutoresetMode.SAME_STEP else restart
        if starting.any():
            rows = np.flatnonzero(starting)
            for i in rows:
                self._reset_arm(int(i), {})
            self._observe(rows)
            self._after_resets(rows)
        self._ended = ended if mode != AutoresetMode.SAME_STEP else np.zeros(self.num_envs, bool)
        if restart is not self._no_one:
            reward[restart] = 0.0
        obs = self._observations()
        info = self._infos()
        if final is not None:
            mask, final_obs, final_info = final
            info["final_obs"] = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(mask):
                info["final_obs"][i] = final_obs[i]
            info["_final_obs"] = mask.copy()
            info["final_info"] = _masked(
                {key: value for key, value in final_info.items() if not key.startswith("_")}, mask
            )
            info["_final_info"] = mask.copy()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------------------------
    def _after_resets(self, rows: np.ndarray) -> None:
        """Hook for subclasses: the arms ``rows`` have just started a new episode."""

    def _plant_args(self, active: np.ndarray) -> tuple:
        """The arguments of :func:`sma_gym.env_kernel.step_batch` for one step of the arms ``active``
        (a plain tuple in the order of ``env_kernel.StepArgs``). Built once for all arms: the arrays
        are this env's own, updated in place, never rebound."""
        if self._step_args is None:
            self._step_args = self._new_plant_args(self._everyone)
        return self._step_args if active is self._everyone else self._new_plant_args(active)

    def _new_plant_args(self, active: np.ndarray) -> tuple:
        return tuple(env_kernel.StepArgs(
            state=self._x, memories=self._mem, voltage=self._voltage, active=active,
            n_substeps=self.n_substeps, sim_dt=self.sim_dt, plant=self._core,
            episode_limits=self._episode_limits, ref_values=self._ref_values, step=self._k,
            weights=self._weights, terminate=self.settings.terminate_on_over_temperature, noise=self._noise,
            noise_std=self.settings.measurement_noise_std, step_outputs=self._step_outputs,
            step_flags=self._step_flags, observations=self._obs, ref_now=self._ref_now,
        ))  # fmt: skip

    def _advance_arms(self, active: np.ndarray) -> None:
        """Move the arms of ``active`` one control period (subclasses add to the same kernel)."""
        self._kernel(*self._plant_args(active))

    def _applied_voltages(self, actions) -> np.ndarray:
        if type(actions) is np.ndarray and actions.dtype.kind == "f":
            a = actions.astype(np.float64, copy=False)  # the common case
        else:
            a = real_array(actions, "actions", self._expected_actions())
        if a.shape != (self.num_envs, 1):
            raise ValueError(f"actions must be {self._expected_actions()}, got shape {a.shape}")
        v = a[:, 0]
        if not np.isfinite(v).all():
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            raise ValueError(
                f"action of arm {i} must be a finite voltage in [0, {self.episode_params[i].V_max}] V, "
                f"got {v[i]}"
            )
        return np.minimum(np.maximum(v, 0.0), self._episode_limits[:, LIMIT.v_max])

    def _expected_actions(self) -> str:
        return f"a numeric array of shape ({self.num_envs}, 1) (voltage in V per arm)"

    def _refresh_noise(self, stepped: np.ndarray) -> None:
        """Refill, for every stepped arm that has just entered a new noise block, the other block
        with the next NOISE_CHUNK draws of its noise stream (the block after this one)."""
        due = self._k % env_kernel.NOISE_CHUNK == 0
        if due.any():
            for i in np.flatnonzero(due & stepped):
                k = int(self._k[i])
                env_kernel.refill_noise(self._noise[i], self._noise_rngs[i], k)
                if self.settings.observe_resistance:
                    env_kernel.refill_noise(self._resistance_noise[i], self._resistance_rngs[i], k)

    def _observe(self, rows: np.ndarray) -> None:
        """The observations of the arms ``rows`` at their present step (after resets)."""
        env_kernel.observe_rows(
            rows, self._x, self._noise, self._k, self._ref_values, self._episode_limits,
            self.settings.measurement_noise_std, self._obs, self._ref_now, self._core,
        )  # fmt: skip

    def _plant_observations(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The scalar env's observations [θ_measured, θ_ref] (float32) of the arms ``rows`` (all),
        and the measured resistance (Ω) with ``observe_resistance``."""
        obs = self._obs.copy() if rows is None else self._obs[rows]
        if not self.settings.observe_resistance:
            return obs
        return np.concatenate([obs, self._measured_resistance(rows)[:, None]], axis=1, dtype=np.float32)

    def _measured_resistance(self, rows: np.ndarray | None) -> np.ndarray:
        """:func:`sma_gym.env_kernel.measured_resistance` of the arms ``rows`` (all), vectorised
        with the same arithmetic (float64, Ω)."""
        rows = slice(None) if rows is None else rows
        core, xi = self._core[rows], self._x[rows, STATE.MARTENSITE]
        ratio = core[:, SLOT.RESISTANCE_RATIO]
        resistance = (ratio + xi * (1.0 - ratio)) / core[:, SLOT.INV_R]
        column = self._k[rows] % (2 * env_kernel.NOISE_CHUNK)
        noise = np.take_along_axis(self._resistance_noise[rows], column[:, None], axis=1)[:, 0]
        return np.maximum(resistance + self.settings.resistance_noise_std * noise, 0.0)

    def _observations(self) -> np.ndarray:
        return self._plant_observations()

    def _infos(self) -> dict[str, Any]:
        x = self._x
        info = {
            "state": x.copy(),
            "martensite_rate": self._step_outputs[:, OUTPUT.xi_rate].copy(),
            "reference": self._ref_now.copy(),
            "voltage": self._voltage.copy(),
            "time": self._k * self.dt,
            "over_temperature": x[:, STATE.TEMPERATURE] > self._episode_limits[:, LIMIT.t_max],
            "over_stress": x[:, STATE.STRESS] > self._sigma_max,
        }
        info["cost"] = np.add(info["over_temperature"], info["over_stress"], dtype=np.float64)
        masks = np.ones((len(INFO_KEYS) + 1, self.num_envs), dtype=np.bool_)  # one all-True row per key
        for key, mask in zip(INFO_KEYS, masks, strict=False):
            info[f"_{key}"] = mask
        if self._disturbance is not None:
            info["disturbance"], info["_disturbance"] = self._disturbance.values.copy(), masks[-1]
        if self._requested_values is not None:
            rows = np.minimum(self._k, self._requested_values.shape[1] - 1)  # env_kernel.reference_index
            requested = self._requested_values[np.arange(self.num_envs), rows]
            info["reference_requested"], info["_reference_requested"] = requested, masks[-1]
            info["reference_governed"], info["_reference_governed"] = requested != self._ref_now, masks[-1]
        return info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB frame per arm (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        from sma_gym.render import render_arm

        ref = self._ref_now
        return tuple(
            render_arm(self._x[i, 0], float(ref[i]), self._x[i, 2], self.episode_params[i])
            for i in range(self.num_envs)
        )


def _masked(info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    """``info`` with the rows outside ``mask`` zeroed and a ``_key`` mask per key (SyncVectorEnv)."""
    out: dict[str, np.ndarray] = {}
    for key, value in info.items():
        array = np.zeros_like(value)
        array[mask] = value[mask]
        out[key], out[f"_{key}"] = array, mask.copy()
    return out
