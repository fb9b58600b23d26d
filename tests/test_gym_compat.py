"""Other projects' tools on the registered ids: the spec's episode length, TimeLimit and
TimeAwareObservation, pickled and recreated wrapper stacks, make_vec, gym.make's render modes,
RecordVideo, and the renderer."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env, data_equivalence

import sma_gym
from sma_gym import SMAArmEnv, SMAArmParams
from sma_gym import render as render_module
from sma_gym.statics import reachable_range
from sma_gym.tasks import DEFAULT_EPISODE_STEPS, TASKS, make_reference
from sma_gym.vector_env import SMAArmVectorEnv

ARM = "sma_gym:SMAArm-v0"
IDS = [f"sma_gym:{env_id}" for env_id in sma_gym.ENV_IDS]
HUMAN_WARNING = "ignore:.*The HumanRendering wrapper is being applied"
ZERO = np.zeros(1, dtype=np.float32)


def episode_length(env, action=ZERO, limit=100_000) -> int:
    env.reset(seed=0)
    for k in range(1, limit + 1):
        *_, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            assert not terminated
            return k
    raise AssertionError("the episode did not end")


# --- the episode length -------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_the_spec_carries_one_default_length(env_id):
    assert gym.spec(env_id.split(":")[1]).max_episode_steps == DEFAULT_EPISODE_STEPS == 5000
    env = gym.make(env_id, task="setpoint")
    assert env.spec.max_episode_steps == 5000 and isinstance(env.spec.max_episode_steps, int)
    for task in TASKS:
        assert SMAArmEnv(task=task).max_steps == 5000  # direct construction: the same default


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(("task", "steps"), [("setpoint", 3000), ("steps", 5300)])
def test_gym_make_max_episode_steps_sets_the_length(env_id, task, steps):
    """Shorter or longer than the default: gym.make's TimeLimit alone ends the episode."""
    env = gym.make(env_id, task=task, max_episode_steps=steps)
    assert env.spec.max_episode_steps == steps
    assert episode_length(env) == steps


def test_a_longer_episode_draws_the_same_reference_further():
    """gym.make's env draws its reference for 50 s and extends it; a direct env with the same
    length draws it for 80 s at once: the same observations bit for bit."""
    made = gym.make(ARM, task="steps", max_episode_steps=8000)
    direct = SMAArmEnv(task="steps", max_episode_steps=8000)
    runs = []
    for env in (made, direct):
        obs, _ = env.reset(seed=5)
        out = [obs]
        for _ in range(8000):
            obs, *_ = env.step(np.array([1.2], dtype=np.float32))
            out.append(obs)
        runs.append(np.array(out))
    assert runs[0].tobytes() == runs[1].tobytes()
    assert made.unwrapped.reference.times[-1] > 50.0  # the reference was drawn further


@pytest.mark.parametrize("task", sorted(TASKS))
def test_a_longer_draw_extends_a_shorter_one(task):
    p = SMAArmParams()
    reachable = reachable_range(p, 0.05)
    t = np.arange(5001) * 0.01
    for seed in range(10):
        short = make_reference(task, np.random.default_rng(seed), reachable, p.theta_cold, 50.0)
        long = make_reference(task, np.random.default_rng(seed), reachable, p.theta_cold, 100.0)
        assert short(t).tobytes() == long(t).tobytes()  # the horizon t = 50 s included


def test_the_length_keywords_are_one_length():
    env = SMAArmEnv(max_episode_steps=7)
    assert (env.max_steps, env.episode_seconds) == (7, 0.07)
    assert episode_length(env) == 7
    assert SMAArmEnv(episode_seconds=3.0, max_episode_steps=300).max_steps == 300
    assert SMAArmEnv(dt=0.02, max_episode_steps=10).episode_seconds == pytest.approx(0.2)
    with pytest.raises(ValueError, match=r"episode_seconds=3\.0 .*max_episode_steps=299"):
        SMAArmEnv(episode_seconds=3.0, max_episode_steps=299)
    for bad in (0, -1, 2.5, True, "10"):
        with pytest.raises(ValueError, match="max_episode_steps must be a whole number of steps"):
            SMAArmEnv(max_episode_steps=bad)


def test_an_env_length_through_gym_make_still_truncates_the_env():
    env = gym.make(ARM, task="setpoint", episode_seconds=0.3)
    assert episode_length(env) == 30


