"""Steps per second of SMAArm-v0 and SMAArmEstimated-v0 through ``gym.make`` next to Pendulum-v1.

Usage: ``python benchmarks/bench_env.py [--steps N] [--repeats R]``. Prints the median over
repeats of each env's steps/s and the ratios to Pendulum-v1 — part 1 of ``bench_speed.py``
(same wrapper stack for every env, interleaved repeats), without writing the results file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_speed import ARM, ESTIMATED, PENDULUM, bench_scalar


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    result = bench_scalar(args.steps, args.repeats)
    rates = result["steps_per_s"]
    print(f"{'env':<22}{'steps/s':>12}{'vs Pendulum-v1':>16}")
    for env_id in (PENDULUM, ARM, ESTIMATED):
        print(f"{env_id.split(':')[-1]:<22}{rates[env_id]:>12,.0f}{rates[env_id] / rates[PENDULUM]:>15.2f}×")
    print("wrappers:", ", ".join(result["wrappers"][ARM]))
    return result


if __name__ == "__main__":
    main()
