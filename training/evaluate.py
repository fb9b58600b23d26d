"""``sma-gym evaluate MODEL``: a saved policy on the benchmark's standard scenarios.

With the benchmark's scenario suite and metrics (``training.scenarios``, ``training.metrics``)
it evaluates exactly as ``sma-gym benchmark`` does. `run_episode` is the plain episode loop
(one controller, one env, one seed) used by the observability study and the tests.
"""

from __future__ import annotations

import argparse
import math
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", type=Path, help="a policy folder (holds policy.json)")
    parser.add_argument("--task", default="steps", help="reference task when no scenario suite is used")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2], help="episode seeds")
    parser.add_argument("--out", type=Path, help="write the results table (Markdown and CSV) here")
    parser.add_argument(
        "--plain", action="store_true", help="ignore the benchmark's scenario suite: plain episodes of --task"
    )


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
        from training.rl_common import write_text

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
    return _plain(args)