def first_reset_warnings(env) -> list[str]:
    """The messages about the episode length that the first two resets of ``env`` warn."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0)
        env.reset(seed=1)
    return [str(w.message) for w in caught if "max_episode_steps" in str(w.message)]


@pytest.mark.parametrize("env_id", IDS)
def test_a_length_beyond_the_time_limit_warns(env_id):
    """The warning names the TimeLimit gym.make put around the env: the spec's 5000 steps, or the
    max_episode_steps gym.make got, and only when it is shorter than the env's own length."""
    (message,) = first_reset_warnings(gym.make(env_id, episode_seconds=60.0))
    assert "6000 steps (60 s)" in message and "ends episodes after 5000" in message
    assert "gym.make(..., max_episode_steps=6000)" in message
    (message,) = first_reset_warnings(gym.make(env_id, episode_seconds=150, max_episode_steps=10000))
    assert "15000 steps (150 s)" in message and "ends episodes after 10000" in message
    assert first_reset_warnings(gym.make(env_id, episode_seconds=50.0)) == []
    assert first_reset_warnings(SMAArmEnv(episode_seconds=60.0)) == []


@pytest.mark.parametrize("env_id", IDS)
def test_a_time_limit_as_long_as_the_env_does_not_warn(env_id):
    """gym.make(id, episode_seconds=150, max_episode_steps=15000) runs the whole 150 s, silently;
    so does a longer TimeLimit, or none (max_episode_steps=-1)."""
    long = gym.make(env_id, episode_seconds=150, max_episode_steps=15000)
    assert first_reset_warnings(long) == []
    assert first_reset_warnings(gym.make(env_id, episode_seconds=150, max_episode_steps=20000)) == []
    assert first_reset_warnings(gym.make(env_id, episode_seconds=150, max_episode_steps=-1)) == []
    assert episode_length(long, limit=15000) == 15000


# --- wrappers that read the spec ----------------------------------------------------------
def wrapper_stack(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env = gym.wrappers.FlattenObservation(env)
    env = gym.wrappers.TimeAwareObservation(env)
    return gym.wrappers.NormalizeReward(env, gamma=0.8)


@pytest.mark.parametrize("env_id", IDS)
def test_time_aware_observation_and_a_recreated_wrapper_stack(env_id):
    """Gymnasium's own integration check: the spec of a wrapped env, through JSON, remakes it."""
    env = wrapper_stack(env_id)
    assert env.spec.max_episode_steps == 5000
    spec = EnvSpec.from_json(env.spec.to_json())
    assert spec == env.spec
    recreated = gym.make(spec)
    assert recreated.spec == env.spec and recreated.render_mode == "rgb_array"
    assert isinstance(recreated.env, gym.wrappers.TimeAwareObservation)
    assert data_equivalence(env.reset(seed=42), recreated.reset(seed=42))
    action = env.action_space.sample()
    assert data_equivalence(env.step(action), recreated.step(action))
    obs, *_ = env.step(action)
    assert obs[-1] == 2  # TimeAwareObservation's step count


@pytest.mark.parametrize("env_id", IDS)
def test_a_pickled_wrapper_stack_continues_identically(env_id):
    cloudpickle = pytest.importorskip("cloudpickle")  # gymnasium's wrappers hold lambdas
    env = wrapper_stack(env_id)
    env.reset(seed=123)
    env.action_space.seed(0)
    copy = cloudpickle.loads(cloudpickle.dumps(env))
    for _ in range(3):
        action = env.action_space.sample()
        assert data_equivalence(env.step(action), copy.step(action))
    assert data_equivalence(env.reset(seed=7), copy.reset(seed=7))


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker_on_the_made_env(env_id):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*symmetric and normalized")
        check_env(gym.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=False)


# --- vector envs --------------------------------------------------------------------------
VEC_LENGTHS = [{"max_episode_steps": 100}, {"max_episode_steps": 100, "episode_seconds": 0.7}]


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("kwargs", VEC_LENGTHS)
def test_make_vec_max_episode_steps_native_equals_sync(env_id, kwargs):
    """make_vec passes max_episode_steps to the native env as gym.make's TimeLimit acts on each
    scalar env: the shorter of it and an episode_seconds ends the episode."""
    native = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", task="steps", **kwargs)
    sync = gym.make_vec(env_id, 2, vectorization_mode="sync", task="steps", **kwargs)
    assert native.spec.max_episode_steps == 5000 and native.spec.kwargs["max_episode_steps"] == 100
    a, b = native.reset(seed=3), sync.reset(seed=3)
    assert a[0].tobytes() == b[0].tobytes()
    ends = []
    action = np.full((2, 1), 2.0, dtype=np.float32)
    for k in range(1, 160):
        out, ref = native.step(action), sync.step(action)
        for x, y in zip(out[:4], ref[:4], strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
        if out[3].any():
            ends.append(k)
    assert ends[0] == (70 if "episode_seconds" in kwargs else 100)


def test_the_vector_env_refuses_a_bad_max_episode_steps():
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="max_episode_steps must be a whole number of steps"):
            SMAArmVectorEnv(2, max_episode_steps=bad)


# --- rendering ----------------------------------------------------------------------------
def test_render_fps_is_the_control_rate():
    assert SMAArmEnv().metadata["render_fps"] == 100
    assert SMAArmEnv(dt=0.02, sim_dt=0.001).metadata["render_fps"] == 50
    assert SMAArmEnv.metadata["render_fps"] == 100  # the class's stays
    assert SMAArmVectorEnv(2, dt=0.005).metadata["render_fps"] == 200
    for env_id in IDS:
        assert gym.make(env_id, dt=0.02).metadata["render_fps"] == 50


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_list_collects_every_frame(env_id):
    env = gym.make(env_id, render_mode="rgb_array_list")
    assert isinstance(env, gym.wrappers.RenderCollection) and env.unwrapped.render_mode == "rgb_array"
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([5.0], dtype=np.float32))
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (400, 400, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])


