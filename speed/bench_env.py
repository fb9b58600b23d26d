"""Steps per second of SMAArm-v0 and SMAArmEstimated-v0 through ``gym.make`` next to Pendulum-v1,
and the cost of a rendered frame.

Usage: ``python speed/bench_env.py [--steps N] [--repeats R] [--frames F] [--video-seconds S]``.
Prints the median over repeats of each env's steps/s and the ratios to Pendulum-v1 — part 1 of
``bench_speed.py`` (same wrapper stack for every env, interleaved repeats), without writing the
results file; then ms per ``render()`` (``render_mode="rgb_array"``) next to ms per step over F
steps; with ``--video-seconds S`` (needs moviepy) the wall time of ``RecordVideo`` on one
S-second episode (frames at render_fps = 1/dt, so the video plays in real time).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_speed import ARM, ESTIMATED, PENDULUM, bench_scalar


def bench_render(n_frames: int) -> dict:
    """ms per ``env.step`` and per ``env.render()`` of SMAArm-v0 (a 2.5 V episode, seed 0)."""
    env = gym.make(ARM, render_mode="rgb_array", max_episode_steps=-1)
    env.reset(seed=0)
    action = np.array([2.5], dtype=np.float32)
    env.step(action)
    env.render()  # warm-up
    step_s = render_s = 0.0
    for _ in range(n_frames):
        t0 = time.perf_counter()
        env.step(action)
        t1 = time.perf_counter()
        frame = env.render()
        render_s += time.perf_counter() - t1
        step_s += t1 - t0
    env.close()
    return {
        "ms_per_step": 1e3 * step_s / n_frames,
        "ms_per_frame": 1e3 * render_s / n_frames,
        "frame_shape": frame.shape,
        "render_fps": env.metadata["render_fps"],
    }


def bench_video(seconds: float) -> dict:
    """Wall seconds of a whole ``RecordVideo`` episode of ``seconds`` (recording, then encoding)."""
    with tempfile.TemporaryDirectory() as folder:
        steps = max(1, round(seconds / 0.01))  # the default dt
        kw = {"render_mode": "rgb_array", "terminate_on_over_temperature": False}
        env = gym.make(ARM, max_episode_steps=steps, **kw)
        video = Path(folder) / "video"
        env = gym.wrappers.RecordVideo(env, str(video), episode_trigger=lambda _: True, disable_logger=True)
        t0 = time.perf_counter()
        env.reset(seed=0)
        n, done = 0, False
        action = np.array([1.5], dtype=np.float32)
        while not done:
            *_, terminated, truncated, _ = env.step(action)
            n, done = n + 1, terminated or truncated
        t1 = time.perf_counter()
        env.close()  # writes the video
        t2 = time.perf_counter()
        size = sum(p.stat().st_size for p in video.glob("*.mp4"))
    return {"frames": n + 1, "record_s": t1 - t0, "encode_s": t2 - t1, "video_bytes": size}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frames", type=int, default=1000, help="rendered frames to time (0: skip)")
    parser.add_argument("--video-seconds", type=float, default=0.0, help="RecordVideo episode (s; 0: skip)")
    args = parser.parse_args(argv)
    result = bench_scalar(args.steps, args.repeats)
    rates = result["steps_per_s"]
    print(f"{'env':<22}{'steps/s':>12}{'vs Pendulum-v1':>16}")
    for env_id in (PENDULUM, ARM, ESTIMATED):
        print(f"{env_id.split(':')[-1]:<22}{rates[env_id]:>12,.0f}{rates[env_id] / rates[PENDULUM]:>15.2f}×")
    print("wrappers:", ", ".join(result["wrappers"][ARM]))
    if args.frames > 0:
        r = result["render"] = bench_render(args.frames)
        height, width, _ = r["frame_shape"]
        print(
            f"render (SMAArm-v0, {width}×{height} px): {r['ms_per_frame']:.2f} ms/frame, "
            f"{r['ms_per_step']:.3f} ms/step, render_fps {r['render_fps']:g}"
        )
    if args.video_seconds > 0:
        v = result["video"] = bench_video(args.video_seconds)
        print(
            f"RecordVideo, {args.video_seconds:g} s episode ({v['frames']} frames): "
            f"{v['record_s']:.1f} s recording + {v['encode_s']:.1f} s encoding, "
            f"{v['video_bytes'] / 1e6:.1f} MB"
        )
    return result


if __name__ == "__main__":
    main()
