"""The estimated-state environment: `SMAArm-v0` seen through an observer.

``EstimatedStateWrapper(env, observer="ekf_ui", observer_params=None, **tuning)`` replaces the
observation ``[θ_measured, θ_ref]`` by ``[θ̂ (rad), ω̂ (rad/s), T̂ (°C), σ̂ (MPa), d̂ (1/s), θ_ref
(rad)]``, float32, clipped to ``OBS_LOW``/``OBS_HIGH``. Registered as ``SMAArmEstimated-v0``
(entry point :func:`make_estimated_env`, which takes every ``SMAArm-v0`` keyword plus the
observer keywords).

**Initial guess.** At every ``env.reset()`` the observer restarts at the cold equilibrium of its
own parameters (θ_cold, 0, T_amb, σ_cold) with the tuning's P0, never at the true state; a reset
option ``{"observer_state": [θ, ω, T, σ (Pa)]}`` starts it elsewhere. The first measurement (the
reset observation) is not used; the first ``step`` predicts with the applied voltage and corrects
with the new measurement.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces

from observers import kernel
from observers.estimators import ESTIMATORS, make_estimator
from observers.kernel import OBS_HIGH, OBS_LOW
from sma_gym.env import SMAArmEnv
from sma_gym.model_terms import SLOT
from sma_gym.params import SMAArmParams

__all__ = [
    "OBSERVER_KEYWORDS",
    "OBS_HIGH",
    "OBS_LOW",
    "EstimatedStateWrapper",
    "make_estimated_env",
    "observer_keywords",
]


def observer_keywords() -> tuple[str, ...]:
    """The keywords that go to the observer rather than the env: ``observer``,
    ``observer_params`` and every tuning field of the estimators registered now."""
    tuning = (f.name for est in ESTIMATORS.values() for f in dataclasses.fields(est.TUNING))
    return ("observer", "observer_params", "resistance_power", *dict.fromkeys(tuning))


OBSERVER_KEYWORDS = observer_keywords()  # those of the built-in estimators


class EstimatedStateWrapper(gym.Wrapper):
    """Observation = the observer's estimate; info adds ``"estimate"`` (float64 SI ``[θ̂, ω̂, T̂,
    σ̂ (Pa), d̂]``), ``"estimate_std"`` (√diag P, SI, 4), ``"measured_angle"`` (rad, the inner
    env's measured θ), ``"observer_gated"`` (this step's innovation was outside the gate and not
    used) and ``"observer_reset"`` (the filter restarted from the measurement this step).

    ``observer``: a name of ``observers.ESTIMATORS`` (``"ekf_ui"``, ``"ekf"``, ``"aekf"`` or one
    registered there);
    ``observer_params``: the observer's model (an ``SMAArmParams`` or a dict of overrides of the
    env's nominal ``params``; default the env's nominal params, even when the env randomises);
    ``resistance_power``: with the env's ``observe_resistance``, the observer's Joule heating
    uses the measured resistance instead of its model's (the power V²/R_measured each step: what
    SMA practice does by sensing the wire's current), which removes a resistance mismatch from
    the thermal prediction (default False: the model's resistance, the paper's observer; the
    native vector env refuses it);
    ``**tuning``: the estimator's tuning keywords (Q, R, P0, rho, epsilon, n_substeps, gate,
    max_rejections).
    """

    def __init__(
        self,
        env: gym.Env,
        observer: str = "ekf_ui",
        observer_params: SMAArmParams | Mapping[str, Any] | None = None,
        resistance_power: bool = False,
        **tuning: Any,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        nominal = getattr(base, "params", None)
        if not isinstance(nominal, SMAArmParams):
            raise TypeError(f"EstimatedStateWrapper needs an SMAArmEnv inside, got {base!r}")
        if not isinstance(observer, str) or observer not in ESTIMATORS:
            raise ValueError(f"unknown observer {observer!r}; expected one of {sorted(ESTIMATORS)}")
        if observer_params is None:
            params = nominal
        elif isinstance(observer_params, Mapping):
            params = nominal.replace(**dict(observer_params)) if observer_params else nominal
        elif isinstance(observer_params, SMAArmParams):
            params = observer_params
        else:
            raise TypeError(
                f"observer_params must be an SMAArmParams, a dict of overrides or None: {observer_params!r}"
            )
        self.observer_name = observer
        self.observer = make_estimator(observer, params, base.dt, **tuning)
        state = self.observer.state
        # the filter's arrays and compiled steps, looked up once (the step is on the hot path)
        self._filter = (state.x, state.P, state.memory)
        self._constants = self.observer.kernel.constants
        self._power_model = None  # with resistance_power: the observer's own copy of its plant vector
        if not isinstance(resistance_power, (bool, np.bool_)):
            raise TypeError(f"resistance_power must be True or False, got {resistance_power!r}")
        if resistance_power:
            if not getattr(getattr(base, "settings", None), "observe_resistance", False):
                raise ValueError("resistance_power needs the env's observe_resistance=True (a reading)")
            settings, counts, model = self._constants
            self._power_model = model.copy()
            self._constants = (settings, counts, self._power_model)
        self._step_observe_into = self._compiled_step()
        self._estimate_and_observe = kernel.compiled(self.observer.kernel).estimate_and_observe
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)

    def _compiled_step(self):
        """The machine-code entry of :func:`observers.kernel.step_observe_into` compiled for this
        filter's arrays and float inputs (:func:`_compiled_for`)."""
        dispatcher = kernel.compiled(self.observer.kernel).step_observe_into
        return _compiled_for(dispatcher, *self._filter, 0.0, 0.0, 0.0, self._constants, _new_outputs())

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_step_observe_into"]  # machine code, not picklable: compiled again on loading
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._step_observe_into = self._compiled_step()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options) if options else {}
        x0 = options.pop("observer_state", None)
        obs, info = self.env.reset(seed=seed, options=options or None)
        self.observer.reset(x0=x0)
        x, P, memory = self._filter
        observation, estimate, std = self._estimate_and_observe(x, P, memory, float(obs[1]), self._constants)
        return observation, self._add_info(info, obs.item(0), estimate, std, kernel.EVENT_NONE)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        x, P, memory = self._filter
        out = observation, estimate, std = _new_outputs()  # new arrays: the caller may keep them
        # Python floats (the float32 measurement and reference exactly): the types it was compiled for
        y, reference, voltage = obs.item(0), obs.item(1), float(info["voltage"])
        if self._power_model is not None:
            self._use_measured_resistance(obs.item(2))
        event = self._step_observe_into(x, P, memory, y, voltage, reference, self._constants, out)
        if event == kernel.EVENT_BAD_INPUT:
            raise ValueError(f"the measured angle must be finite, got {obs[0]!r}")
        self.observer.last_event = event
        return observation, reward, terminated, truncated, self._add_info(info, y, estimate, std, event)

    def _use_measured_resistance(self, resistance: float) -> None:
        """Set the observer's 1/R_M so that its Joule term V²/(R_M f) is V²/R_measured, f its
        `Estimator.joule_resistance_factor`."""
        if resistance > 0.0:  # a reading clipped at 0 Ω: keep the last one
            self._power_model[SLOT.INV_R] = self.observer.joule_resistance_factor() / resistance

    @staticmethod
    def _add_info(info: dict[str, Any], measured_angle: float, estimate: np.ndarray, std: np.ndarray, event):
        info["estimate"] = estimate
        info["estimate_std"] = std
        info["measured_angle"] = measured_angle  # the float32 measurement as a Python float
        info["observer_gated"] = event == kernel.EVENT_GATED
        info["observer_reset"] = event == kernel.EVENT_REINIT
        return info


