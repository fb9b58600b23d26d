"""Learning curves from the ``evaluations.csv`` files that ``sma-gym train`` writes.

PYTHONPATH=. python -m training.rl_plots runs/ppo-ship/evaluations.csv -o docs/img/rl_learning_curve.png

With ``--bands`` the runs are grouped by their folder name less its ``-s<seed>`` tail (the
default ``--out`` of ``sma-gym train``), and each group is drawn as the interquartile mean over
its seeds with a 95 % stratified bootstrap band (`training.stats`), against agent steps or, with
``--x wall_seconds``, wall-clock time; a Markdown table gives each group's final IQM [95 % CI] and
the probability that a run of one group ends above a run of another. With ``--scores`` the files
are the ``results.json`` of ``sma-gym evaluate --out`` (one folder per run, named as above), and
the table gives the benchmark metrics instead: per scenario the IQM [95 % CI] over seeds, and the
probability that a run of one group has the lower value, scenarios as strata.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "benchmark_scores",
    "curve_band",
    "final_returns",
    "improvement_table",
    "plot_learning_bands",
    "plot_learning_curves",
    "read_evaluations",
    "scores_table",
    "seed_groups",
]
SCORE_METRICS = ("rmse_deg", "steady_error_deg")
X_AXES = {"timesteps": "agent steps (0.1 s each)", "wall_seconds": "wall-clock time (s)"}
SEED_TAIL = re.compile(r"-s\d+$")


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
    fig, ax, colors = _figure()
    for (label, paths), color in zip(groups.items(), colors, strict=False):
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
    _save(fig, ax, out, X_AXES["timesteps"], "evaluation return (5 staircase episodes)", title)


def _figure():
    """(figure, axes, colour cycle) of one learning-curve plot, on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.0), constrained_layout=True)
    return fig, ax, plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _save(fig, ax, out: str | Path, xlabel: str, ylabel: str, title: str) -> None:
    """Label, grid and legend, then the PNG written atomically and the figure closed."""
    import matplotlib.pyplot as plt

    from sma_gym._io import atomic_write

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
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


def seed_groups(paths: Sequence[str | Path]) -> dict[str, list[Path]]:
    """``evaluations.csv`` paths grouped by their run folder's name less a ``-s<seed>`` tail."""
    groups: dict[str, list[Path]] = {}
    for p in map(Path, paths):
        groups.setdefault(SEED_TAIL.sub("", p.parent.name), []).append(p)
    return groups


