"""Gymnasium wrappers of the RL pipeline, and the observation transforms they share with
`controllers.PolicyController` (which replays them at the plant period).

- `ActionRepeat`: the agent acts every ``repeat`` control periods (rewards summed).
- `OracleState`: the observation is the true state from ``info["state"]`` (the oracle).
- `AngleHistory`: the observation is a short history of measured angles and applied voltages.

Only numpy and gymnasium are imported here (no torch, no SB3).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.policy import HistoryBuffer, check_count, oracle_observation

__all__ = ["ActionRepeat", "AngleHistory", "HistoryBuffer", "OracleState", "oracle_observation"]


class ActionRepeat(gym.Wrapper):
    """Hold each agent action for ``repeat`` steps of the wrapped env; the reward is their sum.

    The episode stops inside a repeat as soon as the env terminates or truncates; the returned
    observation and info are those of the last inner step. Agent period = repeat × env dt.
    """

    def __init__(self, env: gym.Env, repeat: int = 1) -> None:
        super().__init__(env)
        self.repeat = check_count("repeat", repeat)

    def step(self, action):
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class OracleState(gym.Wrapper):
    """Replace the observation by the true plant state of ``info["state"]`` and the reference
    (see `oracle_observation`): what an agent could do with a perfect observer."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        return oracle_observation(info), info

    def step(self, action):
        _, reward, terminated, truncated, info = self.env.step(action)
        return oracle_observation(info), reward, terminated, truncated, info


class AngleHistory(gym.Wrapper):
    """Observation: a `HistoryBuffer` of ``length`` agent periods over an env whose observation
    is ``[θ_measured, θ_ref]`` (``SMAArm-v0``); the applied voltage comes from ``info["voltage"]``.

    Put it outside `ActionRepeat` so that the history spans agent periods, not control periods.
    """

    def __init__(self, env: gym.Env, length: int = 8) -> None:
        super().__init__(env)
        shape = env.observation_space.shape
        if shape != (2,):
            raise ValueError(f"AngleHistory expects an observation [θ_measured, θ_ref], got shape {shape}")
        self.buffer = HistoryBuffer(length)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(2 * self.buffer.length + 1,), dtype=np.float32
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self.buffer.reset(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.buffer.push(obs, info["voltage"]), reward, terminated, truncated, info
