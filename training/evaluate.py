"""``sma-gym evaluate POLICY``: a saved policy on the benchmark's standard scenarios.

POLICY is a policy folder (``training/policies/<name>``, any folder with ``policy.json``) or the
run folder that ``sma-gym train`` prints (its ``best/`` policy); `policy_folder` resolves it.
`evaluate_on_scenarios` runs the policy through the scenario suite (``training.scenarios``) with
the benchmark's env, episode loop and metrics (``training.benchmark``, ``training.metrics``), so
its rows equal the policy's rows of ``sma-gym benchmark``; ``--compare lqr`` adds classic
controllers. `run_episode` is the plain episode loop on an env's own task (one controller, one
env, one seed), used by the observability study and the tests (``--plain``).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sma_gym.tasks import TASKS
from training.cli import UsageError, names, nonnegative_int

HELP = "evaluate a saved policy (a policy folder or a sma-gym train run folder) on the standard scenarios"


@dataclass(frozen=True)
class EpisodeMetrics:
    """rmse_deg: tracking RMSE over the episode (°); peak_T: highest wire temperature (°C);
    energy_J: Joule energy ∑ V²/R dt (J); over_temperature: T passed T_max; steps; episode_return."""

    rmse_deg: float
    peak_T: float
    energy_J: float
    over_temperature: bool
    steps: int
    episode_return: float


def run_episode(
    controller: Any, env: Any, seed: int | None, options: Mapping[str, Any] | None = None
) -> EpisodeMetrics:
    """Run ``controller`` (``reset``/``act``) for one episode of ``env`` reset with ``seed``."""
    obs, info = env.reset(seed=seed, options=None if options is None else dict(options))
    controller.reset(seed=seed)
    p = env.unwrapped.episode_params
    dt = env.unwrapped.dt
    sq_err, peak, energy, total, steps, over = 0.0, info["state"][2], 0.0, 0.0, 0, False
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(controller.act(obs, info))
        x = info["state"]
        sq_err += (x[0] - info["reference"]) ** 2
        peak = max(peak, x[2])
        energy += info["voltage"] ** 2 / p.resistance * dt
        total += reward
        over = over or info["over_temperature"]
        steps += 1
        done = terminated or truncated
    rmse = math.degrees(math.sqrt(sq_err / steps))
    return EpisodeMetrics(rmse, float(peak), float(energy), bool(over), steps, float(total))


def evaluate_folder(
    path: Path, seeds: list[int], task: str, env_overrides: Mapping[str, Any]
) -> list[EpisodeMetrics]:
    """`run_episode` of the policy in ``path`` on its own env with ``task`` for each seed."""
    from controllers.policy import PolicyController

    controller = PolicyController.load(path)
    env = controller.make_env(task=task, **env_overrides)
    try:
        return [run_episode(controller, env, s) for s in seeds]
    finally:
        env.close()


def evaluate_on_scenarios(
    path: Path, scenarios: list[str], seed: int = 0, scale: float = 1.0, label=None, progress=None
):
    """The policy in ``path`` through each benchmark scenario, with the benchmark's env, episode
    loop and metrics; returns ``[(Job, metrics, trajectory dict)]`` as `training.benchmark` does.
    ``progress`` (e.g. ``print``) gets the benchmark's line for each finished scenario."""
    import time

    from controllers.policy import PolicyController
    from training import benchmark
    from training.metrics import progress_line
    from training.scenarios import make_scenario

    controller = PolicyController.load(path)
    name = label or benchmark.RL_PREFIX + Path(path).name
    results = []
    for i, scenario_name in enumerate(scenarios):
        scenario = make_scenario(scenario_name, seed=seed, params=benchmark.nominal_params(), scale=scale)
        env = benchmark.policy_env(controller, scenario)
        t0 = time.perf_counter()
        metrics, traj = benchmark.run_episode(controller, scenario, env, seed=seed)
        metrics["wall_s"] = time.perf_counter() - t0
        env.close()
        results.append((benchmark.Job(name, scenario_name, seed, scale), metrics, traj.as_dict()))
        if progress is not None:
            progress(progress_line(i + 1, len(scenarios), name, scenario_name, metrics))
    return results


def policy_folder(path: Path) -> tuple[Path, str]:
    """(policy folder, label) of what ``path`` names: a policy folder (or its ``policy.json``) as
    is, labelled by its name; a run folder of ``sma-gym train`` by its ``best/`` policy, labelled
    by the run's name. Anything else, or a policy folder with files missing, raises `UsageError`."""
    from controllers.policy import POLICY_FILE, PolicySpec

    path = Path(path)
    if path.name == POLICY_FILE and path.is_file():
        path = path.parent
    if not path.exists():
        raise UsageError(f"{path}: no such folder")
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
        help="a policy folder (holds policy.json), or a run folder of sma-gym train (its best policy)",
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
            f"| {seed} | {m.rmse_deg:.2f} | {m.peak_T:.1f} | {m.energy_J:.1f} | {m.over_temperature} | "
            f"{m.episode_return:.1f} |"
        )
    rmse = np.mean([m.rmse_deg for m in rows])
    lines.append(f"| mean | {rmse:.2f} | {max(m.peak_T for m in rows):.1f} | | | |")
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
    results = evaluate_on_scenarios(folder, scenarios, args.seed, args.scale, label=label, progress=print)
    if compare:
        jobs = [benchmark.Job(c, s, args.seed, args.scale) for s in scenarios for c in compare]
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
