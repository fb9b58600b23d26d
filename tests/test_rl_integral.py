"""Integral action through the observation: `ErrorIntegral` (training) and its replay by
`PolicyController` (evaluation), bit for bit, and the errors of bad keywords."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import sma_gym  # noqa: F401
from controllers.policy import ERROR_INTEGRAL, ErrorIntegrator, PolicyController, PolicySpec
from controllers.policy import make_env as gym_make
from training.rl_common import HYPERPARAMS_DIR, ZooConfig, load_hyperparams, make_env
from training.rl_wrappers import PRECISION_REWARD, AngleHistory, ErrorIntegral

CHAIN = (
    ("training.rl_wrappers.ActionRepeat", {"repeat": 10}),
    (ERROR_INTEGRAL, {"limit_rad_s": 0.05, "error_clip_rad": 0.0175, "time_constant_s": 20.0}),
    ("gymnasium.wrappers.RescaleAction", {"min_action": -1.0, "max_action": 1.0}),
)


class ErrorThenHold(gym.Env):
    """Observation [θ, θ_ref] with a scripted θ (rad) and info["time"] advancing by ``dt`` (s)."""

    observation_space = spaces.Box(-np.pi, np.pi, (2,), np.float32)
    action_space = spaces.Box(0.0, 5.0, (1,), np.float32)

    def __init__(self, angles, dt=0.1, reference=0.1):
        self.angles, self.dt, self.reference = list(angles), dt, reference

    def reset(self, *, seed=None, options=None):
        self.k = 0
        return np.array([self.angles[0], self.reference], np.float32), {"time": 0.0}

    def step(self, action):
        self.k += 1
        obs = np.array([self.angles[self.k], self.reference], np.float32)
        return obs, 0.0, False, False, {"time": self.k * self.dt}


class Recorder:
    """A deterministic 'policy' (a PI law on the last two entries) that records what it saw."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def predict(self, obs, deterministic=True):
        obs = np.asarray(obs, dtype=np.float32)
        self.seen.append(obs.copy())
        action = np.tanh(np.float32(20.0) * (obs[-2] - obs[0]) + np.float32(60.0) * obs[-1]) * 0.9
        return np.array([action], dtype=np.float32), None


def test_integral_steps_leaks_and_clips_as_documented():
    angles = [0.1, 0.1 - 0.01, 0.1 - 0.01, 0.1 + 0.5, 0.1 + 0.5, 0.1 + 0.5, 0.1]
    env = ErrorIntegral(ErrorThenHold(angles), limit_rad_s=0.003, time_constant_s=2.0, error_clip_rad=0.02)
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (3,) and obs[-1] == 0.0
    decay, expected, got = math.exp(-0.1 / 2.0), 0.0, []
    for k in range(1, len(angles)):
        obs, *_ = env.step(np.zeros(1))
        dt = k * 0.1 - (k - 1) * 0.1  # the info times' difference
        error = min(max(float(np.float32(0.1)) - float(np.float32(angles[k])), -0.02), 0.02)
        expected = min(max(math.exp(-dt / 2.0) * expected + error * dt, -0.003), 0.003)
        got.append(env.integrator.value)
        assert obs[-1] == np.float32(expected)
    # +1 mrad·s twice (leaking), then -2 mrad·s per step (the clipped integrand) down to the clip
    assert got[0] == pytest.approx(0.001) and got[1] == pytest.approx(0.001 * decay + 0.001)
    assert got[3] > -0.003 and got[4] == -0.003 and got[5] == pytest.approx(-0.003 * decay)
    assert env.observation_space.high[-1] == np.float32(0.003)
    env.reset()
    assert env.integrator.value == 0.0


