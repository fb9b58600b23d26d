"""Shared pieces of the RL pipeline: RL-Zoo hyperparameter files, env construction, atomic saves.

The hyperparameter files in ``training/hyperparams/<algo>.yml`` use the RL Baselines3 Zoo format
(one entry per env id: ``n_timesteps``, ``policy``, ``n_envs``, ``normalize``, ``env_wrapper``,
``env_kwargs``, ``policy_kwargs``, ``noise_type``/``noise_std`` and the algorithm's own keywords),
so the same files serve the zoo. Nothing here imports torch or SB3 at module level.
"""

from __future__ import annotations

import ast
import importlib
import os
import re
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from controllers.policy import ALGOS, ANGLE_HISTORY, ERROR_INTEGRAL, ORACLE_STATE, RESCALE_ACTION
from sma_gym._io import current_umask
from training.learners import LEARNERS, SBX_ALGOS

__all__ = [
    "ALGOS",
    "HYPERPARAMS_DIR",
    "ZooConfig",
    "load_hyperparams",
    "make_env",
    "parse_assignment",
    "remove_folder",
    "replace_folder",
    "save_policy",
]

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")
OBS_WRAPPERS = {
    "none": None,
    "oracle": (ORACLE_STATE, {}),
    "history": (ANGLE_HISTORY, {"length": 8}),
    # the last measured angle and applied voltage only: for a recurrent policy, which keeps its own memory
    "angle": (ANGLE_HISTORY, {"length": 1}),
    # the error integral (rad·s), integrand clipped to ±1°, integral to ±0.05 rad·s (anti-windup)
    "integral": (ERROR_INTEGRAL, {"limit_rad_s": 0.05, "error_clip_rad": 0.0175}),
}
EXPONENT_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
ZOO_ONLY = ("frame_stack", "callback", "vec_env_wrapper", "normalize_kwargs")  # not supported here


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"key=value"`` → (key, value) with the value read as YAML (numbers, lists, dicts,
    strings); a number in exponent notation, ``1e-3``, which YAML 1.1 leaves a string, is a
    float, inside lists and dicts too (``P0=[1e-4, 1e-4, 1.0, 1e14]``)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected key=value, got {text!r}")
    return key.strip(), _exponent_floats(yaml.safe_load(value))


def _exponent_floats(value: Any) -> Any:
    if isinstance(value, str) and EXPONENT_NUMBER.fullmatch(value.strip()):
        return float(value)
    if isinstance(value, list):
        return [_exponent_floats(v) for v in value]
    if isinstance(value, dict):
        return {k: _exponent_floats(v) for k, v in value.items()}
    return value