def _held(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """y of the last evaluation at or before each grid point (x ascending, grid ≥ x[0])."""
    return y[np.searchsorted(x, grid, side="right") - 1]


def curve_band(
    runs: Sequence[Mapping[str, np.ndarray]], x: str = "timesteps", points: int = 50, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(grid, IQM, CI low, CI high) of the evaluation return over ``runs`` (`read_evaluations`
    dicts). x="timesteps": the evaluation steps that every run has; x="wall_seconds": ``points``
    times from the latest first evaluation to the earliest last one, each run's latest return
    held in between. The band is the 95 % stratified bootstrap CI of the IQM (one stratum)."""
    from training.stats import iqm, stratified_bootstrap_ci

    if x not in X_AXES:
        raise ValueError(f"x must be one of {sorted(X_AXES)}, got {x!r}")
    if not runs or any(len(r["timesteps"]) == 0 for r in runs):
        raise ValueError("curve_band needs at least one run, each with at least one evaluation")
    if x == "timesteps":
        grid = sorted(set.intersection(*(set(r["timesteps"].tolist()) for r in runs)))
        if not grid:
            raise ValueError("the runs share no evaluation step: compare them against wall_seconds")
        grid = np.array(grid)
        table = np.array([[r["mean_return"][r["timesteps"] == g][0] for g in grid] for r in runs])
    else:
        start = max(float(r["wall_seconds"][0]) for r in runs)
        stop = min(float(r["wall_seconds"][-1]) for r in runs)
        grid = np.linspace(start, max(start, stop), points)
        table = np.array([_held(r["wall_seconds"], r["mean_return"], grid) for r in runs])
    centre = np.array([iqm(col) for col in table.T])
    bands = np.array([stratified_bootstrap_ci(col, seed=seed) for col in table.T])
    return grid, centre, bands[:, 0], bands[:, 1]


def final_returns(paths: Sequence[str | Path]) -> np.ndarray:
    """The last evaluation return of each run (its ``evaluations.csv``)."""
    return np.array([read_evaluations(p)["mean_return"][-1] for p in paths])


def improvement_table(scores: Mapping[str, np.ndarray], seed: int = 0) -> str:
    """Markdown: each group's IQM [95 % stratified bootstrap CI] and P(row > column), higher
    scores better (the probability that a run of the row scores above a run of the column)."""
    from training.stats import iqm, probability_of_improvement, stratified_bootstrap_ci

    names = list(scores)
    lines = [
        "| group | runs | IQM [95 % CI] | " + " | ".join(f"P(> {n})" for n in names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for a in names:
        low, high = stratified_bootstrap_ci(scores[a], seed=seed)
        cells = ["–" if a == b else f"{probability_of_improvement(scores[a], scores[b]):.2f}" for b in names]
        head = f"| {a} | {len(scores[a])} | {iqm(scores[a]):.1f} [{low:.1f}, {high:.1f}] | "
        lines.append(head + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def benchmark_scores(
    paths: Sequence[str | Path], metrics: Sequence[str] = SCORE_METRICS
) -> dict[str, dict[str, dict[str, list[float]]]]:
    """{group: {metric: {scenario: [one value per run]}}} from ``sma-gym evaluate --out`` files
    (``results.json``), grouped as `seed_groups` groups them."""
    import json

    out: dict[str, dict[str, dict[str, list[float]]]] = {}
    for group, files in seed_groups(paths).items():
        table = out.setdefault(group, {m: {} for m in metrics})
        for path in files:
            for row in json.loads(Path(path).read_text()):
                for m in metrics:
                    table[m].setdefault(row["scenario"], []).append(float(row["metrics"][m]))
    return out


def scores_table(scores: Mapping[str, Mapping[str, Mapping[str, Sequence[float]]]], seed: int = 0) -> str:
    """Markdown of `benchmark_scores`: per group and metric, each scenario's IQM [95 % CI] over
    runs, and P(lower than g): the probability that a run of the row's group has a lower value
    than a run of group g on the same scenario (averaged over the scenarios; lower is better)."""
    from training.stats import iqm, probability_of_improvement, stratified_bootstrap_ci

    names = list(scores)
    first = next(iter(scores.values()))
    scenarios = list(next(iter(first.values())))
    lines = [
        "| group | metric | runs | " + " | ".join(f"{s} IQM [95 % CI]" for s in scenarios) + " | "
        + " | ".join(f"P(lower than {n})" for n in names) + " |",
        "|---|---|---|" + "---|" * (len(scenarios) + len(names)),
    ]  # fmt: skip
    for a in names:
        for metric, by_scenario in scores[a].items():
            cells = []
            for s in scenarios:
                low, high = stratified_bootstrap_ci(by_scenario[s], seed=seed)
                cells.append(f"{iqm(by_scenario[s]):.2f} [{low:.2f}, {high:.2f}]")
            for b in names:
                negated = [[-v for v in scores[g][metric][s]] for g in (a, b) for s in scenarios]
                p = probability_of_improvement(negated[: len(scenarios)], negated[len(scenarios) :])
                cells.append("–" if a == b else f"{p:.2f}")
            runs = len(by_scenario[scenarios[0]])
            lines.append(f"| {a} | {metric} | {runs} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_learning_bands(
    groups: Mapping[str, Sequence[str | Path]], out: str | Path, x: str = "timesteps", title: str = ""
) -> None:
    """One IQM line and 95 % CI band per group (`curve_band`) against ``x``; atomically written PNG."""
    fig, ax, colors = _figure()
    for (label, paths), color in zip(groups.items(), colors, strict=False):
        grid, centre, low, high = curve_band([read_evaluations(p) for p in paths], x)
        ax.fill_between(grid, low, high, color=color, alpha=0.25, lw=0)
        ax.plot(grid, centre, color=color, lw=2.0, label=f"{label} (IQM of {len(paths)} seeds, 95 % CI)")
    _save(fig, ax, out, X_AXES[x], "evaluation return", title)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="plot learning curves of sma-gym train runs", allow_abbrev=False
    )
    parser.add_argument(
        "csv", nargs="+", type=Path, help="evaluations.csv files (one group each); with --scores results.json"
    )
    parser.add_argument("-o", "--out", type=Path, help="PNG to write (not with --scores)")
    parser.add_argument("--title", default="")
    parser.add_argument("--log-x", action="store_true", help="logarithmic agent-step axis")
    parser.add_argument(
        "--lqr-reference",
        action="store_true",
        help="draw LQR's return on the first run's evaluation episodes",
    )
    parser.add_argument(
        "--bands", action="store_true", help="group the runs by seed: IQM lines with 95 %% CI bands"
    )
    parser.add_argument("--x", choices=sorted(X_AXES), default="timesteps", help="with --bands: the x axis")
    parser.add_argument(
        "--scores", action="store_true", help="the files are results.json of sma-gym evaluate: print a table"
    )
    args = parser.parse_args(argv)
    if args.scores:
        print(scores_table(benchmark_scores(args.csv)), end="")
        return 0
    if args.out is None:
        parser.error("-o/--out is required (a PNG to write) unless --scores")
    if args.bands:
        groups = seed_groups(args.csv)
        plot_learning_bands(groups, args.out, args.x, args.title)
        print(improvement_table({k: final_returns(v) for k, v in groups.items()}), end="")
        return 0
    reference = lqr_eval_return(args.csv[0].parent) if args.lqr_reference else None
    if reference is not None:
        print(f"LQR on the evaluation episodes of {args.csv[0].parent}: mean return {reference:.1f}")
    groups = {p.parent.name: [p] for p in args.csv}
    plot_learning_curves(groups, args.out, args.title, reference, log_x=args.log_x)
    return 0


if __name__ == "__main__":
    sys.exit(main())