def test_controller_replays_the_training_observation_bit_for_bit():
    """Over a whole episode of SMAArmEstimated-v0: the training chain's observations at every
    agent step equal those `PolicyController` builds at the plant period (in its second episode
    too), and so do the volts."""
    kwargs = {"episode_seconds": 40.0}
    trained, replayed = Recorder(), Recorder()
    env = make_env("SMAArmEstimated-v0", kwargs, CHAIN)
    obs, _ = env.reset(seed=5)
    volts, done = [], False
    while not done:
        action, _ = trained.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        volts.append(info["voltage"])
        done = terminated or truncated
    controller = PolicyController(replayed, wrappers=CHAIN, voltage_range=(0.0, 5.0))
    plant = gym_make("SMAArmEstimated-v0", **kwargs)
    for _ in range(2):  # the second episode starts afresh: I = 0 again
        replayed.seen.clear()
        obs, info = plant.reset(seed=5)
        controller.reset()
        per_step, done = [], False
        while not done:
            obs, _, terminated, truncated, info = plant.step(controller.act(obs, info))
            per_step.append(info["voltage"])
            done = terminated or truncated
    seen = np.array(trained.seen)
    assert len(seen) == 400 and seen.shape[1] == 7
    np.testing.assert_array_equal(np.array(replayed.seen), seen)
    np.testing.assert_array_equal(np.array(per_step), np.repeat(volts, 10))
    # the integral moved both ways and met its clip: every branch of the update ran
    assert np.abs(seen[:, -1]).max() == np.float32(0.05) and seen[:, -1].min() < 0.0 < seen[:, -1].max()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"limit_rad_s": 0.0}, "limit_rad_s must be a finite number > 0, got 0.0"),
        ({"limit_rad_s": float("nan")}, "limit_rad_s must be a finite number > 0"),
        ({"limit_rad_s": True}, "limit_rad_s must be a finite number > 0, got True"),
        ({"time_constant_s": -1.0}, "time_constant_s must be a finite number > 0, got -1.0"),
        ({"error_clip_rad": "1deg"}, "error_clip_rad must be a finite number > 0, got '1deg'"),
    ],
)
def test_bad_keywords_name_the_value_and_what_was_expected(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        ErrorIntegral(gym_make("SMAArm-v0"), **kwargs)
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        PolicyController(Recorder(), wrappers=[(ERROR_INTEGRAL, kwargs)])


def test_unknown_keywords_wrong_order_and_missing_time_are_refused():
    with pytest.raises(ValueError, match=r"unknown keyword\(s\) \['limit'\]"):
        PolicyController(Recorder(), wrappers=[(ERROR_INTEGRAL, {"limit": 0.1})])
    history = ("training.rl_wrappers.AngleHistory", {"length": 4})
    with pytest.raises(ValueError, match="put it inside AngleHistory"):
        PolicyController(Recorder(), wrappers=[history, (ERROR_INTEGRAL, {})])
    with pytest.raises(ValueError, match="put it inside AngleHistory"):
        ErrorIntegral(AngleHistory(gym_make("SMAArm-v0"), length=4))
    PolicyController(Recorder(), wrappers=[(ERROR_INTEGRAL, {}), history])  # the right order
    with pytest.raises(ValueError, match=r"needs the env's info\['time'\]"):
        ErrorIntegrator().reset(np.zeros(2), {})
    spec = PolicySpec("td3", "SMAArmEstimated-v0", (0.0, 5.0), wrappers=CHAIN)
    assert PolicySpec.from_dict(spec.to_dict()) == spec  # a known wrapper of the policy file


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_integral_files_are_the_precision_files_plus_the_integral(algo):
    from training.rl_common import OBS_WRAPPERS

    def entry(kind):
        return load_hyperparams(algo, "SMAArmEstimated-v0", HYPERPARAMS_DIR / f"{algo}_{kind}.yml")

    integral, precision = ZooConfig.parse(entry("integral")), ZooConfig.parse(entry("precision"))
    names = [name.rsplit(".", 1)[1] for name, _ in integral.env_wrapper]
    assert names == ["PrecisionReward", "ActionRepeat", "ErrorIntegral", "RescaleAction"]
    assert tuple(w for w in integral.env_wrapper if w[0] != ERROR_INTEGRAL) == precision.env_wrapper
    assert dict(integral.env_wrapper)[ERROR_INTEGRAL] == OBS_WRAPPERS["integral"][1]  # one tuning
    assert integral.env_kwargs == precision.env_kwargs and integral.algo_kwargs == precision.algo_kwargs


@pytest.mark.parametrize("variant", ["integral_box30", "integral_hot", "residual", "residual_small"])
def test_integral_variant_files_differ_from_td3_integral_in_their_one_change(variant):
    def entry(name):
        return ZooConfig.parse(load_hyperparams("td3", "SMAArmEstimated-v0", HYPERPARAMS_DIR / f"{name}.yml"))

    base, other = entry("td3_integral"), entry(f"td3_{variant}")
    assert other.algo_kwargs == base.algo_kwargs and other.n_timesteps == base.n_timesteps
    chain, base_chain = dict(other.env_wrapper), dict(base.env_wrapper)
    box, base_box = other.env_kwargs["randomize"], base.env_kwargs["randomize"]
    if variant == "integral_box30":  # ±30 % instead of ±20 % around the same nominal values
        assert chain == base_chain and set(box) == set(base_box)
        for name, (low, high) in box.items():
            nominal = sum(base_box[name]) / 2
            assert (low, high) == pytest.approx((0.7 * nominal, 1.3 * nominal), rel=1e-3), name
        return
    assert box == base_box
    if variant == "integral_hot":
        hot, plain = chain.pop(PRECISION_REWARD), base_chain.pop(PRECISION_REWARD)
        assert hot.pop("hot_side_factor") == 3.0 and hot == plain
        assert chain == base_chain
    else:  # the residual innermost but for the reward, inside the action repeat
        names = [name.rsplit(".", 1)[1] for name, _ in other.env_wrapper]
        assert names == ["PrecisionReward", "ResidualPID", "ActionRepeat", "ErrorIntegral", "RescaleAction"]
        bound = 0.5 if variant == "residual_small" else 1.5
        assert chain.pop("training.rl_wrappers.ResidualPID") == {"residual_V": bound} and chain == base_chain


def test_a_policy_trained_with_the_integral_saves_loads_and_replays(tmp_path):
    """`sma-gym train` end to end (a few hundred steps): the saved policy records ErrorIntegral and
    `PolicyController.load` gives the volts of the raw model driven through the training chain."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import TD3

    from training.train import TrainConfig, train

    tiny = {"learning_starts": 50, "train_freq": 1, "gradient_steps": 1, "batch_size": 32, "buffer_size": 999}
    hyperparams = {**tiny, "env_wrapper": [{name: kwargs} for name, kwargs in CHAIN]}
    config = TrainConfig(
        "td3", tmp_path / "run", env_kwargs={"episode_seconds": 3.0}, hyperparams=hyperparams,
        n_timesteps=200, eval_freq=100, eval_episodes=1, checkpoint_freq=100, progress_bar=False,
    )  # fmt: skip
    folder = train(config).out / "final"
    spec = PolicySpec.read(folder)
    assert [name for name, _ in spec.wrappers] == [name for name, _ in CHAIN]
    controller = PolicyController.load(folder)
    model = TD3.load(folder / spec.model_file, device="cpu")
    env = make_env(spec.env_id, {**spec.env_kwargs, "episode_seconds": 5.0}, spec.wrappers)
    plant = controller.make_env(episode_seconds=5.0)
    obs, _ = env.reset(seed=2)
    plant_obs, info = plant.reset(seed=2)
    controller.reset()
    for _ in range(50):
        integral = env.env.integrator.value  # ErrorIntegral, just inside RescaleAction
        action, _ = model.predict(controller.vecnormalize.normalize_obs(obs), deterministic=True)
        obs, _, _, _, wrapped_info = env.step(action)
        for k in range(10):
            plant_obs, _, _, _, info = plant.step(controller.act(plant_obs, info))
            if k == 0:  # the controller updated its integral at this decision
                assert controller._outer[0].integrator.value == integral
        assert info["voltage"] == wrapped_info["voltage"]
    assert env.env.integrator.value != 0.0