@pytest.mark.filterwarnings(HUMAN_WARNING)
@pytest.mark.parametrize("env_id", IDS)
def test_human_mode_gets_gymnasiums_human_rendering(env_id):
    """gym.make builds HumanRendering around the rgb_array env (no display needed to build it)."""
    env = gym.make(env_id, render_mode="human")
    assert isinstance(env, gym.wrappers.HumanRendering)
    assert env.render_mode == "human" and env.unwrapped.render_mode == "rgb_array"


@pytest.mark.render
@pytest.mark.filterwarnings(HUMAN_WARNING)
@pytest.mark.parametrize("env_id", IDS)
def test_human_mode_shows_frames(env_id, monkeypatch):
    """render_mode="human" opens a pygame window (SDL's dummy driver: no display needed) and shows
    each step's frame in it, pixel for pixel the env's rgb_array frame."""
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a display
    env = gym.make(env_id, render_mode="human")
    try:
        env.reset(seed=0)
        shown = []
        for _ in range(3):
            env.step(np.array([5.0], dtype=np.float32))
            assert env.window is not None and env.screen_size == (400, 400)
            shown.append(pygame.surfarray.array3d(env.window).transpose(1, 0, 2))
            np.testing.assert_array_equal(shown[-1], env.unwrapped.render())
        assert not np.array_equal(shown[0], shown[-1])  # a new frame each step, not the first one kept
        assert env.render() is None  # HumanRendering draws in step and reset
    finally:
        env.close()


@pytest.mark.render
def test_record_video_plays_in_real_time(tmp_path):
    """RecordVideo on render_mode="rgb_array" writes an mp4 of the whole episode: 400×400 px at
    1/dt = 100 fps, 101 frames (the reset's and each step's), its first frame the reset's."""
    moviepy = pytest.importorskip("moviepy")
    env = gym.make(ARM, render_mode="rgb_array", max_episode_steps=100)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "video"), disable_logger=True)
    assert episode_length(env) == 100
    env.close()
    (path,) = (tmp_path / "video").glob("*.mp4")
    assert path.stat().st_size > 1000
    first = gym.make(ARM, render_mode="rgb_array")
    first.reset(seed=0)
    clip = moviepy.VideoFileClip(str(path))
    try:
        assert clip.fps == pytest.approx(100) and clip.duration == pytest.approx(1.01, abs=0.03)
        assert tuple(clip.size) == (400, 400)
        frame = clip.get_frame(0).astype(float)  # lossy: close to the rendered frame, not equal
        assert np.abs(frame - first.render()).mean() < 8.0
    finally:
        clip.close()


def test_the_renderer_equals_painting_the_whole_canvas(monkeypatch):
    """The bounding-box renderer against the same shapes blended over every pixel."""
    fast = [render_module.render_arm(*case, SMAArmParams()) for case in _render_cases()]

    def paint_everywhere(canvas, p0, p1, width, colour):
        size = canvas.shape[0]
        yy = np.arange(size, dtype=np.float32)[:, None]
        xx = np.arange(size, dtype=np.float32)[None, :]
        mask = render_module._segment_mask(yy, xx, p0, p1, width)
        rows, cols = np.nonzero(mask)
        render_module._blend(canvas, rows, cols, mask[rows, cols], colour)

    monkeypatch.setattr(render_module, "_paint", paint_everywhere)
    for case, frame in zip(_render_cases(), fast, strict=True):
        assert frame.tobytes() == render_module.render_arm(*case, SMAArmParams()).tobytes()
    small = render_module.render_arm(0.3, 0.1, 60.0, SMAArmParams(), size=64)
    assert small.shape == (64, 64, 3)
    with pytest.raises(ValueError, match="size must be an integer >= 16"):
        render_module.render_arm(0.3, 0.1, 60.0, SMAArmParams(), size=8)


def _render_cases():
    rng = np.random.default_rng(0)
    edge = [(np.pi / 2, -np.pi / 2, 200.0), (-2.0, 3.0, 0.0)]  # shapes touching the canvas edge
    return edge + [(*rng.uniform(-1.5, 1.5, 2), rng.uniform(20, 150)) for _ in range(6)]
