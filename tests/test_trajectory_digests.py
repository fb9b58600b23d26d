"""Bit-for-bit regression: digests of seeded trajectories of every layer (plant, randomised
plant, vector env, estimators, estimated envs, the classic controllers' actions, statics).

A change that alters any of these numbers, even in the last bit, fails here. When a change of
behaviour is intended, print the new digests with ``python tests/test_trajectory_digests.py``
and replace ``DIGESTS``, saying why in the commit.
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np
import pytest

import controllers
import sma_gym
from observers import ESTIMATORS, make_estimator
from sma_gym import SMAArmParams, statics


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


def _volts(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 5.0, size=(n, 1)).astype(np.float32)


def _scalar(env_id: str, steps: int = 1500, **kw) -> str:
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=3)
    rows = [np.concatenate([obs, info["state"]])]
    for a in _volts(steps):
        obs, reward, terminated, truncated, info = env.step(a)
        rows.append(np.concatenate([obs, info["state"], [reward, info["martensite_rate"]]]))
        if terminated or truncated:
            obs, info = env.reset()
    return _digest(*rows)


def _vector(env_id: str, steps: int = 300) -> str:
    envs = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=120)
    obs, info = envs.reset(seed=5)
    rows = [obs, info["state"]]
    volts = _volts(3 * steps, seed=2).reshape(steps, 3, 1)
    for a in volts:
        obs, reward, terminated, truncated, info = envs.step(a)
        rows += [obs, reward, terminated, truncated, info["state"]]
    return _digest(*rows)


def _estimator(name: str) -> str:
    params = SMAArmParams()
    plant = sma_gym.SMAArmEnv(task="hold")
    est = make_estimator(name, params, plant.dt)
    obs, _ = plant.reset(seed=4)
    est.reset()
    rows = []
    for a in _volts(800, seed=3):
        obs, *_ = plant.step(a)
        rows += [est.step(float(a[0]), float(obs[0])), est.P]
    return _digest(*rows)


def _controller(name: str) -> str:
    env = gym.make("sma_gym:SMAArmEstimated-v0", task="steps")
    make = {
        "lqr": lambda: controllers.LQR.from_env(env),
        "pole-placement": lambda: controllers.PolePlacement.from_env(env),
        "sliding-mode": lambda: controllers.SlidingMode.from_env(env),
        "pid": lambda: controllers.PID.from_env(env),
        "adaptive-sliding": lambda: controllers.AdaptiveSlidingMode.from_env(env),
        "mpc": lambda: controllers.MPC.from_env(env),
    }[name]
    c = make()
    obs, info = env.reset(seed=6)
    c.reset()
    rows = []
    for _ in range(1500):
        a = c.act(obs, info)
        obs, _, terminated, truncated, info = env.step(a)
        rows += [a, info["state"]]
        if terminated or truncated:
            break
    return _digest(*rows)


def _statics() -> str:
    p = SMAArmParams()
    values = [statics.reachable_range(p), statics.hot_angle(p), statics.steady_temperature(3.0, p)]
    values += [statics.equilibrium_angle(xi, T, p) for xi in (0.0, 0.4, 1.0) for T in (25.0, 70.0, 90.0)]
    return _digest(*values)


CONTROLLERS = ("lqr", "pole-placement", "sliding-mode", "pid", "adaptive-sliding", "mpc")
CASES = {
    "plant": lambda: _scalar("sma_gym:SMAArm-v0"),
    "plant-randomised": lambda: _scalar(
        "sma_gym:SMAArm-v0", randomize={"h0": (15.0, 30.0), "E": (60e9, 90e9), "m_load": (0.025, 0.035)}
    ),
    "estimated-env": lambda: _scalar("sma_gym:SMAArmEstimated-v0", task="sine"),
    "vector": lambda: _vector("sma_gym:SMAArm-v0"),
    "estimated-vector": lambda: _vector("sma_gym:SMAArmEstimated-v0"),
    **{f"estimator-{name}": (lambda name=name: _estimator(name)) for name in sorted(ESTIMATORS)},
    **{f"controller-{name}": (lambda name=name: _controller(name)) for name in CONTROLLERS},
    "statics": _statics,
}

DIGESTS = {
    "controller-adaptive-sliding": "74aee9f766dfd9b7",
    "controller-lqr": "c3ebd223ad4f92c4",
    "controller-mpc": "cc28d77c072f5951",
    "controller-pid": "ac60b108be67f620",
    "controller-pole-placement": "e863157242fc6081",
    "controller-sliding-mode": "5c65c42d9ee49019",
    "estimated-env": "8264bc0bed567e96",
    "estimated-vector": "77cd47be426caf10",
    "estimator-aekf": "85fab3690666c53f",
    "estimator-ekf": "b98cf098ee7cf110",
    "estimator-ekf_ui": "f0300bcfe75e3cf5",
    "estimator-hybrid_ekf": "14a6d8dee3754803",
    "plant": "496dce2feacb7100",
    "plant-randomised": "37c25b80c4fbdc07",
    "statics": "85fabad21d6d5204",
    "vector": "61defc680b9cec77",
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_trajectory_is_unchanged_bit_for_bit(case):
    assert CASES[case]() == DIGESTS[case]


if __name__ == "__main__":
    for case in sorted(CASES):
        print(f'    "{case}": "{CASES[case]()}",')
