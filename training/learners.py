"""The learners of ``sma-gym train``: Stable-Baselines3's (torch) and Stable-Baselines-Jax's.

``sbx_td3``, ``sbx_sac`` and ``sbx_crossq`` are SBX's TD3, SAC and CrossQ (JAX, ``pip install -e
".[fast-rl]"``), which take the keywords of SB3's classes and train on the same vector envs. A
policy folder always holds an SB3 model, so `controllers.PolicyController` needs neither JAX nor
SBX: `exported` turns an SBX TD3 model into an SB3 TD3 model with the same actor (the same
layers, ReLU between, tanh at the end; its weights copied), which is all that replays a policy.
Nothing here imports torch, JAX or SB3 at module level.
"""

from __future__ import annotations

from typing import Any

from controllers.policy import ALGOS, algorithm_class

__all__ = [
    "EXPORTED_ALGO", "LEARNERS", "SBX_ALGOS", "TRAIN_ALGOS", "exported", "is_off_policy", "learner_class",
    "saved_algo",
]  # fmt: skip

SBX_ALGOS = {"sbx_td3": "TD3", "sbx_sac": "SAC", "sbx_crossq": "CrossQ"}  # name: the sbx class
LEARNERS = (*ALGOS, *SBX_ALGOS)  # what learner_class builds (speed/bench_learners.py)
EXPORTED_ALGO = {"sbx_td3": "td3"}  # the SB3 algorithm a saved policy of an SBX learner records
TRAIN_ALGOS = (*ALGOS, *EXPORTED_ALGO)  # what sma-gym train trains: each gives a loadable policy folder
OFF_POLICY = ("sac", "td3", *SBX_ALGOS)
SBX_MISSING = 'algo {algo!r} needs Stable-Baselines-Jax: pip install -e ".[fast-rl]" (sbx-rl)'


def is_off_policy(algo: str) -> bool:
    """Whether ``algo`` learns from a replay buffer (its checkpoints keep one)."""
    return algo in OFF_POLICY


def saved_algo(algo: str) -> str:
    """The algorithm that a policy folder of a run of ``algo`` records (the SB3 one it loads as)."""
    return EXPORTED_ALGO.get(algo, algo)


def learner_class(algo: str):
    """The class that trains ``algo`` (one of `LEARNERS`); imports torch, or JAX and SBX.
    Raises ValueError for an unknown name or a missing SBX, naming what to install."""
    if algo not in LEARNERS:
        raise ValueError(f"algo must be one of {LEARNERS}, got {algo!r}")
    if algo not in SBX_ALGOS:
        return algorithm_class(algo)
    try:
        import sbx
    except ImportError:
        raise ValueError(SBX_MISSING.format(algo=algo)) from None
    return getattr(sbx, SBX_ALGOS[algo])


def exported(model: Any, algo: str) -> Any:
    """The SB3 model that a policy folder of ``model`` (trained as ``algo``) holds: ``model``
    itself for an SB3 learner, an SB3 TD3 with the SBX TD3 actor's weights for ``sbx_td3``."""
    if algo not in SBX_ALGOS:
        return model
    if algo not in EXPORTED_ALGO:
        raise ValueError(
            f"a policy of {algo!r} cannot be saved for PolicyController (only {sorted(EXPORTED_ALGO)} can)"
        )
    import numpy as np
    import torch
    from stable_baselines3 import TD3

    net_arch = list(model.policy_kwargs.get("net_arch", [256, 256]))
    target = TD3(
        "MlpPolicy",
        model.env,
        policy_kwargs={"net_arch": net_arch},
        device="cpu",
        learning_starts=0,
        buffer_size=1,
    )  # fmt: skip - unseeded: seeding would reseed numpy's and torch's global generators mid-run
    dense = model.policy.actor_state.params["params"]
    layers = [m for m in target.actor.mu if isinstance(m, torch.nn.Linear)]
    if len(layers) != len(dense):
        raise ValueError(f"the SBX actor has {len(dense)} layers, the SB3 one {len(layers)}")
    with torch.no_grad():
        for k, layer in enumerate(layers):
            params = dense[f"Dense_{k}"]
            layer.weight.copy_(torch.tensor(np.array(params["kernel"]).T))
            layer.bias.copy_(torch.tensor(np.array(params["bias"])))
    target.actor_target.load_state_dict(target.actor.state_dict())
    target.num_timesteps = model.num_timesteps
    return target
