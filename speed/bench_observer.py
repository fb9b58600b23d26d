"""Cost of the observers per step (µs), next to the environment's own step cost.

Usage: ``PYTHONPATH=. python speed/bench_observer.py [--steps N] [--repeats R]``. Measures,
best of ``--repeats`` runs, on a recorded 80 s study trajectory (``observers.study``):

- ``Estimator.step`` from Python (one call per control step, what a controller loop pays);
- ``Estimator.run`` (the compiled loop over the whole sequence: the filter arithmetic alone);
- ``SMAArm-v0`` and ``SMAArmEstimated-v0`` through ``gym.make`` (µs and steps/s), and
  ``Pendulum-v1`` for scale, in the same process.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import sma_gym  # noqa: F401  (registers the envs)
from observers import ESTIMATORS
from observers.study import StudyConfig, simulate_plant


def _best_us(fn, n_steps: int, repeats: int) -> float:
    """µs per step of the fastest of ``repeats`` runs (the CPU is shared: the minimum is the
    least disturbed run)."""
    fn()  # warm-up: compilation, caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times) / n_steps * 1e6


def estimator_costs(n_steps: int, repeats: int) -> dict[str, tuple[float, float]]:
    """{name: (µs per Python step call, µs per step of the compiled loop)}."""
    tr = simulate_plant(None, StudyConfig(seconds=n_steps * 0.01))
    volts, ys = tr.voltage, tr.measured
    out = {}
    for name, cls in ESTIMATORS.items():
        est = cls()

        def python_loop(est=est):
            est.reset()
            for v, y in zip(volts.tolist(), ys.tolist(), strict=True):
                est.step(v, y)

        def compiled(est=est):
            est.reset()
            est.run(volts, ys)

        out[name] = (_best_us(python_loop, n_steps, repeats), _best_us(compiled, n_steps, repeats))
    return out


def env_cost(env_id: str, n_steps: int, repeats: int, **kwargs) -> float:
    """µs per ``env.step`` through ``gym.make`` (resets excluded from the timing only at ends)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(64)]

    def loop():
        env.reset(seed=0)
        for i in range(n_steps):
            _, _, terminated, truncated, _ = env.step(actions[i % 64])
            if terminated or truncated:
                env.reset()

    us = _best_us(loop, n_steps, repeats)
    env.close()
    return us


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    n, r = args.steps, args.repeats
    print(f"{'estimator':<10}{'step() µs':>12}{'run() µs/step':>16}")
    for name, (py, jit) in estimator_costs(n, r).items():
        print(f"{name:<10}{py:>12.2f}{jit:>16.2f}")
    rows = [
        ("Pendulum-v1", env_cost("Pendulum-v1", n, r)),
        ("SMAArm-v0", env_cost("sma_gym:SMAArm-v0", n, r)),
        ("SMAArmEstimated-v0", env_cost("sma_gym:SMAArmEstimated-v0", n, r)),
    ]
    print(f"\n{'env (gym.make)':<22}{'µs/step':>10}{'steps/s':>12}{'× Pendulum':>12}")
    pend = rows[0][1]
    for name, us in rows:
        print(f"{name:<22}{us:>10.2f}{1e6 / us:>12,.0f}{pend / us:>12.2f}")


if __name__ == "__main__":
    main()
