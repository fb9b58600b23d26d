"""Learning curves from the ``evaluations.csv`` files that ``sma-gym train`` writes.

PYTHONPATH=. python -m training.rl_plots runs/ppo-ship/evaluations.csv -o docs/img/rl_learning_curve.png
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["plot_learning_curves", "read_evaluations"]


def read_evaluations(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of an ``evaluations.csv``: timesteps (agent steps), wall_seconds (s), mean_return."""
    lines = Path(path).read_text().splitlines()
    if not lines or lines[0] != "timesteps,wall_seconds,mean_return":
        raise ValueError(f"{path} is not an evaluations.csv of sma-gym train (header {lines[:1]})")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]]).reshape(-1, 3)
    return {"timesteps": data[:, 0], "wall_seconds": data[:, 1], "mean_return": data[:, 2]}


def plot_learning_curves(
    groups: Mapping[str, Sequence[str | Path]],
    out: str | Path,
    title: str = "",
    max_return: float | None = None,
    log_x: bool = False,
) -> None:
    """One line per group (the mean over its runs, the runs faint); atomically written PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sma_gym._io import atomic_write

    fig, ax = plt.subplots(figsize=(7.0, 4.0), constrained_layout=True)
    for (label, paths), color in zip(
        groups.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False
    ):
        runs = [read_evaluations(p) for p in paths]
        n = min(len(r["timesteps"]) for r in runs)
        for r in runs:
            ax.plot(r["timesteps"], r["mean_return"], color=color, alpha=0.25, lw=0.8)
        mean = np.mean([r["mean_return"][:n] for r in runs], axis=0)
        ax.plot(runs[0]["timesteps"][:n], mean, color=color, lw=2.0, label=f"{label} ({len(runs)} run(s))")
    if max_return is not None:
        ax.axhline(max_return, color="k", ls=":", lw=1.0, label="LQR on EKF-UI (same episodes)")
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel("agent steps (0.1 s each)")
    ax.set_ylabel("evaluation return (5 staircase episodes)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"), suffix=".png")
    plt.close(fig)


def lqr_eval_return(run_folder: str | Path) -> float:
    """Mean return of `controllers.LQR` (defaults) on the evaluation episodes of a training run
    (the same seeded sequence of episodes as its EvalCallback, at the plant period)."""
    import json

    from controllers.state_feedback import LQR
    from training.rl_common import make_env
    from training.runner import run_episode
    from training.train import EVAL_SEED_OFFSET

    config = json.loads((Path(run_folder) / "run.json").read_text())
    env = make_env(config["env_id"], config["env_kwargs"], ())
    controller = LQR.from_env(env)
    returns = []
    for i in range(config["eval_episodes"]):
        seed = config["seed"] + EVAL_SEED_OFFSET if i == 0 else None  # one seeded reset, then the stream
        returns.append(float(np.sum(run_episode(env, controller, seed).reward)))
    return float(np.mean(returns))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="plot learning curves of sma-gym train runs", allow_abbrev=False
    )
    parser.add_argument("csv", nargs="+", type=Path, help="evaluations.csv files (one group each)")
    parser.add_argument("-o", "--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--title", default="")
    parser.add_argument("--log-x", action="store_true", help="logarithmic agent-step axis")
    parser.add_argument(
        "--lqr-reference",
        action="store_true",
        help="draw LQR's return on the first run's evaluation episodes",
    )
    args = parser.parse_args(argv)
    reference = lqr_eval_return(args.csv[0].parent) if args.lqr_reference else None
    if reference is not None:
        print(f"LQR on the evaluation episodes of {args.csv[0].parent}: mean return {reference:.1f}")
    groups = {p.parent.name: [p] for p in args.csv}
    plot_learning_curves(groups, args.out, args.title, reference, log_x=args.log_x)
    return 0


if __name__ == "__main__":
    sys.exit(main())
