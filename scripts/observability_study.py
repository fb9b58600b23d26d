"""What the EKF-UI observer buys an RL agent: one budget, five observations, IQMs over seeds.

Variants (all on the same plant, reward and staircase task):

- ``raw``: ``SMAArm-v0`` with an `AngleHistory` of 8 agent periods (measured angles and the
  voltages applied), i.e. what an agent without an observer can see;
- ``ekf_ui``: ``SMAArmEstimated-v0``, the EKF-UI estimate ``[θ̂, ω̂, T̂, σ̂, d̂, θ_ref]``;
- ``ekf``: the same env with ``observer="ekf"``, the EKF without the unknown input (no d̂);
- ``oracle``: ``SMAArm-v0`` with `OracleState`, the true ``[θ, ω, T, σ, ξ, θ_ref]``;
- ``lstm``: RecurrentPPO (``ppo_lstm``, always) on ``SMAArm-v0`` with the last measured angle and
  applied voltage only: does a policy's own memory replace the observer?

Each variant is trained with every seed (``sma-gym train`` settings, the YAML of the algorithm),
then its best checkpoint is run at the plant period on held-out staircase episodes. Writes
``runs.csv`` (one row per run) and ``table.md`` (interquartile mean over seeds with its 95 %
stratified bootstrap CI, and the probability that a run of one variant has a lower RMSE than a
run of another) to ``--out``; finished runs are reused, so an interrupted study continues where
it stopped, and several processes can share the work (``--seeds``/``--variants``).

    PYTHONPATH=. python scripts/observability_study.py --algo ppo --seeds 0 1 2 3 4 -n 300000 \
        --table docs/img/observability.md --plot docs/img/observability_curves.png
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers.policy import ALGOS
from sma_gym._io import write_text
from training.evaluate import evaluate_folder, summarize_episode
from training.train import TrainConfig, train


class Variant(NamedTuple):
    algo: str | None  # None: the study's --algo
    env_id: str
    obs_wrapper: str
    env_kwargs: dict
    short: str  # in figure titles
    description: str  # in the table


VARIANTS = {
    "raw": Variant(
        None, "SMAArm-v0", "history", {}, "raw history", "measured angle + voltage history (8 × 0.1 s)"
    ),
    "ekf_ui": Variant(None, "SMAArmEstimated-v0", "none", {}, "EKF-UI", "EKF-UI estimate [θ̂, ω̂, T̂, σ̂, d̂]"),
    "ekf": Variant(
        None,
        "SMAArmEstimated-v0",
        "none",
        {"observer": "ekf"},
        "EKF",
        "EKF estimate, no unknown input [θ̂, ω̂, T̂, σ̂] (d̂ = 0)",
    ),
    "oracle": Variant(None, "SMAArm-v0", "oracle", {}, "true state", "true state [θ, ω, T, σ, ξ] from info"),
    "lstm": Variant(
        "ppo_lstm", "SMAArm-v0", "angle", {}, "LSTM", "LSTM policy on the last measured angle + voltage"
    ),
}
EVAL_SEEDS = (100, 101, 102, 103, 104)
ALGO_NAMES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3", "ppo_lstm": "RecurrentPPO"}


def run_one(variant: str, algo: str, seed: int, n_timesteps: int, out: Path, eval_freq: int = 20_000) -> dict:
    """Train (or reuse) one run and evaluate its best policy on the held-out episodes."""
    spec = VARIANTS[variant]
    algo = spec.algo or algo
    folder = out / f"{variant}-s{seed}"
    record = folder / "study.json"
    if record.is_file():
        return json.loads(record.read_text())
    config = TrainConfig(
        algo=algo,
        out=folder,
        env_id=spec.env_id,
        env_kwargs=spec.env_kwargs,
        obs_wrapper=spec.obs_wrapper,
        n_timesteps=n_timesteps,
        seed=seed,
        eval_freq=eval_freq,
        progress_bar=False,
        command=f"study {variant} {algo} seed {seed}",
    )
    t0 = time.perf_counter()
    resume = (folder / "checkpoints" / "last.json").is_file()
    result = train(config, resume=resume)
    if result.interrupted:
        raise KeyboardInterrupt
    train_s = time.perf_counter() - t0
    metrics = evaluate_folder(folder / "best", list(EVAL_SEEDS), "steps", {})
    row = {
        "variant": variant,
        "algo": algo,
        "seed": seed,
        "timesteps": result.num_timesteps,
        "train_seconds": round(train_s, 1),
        "rmse_deg": float(np.mean([m.rmse_deg for m in metrics])),
        "peak_T": float(max(m.peak_T_C for m in metrics)),
        "over_temperature": int(sum(m.over_temperature for m in metrics)),
        "mean_return": float(np.mean([m.episode_return for m in metrics])),
    }
    write_text(record, json.dumps(row, indent=2) + "\n")
    return row


def table(rows: list[dict], n_timesteps: int, lqr: dict | None = None) -> str:
    """Markdown: per variant the IQM [95 % stratified bootstrap CI] of the RMSE over seeds, the
    seeds' values, and P(lower RMSE than v): that a run of the row beats a run of variant v."""
    from training.stats import iqm, probability_of_improvement, stratified_bootstrap_ci

    rmse = {v: np.array([r["rmse_deg"] for r in rows if r["variant"] == v]) for v in VARIANTS}
    rmse = {v: x for v, x in rmse.items() if len(x)}
    lines = [
        f"{n_timesteps} agent steps (0.1 s each) per run; held-out staircase episodes, seeds "
        f"{EVAL_SEEDS[0]}–{EVAL_SEEDS[-1]}; IQM over seeds [95 % stratified bootstrap CI].",
        "",
        "| observation | algorithm | seeds | staircase RMSE (°) | per seed | peak T (°C) | episodes over "
        "T_max | " + " | ".join(f"P(lower than {v})" for v in rmse) + " |",
        "|---|---|---|---|---|---|---|" + "---|" * len(rmse),
    ]
    for variant, x in rmse.items():
        sel = [r for r in rows if r["variant"] == variant]
        low, high = stratified_bootstrap_ci(x, seed=0)
        beats = [
            "–" if v == variant else f"{probability_of_improvement(-x, -y):.2f}" for v, y in rmse.items()
        ]
        lines.append(
            f"| {variant}: {VARIANTS[variant].description} | {ALGO_NAMES[sel[0]['algo']]} | {len(x)} | "
            f"{iqm(x):.2f} [{low:.2f}, {high:.2f}] | {', '.join(f'{v:.2f}' for v in x)} | "
            f"{max(r['peak_T'] for r in sel):.1f} | {sum(r['over_temperature'] for r in sel)} | "
            + " | ".join(beats)
            + " |"
        )
    if lqr is not None:
        lines.append(
            f"| reference: LQR (defaults) on the EKF-UI estimate | – | – | {lqr['rmse_deg']:.2f} | – | "
            f"{lqr['peak_T']:.1f} | {lqr['over_temperature']} |" + " |" * len(rmse)
        )
    return "\n".join(lines) + "\n"


