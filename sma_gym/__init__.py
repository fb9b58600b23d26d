"""sma-gym: a Gymnasium testbed of a robotic arm actuated by a shape-memory-alloy wire.

``import sma_gym`` registers the environments; it imports neither torch nor python-control.
"""

from importlib import import_module

from gymnasium.envs.registration import register, registry

from sma_gym import _kernel_cache
from sma_gym.levels import LEVEL_IDS, LEVELS
from sma_gym.params import SMAArmParams
from sma_gym.rewards import RewardWeights
from sma_gym.tasks import DEFAULT_EPISODE_STEPS, TASKS, Reference

__all__ = ["TASKS", "Reference", "RewardWeights", "SMAArmEnv", "SMAArmParams", "plot_episode"]
__version__ = "0.1.0"

_kernel_cache.configure()  # before numba compiles (or loads) any kernel

ENV_IDS = ("SMAArm-v0", "SMAArmEstimated-v0", *LEVEL_IDS.values())

# The spec carries the episode length (gym.make's TimeLimit, make_vec's max_episode_steps): one
# default for every task, DEFAULT_EPISODE_STEPS = 5000 steps (50 s at dt = 0.01 s).

if "SMAArm-v0" not in registry:
    register(
        id="SMAArm-v0",
        entry_point="sma_gym.env:SMAArmEnv",
        vector_entry_point="sma_gym.vector_env:SMAArmVectorEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
    )

if "SMAArmEstimated-v0" not in registry:
    register(
        id="SMAArmEstimated-v0",
        entry_point="observers.wrapper:make_estimated_env",
        vector_entry_point="observers.vector:SMAArmEstimatedVectorEnv",
        max_episode_steps=DEFAULT_EPISODE_STEPS,
    )

# The difficulty levels (sma_gym.levels): the estimated env on harder plants, one id each.
for _level, _id in LEVEL_IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="observers.wrapper:make_estimated_env",
            vector_entry_point="observers.vector:SMAArmEstimatedVectorEnv",
            max_episode_steps=DEFAULT_EPISODE_STEPS,
            kwargs=LEVELS[_level],
        )

# The env pulls in numba and scipy (≈ 0.4 s): load it on first use, not on import.
_LAZY = {"SMAArmEnv": "sma_gym.env", "plot_episode": "sma_gym.plotting"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sma_gym' has no attribute {name!r}")