def _new_outputs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty ``(observation (6,) float32, estimate (5,), estimate_std (4,))``."""
    return np.empty(kernel.N_OBSERVATION, np.float32), np.empty(kernel.N_ESTIMATE), np.empty(kernel.N_STD)


def _compiled_for(dispatcher, *args):
    """The machine-code entry of numba ``dispatcher`` for the types of ``args`` (compiled or loaded
    from numba's cache now). Calling it skips the dispatcher's type resolution (≈ 0.3 µs a call);
    it must then get arguments of exactly those types: the wrapper's own arrays, and floats."""
    return dispatcher.compile(tuple(numba.typeof(a) for a in args))


def make_estimated_env(**kwargs: Any) -> EstimatedStateWrapper:
    """Entry point of ``SMAArmEstimated-v0``: ``SMAArmEnv(**env_kwargs)`` wrapped in
    :class:`EstimatedStateWrapper` with the observer keywords (:func:`observer_keywords`)."""
    obs_kw = {k: kwargs.pop(k) for k in observer_keywords() if k in kwargs}
    return EstimatedStateWrapper(SMAArmEnv(**kwargs), **obs_kw)


# gym.make reads the entry point's render modes to add HumanRendering ("human") or
# RenderCollection ("rgb_array_list") around the env: those of SMAArm-v0.
make_estimated_env.metadata = dict(SMAArmEnv.metadata)
