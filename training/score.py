"""``sma-gym benchmark --score``: one normalised score per difficulty level (`sma_gym.levels`).

On each level every controller runs the same ``episodes`` seeded episodes (reset seeds
``seed``, ``seed + 1``, …: the same plants, references and noise for every controller), each
5000 steps (50 s) of the level's ``steps`` task. A run's figure is its tracking RMSE (°, true θ
against θ_ref over the episode), averaged over the episodes. The score normalises it between
zero voltage (0) and the reference controller, ``REFERENCE_CONTROLLER`` (1), as DeepMind Control
and the real-world RL suite report levels:

    score = (RMSE_zero − RMSE) / (RMSE_zero − RMSE_reference)

so a law better than the reference scores above 1. Every law and policy runs under its thermal
guard unless ``--no-guard``; the table also gives the peak wire temperature and the episodes
that passed T_max.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sma_gym._io import write_text
from sma_gym.levels import LEVELS
from training import benchmark
from training.cli import UsageError, names

__all__ = ["REFERENCE_CONTROLLER", "ZERO", "LevelRun", "run", "run_level", "score_table", "scores"]

REFERENCE_CONTROLLER = "pid"  # score 1: the classic law that settles every step of the Monte Carlo
ZERO = "zero-voltage"  # score 0
EPISODE_SECONDS = 50.0


class ZeroVoltage:
    """The score's floor: 0 V at every step."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observation, info) -> np.ndarray:
        return np.zeros(1, dtype=np.float32)


@dataclass(frozen=True)
class LevelRun:
    """``controller`` on ``level`` over ``episodes`` episodes from reset seed ``seed``; the policy
    folder root ``policies`` (None: the shipped ones) and whether the guard is on."""

    controller: str
    level: str
    episodes: int
    seed: int = 0
    policies: str | None = None
    guard: bool = True


def _controller_and_env(run: LevelRun):
    """(controller, env) of a run: the controller as the benchmark builds it, on the
    estimated env with the level's keywords (a policy keeps its other env keywords)."""
    from controllers.policy import make_env

    level = {**LEVELS[run.level], "episode_seconds": EPISODE_SECONDS}
    if run.controller == ZERO:
        return ZeroVoltage(), make_env("sma_gym:SMAArmEstimated-v0", **level)
    if run.controller.startswith(benchmark.RL_PREFIX):
        policy = benchmark.load_policy(run.controller, run.policies, run.guard)
        env_id, own = benchmark.policy_env_keywords(policy, level)
        return policy, make_env(env_id, **own, **level)
    law = benchmark.designed_controller(run.controller, run.guard)
    return law, make_env("sma_gym:SMAArmEstimated-v0", **level)


def run_level(run: LevelRun) -> dict:
    """``{"rmse_deg": [...], "peak_T_C": [...], "over_T_max": [...]}``, one entry per episode
    (`training.runner.run_episode` and the benchmark's RMSE, `training.metrics.rmse_deg`)."""
    from training.metrics import rmse_deg
    from training.runner import run_episode

    controller, env = _controller_and_env(run)
    out = {"rmse_deg": [], "peak_T_C": [], "over_T_max": []}
    for episode in range(run.episodes):
        traj = run_episode(env, controller, run.seed + episode)
        out["rmse_deg"].append(rmse_deg(traj))
        out["peak_T_C"].append(float(traj.T.max()))
        out["over_T_max"].append(bool((env.unwrapped.episode_params.T_max < traj.T).any()))
    env.close()
    return out


def scores(results: dict[tuple[str, str], dict]) -> dict[tuple[str, str], float]:
    """{(controller, level): score} from `run_level`'s results, which hold ``ZERO`` and
    ``REFERENCE_CONTROLLER`` on every level."""
    out = {}
    for (controller, level), r in results.items():
        zero = np.mean(results[(ZERO, level)]["rmse_deg"])
        reference = np.mean(results[(REFERENCE_CONTROLLER, level)]["rmse_deg"])
        out[(controller, level)] = float((zero - np.mean(r["rmse_deg"])) / (zero - reference))
    return out


def score_table(results: dict[tuple[str, str], dict], levels: list[str]) -> str:
    """Markdown: one row per controller, per level its score, mean RMSE, peak T and episodes over
    T_max."""
    s = scores(results)
    head = ["controller"]
    for level in levels:
        head += [f"{level} score", f"{level} RMSE °", f"{level} peak T °C", f"{level} >T_max"]
    lines = ["| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
    for controller in dict.fromkeys(c for c, _ in results):
        cells = [controller]
        for level in levels:
            r = results[(controller, level)]
            hot = f"{sum(r['over_T_max'])}/{len(r['over_T_max'])}"
            rmse, peak = np.mean(r["rmse_deg"]), max(r["peak_T_C"])
            cells += [f"{s[(controller, level)]:.3f}", f"{rmse:.2f}", f"{peak:.1f}", hot]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """``sma-gym benchmark --score``: every controller on every level; writes score.md and
    score.json to ``--out``."""
    given, root = benchmark.policy_root(args)
    levels = names(args.levels, list(LEVELS), "level")
    if not (isinstance(args.episodes, int) and args.episodes >= 1):
        raise UsageError(f"--episodes must be an integer >= 1, got {args.episodes}")
    known = [*benchmark.CLASSIC]
    if not args.no_rl and benchmark.rl_available() is None:
        known += list(benchmark.policy_folders(root))
    chosen = names(args.controller, known, "controller")
    controllers_ = list(dict.fromkeys([ZERO, REFERENCE_CONTROLLER, *chosen]))
    runs = [LevelRun(c, level, args.episodes, args.seed, given, not args.no_guard)
            for c in controllers_ for level in levels]  # fmt: skip
    print(f"sma-gym benchmark --score: {len(controllers_)} controllers × {len(levels)} levels × "
          f"{args.episodes} episodes, {args.jobs} processes", flush=True)  # fmt: skip
    t0 = time.perf_counter()
    if args.jobs == 1:
        outs = [run_level(r) for r in runs]
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            outs = list(pool.map(run_level, runs))
    results = {(r.controller, r.level): out for r, out in zip(runs, outs, strict=True)}
    table = score_table(results, levels)
    command = f"sma-gym benchmark --score --episodes {args.episodes} --seed {args.seed}"
    about = f"Scores per level (`{command}`): 0 = {ZERO}, 1 = {REFERENCE_CONTROLLER}; mean tracking RMSE.\n\n"
    out: Path = args.out
    write_text(out / "score.md", about + table)
    s = scores(results)
    record = [{"controller": c, "level": level, "score": s[(c, level)], **results[(c, level)]}
              for c, level in results]  # fmt: skip
    write_text(out / "score.json", json.dumps(record, indent=1) + "\n")
    print(about + table)
    print(f"{len(runs)} runs in {time.perf_counter() - t0:.1f} s; score.md and score.json in {out}/")
    return 0
