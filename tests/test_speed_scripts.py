"""The speed benchmark scripts run, write their results atomically, and the SB3 adapter works."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "speed"))

import bench_guard  # noqa: E402
import bench_mpc  # noqa: E402
import bench_speed  # noqa: E402
import compare_commits  # noqa: E402


def test_quick_benchmark_writes_json_and_markdown(tmp_path):
    out, doc = tmp_path / "results", tmp_path / "README.md"
    doc.write_text("intro\n<!-- bench_speed results -->\nold table\n<!-- /bench_speed results -->\nend\n")
    args = ["--quick", "--skip-fresh", "--skip-ppo", "--out", str(out), "--update-doc", str(doc)]
    results = bench_speed.main(args)
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["scalar"]["steps_per_s"] == results["scalar"]["steps_per_s"]
    for env_id in (bench_speed.PENDULUM, bench_speed.ARM, bench_speed.ESTIMATED):
        assert saved["scalar"]["steps_per_s"][env_id] > 0
        assert "TimeLimit" in saved["scalar"]["wrappers"][env_id]
    assert set(saved["vector"]) == {"1", "64"} and set(saved["estimated_vector"]) == {"1", "64"}
    assert saved["vector"]["64"]["native_vs_sync"] > 0
    assert saved["observer"]["batched_filter_steps_per_s"] > 0
    assert "arm_vs_pendulum >= 1.0" in saved["checks"]
    text = out.with_suffix(".md").read_text()
    assert "| SMAArm-v0 | 64 |" in text and "Pendulum-v1" in text
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind
    updated = doc.read_text()
    assert "old table" not in updated and updated.startswith("intro\n") and updated.endswith("end\n")
    assert text in updated
    with pytest.raises(ValueError, match="no <!-- bench_speed results -->"):
        bench_speed.update_doc(out.with_suffix(".json"), text)


def test_controller_latency_scripts_print_their_tables(capsys):
    bench_mpc.main(["--scenario", "step-up", "--repeats", "1"])
    bench_guard.main(["--steps", "200", "--repeats", "1", "--arms", "4"])
    out = capsys.readouterr().out
    assert "| step-up | 1000 | wall |" in out and "| step-up | 1000 | CPU |" in out
    assert "guard alone:" in out and "| LQR under ThermalGuard |" in out
    assert "| under VectorThermalGuard |" in out


def test_compare_commits_worker_times_every_row_of_its_own_checkout():
    spec = {"scalar_steps": 200, "sizes": [1], "budget": 10, "sync": True, "sync_budget": 6, "repeats": 2}
    rows = compare_commits.worker(ROOT, spec)
    for env in ("Pendulum-v1", "SMAArm-v0", "SMAArmEstimated-v0"):
        assert rows[f"scalar {env} steps/s"] > 0 and rows[f"scalar {env} steps per CPU-s"] > 0
    ratio = rows["scalar SMAArmEstimated-v0 steps per CPU-s"] / rows["scalar Pendulum-v1 steps per CPU-s"]
    assert rows["scalar SMAArmEstimated-v0 vs Pendulum-v1 (steps per CPU-s)"] == ratio
    for env in ("SMAArm-v0", "SMAArmEstimated-v0"):
        assert rows[f"vector {env} N=1 env-steps/s"] > 0 and rows[f"sync {env} N=1 env-steps/s"] > 0
    with pytest.raises(RuntimeError, match="not the sma_gym of"):  # sma_gym is this checkout's already
        compare_commits.worker(ROOT / "speed", spec)


def test_compare_commits_table_marks_rows_slower_than_the_tolerance():
    best = {
        "old": {"scalar X vs Pendulum-v1 (steps/s)": 1.0, "vector Y N=1 env-steps/s": 1000.0},
        "new": {"scalar X vs Pendulum-v1 (steps/s)": 1.1, "vector Y N=1 env-steps/s": 940.0},
    }
    table = compare_commits.markdown(best, 0.05, "cmd")
    assert "| scalar X vs Pendulum-v1 (steps/s) | 1.000× | 1.100× | 1.100 |" in table
    assert "| vector Y N=1 env-steps/s | 1,000 | 940 | 0.940 **slower** |" in table
    assert table.endswith("slower than it: vector Y N=1 env-steps/s (new).")
    assert "slower than it: none." in compare_commits.markdown(best, 0.07, "cmd")


def test_import_is_light_and_fast():
    code = (
        "import sys, time; t = time.perf_counter(); import sma_gym; t = time.perf_counter() - t; "
        "print(t, [m for m in ('numba', 'scipy', 'torch', 'control') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    seconds, heavy = out.stdout.split(maxsplit=1)
    assert heavy.strip() == "[]"
    assert float(seconds) < 2.0  # the target is 0.5 s (bench_speed.py measures it); loose for busy CI


def test_sb3_adapter_matches_the_vector_env_and_trains():
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from training.sb3_vec_env import NativeVecEnv

    torch.set_num_threads(1)
    venv = NativeVecEnv.make("sma_gym:SMAArm-v0", 3, episode_seconds=0.05)
    reference = gym.make_vec(
        "sma_gym:SMAArm-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        episode_seconds=0.05,
    )
    venv.seed(4)
    obs = venv.reset()
    ref_obs, _ = reference.reset(seed=4)
    np.testing.assert_array_equal(obs, ref_obs)
    actions = np.full((3, 1), 2.0, dtype=np.float32)
    for _ in range(10):
        obs, reward, done, infos = venv.step(actions)
        ref_obs, ref_reward, terminated, truncated, ref_info = reference.step(actions)
        np.testing.assert_array_equal(obs, ref_obs)
        np.testing.assert_array_equal(reward, ref_reward.astype(np.float32))
        np.testing.assert_array_equal(done, terminated | truncated)
        for i in np.flatnonzero(done):
            np.testing.assert_array_equal(infos[i]["terminal_observation"], ref_info["final_obs"][i])
            assert infos[i]["TimeLimit.truncated"] and infos[i]["episode"]["l"] == 5
    assert done.all()  # 5-step episodes: steps 5 and 10 end every episode
    model = PPO("MlpPolicy", NativeVecEnv.make("sma_gym:SMAArm-v0", 4), n_steps=16, batch_size=32, n_epochs=1)
    model.learn(total_timesteps=64)
    assert model.num_timesteps >= 64
    with pytest.raises(ValueError, match="DISABLED"):
        NativeVecEnv(gym.make_vec("sma_gym:SMAArm-v0", num_envs=2, vectorization_mode="vector_entry_point"))
