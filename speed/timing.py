"""The timed runs of the speed benchmarks, on the public Gymnasium API only.

Imports neither ``sma_gym`` nor anything of this repository, so that ``compare_commits.py``
can time another checkout's envs with the same code: the env ids resolve to whichever
``sma_gym`` is first on ``sys.path``.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

ARM, ESTIMATED, PENDULUM = "sma_gym:SMAArm-v0", "sma_gym:SMAArmEstimated-v0", "Pendulum-v1"
MAX_EPISODE_STEPS = {PENDULUM: 200, ARM: 5000, ESTIMATED: 5000}  # each env's own episode length


class ScalarRun:
    """One env through ``gym.make`` (TimeLimit at its episode length) stepped with random actions;
    a call returns steps per wall second, resets included."""

    def __init__(self, env_id: str, seed: int = 0) -> None:
        self.env = gym.make(env_id, max_episode_steps=MAX_EPISODE_STEPS[env_id])
        self.env.reset(seed=seed)
        self.env.action_space.seed(seed)
        self.actions = [self.env.action_space.sample() for _ in range(256)]
        self.wrappers = wrapper_names(self.env)
        self(300)  # warm-up: compilation, caches

    def __call__(self, n_steps: int) -> float:
        env, actions = self.env, self.actions
        t0 = time.perf_counter()
        for i in range(n_steps):
            _, _, terminated, truncated, _ = env.step(actions[i & 255])
            if terminated or truncated:
                env.reset()
        return n_steps / (time.perf_counter() - t0)


def wrapper_names(env: gym.Env) -> list[str]:
    """The class names of the wrappers around ``env``'s base env, outermost first."""
    names = []
    while isinstance(env, gym.Wrapper):
        names.append(type(env).__name__)
        env = env.env
    return names


class VectorRun:
    """A vector env stepped with fixed random actions; a call returns (env-steps per wall second,
    env-steps per CPU second of the whole process, all its threads)."""

    def __init__(self, env_id: str, n: int, mode: str, seed: int = 0) -> None:
        self.n = n
        self.env = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode)
        t0 = time.perf_counter()
        self.env.reset(seed=seed)
        self.reset_s = time.perf_counter() - t0
        rng = np.random.default_rng(seed)
        high = float(self.env.single_action_space.high[0])
        self.actions = [rng.uniform(0.0, high, size=(n, 1)).astype(np.float32) for _ in range(8)]
        self(2)  # warm-up

    def __call__(self, n_steps: int) -> tuple[float, float]:
        env, actions = self.env, self.actions
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(n_steps):
            env.step(actions[i & 7])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return self.n * n_steps / wall, self.n * n_steps / max(cpu, 1e-9)


def vector_steps(n: int, budget: int, low: int, high: int) -> int:
    """Vector steps per repeat for N = ``n`` arms: ``budget`` env-steps, within [low, high]."""
    return int(np.clip(budget // n, low, high))
