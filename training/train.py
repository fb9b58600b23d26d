"""``sma-gym train``: PPO, SAC, TD3 or RecurrentPPO on an sma-gym env, with RL-Zoo hyperparameters.

A run folder (``--out``) receives:

- ``final/`` and ``best/``: policy folders (``policy.json``, ``model.zip``, ``vecnormalize.pkl``)
  that `controllers.PolicyController.load` reads; ``best`` is the best on the evaluation env;
- ``checkpoints/``: the last periodic checkpoint (model, VecNormalize, replay buffer) and
  ``last.json`` naming it, for ``--resume``;
- ``evaluations.csv`` (agent steps, wall seconds, mean evaluation return), ``tb/`` (TensorBoard)
  and ``run.json`` (the resolved configuration).

The YAML entry's ``env_kwargs`` (e.g. a ``randomize`` box) are the training env's keywords, under
those of the command line. Training-only parts stay out of the saved policy: reward wrappers
(`TRAINING_ONLY_WRAPPERS`) shape the training reward only (evaluations use the env's own reward),
and ``randomize`` draws the training plants (the policy records the nominal env).

Every run ends with an evaluation (unless one was just made), so ``best/`` and the evaluation
rows are always the run's own; a fresh run refuses a folder that already holds files unless told
to clear it (``force``). Every file is written to a temporary name and renamed. Ctrl-C saves a
checkpoint and ``final/``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from controllers.policy import RESCALE_ACTION
from sma_gym._io import atomic_write, write_text
from training.cli import UsageError, nonnegative_int
from training.learners import TRAIN_ALGOS, exported, is_off_policy, learner_class, saved_algo
from training.recipe import Recipe, read_recipe, recipe_names
from training.rl_common import (
    OBS_WRAPPERS,
    ZooConfig,
    load_hyperparams,
    make_env,
    parse_assignment,
    remove_folder,
    replace_folder,
    save_policy,
)

HELP = "train PPO, SAC, TD3 or RecurrentPPO on an sma-gym env (hyperparameters in training/hyperparams/)"
DEFAULT_ENV_ID = "SMAArmEstimated-v0"
EVAL_SEED_OFFSET = 1_000_003
RUN_FILE = "run.json"  # every run folder holds it: what --force is allowed to clear
TRAINING_ONLY_WRAPPERS = ("training.rl_wrappers.PrecisionReward",)  # reward only: not in the policy
TRAINING_ONLY_ENV_KWARGS = ("randomize",)  # the training plants' box: the policy records the nominal env
VEC_ENVS = ("native", "dummy")
# with one env, chains holding these keep the DummyVecEnv: the vector env buys one env nothing
# (speed/bench_learners.py), and the DummyVecEnv's episodes are the scalar env's exactly, also
# after an episode that terminates inside a repeat, so td3_integral.yml's seed 4 gives the shipped
# td3_integral_ekfui
DUMMY_AT_ONE_ENV = ("training.rl_wrappers.PrecisionReward", "training.rl_wrappers.ErrorIntegral")


@dataclass(frozen=True)
class TrainConfig:
    """One training run. env_kwargs: keywords of the env id; obs_wrapper: "none", "oracle" (true
    state), "history" (8 periods of angles and voltages), "angle" (the last angle and voltage, for
    ``ppo_lstm``) or "integral" (the error integral appended);
    hyperparams: overrides of the YAML entry;
    n_timesteps: agent steps (None: the YAML's); eval_freq and checkpoint_freq: agent steps between
    evaluations / checkpoints; eval_episodes: episodes per evaluation; vec_env: the training envs,
    "native" (the env id's batched vector env where it has one and the wrapper chain allows it,
    see `training.sb3_vec_env`) or "dummy" (a DummyVecEnv of scalar envs); recipe: the name of a
    recipe under ``training/recipes/`` whose RL-Zoo entry replaces the hyperparameter file's
    (`training.recipe`; algo and env_id are then the recipe's)."""

    algo: str
    out: Path
    env_id: str = DEFAULT_ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    obs_wrapper: str = "none"
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    hyperparams_file: Path | None = None
    n_timesteps: int | None = None
    seed: int = 0
    eval_freq: int = 20_000
    eval_episodes: int = 5
    checkpoint_freq: int = 50_000
    progress_bar: bool = True
    verbose: int = 0
    command: str = ""
    vec_env: str = "native"
    recipe: str | None = None

    def __post_init__(self) -> None:
        if self.algo not in TRAIN_ALGOS:
            raise ValueError(f"algo must be one of {TRAIN_ALGOS}, got {self.algo!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        if self.obs_wrapper not in OBS_WRAPPERS:
            raise ValueError(f"obs_wrapper must be one of {sorted(OBS_WRAPPERS)}, got {self.obs_wrapper!r}")
        for name in ("eval_freq", "eval_episodes", "checkpoint_freq"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.n_timesteps is not None and self.n_timesteps < 1:
            raise ValueError(f"n_timesteps must be >= 1, got {self.n_timesteps}")
        try:  # the policy folder records them as JSON: refuse now, not after training
            json.dumps(dict(self.env_kwargs), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"env_kwargs must be JSON values (numbers, strings, lists, dicts; SMAArmParams as a dict "
                f"of overrides), got {self.env_kwargs!r}: {exc}"
            ) from None
        object.__setattr__(self, "out", Path(self.out))


@dataclass(frozen=True)
class TrainResult:
    """num_timesteps: agent steps done; interrupted: stopped by Ctrl-C; wall_seconds: this call."""

    out: Path
    num_timesteps: int
    interrupted: bool
    wall_seconds: float
    best_mean_reward: float


def resolve(config: TrainConfig) -> tuple[ZooConfig, tuple[tuple[str, dict[str, Any]], ...]]:
    """The parsed YAML entry and the full wrapper chain (the observation wrapper goes just inside
    RescaleAction, i.e. outside the action repeat)."""
    if config.recipe is None:
        hp = load_hyperparams(config.algo, config.env_id, config.hyperparams_file, config.hyperparams)
    else:
        hp = {**read_recipe(config.recipe).hyperparams, **dict(config.hyperparams)}
    zoo = ZooConfig.parse(hp)
    chain = [(name, dict(kwargs)) for name, kwargs in zoo.env_wrapper]
    extra = OBS_WRAPPERS[config.obs_wrapper]
    if extra is not None:
        at = next((i for i, (name, _) in enumerate(chain) if name == RESCALE_ACTION), len(chain))
        chain.insert(at, (extra[0], dict(extra[1])))
    return zoo, tuple(chain)


def with_yaml_env_kwargs(config: TrainConfig, zoo: ZooConfig) -> TrainConfig:
    """``config`` with the YAML entry's ``env_kwargs`` under its own (the command line's win)."""
    import dataclasses

    return dataclasses.replace(config, env_kwargs={**zoo.env_kwargs, **config.env_kwargs})


def policy_chain(chain) -> tuple[tuple[str, dict[str, Any]], ...]:
    """The wrapper chain without `TRAINING_ONLY_WRAPPERS`: what the policy sees and what it is
    evaluated through."""
    return tuple((name, kwargs) for name, kwargs in chain if name not in TRAINING_ONLY_WRAPPERS)


def nominal_env_kwargs(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` without `TRAINING_ONLY_ENV_KWARGS`: the env a saved policy records."""
    return {k: v for k, v in env_kwargs.items() if k not in TRAINING_ONLY_ENV_KWARGS}


def _vec_env(config: TrainConfig, chain, n_envs: int, native: bool = False):
    """``n_envs`` copies of the wrapped env: the env id's native vector env (see
    `training.sb3_vec_env.native_vec_env`) when ``native`` and the chain allows it, else a
    ``DummyVecEnv`` of Monitor-wrapped scalar envs (also for one env with a wrapper of
    `DUMMY_AT_ONE_ENV`)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    if native and (n_envs > 1 or not any(name in DUMMY_AT_ONE_ENV for name, _ in chain)):
        from training.sb3_vec_env import native_vec_env

        venv = native_vec_env(config.env_id, n_envs, config.env_kwargs, chain)
        if venv is not None:
            return venv

    def factory():
        return Monitor(make_env(config.env_id, config.env_kwargs, chain))

    return DummyVecEnv([factory] * n_envs)


def eval_vec_env(config: TrainConfig, chain):
    """The one-env evaluation ``DummyVecEnv``: the training env less `TRAINING_ONLY_WRAPPERS`, so
    the evaluation returns (and the ``best/`` choice) are in the env's own reward units."""
    return _vec_env(config, policy_chain(chain), 1)


def recorded_env_kwargs(env, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` plus, when ``env`` estimates its state, the observer's name and every field
    of its tuning, defaults resolved (the sub-step count it chose): what a saved policy records,
    so that later package defaults cannot change the observer it was trained with."""
    import dataclasses

    try:
        observer, name = env.get_wrapper_attr("observer"), env.get_wrapper_attr("observer_name")
    except AttributeError:  # no observer (SMAArm-v0)
        return dict(env_kwargs)
    tuning = dataclasses.asdict(observer.tuning)
    tuning["n_substeps"] = observer.n_substeps
    record = {"observer": name, **{k: list(v) if isinstance(v, tuple) else v for k, v in tuning.items()}}
    return {**{k: v for k, v in env_kwargs.items() if k not in record}, **record}


def _spec(config: TrainConfig, chain, vecnormalize, timesteps: int):
    from controllers.policy import PolicySpec

    nominal = nominal_env_kwargs(config.env_kwargs)
    base = make_env(config.env_id, nominal, ())
    space = base.action_space
    env_kwargs = recorded_env_kwargs(base, nominal)
    base.close()
    return PolicySpec(
        algo=saved_algo(config.algo),
        env_id=config.env_id,
        env_kwargs=env_kwargs,
        wrappers=policy_chain(chain),
        voltage_range=(float(space.low[0]), float(space.high[0])),
        vecnormalize_file=None if vecnormalize is None else "vecnormalize.pkl",
        timesteps=int(timesteps),
        seed=config.seed,
        command=config.command,
    )


class _Checkpoints:
    """The checkpoint folder: numbered files and ``last.json`` (written last) naming them."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def save(self, model, off_policy: bool) -> None:
        n = model.num_timesteps
        names = {"model": f"model_{n}.zip", "vecnormalize": None, "replay_buffer": None}
        atomic_write(self.folder / names["model"], lambda tmp: model.save(tmp), suffix=".zip")
        vn = model.get_vec_normalize_env()
        if vn is not None:
            names["vecnormalize"] = f"vecnormalize_{n}.pkl"
            atomic_write(self.folder / names["vecnormalize"], lambda tmp: vn.save(tmp))
        if off_policy:
            names["replay_buffer"] = f"replay_buffer_{n}.pkl"
            atomic_write(self.folder / names["replay_buffer"], lambda tmp: model.save_replay_buffer(tmp))
        write_text(self.folder / "last.json", json.dumps({"num_timesteps": n, **names}, indent=2) + "\n")
        keep = {v for v in names.values() if v} | {"last.json"}
        for f in self.folder.iterdir():
            if f.name not in keep and not f.name.startswith("."):
                f.unlink()

    def last(self) -> dict[str, Any] | None:
        path = self.folder / "last.json"
        return json.loads(path.read_text()) if path.is_file() else None


def _callbacks(
    config: TrainConfig, chain, zoo: ZooConfig, eval_env, checkpoints: _Checkpoints, off_policy, t0,
    resumed_at: int | None,
):  # fmt: skip
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    out = config.out

    class SaveBest(BaseCallback):
        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            spec = _spec(config, chain, vn, self.model.num_timesteps)
            save_policy(out / "best", exported(self.model, config.algo), vn, spec)
            return True

    class RecordEval(BaseCallback):
        def _on_step(self) -> bool:
            rows = self.parent.rows
            wall = time.perf_counter() - t0
            rows.append(f"{self.model.num_timesteps},{wall:.1f},{self.parent.last_mean_reward:.4f}")
            write_text(
                out / "evaluations.csv", "timesteps,wall_seconds,mean_return\n" + "\n".join(rows) + "\n"
            )
            return True

    class SeededEval(EvalCallback):
        """EvalCallback on the same seeded episodes at every evaluation."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(config.seed + EVAL_SEED_OFFSET)
            return super()._on_step()

        def evaluate_at_end(self) -> None:
            """One more evaluation of the present model, unless the last one was at this step."""
            if self.rows and int(self.rows[-1].split(",")[0]) == self.model.num_timesteps:
                return
            every, self.eval_freq = self.eval_freq, 1  # every call is an evaluation call
            try:
                self._on_step()
            finally:
                self.eval_freq = every

    class Checkpoint(BaseCallback):
        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every

        def _on_step(self) -> bool:
            if self.n_calls % self.every == 0:
                checkpoints.save(self.model, off_policy)
            return True

    evaluator = SeededEval(
        eval_env,
        n_eval_episodes=config.eval_episodes,
        eval_freq=max(config.eval_freq // zoo.n_envs, 1),
        deterministic=True,
        callback_on_new_best=SaveBest(),
        callback_after_eval=RecordEval(),
        verbose=config.verbose,
    )
    # on resume, keep the evaluations up to the checkpoint (later ones came from a model that is
    # gone: a crash after them); a fresh run starts a fresh table
    previous = out / "evaluations.csv"
    lines = previous.read_text().splitlines()[1:] if resumed_at is not None and previous.is_file() else []
    lines = [r for r in lines if int(r.split(",")[0]) <= (resumed_at or 0)]
    evaluator.rows = lines
    evaluator.best_mean_reward = max((float(r.split(",")[2]) for r in lines), default=-np.inf)
    return [evaluator, Checkpoint(max(config.checkpoint_freq // zoo.n_envs, 1))]


def check_algo_kwargs(algo_cls, zoo: ZooConfig) -> None:
    """Refuse (`UsageError`) hyperparameters that the SB3 class does not take, or that `train`
    sets itself, before anything is built."""
    import inspect

    own = {"self", "policy", "env", "seed", "device", "tensorboard_log", "verbose", "_init_setup_model"}
    accepted = set(inspect.signature(algo_cls.__init__).parameters) - own
    unknown = sorted(set(zoo.algo_kwargs) - accepted - {"noise_type", "noise_std"})
    if unknown:
        raise UsageError(
            f"hyperparameter(s) {unknown} are not {algo_cls.__name__} keywords; "
            f"expected some of {sorted(accepted)}"
        )


def prepare_folder(out: Path, resume: bool = False, force: bool = False) -> None:
    """Make ``out`` ready for a run. A fresh run needs a new or empty folder; ``force`` first
    clears one that holds an earlier run (it must hold ``run.json``: nothing else is deleted),
    renamed aside and then removed, so it is never left half-deleted. ``resume`` keeps it.
    Raises `UsageError` for a folder in use, a file, or ``resume`` with ``force``."""
    if resume and force:
        raise UsageError("--resume continues the run in the folder and --force clears it: give one of them")
    if out.exists() and not out.is_dir():
        raise UsageError(f"the run folder {out} is a file")
    if not resume and out.is_dir() and any(out.iterdir()):
        if not force:
            raise UsageError(
                f"{out} already holds files (an earlier run?): continue that run with --resume, clear "
                f"it with --force, or choose another --out"
            )
        if not (out / RUN_FILE).is_file():
            raise UsageError(
                f"--force clears only a run folder; {out} holds no {RUN_FILE}: choose another --out"
            )
        if Path.cwd().resolve().is_relative_to(out.resolve()):
            raise UsageError(f"--force will not clear {out}: it holds the current directory")
        remove_folder(out)
    if not resume:
        out.mkdir(parents=True, exist_ok=True)


def train(config: TrainConfig, resume: bool = False, force: bool = False) -> TrainResult:
    """Train (or, with ``resume``, continue from the last checkpoint in ``config.out``; with
    ``force``, start afresh in a folder that holds an earlier run: see `prepare_folder`)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    algo_cls = learner_class(config.algo)
    off_policy = is_off_policy(config.algo)
    zoo, chain = resolve(config)
    config = with_yaml_env_kwargs(config, zoo)
    check_algo_kwargs(algo_cls, zoo)
    total = config.n_timesteps or zoo.n_timesteps
    out = config.out
    prepare_folder(out, resume, force)
    checkpoints = _Checkpoints(out / "checkpoints")
    last = checkpoints.last() if resume else None
    if resume and last is None:
        raise UsageError(f"--resume: no checkpoint in {out / 'checkpoints'} (last.json is missing)")

    env = _vec_env(config, chain, zoo.n_envs, native=config.vec_env == "native")
    eval_env = eval_vec_env(config, chain)
    if zoo.normalize is not None:
        gamma = zoo.algo_kwargs.get("gamma", 0.99)
        if last is not None and last["vecnormalize"]:
            env = VecNormalize.load(str(checkpoints.folder / last["vecnormalize"]), env)
            env.training = True
        else:
            env = VecNormalize(env, gamma=gamma, **zoo.normalize)
        eval_env = VecNormalize(
            eval_env,
            training=False,
            norm_reward=False,
            gamma=gamma,
            **{k: v for k, v in zoo.normalize.items() if k not in ("norm_reward", "training")},
        )
    if last is None:
        env.seed(config.seed)
        write_text(
            out / RUN_FILE, json.dumps(_run_record(config, zoo, chain, total), indent=2, default=str) + "\n"
        )
        model = algo_cls(
            zoo.policy,
            env,
            seed=config.seed,
            tensorboard_log=str(out / "tb"),
            verbose=config.verbose,
            device="cpu",
            **zoo.sb3_kwargs(env.action_space.shape[0]),
        )
    else:
        model = algo_cls.load(
            checkpoints.folder / last["model"], env=env, device="cpu", tensorboard_log=str(out / "tb")
        )
        if off_policy and last["replay_buffer"]:
            model.load_replay_buffer(checkpoints.folder / last["replay_buffer"])
        env.seed(config.seed + model.num_timesteps)  # fresh episodes after the resume point

    t0 = time.perf_counter()
    resumed_at = None if last is None else int(model.num_timesteps)
    callbacks = _callbacks(config, chain, zoo, eval_env, checkpoints, off_policy, t0, resumed_at)
    interrupted = False
    try:  # learn(0) too: it sets up the callbacks that the last evaluation below uses
        model.learn(
            max(total - model.num_timesteps, 0),
            callback=callbacks,
            progress_bar=config.progress_bar,
            reset_num_timesteps=last is None,
            tb_log_name=config.algo.upper(),
        )
    except KeyboardInterrupt:
        interrupted = True
        print(f"\ninterrupted at {model.num_timesteps} steps: saving a checkpoint", file=sys.stderr)
    checkpoints.save(model, off_policy)
    vn = model.get_vec_normalize_env()
    final_spec = _spec(config, chain, vn, model.num_timesteps)
    save_policy(out / "final", exported(model, config.algo), vn, final_spec)
    callbacks[0].evaluate_at_end()  # best/ and the evaluation rows are this run's
    env.close()
    eval_env.close()
    return TrainResult(
        out, model.num_timesteps, interrupted, time.perf_counter() - t0, callbacks[0].best_mean_reward
    )


def _run_record(config: TrainConfig, zoo: ZooConfig, chain, total: int) -> dict[str, Any]:
    record = asdict(config)
    record["resolved"] = {
        "n_timesteps": total,
        "policy": zoo.policy,
        "n_envs": zoo.n_envs,
        "normalize": zoo.normalize,
        "wrappers": chain,
        "algo_kwargs": dict(zoo.algo_kwargs),
    }
    return record


# --------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--recipe",
        metavar="NAME",
        help="train a recipe of training/recipes/ (algorithm, env, wrappers, hyperparameters, budget); "
        "'list' lists them",
    )
    what.add_argument(
        "--algo",
        choices=TRAIN_ALGOS,
        help="the algorithm (ppo_lstm: sb3-contrib's RecurrentPPO; sbx_td3: SBX's TD3 in JAX, "
        'pip install -e ".[fast-rl]", saved as an SB3 TD3 policy)',
    )
    parser.add_argument("--env", help=f"registered env id (default {DEFAULT_ENV_ID}; not with --recipe)")
    parser.add_argument(
        "--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help="env keywords (values read as YAML)"
    )
    parser.add_argument(
        "--obs-wrapper",
        choices=sorted(OBS_WRAPPERS),
        help="observation variant (not with --recipe): none (the env's), oracle (true state), "
        "history (angle/voltage history), "
        "angle (the last angle and voltage, for ppo_lstm), "
        "integral (the env's plus the integral of θ_ref − θ, see training.rl_wrappers.ErrorIntegral)",
    )
    parser.add_argument(
        "--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="overrides of the YAML entry"
    )
    parser.add_argument(
        "--hyperparams-file",
        type=Path,
        help="YAML file (default training/hyperparams/<algo>.yml; not with --recipe)",
    )
    parser.add_argument("-n", "--n-timesteps", type=int, help="agent steps (default: the YAML's n_timesteps)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--out",
        type=Path,
        help="run folder (default runs/<algo>-<env>-<obs-wrapper>-s<seed> in the current directory); "
        "a fresh run needs it new or empty",
    )
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    again.add_argument("--force", action="store_true", help="clear the earlier run in --out and start afresh")
    parser.add_argument(
        "--eval-freq", type=int, help="agent steps between evaluations (default the recipe's, else 20000)"
    )
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation (default 5)")
    parser.add_argument("--checkpoint-freq", type=int, default=50_000, help="agent steps between checkpoints")
    parser.add_argument(
        "--vec-env",
        choices=VEC_ENVS,
        default="native",
        help="training envs: native (the env's batched vector env where the wrappers allow) or dummy",
    )
    parser.add_argument("--save-policy", type=Path, help="also copy the best policy folder here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("-v", "--verbose", type=int, default=0, help="SB3 verbosity (0, 1, 2)")


def _recipe_of(args: argparse.Namespace) -> Recipe | None:
    """The recipe that ``--recipe`` names (None: ``--algo``); `UsageError` for an unknown one or
    for options that a recipe sets itself."""
    if args.recipe is None:
        return None
    clash = [flag for flag, value in (("--env", args.env), ("--obs-wrapper", args.obs_wrapper),
             ("--hyperparams-file", args.hyperparams_file)) if value is not None]  # fmt: skip
    if clash:
        raise UsageError(
            f"--recipe {args.recipe} sets the env, wrappers and hyperparameters: drop {', '.join(clash)}"
        )
    try:
        return read_recipe(args.recipe)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The `TrainConfig` of the command line, its hyperparameter entry read and checked: what the
    user got wrong (a value, an env id without an entry, a missing file, an unknown recipe)
    raises `UsageError`."""
    recipe = _recipe_of(args)
    algo = args.algo if recipe is None else recipe.algo
    env_id = (args.env or DEFAULT_ENV_ID) if recipe is None else recipe.env_id
    env_id = env_id.split(":")[-1]
    obs_wrapper = args.obs_wrapper or "none"
    eval_freq = args.eval_freq or (recipe.eval_freq if recipe is not None else None) or 20_000
    name = f"{algo}-{env_id}-{obs_wrapper}" if recipe is None else recipe.name
    out = args.out or Path("runs") / f"{name}-s{args.seed}"
    try:
        learner_class(algo)  # a missing optional learner (SBX) is the user's to install
        config = TrainConfig(
            algo=algo,
            out=out,
            env_id=env_id,
            env_kwargs=dict(parse_assignment(a) for a in args.env_kwargs),
            obs_wrapper=obs_wrapper,
            hyperparams=dict(parse_assignment(a) for a in args.hyperparams),
            hyperparams_file=args.hyperparams_file,
            n_timesteps=args.n_timesteps,
            seed=args.seed,
            eval_freq=eval_freq,
            eval_episodes=args.eval_episodes,
            checkpoint_freq=args.checkpoint_freq,
            progress_bar=not args.no_progress,
            verbose=args.verbose,
            vec_env=args.vec_env,
            command="sma-gym train " + shlex.join(sys.argv[2:]) if sys.argv[1:2] == ["train"] else "",
            recipe=None if recipe is None else recipe.name,
        )
        zoo, _ = resolve(config)
        merged = with_yaml_env_kwargs(config, zoo)
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc)) from exc
    import gymnasium as gym

    try:  # the env with the user's keywords: an unknown id, keyword or value is theirs to fix
        make_env(merged.env_id, merged.env_kwargs, ()).close()
    except (ValueError, TypeError, gym.error.Error) as exc:
        raise UsageError(f"--env {config.env_id} --env-kwargs {' '.join(args.env_kwargs)}: {exc}") from exc
    return config


def copy_policy(src: Path, dst: Path) -> None:
    """Copy a policy folder's files (model, statistics, ``policy.json``), swapped in whole."""
    import shutil

    from controllers.policy import POLICY_FILE, PolicySpec

    spec = PolicySpec.read(src)
    names = [n for n in (spec.model_file, spec.vecnormalize_file, POLICY_FILE) if n is not None]
    replace_folder(dst, lambda tmp: [shutil.copyfile(src / n, tmp / n) for n in names])


def list_recipes() -> str:
    """``--recipe list``: one line per recipe, its name and description."""
    recipes = [read_recipe(name) for name in recipe_names()]
    width = max(len(r.name) for r in recipes)
    return "\n".join(f"{r.name:<{width}}  {r.algo:<8} {r.description}" for r in recipes) + "\n"


def run(args: argparse.Namespace) -> int:
    if args.recipe == "list":
        print(list_recipes(), end="")
        return 0
    config = config_from_args(args)
    result = train(config, resume=args.resume, force=args.force)
    what = (
        f"recipe {config.recipe}"
        if config.recipe
        else f"{config.algo} on {config.env_id} ({config.obs_wrapper})"
    )
    print(
        f"{what}: {result.num_timesteps} agent steps in "
        f"{result.wall_seconds:.0f} s, best evaluation return {result.best_mean_reward:.1f}"
    )
    print(f"run folder: {result.out}  (its best policy: sma-gym evaluate {shlex.quote(str(result.out))})")
    if args.save_policy is not None:
        copy_policy(result.out / "best", args.save_policy)
        print(f"  best policy copied to {args.save_policy}")
    return 130 if result.interrupted else 0
