"""``sma-gym evaluate POLICY``: a saved policy on the benchmark's standard scenarios.

POLICY is a policy folder (any folder with ``policy.json``), the run folder that ``sma-gym train``
prints (its ``best/`` policy), or the name of a shipped policy (``td3_ekfui``, a folder of
``training/policies/``; ``rl-td3_ekfui``, its benchmark label, too); `policy_folder` resolves it.
`evaluate_on_scenarios` runs the policy through the scenario suite (``training.scenarios``) with
the benchmark's env and run (``training.benchmark``), so its rows equal the policy's rows of
``sma-gym benchmark``; ``--compare lqr`` adds classic controllers. ``--plain`` instead runs
episodes of the env's own task and prints their `EpisodeSummary` (`summarize_episode`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from sma_gym.tasks import TASKS
from training.cli import UsageError, names, nonnegative_int
from training.metrics import EpisodeSummary
from training.runner import run_episode

HELP = (
    "evaluate a saved policy (a policy folder, a sma-gym train run folder or a shipped policy's name) "
    "on the standard scenarios"
)


def summarize_episode(controller: Any, env: Any, seed: int | None) -> EpisodeSummary:
    """The `EpisodeSummary` of one episode of ``controller`` on ``env`` reset with ``seed``."""
    traj = run_episode(env, controller, seed)
    return EpisodeSummary.of(traj, env.unwrapped.episode_params, env.unwrapped.dt)


def evaluate_folder(
    path: Path, seeds: list[int], task: str, env_overrides: Mapping[str, Any]
) -> list[EpisodeSummary]:
    """`summarize_episode` of the policy in ``path`` on its own env with ``task`` for each seed."""
    from controllers.policy import PolicyController

    controller = PolicyController.load(path)
    env = controller.make_env(task=task, **env_overrides)
    try:
        return [summarize_episode(controller, env, s) for s in seeds]
    finally:
        env.close()


def evaluate_on_scenarios(
    path: Path, scenarios: list[str], seed: int = 0, scale: float = 1.0, label=None, progress=None, guard=True
):
    """The policy in ``path`` (under its thermal guard unless ``guard`` is False) through each
    benchmark scenario, with the benchmark's env, episode loop and metrics; returns
    ``[(Job, metrics, trajectory dict)]`` as `training.benchmark` does.
    ``progress`` (e.g. ``print``) gets the benchmark's line for each finished scenario."""
    from controllers.guard import DEFAULT_GUARD
    from controllers.policy import PolicyController
    from training import benchmark
    from training.metrics import progress_line

    controller = PolicyController.load(path, guard=DEFAULT_GUARD if guard else None)
    name = label or benchmark.RL_PREFIX + Path(path).name
    results = []
    for i, scenario_name in enumerate(scenarios):
        job = benchmark.Job(name, scenario_name, seed, scale, guard=guard)
        scenario = benchmark.job_scenario(job)
        env = benchmark.policy_env(controller, scenario)
        results.append(benchmark.timed_run(job, scenario, controller, env))
        if progress is not None:
            progress(progress_line(i + 1, len(scenarios), name, scenario_name, results[-1][1]))
    return results


def shipped_policy(name: str) -> Path | None:
    """The folder of the shipped policy ``name`` (``td3_ekfui`` or its label ``rl-td3_ekfui``),
    or None when no shipped policy has that name."""
    from training.benchmark import RL_PREFIX, policy_folders

    shipped = policy_folders()
    return shipped.get(name) or shipped.get(RL_PREFIX + name)


def shipped_policy_names() -> list[str]:
    """The names of the shipped policies (the folders of ``training/policies/``)."""
    from training.benchmark import RL_PREFIX, policy_folders

    return [label.removeprefix(RL_PREFIX) for label in policy_folders()]


