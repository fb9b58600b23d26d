"""`sma-gym train --recipe`: the recipes of training/recipes/, listed, refused when unknown, trained
for a tiny budget into loadable policy folders; the SBX learner's export to SB3."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from training.cli import main
from training.recipe import RECIPES_DIR, read_recipe, recipe_names
from training.rl_common import HYPERPARAMS_DIR

TINY = ["--env-kwargs", "episode_seconds=3.0", "--eval-freq", "100", "--eval-episodes", "1", "--no-progress"]


def test_recipe_list_prints_every_recipe(capsys):
    assert main(["train", "--recipe", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == recipe_names() and len(lines) >= 2
    assert {"td3_integral", "fast"} <= set(recipe_names())
    for line, name in zip(lines, recipe_names(), strict=True):
        assert read_recipe(name).description in line


def test_an_unknown_recipe_is_a_usage_error(capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--recipe", "td3_integrall", "--out", str(tmp_path / "run")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "unknown recipe 'td3_integrall'" in err and "td3_integral" in err
    assert not (tmp_path / "run").exists()


def test_a_recipe_sets_env_and_hyperparameter_file_itself(capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["train", "--recipe", "td3_integral", "--env", "SMAArm-v0", "--out", str(tmp_path)])
    assert "drop --env" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--recipe", "td3_integral", "--algo", "td3"])
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.parametrize("key, value, match", [
    ("algo", "tdd3", "algo must be one of"),
    ("description", "two\nlines", "one line"),
    ("eval_freq", 0, "eval_freq must be"),
    ("hyperparam", {}, "unknown key"),
])  # fmt: skip
def test_a_bad_recipe_file_names_its_key(tmp_path, key, value, match):
    table = yaml.safe_load((RECIPES_DIR / "td3_integral.yml").read_text())
    table[key] = value
    (tmp_path / "bad.yml").write_text(yaml.safe_dump(table))
    with pytest.raises(ValueError, match=match):
        read_recipe("bad", tmp_path)


def test_the_shipped_policys_recipe_is_td3_integral_yml():
    """The recipe of td3_integral_ekfui holds the hyperparameter file's entry, nothing else."""
    recipe = read_recipe("td3_integral")
    entry = yaml.safe_load((HYPERPARAMS_DIR / "td3_integral.yml").read_text())["SMAArmEstimated-v0"]
    assert (recipe.algo, recipe.env_id, dict(recipe.hyperparams)) == ("td3", "SMAArmEstimated-v0", entry)


def train_recipe(name: str, out: Path, *extra: str) -> Path:
    policy = out.with_name(out.name + "-policy")
    args = [
        "train",
        "--recipe",
        name,
        "-n",
        "200",
        "--seed",
        "3",
        "--out",
        str(out),
        "--save-policy",
        str(policy),
    ]
    assert main([*args, *TINY, *extra]) == 0
    return policy


def test_a_recipe_trains_into_a_loadable_policy_folder(tmp_path):
    pytest.importorskip("stable_baselines3")
    from controllers.policy import PolicyController, PolicySpec

    policy = train_recipe("td3_integral", tmp_path / "run", "--hyperparams", "learning_starts=100")
    controller = PolicyController.load(policy)
    spec = PolicySpec.read(policy)
    assert spec.algo == "td3" and spec.timesteps == 200
    assert json.loads((policy.with_name("run") / "run.json").read_text())["recipe"] == "td3_integral"
    env = controller.make_env(episode_seconds=1.0)
    obs, info = env.reset(seed=0)
    assert 0.0 <= controller.act(obs, info) <= env.action_space.high[0]


def exported_actions(policy: Path) -> np.ndarray:
    from stable_baselines3 import TD3

    model = TD3.load(policy / "model.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(32, model.observation_space.shape[0])).astype(np.float32)
    return model.predict(obs, deterministic=True)[0]


def test_the_fast_recipe_trains_an_sb3_policy_the_same_for_the_same_seed(tmp_path):
    pytest.importorskip("sbx")
    from controllers.policy import PolicyController, PolicySpec

    extra = ("--hyperparams", "learning_starts=96", "--checkpoint-freq", "100")
    a = train_recipe("fast", tmp_path / "a", *extra)
    b = train_recipe("fast", tmp_path / "b", *extra)
    assert PolicySpec.read(a).algo == "td3"  # an SB3 TD3: PolicyController needs no JAX
    PolicyController.load(a)
    np.testing.assert_array_equal(exported_actions(a), exported_actions(b))
    assert np.ptp(exported_actions(a)) > 0.0


def test_the_export_keeps_the_sbx_actor():
    sbx = pytest.importorskip("sbx")
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.learners import exported

    model = sbx.TD3("MlpPolicy", DummyVecEnv([lambda: gym.make("Pendulum-v1")]), seed=1,
                    policy_kwargs={"net_arch": [16, 8]}, learning_starts=50)  # fmt: skip
    model.learn(120)
    sb3 = exported(model, "sbx_td3")
    obs = np.random.default_rng(1).normal(size=(64, 3)).astype(np.float32)
    ours, theirs = sb3.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5)
    assert sb3.num_timesteps == model.num_timesteps


def test_without_sbx_the_fast_recipe_says_what_to_install(monkeypatch, capsys, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "sbx", None)  # import sbx raises ImportError
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--recipe", "fast", "--out", str(tmp_path / "run")])
    assert exit_info.value.code == 2
    assert 'pip install -e ".[fast-rl]"' in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
