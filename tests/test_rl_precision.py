"""Training that pays for precision and runs on randomised plants: the `PrecisionReward` terms,
the YAML's ``env_kwargs`` (a ``randomize`` box), and what of them a saved policy records."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium import spaces

import sma_gym  # noqa: F401
from controllers.policy import make_env as gym_make
from training.rl_common import HYPERPARAMS_DIR, ZooConfig, load_hyperparams
from training.rl_wrappers import PRECISION_REWARD, PrecisionReward, precision_terms
from training.train import TrainConfig, nominal_env_kwargs, policy_chain, resolve, with_yaml_env_kwargs

DEG = math.pi / 180.0
TERMS = {"bonus": 0.5, "tolerance_deg": 0.5, "log_weight": 0.5, "log_scale_deg": 0.5, "log_cap_deg": 10.0}
PRECISION_FILE = HYPERPARAMS_DIR / "td3_precision.yml"


def test_tolerance_bonus_pays_inside_the_band_only():
    inside, _ = precision_terms(0.49 * DEG, **TERMS)
    outside, _ = precision_terms(-0.51 * DEG, **TERMS)
    assert inside == 0.5 and outside == 0.0


def test_hot_side_errors_count_the_factor_times_their_size():
    """θ past θ_ref (e > 0) with factor 2 scores as an error twice as large; the cold side as it is."""
    hot = precision_terms(0.3 * DEG, **TERMS, hot_side_factor=2.0)
    assert hot == precision_terms(-0.6 * DEG, **TERMS) and hot[0] == 0.0  # out of the ±0.5° band
    assert precision_terms(-0.3 * DEG, **TERMS, hot_side_factor=2.0) == precision_terms(-0.3 * DEG, **TERMS)
    for bad in (0.5, math.inf, True):
        with pytest.raises(ValueError, match="hot_side_factor must be a finite number >= 1"):
            PrecisionReward(gym_make("SMAArm-v0"), hot_side_factor=bad)


def test_log_term_is_bounded_positive_and_steepest_near_zero():
    values = [precision_terms(e * DEG, **TERMS)[1] for e in (0.0, 0.25, 0.5, 1.0, 2.0, 10.0, 30.0)]
    assert values[0] == pytest.approx(0.5) and values[-2] == 0.0 and values[-1] == 0.0
    assert all(a > b for a, b in itertools.pairwise(values[:-1]))  # falls with |e| up to the cap
    # the last half degree pays three times what the env's linear term (scale 0.25 rad) pays for it
    assert values[0] - values[2] > 3 * (0.5 * DEG / 0.25)
    assert values[1] == pytest.approx(0.5 * (1 - math.log1p(0.5) / math.log1p(20.0)))


def test_wrapper_adds_both_terms_to_the_env_reward():
    plain, wrapped = gym_make("SMAArm-v0"), PrecisionReward(gym_make("SMAArm-v0"), **TERMS)
    plain.reset(seed=4)
    wrapped.reset(seed=4)
    for volts in (0.0, 2.0, 5.0):
        action = np.array([volts], dtype=np.float32)
        _, env_reward, *_ = plain.step(action)
        _, reward, _, _, info = wrapped.step(action)
        error = float(info["state"][0]) - float(info["reference"])
        inside, shaped = precision_terms(error, **TERMS)
        assert info["reward_terms"] == {"env": env_reward, "tolerance_bonus": inside, "log_error": shaped}
        assert reward == pytest.approx(env_reward + inside + shaped, abs=1e-12)


class FixedError(gym.Env):
    """Reward 1 every step and an angle error of ``error_deg`` (info), for the wrapper alone."""

    observation_space = spaces.Box(-1.0, 1.0, (1,))
    action_space = spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, error_deg: float) -> None:
        self.info = {"state": np.array([0.3 + error_deg * DEG, 0, 25, 0, 0]), "reference": 0.3}

    def reset(self, *, seed=None, options=None):
        return np.zeros(1, np.float32), self.info

    def step(self, action):
        return np.zeros(1, np.float32), 1.0, False, False, self.info


def log_term(error_deg: float) -> float:
    return 0.5 * (1 - math.log1p(abs(error_deg) / 0.5) / math.log1p(20.0))


@pytest.mark.parametrize(
    ("error_deg", "added"), [(0.0, 1.0), (-0.4, 0.5 + log_term(0.4)), (2.0, log_term(2.0)), (-12.0, 0.0)]
)
def test_wrapper_pays_the_bonus_and_the_log_term_with_their_signs(error_deg, added):
    env = PrecisionReward(FixedError(error_deg), **TERMS)
    env.reset()
    assert env.step(np.zeros(1))[1] == pytest.approx(1.0 + added, abs=1e-12)


@pytest.mark.parametrize(
    ("name", "value"),
    [("bonus", -0.1), ("log_weight", float("nan")), ("tolerance_deg", 0.0), ("log_cap_deg", True)],
)
def test_wrapper_refuses_bad_terms(name, value):
    with pytest.raises(ValueError, match=f"{name} must be a finite number .*{value!r}"):
        PrecisionReward(gym_make("SMAArm-v0"), **{**TERMS, name: value})


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_precision_file_is_the_robustness_box_and_shapes_per_control_period(algo):
    from training.robustness import plant_box

    path = HYPERPARAMS_DIR / f"{algo}_precision.yml"
    entry = load_hyperparams(algo, "SMAArmEstimated-v0", path)
    plain = load_hyperparams(algo, "SMAArmEstimated-v0")  # the rest is the algorithm's own file
    assert {k: v for k, v in entry.items() if k not in ("env_kwargs", "env_wrapper", "n_timesteps")} == {
        k: v for k, v in plain.items() if k not in ("env_wrapper", "n_timesteps")
    }
    zoo = ZooConfig.parse(entry)
    box = zoo.env_kwargs["randomize"]
    reference = plant_box()
    assert sorted(box) == sorted(reference)
    for field, (low, high) in reference.items():
        assert box[field] == pytest.approx([low, high], rel=1e-6), field
    names = [name for name, _ in zoo.env_wrapper]
    assert names[0] == PRECISION_REWARD and names.index("training.rl_wrappers.ActionRepeat") == 1
    assert dict(zoo.env_wrapper[0][1]) == TERMS
    assert zoo.env_wrapper[1:] == ZooConfig.parse(plain).env_wrapper
    table = yaml.safe_load(path.read_text())
    assert table["SMAArm-v0"] == table["SMAArmEstimated-v0"]


def test_yaml_env_kwargs_sit_under_the_command_lines_and_stay_out_of_the_policy(tmp_path):
    config = TrainConfig(
        "td3", tmp_path, env_kwargs={"episode_seconds": 3.0, "randomize": {"b": [0.03, 0.031]}},
        hyperparams_file=PRECISION_FILE,
    )  # fmt: skip
    zoo, chain = resolve(config)
    merged = with_yaml_env_kwargs(config, zoo).env_kwargs
    assert merged["randomize"] == {"b": [0.03, 0.031]} and merged["episode_seconds"] == 3.0
    plain = TrainConfig("td3", tmp_path, hyperparams_file=PRECISION_FILE)
    assert with_yaml_env_kwargs(plain, zoo).env_kwargs["randomize"] == zoo.env_kwargs["randomize"]
    assert nominal_env_kwargs(merged) == {"episode_seconds": 3.0}
    assert [n for n, _ in policy_chain(chain)] == [n for n, _ in chain[1:]]


def test_the_evaluation_env_pays_the_envs_own_reward(tmp_path):
    """`eval_vec_env` (what `train` evaluates and picks ``best/`` through) drops PrecisionReward:
    its reward is the one of the env wrapped in the rest of the chain, with no precision terms."""
    from training.rl_common import make_env
    from training.train import eval_vec_env

    config = TrainConfig(
        "td3", tmp_path, env_id="SMAArm-v0", env_kwargs={"episode_seconds": 1.0},
        hyperparams_file=PRECISION_FILE,
    )  # fmt: skip
    zoo, chain = resolve(config)
    config = with_yaml_env_kwargs(config, zoo)
    layer, layers = eval_vec_env(config, chain).envs[0], []
    while hasattr(layer, "env"):
        layers.append(type(layer))
        layer = layer.env
    assert PrecisionReward not in layers
    action = np.zeros((1, 1), dtype=np.float32)  # RescaleAction's −1..1: 2.5 V
    steps = []
    for env in (eval_vec_env(config, chain).envs[0], make_env(config.env_id, config.env_kwargs, chain[1:]),
                make_env(config.env_id, config.env_kwargs, chain)):  # fmt: skip
        env.reset(seed=3)
        steps.append(env.step(action[0]))
    assert steps[0][1] == steps[1][1]
    assert "reward_terms" not in steps[0][4] and "reward_terms" in steps[2][4]  # PrecisionReward's record


@pytest.mark.slow  # a tiny training run (≈ 8 s under load)
def test_randomised_precision_training_saves_a_nominal_policy(tmp_path):
    from tests.test_training import TINY, controller_volts
    from training.train import train

    config = TrainConfig(
        "td3", tmp_path / "run", env_id="SMAArm-v0", env_kwargs={"episode_seconds": 3.0},
        hyperparams={**TINY["td3"]}, hyperparams_file=PRECISION_FILE, n_timesteps=120, eval_freq=60,
        eval_episodes=1, checkpoint_freq=60, progress_bar=False,
    )  # fmt: skip
    result = train(config)
    spec = json.loads((result.out / "final" / "policy.json").read_text())
    assert "randomize" not in spec["env_kwargs"]
    assert PRECISION_REWARD not in [w["name"] for w in spec["wrappers"]]
    run = json.loads((result.out / "run.json").read_text())
    assert run["env_kwargs"]["randomize"]["h0"] == [16.0, 24.0]  # the training plants were drawn
    volts = controller_volts(Path(result.out / "final"), 0, 20)
    assert np.all((volts >= 0.0) & (volts <= 5.0))
    # the evaluation return is the env's own reward (no precision terms): at most 1 per period
    rows = (result.out / "evaluations.csv").read_text().splitlines()[1:]
    assert all(float(r.split(",")[2]) <= 300.0 for r in rows)
    import dataclasses

    resumed = train(dataclasses.replace(config, n_timesteps=180), resume=True)
    assert resumed.num_timesteps >= 180 and "randomize" not in json.loads(
        (resumed.out / "final" / "policy.json").read_text()
    )["env_kwargs"]