def lqr_reference() -> dict:
    """`controllers.LQR` with its defaults on ``SMAArmEstimated-v0``, the same held-out episodes."""
    import gymnasium as gym

    from controllers.state_feedback import LQR

    env = gym.make("SMAArmEstimated-v0", task="steps")
    controller = LQR.from_env(env)
    metrics = [summarize_episode(controller, env, s) for s in EVAL_SEEDS]
    return {
        "rmse_deg": float(np.mean([m.rmse_deg for m in metrics])),
        "peak_T": float(max(m.peak_T_C for m in metrics)),
        "over_temperature": int(sum(m.over_temperature for m in metrics)),
        "mean_return": float(np.mean([m.episode_return for m in metrics])),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("--algo", default="ppo", choices=ALGOS)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("-n", "--n-timesteps", type=int, default=300_000, help="agent steps per run")
    parser.add_argument("--eval-freq", type=int, default=20_000, help="agent steps between evaluations")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--out", type=Path, default=Path("runs/observability"))
    parser.add_argument("--table", type=Path, help="also copy table.md here (e.g. docs/img/observability.md)")
    parser.add_argument(
        "--plot", type=Path, help="IQM learning curves with 95 %% CI bands (PNG; also <name>_wall.png)"
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    rows = []
    for seed in args.seeds:  # seed-major: a partial study already compares every variant
        for variant in args.variants:
            row = run_one(variant, args.algo, seed, args.n_timesteps, args.out, args.eval_freq)
            print(json.dumps(row), flush=True)
            rows.append(row)
    keys = list(rows[0])
    csv = [",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]
    write_text(args.out / "runs.csv", "\n".join(csv) + "\n")
    md = table(rows, args.n_timesteps, lqr_reference())
    write_text(args.out / "table.md", md)
    if args.table is not None:
        write_text(args.table, md)
    if args.plot is not None:
        from training.rl_plots import plot_learning_bands

        csvs = {v: [args.out / f"{v}-s{s}" / "evaluations.csv" for s in args.seeds] for v in args.variants}
        groups = {v: [p for p in paths if p.is_file()] for v, paths in csvs.items()}
        groups = {v: p for v, p in groups.items() if p}
        by_algo: dict[str, list[str]] = {}
        for v in groups:
            by_algo.setdefault(ALGO_NAMES[VARIANTS[v].algo or args.algo], []).append(VARIANTS[v].short)
        title = "; ".join(f"{a}: {', '.join(names)}" for a, names in by_algo.items())
        plot_learning_bands(groups, args.plot, "timesteps", title)
        wall = args.plot.with_name(f"{args.plot.stem}_wall{args.plot.suffix}")
        plot_learning_bands(groups, wall, "wall_seconds", title)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
