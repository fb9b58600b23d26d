"""Cost of the thermal guard per control step (µs), next to the law it wraps and Pendulum-v1.

Usage: ``PYTHONPATH=. python speed/bench_guard.py [--steps N] [--repeats R]``. Replays a
recorded `SMAArmEstimated-v0` episode (LQR on the staircase) into ``act`` of: the bare LQR, the
same LQR under `controllers.guard.ThermalGuard`, and the guard around a constant law (the
guard's own cost); and steps ``Pendulum-v1`` for scale, all in the same process, best of
``--repeats`` runs (the CPU is shared: the least disturbed run). Then the native vector env of
``--arms`` arms bare and under `controllers.guard.VectorThermalGuard` (µs per arm-step).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import controllers
from controllers.guard import ThermalGuard, VectorThermalGuard
from training import benchmark
from training.scenarios import make_scenario


class _Constant:
    def reset(self, seed=None) -> None:
        pass

    def act(self, observation, info):
        return np.array([1.0], dtype=np.float32)


def _record(n_steps: int):
    """The (observation, info) pairs of an LQR episode on the staircase, ``n_steps`` long."""
    scenario = make_scenario("staircase", params=benchmark.nominal_params())
    env = benchmark.make_env(scenario)
    law = controllers.LQR.from_env(env, guard=None)
    obs, info = env.reset(seed=0, options={"reference": scenario.reference})
    law.reset(seed=0)
    pairs = []
    for _ in range(n_steps):
        pairs.append((obs, dict(info)))
        obs, _, terminated, truncated, info = env.step(law.act(obs, info))
        if terminated or truncated:
            obs, info = env.reset(seed=0, options={"reference": scenario.reference})
    return env, pairs


def _best_us(controller, pairs, repeats: int) -> float:
    times = []
    for _ in range(repeats + 1):  # the first run warms up
        controller.reset(seed=0)
        t0 = time.perf_counter()
        for obs, info in pairs:
            controller.act(obs, info)
        times.append(time.perf_counter() - t0)
    return min(times[1:]) / len(pairs) * 1e6


def _pendulum_us(n_steps: int, repeats: int) -> float:
    env = gym.make("Pendulum-v1")
    action = np.zeros(1, dtype=np.float32)
    times = []
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(n_steps):
            env.step(action)
        times.append(time.perf_counter() - t0)
    return min(times) / n_steps * 1e6


def _vector_us(env, n_steps: int, repeats: int) -> float:
    actions = np.random.default_rng(0).uniform(0.0, 5.0, (n_steps, env.num_envs, 1)).astype(np.float32)
    times = []
    for _ in range(repeats + 1):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        times.append(time.perf_counter() - t0)
    return min(times[1:]) / (n_steps * env.num_envs) * 1e6


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--arms", type=int, default=64)
    args = parser.parse_args(argv)
    env, pairs = _record(args.steps)
    bare = controllers.LQR.from_env(env, guard=None)
    constant = ThermalGuard.from_env(_Constant(), env)
    rows = {
        "LQR": _best_us(bare, pairs, args.repeats),
        "LQR under ThermalGuard": _best_us(ThermalGuard.from_env(bare, env), pairs, args.repeats),
        "constant law": _best_us(_Constant(), pairs, args.repeats),
        "constant law under ThermalGuard": _best_us(constant, pairs, args.repeats),
        "Pendulum-v1 step": _pendulum_us(args.steps, args.repeats),
    }
    print("| per control step | µs |\n|---|---:|")
    for name, us in rows.items():
        print(f"| {name} | {us:.2f} |")
    guard = rows["constant law under ThermalGuard"] - rows["constant law"]
    ratio = guard / rows["Pendulum-v1 step"]
    print(f"\nguard alone: {guard:.2f} µs a step ({ratio:.2f}× a Pendulum-v1 step)")

    def arms():
        return gym.make_vec("sma_gym:SMAArm-v0", num_envs=args.arms, vectorization_mode="vector_entry_point")

    steps = max(args.steps // 10, 10)
    bare_us = _vector_us(arms(), steps, args.repeats)
    guarded_us = _vector_us(VectorThermalGuard(arms()), steps, args.repeats)
    print(f"\n| {args.arms} arms, per arm-step | µs |\n|---|---:|")
    print(f"| native vector env | {bare_us:.3f} |\n| under VectorThermalGuard | {guarded_us:.3f} |")


if __name__ == "__main__":
    main()
