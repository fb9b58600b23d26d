"""Latency of the MPC per control step (ms): median, 95th and 99th percentile and worst, next to
Pendulum-v1.

Usage: ``PYTHONPATH=. python speed/bench_mpc.py [--scenario NAME,...] [--repeats R]``. Runs
``controllers.MPC.from_env`` (under its default guard, as the benchmark builds it) through each
scenario of the benchmark and times every ``act``, update, QP solve and guard included: wall
time, and the thread's CPU time (without what the OS gives other processes on a shared
machine). Each scenario runs ``--repeats`` times; the figures are those of the run with the
lowest 95th percentile (the least disturbed). A ``Pendulum-v1`` step is timed in the same
process for scale.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import controllers
from training import benchmark
from training.scenarios import make_scenario

PERCENTILES = (50, 95, 99, 100)


def _step_times(scenario_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Wall and thread-CPU seconds of every MPC ``act`` of one run of ``scenario_name``."""
    scenario = make_scenario(scenario_name, params=benchmark.nominal_params())
    env = benchmark.make_env(scenario)
    law = controllers.MPC.from_env(env)
    obs, info = env.reset(seed=0, options={"reference": scenario.reference})
    law.reset(seed=0)
    wall, cpu, done = [], [], False
    while not done:
        t0, c0 = time.perf_counter(), time.thread_time()
        action = law.act(obs, info)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return np.array(wall), np.array(cpu)


def _pendulum_ms(n_steps: int = 5000) -> float:
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    action = np.zeros(1, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(n_steps):
        env.step(action)
    return (time.perf_counter() - t0) / n_steps * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="staircase,random-setpoints,disturbance")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    pendulum = _pendulum_ms()
    print("| scenario | steps | clock | median ms | p95 ms | p99 ms | worst ms | p95 / Pendulum-v1 step |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for name in args.scenario.split(","):
        runs = [_step_times(name) for _ in range(args.repeats)]
        wall, cpu = min(runs, key=lambda r: np.percentile(r[0], 95))
        for clock, times in (("wall", wall), ("CPU", cpu)):
            p50, p95, p99, worst = (float(np.percentile(times, q)) * 1e3 for q in PERCENTILES)
            print(f"| {name} | {times.size} | {clock} | {p50:.3f} | {p95:.3f} | {p99:.3f} | {worst:.2f} "
                  f"| {p95 / pendulum:.1f} |", flush=True)  # fmt: skip
    print(f"\nPendulum-v1 step: {pendulum * 1e3:.1f} µs")


if __name__ == "__main__":
    main()
