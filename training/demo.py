"""``sma-gym demo``: one scripted episode (bang-bang with a hysteresis-aware band), a summary
and a plot of θ, θ_ref, V, T, σ and ξ."""

from __future__ import annotations

import argparse

from sma_gym.tasks import TASKS
from training.cli import add_out_argument, nonnegative_int

HELP = "run one scripted episode of SMAArm-v0, print a summary and write a plot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="episode seed (default 0)")
    parser.add_argument(
        "--task", choices=sorted(TASKS), default="steps", help="reference task (default steps)"
    )
    add_out_argument(parser, "results/demo")


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import numpy as np

    from sma_gym.plotting import episode_arrays, plot_episode

    env = gym.make("sma_gym:SMAArm-v0", task=args.task)
    obs, info = env.reset(seed=args.seed)
    infos, total, done = [info], 0.0, False
    while not done:
        # heat at 2.5 V while below the reference, else let the wire cool (V = 0)
        voltage = 2.5 if obs[0] < obs[1] else 0.0
        obs, reward, terminated, truncated, info = env.step(np.array([voltage], dtype=np.float32))
        infos.append(info)
        total += reward
        done = terminated or truncated
    a = episode_arrays(infos)
    err = np.degrees(a["theta"] - a["reference"])
    energy = float(np.sum(a["voltage"][1:] ** 2) / env.unwrapped.params.resistance * env.unwrapped.dt)
    print(f"SMAArm-v0, task {args.task!r}, seed {args.seed}: {len(infos) - 1} steps, return {total:.1f}")
    rmse = np.sqrt(np.mean(err**2))
    print(f"  tracking RMSE {rmse:.2f} deg, peak T {a['T'].max():.1f} °C, energy {energy:.1f} J")
    plot_episode(infos, args.out / "demo_episode.png", title="sma-gym demo: bang-bang on the measured angle")
    print(f"  plot: {args.out / 'demo_episode.png'}")
    return 0
