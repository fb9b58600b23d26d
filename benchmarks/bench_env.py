"""Steps per second of SMAArm-v0 through ``gym.make`` next to Pendulum-v1, in the same process.

Usage: ``python benchmarks/bench_env.py [--steps N] [--repeats R]``. Prints the median over
repeats of each env's steps/s and their ratio (SMAArm-v0 / Pendulum-v1).
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym


def steps_per_second(env_id: str, n_steps: int, repeats: int, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(64)]
    for a in actions:  # warm-up (compilation, caches)
        env.step(a)
    rates = []
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for i in range(n_steps):
            _, _, terminated, truncated, _ = env.step(actions[i % 64])
            if terminated or truncated:
                env.reset()
        rates.append(n_steps / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    pendulum = steps_per_second("Pendulum-v1", args.steps, args.repeats)
    arm = steps_per_second("sma_gym:SMAArm-v0", args.steps, args.repeats)
    print(f"{'env':<22}{'steps/s':>12}")
    print(f"{'Pendulum-v1':<22}{pendulum:>12,.0f}")
    print(f"{'SMAArm-v0':<22}{arm:>12,.0f}")
    print(f"ratio SMAArm-v0 / Pendulum-v1: {arm / pendulum:.2f}")


if __name__ == "__main__":
    main()