def policy_folder(path: Path) -> tuple[Path, str]:
    """(policy folder, label) of what ``path`` names: a policy folder (or its ``policy.json``) as
    is, labelled by its name; a run folder of ``sma-gym train`` by its ``best/`` policy, labelled
    by the run's name; a path that does not exist but is a shipped policy's name (`shipped_policy`)
    by that policy. Anything else, or a policy folder with files missing, raises `UsageError`."""
    from controllers.policy import POLICY_FILE, PolicySpec

    path = Path(path)
    if path.name == POLICY_FILE and path.is_file():
        path = path.parent
    if not path.exists():
        shipped = shipped_policy(str(path))
        if shipped is None:
            raise UsageError(
                f"{path}: no such folder, nor a shipped policy; expected a policy folder, a run folder of "
                f"sma-gym train or one of {', '.join(shipped_policy_names())}"
            )
        path = shipped
    if (path / POLICY_FILE).is_file():
        folder, label = path, path.resolve().name
    elif (path / "best" / POLICY_FILE).is_file():
        folder, label = path / "best", path.resolve().name
    else:
        raise UsageError(
            f"{path} is neither a policy folder (it holds no {POLICY_FILE}) nor a run folder of "
            f"sma-gym train (no best/{POLICY_FILE})"
        )
    try:
        spec = PolicySpec.read(folder)
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{folder / POLICY_FILE} is not a policy spec: {exc}") from exc
    missing = [n for n in (spec.model_file, spec.vecnormalize_file) if n and not (folder / n).is_file()]
    if missing:
        raise UsageError(f"{folder} lacks {', '.join(missing)}, which its {POLICY_FILE} names")
    return folder, label


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "model",
        type=Path,
        metavar="POLICY",
        help="a policy folder (holds policy.json), a run folder of sma-gym train (its best policy), or the "
        f"name of a shipped policy ({', '.join(shipped_policy_names())})",
    )
    from training.benchmark import add_scenario_arguments

    add_scenario_arguments(parser)
    parser.add_argument(
        "--compare", help="comma-separated classic controllers to run beside it, e.g. lqr,pid"
    )
    parser.add_argument("--out", type=Path, help="write the tables (Markdown, CSV, JSON) and plots here")
    parser.add_argument(
        "--plain", action="store_true", help="no scenario suite: episodes of the env's --task with --seeds"
    )
    parser.add_argument(
        "--task", choices=sorted(TASKS), default="steps", help="with --plain: the env's reference task"
    )
    parser.add_argument(
        "--seeds", type=nonnegative_int, nargs="+", default=[0, 1, 2], help="with --plain: episode seeds"
    )


def _plain(args: argparse.Namespace, folder: Path) -> int:
    rows = evaluate_folder(folder, args.seeds, args.task, {})
    header = "| seed | RMSE (°) | peak T (°C) | energy (J) | over T_max | return |"
    lines = [header, "|---|---|---|---|---|---|"]
    for seed, m in zip(args.seeds, rows, strict=True):
        lines.append(
            f"| {seed} | {m.rmse_deg:.2f} | {m.peak_T_C:.1f} | {m.energy_J:.1f} | {m.over_temperature} | "
            f"{m.episode_return:.1f} |"
        )
    rmse = np.mean([m.rmse_deg for m in rows])
    lines.append(f"| mean | {rmse:.2f} | {max(m.peak_T_C for m in rows):.1f} | | | |")
    print(f"{folder} on task {args.task!r}:")
    print("\n".join(lines))
    if args.out is not None:
        from sma_gym._io import write_text

        write_text(args.out / "evaluation.md", "\n".join(lines) + "\n")
        keys = list(asdict(rows[0]))
        csv = [",".join(["seed", *keys])] + [
            ",".join([str(s), *(str(v) for v in asdict(m).values())])
            for s, m in zip(args.seeds, rows, strict=True)
        ]
        write_text(args.out / "evaluation.csv", "\n".join(csv) + "\n")
    return 0


def run(args: argparse.Namespace) -> int:
    from training import benchmark
    from training.scenarios import scenario_names

    scenarios = names(args.scenario, scenario_names(), "scenario")
    compare = [] if args.compare is None else names(args.compare, benchmark.CLASSIC, "--compare controller")
    folder, label = policy_folder(args.model)
    from controllers.policy import POLICY_FILE, PolicySpec

    spec = PolicySpec.read(folder)
    print(f"policy: {folder / POLICY_FILE} ({spec.algo}, {spec.timesteps} agent steps on {spec.env_id})")
    import torch

    torch.set_num_threads(1)
    if args.plain:
        return _plain(args, folder)
    return _scenarios(args, folder, benchmark.RL_PREFIX + label, scenarios, compare)


def _scenarios(args: argparse.Namespace, folder: Path, label: str, scenarios, compare) -> int:
    from training import benchmark

    print(f"sma-gym evaluate: {label} on {len(scenarios)} scenarios")
    guard = not args.no_guard
    results = evaluate_on_scenarios(folder, scenarios, args.seed, args.scale, label, print, guard)
    if compare:
        jobs = [benchmark.Job(c, s, args.seed, args.scale, guard=guard) for s in scenarios for c in compare]
        print(f"and {len(jobs)} runs of {', '.join(compare)} beside it")
        results += benchmark.run_benchmark(jobs, workers=1, progress=print)
    header, rows = benchmark.results_table(results)
    md = benchmark.markdown(header, rows)
    print(md)
    if args.out is not None:
        command = "sma-gym evaluate " + " ".join(sys.argv[2:])
        benchmark.write_outputs(results, args.out, plots=True, command=command)
        print(f"tables and plots in {args.out}/")
    return 0
