"""``sma-gym demo``: one scripted episode of ``SMAArm-v0`` (bang-bang on the measured angle), its
summary and a plot of θ, θ_ref, V, T, σ and ξ."""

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


class BangBang:
    """``volts`` while the measured angle is below the reference, else 0 V (the wire cools)."""

    def __init__(self, volts: float = 2.5) -> None:
        self.volts = volts

    def reset(self, seed=None) -> None:
        """Stateless: nothing to reset."""

    def act(self, observation, info):
        import numpy as np

        measured, reference = observation[0], observation[1]
        return np.array([self.volts if measured < reference else 0.0], dtype=np.float32)


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from sma_gym.plotting import plot_episode
    from training.metrics import EpisodeSummary
    from training.runner import run_episode

    env = gym.make("sma_gym:SMAArm-v0", task=args.task)
    traj = run_episode(env, BangBang(), seed=args.seed)
    m = EpisodeSummary.of(traj, env.unwrapped.episode_params, env.unwrapped.dt)
    print(f"SMAArm-v0, task {args.task!r}, seed {args.seed}: {m.steps} steps, return {m.episode_return:.1f}")
    print(f"  tracking RMSE {m.rmse_deg:.2f} deg, peak T {m.peak_T_C:.1f} °C, energy {m.energy_J:.1f} J")
    rows = [
        {"time": t, "state": x, "reference": r, "voltage": v}
        for t, x, r, v in zip(traj.time, traj.state, traj.reference, traj.voltage, strict=True)
    ]
    path = args.out / "demo_episode.png"
    title = "sma-gym demo: bang-bang on the measured angle"
    plot_episode(rows, path, params=env.unwrapped.episode_params, title=title)
    print(f"  plot: {path}")
    return 0
