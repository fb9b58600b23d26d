"""The difficulty levels (sma_gym.levels) and their normalised score (training.score)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import sma_gym
from sma_gym.levels import LEVEL_FIELDS, LEVEL_IDS, LEVELS
from training import score


@pytest.mark.parametrize(("level", "spread"), [("medium", 0.2), ("hard", 0.3)])
def test_levels_draw_their_plants_and_carry_their_disturbances(level, spread):
    env = gym.make(f"sma_gym:{LEVEL_IDS[level]}")
    nominal = sma_gym.SMAArmParams()
    drawn = []
    for seed in range(8):
        _, info = env.reset(seed=seed)
        p = env.unwrapped.episode_params
        drawn.append([getattr(p, f) / getattr(nominal, f) for f in LEVEL_FIELDS])
        assert env.get_wrapper_attr("observer").params == nominal  # the observer keeps the nominal model
        assert "disturbance" in info
    ratios = np.array(drawn)
    assert (ratios >= 1 - spread - 1e-12).all() and (ratios <= 1 + spread + 1e-12).all()
    assert ratios.std(axis=0).min() > spread / 4  # every field is drawn
    assert (ratios.max(axis=0) - ratios.min(axis=0)).min() > spread  # over the whole box
    assert env.spec.max_episode_steps == 5000


def test_easy_is_the_nominal_estimated_env_bit_for_bit():
    a, b = gym.make("sma_gym:SMAArmEasy-v0"), gym.make("sma_gym:SMAArmEstimated-v0", task="steps")
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    for v in np.linspace(0.0, 5.0, 200, dtype=np.float32):
        assert oa.tobytes() == ob.tobytes()
        oa, *_ = a.step(np.array([v]))
        ob, *_ = b.step(np.array([v]))


def test_hard_room_is_warmer_than_the_models_and_inside_the_guards_box():
    env = gym.make(f"sma_gym:{LEVEL_IDS['hard']}")
    rooms = []
    for seed in range(10):
        env.reset(seed=seed)
        rooms.append(env.unwrapped.episode_params.T_amb)
    rise = next(d for d in LEVELS["hard"]["disturbances"] if d["kind"] == "ambient_drift")
    warmest = max(rooms) + rise["rate"] * (rise["end"] - rise["start"])
    assert 20.0 <= min(rooms) < 25.0 < max(rooms) <= 35.0 and warmest <= sma_gym.SMAArmParams().T_amb + 15.0


def test_score_is_zero_for_zero_voltage_one_for_the_reference_and_linear_between():
    results = {
        (score.ZERO, "easy"): {"rmse_deg": [10.0, 12.0]},
        (score.REFERENCE_CONTROLLER, "easy"): {"rmse_deg": [2.0, 2.0]},
        ("lqr", "easy"): {"rmse_deg": [5.0, 8.0]},
    }
    s = score.scores(results)
    assert s[(score.ZERO, "easy")] == 0.0 and s[(score.REFERENCE_CONTROLLER, "easy")] == 1.0
    assert s[("lqr", "easy")] == pytest.approx((11.0 - 6.5) / (11.0 - 2.0))


def test_every_controller_meets_the_same_episodes():
    zero = score.run_level(score.LevelRun(score.ZERO, "medium", 2, seed=4))
    again = score.run_level(score.LevelRun(score.ZERO, "medium", 2, seed=4))
    assert zero == again
    other = score.run_level(score.LevelRun(score.ZERO, "medium", 2, seed=5))
    assert other["rmse_deg"] != zero["rmse_deg"]


def test_score_command_writes_its_table(tmp_path):
    from training.cli import main

    args = ["benchmark", "--score", "--levels", "easy", "--episodes", "1", "--controller", "lqr", "--no-rl",
            "--out", str(tmp_path), "--jobs", "1"]  # fmt: skip
    assert main(args) == 0
    records = json.loads((tmp_path / "score.json").read_text())
    by = {r["controller"]: r for r in records}
    assert set(by) == {score.ZERO, score.REFERENCE_CONTROLLER, "lqr"}
    assert by[score.ZERO]["score"] == 0.0 and by[score.REFERENCE_CONTROLLER]["score"] == 1.0
    assert 0.5 < by["lqr"]["score"] < 1.2 and not any(by["lqr"]["over_T_max"])
    assert "| lqr |" in (tmp_path / "score.md").read_text()
    with pytest.raises(SystemExit):
        main(["benchmark", "--score", "--episodes", "0"])
    with pytest.raises(SystemExit) as refused:
        main(["benchmark", "--score", "--levels", "extreme", "--no-rl", "--out", str(tmp_path)])
    assert refused.value.code == 2