def load_hyperparams(
    algo: str, env_id: str, path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The RL-Zoo entry of ``env_id`` in ``path`` (default ``hyperparams/<algo>.yml``, for an SBX
    learner its SB3 twin's, ``sbx_td3``: ``td3.yml``), updated by ``overrides``."""
    if algo not in LEARNERS:
        raise ValueError(f"algo must be one of {LEARNERS}, got {algo!r}")
    default = SBX_ALGOS[algo].lower() if algo in SBX_ALGOS else algo  # sbx_td3 reads td3.yml
    path = HYPERPARAMS_DIR / f"{default}.yml" if path is None else Path(path)
    table = yaml.safe_load(path.read_text()) or {}
    key = env_id.split(":")[-1]
    if key not in table:
        raise ValueError(f"{path} has no entry for env id {key!r}; it has {sorted(table)}")
    return {**table[key], **dict(overrides or {})}


def _linear_schedule(start: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * start

    return schedule


def _wrapper_list(value: Any) -> tuple[tuple[str, dict[str, Any]], ...]:
    """The zoo's ``env_wrapper``: a class path, or a list of paths / {path: kwargs} dicts."""
    if value is None:
        return ()
    items = value if isinstance(value, list) else [value]
    out = []
    for item in items:
        if isinstance(item, str):
            out.append((item, {}))
        elif isinstance(item, Mapping) and len(item) == 1:
            ((name, kwargs),) = item.items()
            out.append((str(name), dict(kwargs or {})))
        else:
            raise ValueError(
                f"env_wrapper entries must be 'module.Class' or {{'module.Class': kwargs}}, got {item!r}"
            )
    return tuple(out)


@dataclass(frozen=True)
class ZooConfig:
    """One parsed RL-Zoo entry. n_timesteps: agent steps; normalize: VecNormalize keywords or
    None (no normalisation); env_wrapper: ``(class path, kwargs)`` innermost first; algo_kwargs:
    the rest, passed to the SB3 constructor (policy_kwargs still a string or a dict); env_kwargs:
    keywords of the training env (e.g. a ``randomize`` box), under those of the command line."""

    n_timesteps: int
    policy: str
    n_envs: int
    normalize: Mapping[str, Any] | None
    env_wrapper: tuple[tuple[str, Mapping[str, Any]], ...]
    algo_kwargs: Mapping[str, Any] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, hyperparams: Mapping[str, Any]) -> ZooConfig:
        hp = dict(hyperparams)
        unsupported = sorted(set(hp) & set(ZOO_ONLY))
        if unsupported:
            raise ValueError(f"hyperparameter(s) {unsupported} are not supported by sma-gym train")
        n_timesteps = int(float(hp.pop("n_timesteps", 100_000)))
        n_envs = hp.pop("n_envs", 1)
        if n_timesteps < 1 or isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_timesteps and n_envs must be integers >= 1, got {n_timesteps}, {n_envs!r}")
        normalize = hp.pop("normalize", False)
        if isinstance(normalize, str):
            normalize = ast.literal_eval(normalize)
        if normalize is True:
            normalize = {"norm_obs": True, "norm_reward": True}
        elif normalize is False or normalize is None:
            normalize = None
        elif not isinstance(normalize, Mapping):
            raise ValueError(
                f"normalize must be true, false or a dict of VecNormalize keywords, got {normalize!r}"
            )
        env_kwargs = hp.pop("env_kwargs", None) or {}
        if not isinstance(env_kwargs, Mapping):
            raise ValueError(f"env_kwargs must be a mapping of env keywords, got {env_kwargs!r}")
        return cls(
            n_timesteps=n_timesteps,
            policy=str(hp.pop("policy", "MlpPolicy")),
            n_envs=n_envs,
            normalize=None if normalize is None else dict(normalize),
            env_wrapper=_wrapper_list(hp.pop("env_wrapper", None)),
            algo_kwargs=hp,
            env_kwargs=_exponent_floats(dict(env_kwargs)),
        )

    def sb3_kwargs(self, n_actions: int) -> dict[str, Any]:
        """The SB3 constructor keywords: schedules, policy_kwargs and action noise resolved."""
        import numpy as np

        kwargs = dict(self.algo_kwargs)
        for key in ("learning_rate", "clip_range"):
            value = kwargs.get(key)
            if isinstance(value, str) and value.startswith("lin_"):
                kwargs[key] = _linear_schedule(float(value[4:]))
        policy_kwargs = kwargs.get("policy_kwargs")
        if isinstance(policy_kwargs, str):
            from torch import nn

            kwargs["policy_kwargs"] = eval(policy_kwargs, {"__builtins__": {}, "dict": dict, "nn": nn})
        noise_type = kwargs.pop("noise_type", None)
        noise_std = float(kwargs.pop("noise_std", 0.1))
        if noise_type == "normal":
            from stable_baselines3.common.noise import NormalActionNoise

            kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), noise_std * np.ones(n_actions))
        elif noise_type is not None:
            raise ValueError(f"noise_type must be 'normal' or absent, got {noise_type!r}")
        return kwargs


def _import_class(path: str):
    module, _, name = path.rpartition(".")
    if not module:
        raise ValueError(f"wrapper must be a 'module.Class' path, got {path!r}")
    return getattr(importlib.import_module(module), name)


def make_env(env_id: str, env_kwargs: Mapping[str, Any], wrappers: Sequence[tuple[str, Mapping[str, Any]]]):
    """``gym.make(env_id, **env_kwargs)`` (an ``episode_seconds`` as gym.make's time limit, see
    `controllers.policy.make_env`) wrapped by ``wrappers`` (innermost first)."""
    import numpy as np

    from controllers.policy import make_env as gym_make

    env = gym_make(env_id, **dict(env_kwargs))
    for name, kwargs in wrappers:
        kwargs = dict(kwargs)
        if name == RESCALE_ACTION:  # float32 bounds, as the action box
            kwargs = {k: np.float32(v) for k, v in kwargs.items()}
        env = _import_class(name)(env, **kwargs)
    return env


def _move_aside(folder: Path) -> Path:
    """Rename ``folder`` (one atomic step) into a fresh hidden folder beside it; returns that."""
    old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
    os.replace(folder, old / folder.name)
    return old


def remove_folder(folder: str | Path) -> None:
    """Delete ``folder`` so that it is never seen half-deleted: renamed aside, then removed."""
    import shutil

    shutil.rmtree(_move_aside(Path(folder)), ignore_errors=True)


def replace_folder(folder: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a fresh temporary folder beside ``folder``, then swap it in.

    Readers see the old folder or the new one, never a mix of their files (a model with the
    other run's normalisation statistics): the old one is renamed aside first, then removed.
    """
    import shutil

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    try:
        write(tmp)
        os.chmod(tmp, 0o777 & ~current_umask())
        old = _move_aside(folder) if folder.exists() else None
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return folder


def save_policy(folder: str | Path, model: Any, vecnormalize: Any, spec: Any) -> None:
    """Write a policy folder that `controllers.PolicyController.load` reads: the model, the
    VecNormalize statistics (if any) and ``policy.json`` (a `PolicySpec`), swapped in whole."""
    import json

    from controllers.policy import POLICY_FILE

    def write(tmp: Path) -> None:
        model.save(tmp / spec.model_file)
        if spec.vecnormalize_file is not None:
            vecnormalize.save(tmp / spec.vecnormalize_file)
        (tmp / POLICY_FILE).write_text(json.dumps(spec.to_dict(), indent=2) + "\n")

    replace_folder(folder, write)
