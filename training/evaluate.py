"""``sma-gym evaluate MODEL``: a saved policy on the benchmark's standard scenarios.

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

HELP = "evaluate a saved policy folder (training/policies/<name>) on the standard scenarios"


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


def evaluate_on_scenarios(path: Path, scenarios: list[str], seed: int = 0, scale: float = 1.0, label=None):
    """The policy in ``path`` through each benchmark scenario, with the benchmark's env, episode
    loop and metrics; returns ``[(Job, metrics, trajectory dict)]`` as `training.benchmark` does."""
    import time

    from controllers.policy import PolicyController
    from training import benchmark
    from training.scenarios import make_scenario

    controller = PolicyController.load(path)
    name = label or benchmark.RL_PREFIX + Path(path).name
    results = []
    for scenario_name in scenarios:
        scenario = make_scenario(scenario_name, seed=seed, params=benchmark.nominal_params(), scale=scale)
        env = benchmark.policy_env(controller, scenario)
        t0 = time.perf_counter()
        metrics, traj = benchmark.run_episode(controller, scenario, env, seed=seed)
        metrics["wall_s"] = time.perf_counter() - t0
        env.close()
        results.append((benchmark.Job(name, scenario_name, seed, scale), metrics, traj.as_dict()))
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", type=Path, help="a policy folder (holds policy.json)")
    parser.add_argument("--scenario", help="comma-separated benchmark scenarios (default: the whole suite)")
    parser.add_argument(
        "--compare", help="comma-separated classic controllers to run beside it, e.g. lqr,pid"
    )
    parser.add_argument("--seed", type=int, default=0, help="scenario and noise seed (default 0)")
    parser.add_argument("--scale", type=float, default=1.0, help="shorten every scenario by this factor")
    parser.add_argument("--out", type=Path, help="write the tables (Markdown, CSV, JSON) and plots here")
    parser.add_argument(
        "--plain", action="store_true", help="no scenario suite: episodes of the env's --task with --seeds"
    )
    parser.add_argument("--task", default="steps", help="with --plain: the env's reference task")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2], help="with --plain: episode seeds")


def _plain(args: argparse.Namespace) -> int:
    rows = evaluate_folder(args.model, args.seeds, args.task, {})
    header = "| seed | RMSE (°) | peak T (°C) | energy (J) | over T_max | return |"
    lines = [header, "|---|---|---|---|---|---|"]
    for seed, m in zip(args.seeds, rows, strict=True):
        lines.append(
            f"| {seed} | {m.rmse_deg:.2f} | {m.peak_T:.1f} | {m.energy_J:.1f} | {m.over_temperature} | "
            f"{m.episode_return:.1f} |"
        )
    rmse = np.mean([m.rmse_deg for m in rows])
    lines.append(f"| mean | {rmse:.2f} | {max(m.peak_T for m in rows):.1f} | | | |")
    print(f"{args.model} on task {args.task!r}:")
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
    import torch

    torch.set_num_threads(1)
    if args.plain:
        return _plain(args)
    return _scenarios(args)


def _scenarios(args: argparse.Namespace) -> int:
    from training import benchmark
    from training.scenarios import scenario_names

    known = scenario_names()
    scenarios = known if args.scenario is None else [s.strip() for s in args.scenario.split(",") if s.strip()]
    unknown = [s for s in scenarios if s not in known]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; expected some of {known}")
    results = evaluate_on_scenarios(args.model, scenarios, args.seed, args.scale)
    if args.compare:
        names = [c.strip() for c in args.compare.split(",") if c.strip()]
        bad = [c for c in names if c not in benchmark.CLASSIC]
        if bad:
            raise ValueError(f"--compare takes classic controllers {benchmark.CLASSIC}, got {bad}")
        jobs = [benchmark.Job(c, s, args.seed, args.scale) for s in scenarios for c in names]
        results += benchmark.run_benchmark(jobs, workers=1, progress=lambda line: None)
    header, rows = benchmark.results_table(results)
    md = benchmark.markdown(header, rows)
    print(md)
    if args.out is not None:
        command = "sma-gym evaluate " + " ".join(sys.argv[2:])
        benchmark.write_outputs(results, args.out, plots=True, command=command)
        print(f"tables and plots in {args.out}/")
    return 0
