"""The speed benchmarks and their targets, in one process on one machine; writes ``results.json``/``.md``.

Usage: ``PYTHONPATH=. python speed/bench_speed.py [--repeats R] [--sizes 1 64 1024 4096]
[--skip-ppo] [--out speed/results]``. ``--quick`` runs a small version (for the tests).

Measured (medians over ``--repeats``; the repeats of the compared things are interleaved so
that a busy machine slows both alike):

1. scalar env steps/s through ``gym.make`` with the same wrapper stack (PassiveEnvChecker,
   OrderEnforcing, TimeLimit): Pendulum-v1, SMAArm-v0, SMAArmEstimated-v0 (random actions,
   resets included);
2. the native vector envs at each size N against a ``SyncVectorEnv`` of the scalar env, in
   env-steps/s (N × vector steps / s);
3. the observer's step alone: the scalar ``EKFUI.advance`` and the batched kernel per filter;
4. ``import sma_gym`` and the first step (import, make, reset, step) of a fresh process with a
   warm numba cache;
5. SB3 PPO training steps/s on 16 envs: the native vector env against ``DummyVecEnv``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import sma_gym  # noqa: E402, F401  (registers the ids)
from sma_gym._io import write_text  # noqa: E402
from sma_gym.vector_env import PARALLEL_MIN_ENVS  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import ARM, ESTIMATED, PENDULUM, ScalarRun, VectorRun, vector_steps  # noqa: E402

TARGETS = {
    "arm_vs_pendulum": 1.0,
    "estimated_vs_pendulum": 0.5,
    "vector_4096_env_steps_per_s": 1_000_000,
    "estimated_vector_4096_env_steps_per_s": 300_000,
    "vector_4096_vs_sync": 20.0,
    "import_s": 0.5,
    "first_step_s": 2.0,
}


def median(values: list[float]) -> float:
    return float(statistics.median(values))


# 1. scalar envs -----------------------------------------------------------------------------
def bench_scalar(n_steps: int, repeats: int) -> dict:
    runs = {env_id: ScalarRun(env_id) for env_id in (PENDULUM, ARM, ESTIMATED)}
    rates: dict[str, list[float]] = {env_id: [] for env_id in runs}
    for _ in range(repeats):
        for env_id, run in runs.items():
            rates[env_id].append(run(n_steps))
    med = {env_id: median(r) for env_id, r in rates.items()}
    return {
        "steps_per_repeat": n_steps,
        "wrappers": {env_id: run.wrappers for env_id, run in runs.items()},
        "steps_per_s": med,
        "all_steps_per_s": rates,
        "arm_vs_pendulum": med[ARM] / med[PENDULUM],
        "estimated_vs_pendulum": med[ESTIMATED] / med[PENDULUM],
    }


# 2. vector envs -----------------------------------------------------------------------------
def bench_vector(env_id: str, sizes: list[int], repeats: int, budget: int, sync_budget: int) -> dict:
    out = {}
    for n in sizes:
        native = VectorRun(env_id, n, "vector_entry_point")
        sync = VectorRun(env_id, n, "sync")
        steps, sync_steps = vector_steps(n, budget, 5, 5000), vector_steps(n, sync_budget, 3, 2000)
        rates_native, rates_sync = [], []
        for _ in range(repeats):
            rates_native.append(native(steps))
            rates_sync.append(sync(sync_steps))
        wall_native, wall_sync = median([r[0] for r in rates_native]), median([r[0] for r in rates_sync])
        cpu_native, cpu_sync = median([r[1] for r in rates_native]), median([r[1] for r in rates_sync])
        cores = min(2, os.cpu_count() or 1) if n >= PARALLEL_MIN_ENVS else 1
        out[str(n)] = {
            "native_env_steps_per_s": wall_native,
            "sync_env_steps_per_s": wall_sync,
            "native_vs_sync": wall_native / wall_sync,
            "native_env_steps_per_cpu_s": cpu_native,
            "sync_env_steps_per_cpu_s": cpu_sync,
            # what the CPU cost per env-step gives on idle cores: the native kernel uses `cores`
            # of them (2 from PARALLEL_MIN_ENVS arms on), SyncVectorEnv one
            "idle_cores_native_env_steps_per_s": cores * cpu_native,
            "idle_cores_native_vs_sync": cores * cpu_native / cpu_sync,
            "native_reset_s": native.reset_s,
            "sync_reset_s": sync.reset_s,
            "steps_per_repeat": {"native": steps, "sync": sync_steps},
        }
        native.env.close()
        sync.env.close()
        del native, sync
    return out


# 3. the observer alone ----------------------------------------------------------------------
def bench_observer(repeats: int, n_steps: int, n_filters: int) -> dict:
    from observers import make_estimator
    from observers.vector import BatchedObserver

    est = make_estimator("ekf_ui")
    rng = np.random.default_rng(0)
    V, y = rng.uniform(0.0, 5.0, 1024), -0.35 + 1e-3 * rng.standard_normal(1024)
    batched = BatchedObserver(make_estimator("ekf_ui"), n_filters)
    Vb, yb = rng.uniform(0.0, 5.0, n_filters), -0.35 + 1e-3 * rng.standard_normal(n_filters)
    batched.advance(Vb, yb)
    est.advance(V[0], y[0])
    scalar_rates, batch_rates = [], []
    batch_steps = max(3, n_steps // n_filters * 4)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n_steps):
            est.advance(V[i & 1023], y[i & 1023])
        scalar_rates.append(n_steps / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for _ in range(batch_steps):
            batched.advance(Vb, yb)
        batch_rates.append(n_filters * batch_steps / (time.perf_counter() - t0))
    return {
        "scalar_ekf_ui_steps_per_s": median(scalar_rates),
        "scalar_ekf_ui_us_per_step": 1e6 / median(scalar_rates),
        "batched_filters": n_filters,
        "batched_filter_steps_per_s": median(batch_rates),
    }


# 4. a fresh process -------------------------------------------------------------------------
FRESH = """
import time
t0 = time.perf_counter()
import sma_gym
t1 = time.perf_counter()
import sys, gymnasium as gym, numpy as np
if sys.argv[1] == "scalar":
    env = gym.make(sys.argv[2])
    env.reset(seed=0)
    env.step(np.array([2.0], dtype=np.float32))
else:
    env = gym.make_vec(sys.argv[2], num_envs=int(sys.argv[1]), vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    env.step(np.full((int(sys.argv[1]), 1), 2.0, dtype=np.float32))
t2 = time.perf_counter()
heavy = sorted(m for m in ("numba", "scipy", "torch", "control") if m in sys.modules)
print(t1 - t0, t2 - t0, ",".join(heavy))
"""


def _fresh_process(kind: str, env_id: str) -> tuple[float, float]:
    cmd = [sys.executable, "-c", FRESH, kind, env_id]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    t_import, t_first = done.stdout.split()[:2]
    return float(t_import), float(t_first)


def bench_fresh(repeats: int) -> dict:
    cases = {"SMAArm-v0": ("scalar", ARM), "SMAArmEstimated-v0": ("scalar", ESTIMATED)}
    cases["SMAArm-v0 vector N=64"] = ("64", ARM)
    cases["SMAArmEstimated-v0 vector N=64"] = ("64", ESTIMATED)
    import_only = [sys.executable, "-c", "import sys, sma_gym; print(sorted(sys.modules))"]
    mods = subprocess.run(import_only, capture_output=True, text=True, check=True, cwd=ROOT).stdout
    out: dict = {
        "heavy_modules_after_import": [m for m in ("numba", "scipy", "torch", "control") if f"'{m}'" in mods]
    }
    for name, (kind, env_id) in cases.items():
        _fresh_process(kind, env_id)  # warms the numba cache
        times = [_fresh_process(kind, env_id) for _ in range(repeats)]
        out[name] = {"import_s": median([t[0] for t in times]), "first_step_s": median([t[1] for t in times])}
    return out


MEMORY = """
import sys, gymnasium as gym, numpy as np
import sma_gym
def make(n, env_id):
    if n == 0:
        env = gym.make(env_id)
        env.reset(seed=0)
        for _ in range(100):
            env.step(np.array([2.0], dtype=np.float32))
    else:
        env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
        env.reset(seed=0)
        for _ in range(100):
            env.step(np.full((n, 1), 2.0, dtype=np.float32))
    return env
def peak_mb():  # VmHWM: this process's peak resident memory (ru_maxrss would carry the parent's)
    with open("/proc/self/status") as f:
        return next(float(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024
warm = make(1, sys.argv[2]), make(0, sys.argv[2])  # compiled code, imports: the baseline
base = peak_mb()
env = make(int(sys.argv[1]), sys.argv[2])
print(base, peak_mb())
"""


def bench_memory() -> dict:
    """Peak resident memory (MB, Linux VmHWM) of a fresh process: the baseline (imports,
    compiled code, one small env) and the increase for a scalar env and for 4096 arms, per arm."""
    out = {}
    for name, n, env_id in (
        ("SMAArm-v0", 0, ARM),
        ("SMAArm-v0 vector N=4096", 4096, ARM),
        ("SMAArmEstimated-v0 vector N=4096", 4096, ESTIMATED),
    ):
        cmd = [sys.executable, "-c", MEMORY, str(n), env_id]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env, cwd=ROOT)
        base, peak = (float(v) for v in done.stdout.split()[:2])
        out[name] = {
            "baseline_mb": base,
            "increase_mb": peak - base,
            "per_arm_kb": (peak - base) * 1024 / max(n, 1),
        }
    return out


# 5. SB3 PPO ---------------------------------------------------------------------------------
def bench_ppo(n_envs: int, timesteps: int, repeats: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.sb3_vec_env import NativeVecEnv

    torch.set_num_threads(1)
    makers: dict[str, Callable[[], object]] = {
        "native": lambda: NativeVecEnv.make(ARM, n_envs),
        "dummy_vec_env": lambda: DummyVecEnv([lambda: gym.make(ARM)] * n_envs),
    }
    n_steps = 128
    config = {"n_envs": n_envs, "n_steps": n_steps, "batch_size": 64, "n_epochs": 10, "timesteps": timesteps}
    rates: dict[str, list[float]] = {name: [] for name in makers}
    for _ in range(repeats):
        for name, make in makers.items():
            model = PPO(
                "MlpPolicy", make(), n_steps=n_steps, batch_size=64, n_epochs=10, device="cpu", seed=0
            )
            t0 = time.perf_counter()
            model.learn(total_timesteps=timesteps)
            rates[name].append(model.num_timesteps / (time.perf_counter() - t0))
            model.env.close()
    med = {name: median(r) for name, r in rates.items()}
    return {"config": config, "steps_per_s": med, "native_vs_dummy": med["native"] / med["dummy_vec_env"]}


# ---------------------------------------------------------------------------------------------
def checks(results: dict) -> dict[str, bool]:
    s, v, e = results["scalar"], results["vector"], results["estimated_vector"]
    out = {
        "arm_vs_pendulum >= 1.0": s["arm_vs_pendulum"] >= TARGETS["arm_vs_pendulum"],
        "estimated_vs_pendulum >= 0.5": s["estimated_vs_pendulum"] >= TARGETS["estimated_vs_pendulum"],
    }
    if "4096" in v:
        out["vector N=4096 >= 1e6 env-steps/s"] = (
            v["4096"]["native_env_steps_per_s"] >= TARGETS["vector_4096_env_steps_per_s"]
        )
        out["vector N=4096 >= 20x SyncVectorEnv"] = (
            v["4096"]["native_vs_sync"] >= TARGETS["vector_4096_vs_sync"]
        )
    if "4096" in v:
        out["vector N=4096 >= 1e6 env-steps/s, per CPU-second × 2 cores"] = (
            v["4096"]["idle_cores_native_env_steps_per_s"] >= TARGETS["vector_4096_env_steps_per_s"]
        )
        out["vector N=4096 >= 20x SyncVectorEnv, per CPU-second × cores"] = (
            v["4096"]["idle_cores_native_vs_sync"] >= TARGETS["vector_4096_vs_sync"]
        )
    if "4096" in e:
        out["estimated vector N=4096 >= 3e5 env-steps/s, per CPU-second × 2 cores"] = (
            e["4096"]["idle_cores_native_env_steps_per_s"] >= TARGETS["estimated_vector_4096_env_steps_per_s"]
        )
    if "4096" in e:
        out["estimated vector N=4096 >= 3e5 env-steps/s"] = (
            e["4096"]["native_env_steps_per_s"] >= TARGETS["estimated_vector_4096_env_steps_per_s"]
        )
    if "fresh_process" in results:
        f = results["fresh_process"]["SMAArm-v0"]
        out["import sma_gym < 0.5 s"] = f["import_s"] < TARGETS["import_s"]
        first = [c["first_step_s"] for c in results["fresh_process"].values() if isinstance(c, dict)]
        out["first step of a fresh process < 2 s"] = max(first) < TARGETS["first_step_s"]
        out["import sma_gym loads no numba/scipy/torch/control"] = not results["fresh_process"][
            "heavy_modules_after_import"
        ]
    return out


def markdown(results: dict) -> str:
    s = results["scalar"]
    lines = [
        f"Machine: {results['machine']}; command: `{results['command']}`; "
        f"medians of {results['repeats']} repeats.",
        f"Load average at the start / end: {results['load_start']} / {results['load_end']} "
        "(the CPUs are shared with other jobs).",
        "",
        "| scalar env through `gym.make` | steps/s | vs Pendulum-v1 |",
        "|---|---:|---:|",
    ]
    for env_id, rate in s["steps_per_s"].items():
        lines.append(f"| {env_id.split(':')[-1]} | {rate:,.0f} | {rate / s['steps_per_s'][PENDULUM]:.2f}× |")
    lines += [
        "",
        "| vector env | N | native env-steps/s | SyncVectorEnv env-steps/s | native / sync "
        "| native per CPU-second × cores | same / sync per CPU-second |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, key in (("SMAArm-v0", "vector"), ("SMAArmEstimated-v0", "estimated_vector")):
        for n, row in results[key].items():
            lines.append(
                f"| {label} | {n} | {row['native_env_steps_per_s']:,.0f} "
                f"| {row['sync_env_steps_per_s']:,.0f} | {row['native_vs_sync']:.1f}× "
                f"| {row['idle_cores_native_env_steps_per_s']:,.0f} "
                f"| {row['idle_cores_native_vs_sync']:.1f}× |"
            )
    lines += [
        "",
        "The last two columns divide by the CPU time the process used (all threads) instead of the "
        "wall time: the rate on cores nobody else uses (×2 from 64 arms on, where the kernel runs on "
        "both cores; SyncVectorEnv runs on one).",
    ]
    o = results["observer"]
    lines += [
        "",
        f"Observer step alone: scalar `EKFUI.advance` {o['scalar_ekf_ui_us_per_step']:.1f} µs "
        f"({o['scalar_ekf_ui_steps_per_s']:,.0f}/s); batched kernel, {o['batched_filters']} filters: "
        f"{o['batched_filter_steps_per_s']:,.0f} filter-steps/s.",
    ]
    if "fresh_process" in results:
        lines += [
            "",
            "| fresh process (warm numba cache) | `import sma_gym` (s) | import → first step (s) |",
            "|---|---:|---:|",
        ]
        for name, row in results["fresh_process"].items():
            if isinstance(row, dict):
                lines.append(f"| {name} | {row['import_s']:.3f} | {row['first_step_s']:.3f} |")
    if "memory" in results:
        lines += [
            "",
            "| peak memory, fresh process | baseline (MB) | increase (MB) | per arm (kB) |",
            "|---|---:|---:|---:|",
        ]
        for name, row in results["memory"].items():
            lines.append(
                f"| {name} | {row['baseline_mb']:.0f} | {row['increase_mb']:.1f} | {row['per_arm_kb']:.1f} |"
            )
    if "ppo" in results:
        p = results["ppo"]
        c = p["config"]
        lines += [
            "",
            f"SB3 PPO (MlpPolicy, {c['n_envs']} envs, n_steps={c['n_steps']}, batch {c['batch_size']}, "
            f"{c['n_epochs']} epochs, {c['timesteps']} timesteps, torch 1 thread): native vector env "
            f"{p['steps_per_s']['native']:,.0f} steps/s, "
            f"DummyVecEnv {p['steps_per_s']['dummy_vec_env']:,.0f} steps/s ({p['native_vs_dummy']:.2f}×).",
        ]
    lines += ["", "| target | met |", "|---|---|"]
    lines += [f"| {name} | {'yes' if ok else '**no**'} |" for name, ok in results["checks"].items()]
    return "\n".join(lines) + "\n"


MARKERS = ("<!-- bench_speed results -->\n", "<!-- /bench_speed results -->")


def update_doc(path: Path, table: str) -> None:
    """Replace the text between the ``MARKERS`` of ``path`` by ``table`` (atomically)."""
    text = path.read_text()
    start, end = text.find(MARKERS[0]), text.find(MARKERS[1])
    if start < 0 or end < start:
        raise ValueError(f"{path} has no {MARKERS[0].strip()} ... {MARKERS[1]} block to update")
    write_text(path, text[: start + len(MARKERS[0])] + table + text[end:])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scalar-steps", type=int, default=20_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--budget", type=int, default=400_000, help="native env-steps per repeat")
    parser.add_argument("--sync-budget", type=int, default=20_000, help="SyncVectorEnv env-steps per repeat")
    parser.add_argument("--ppo-timesteps", type=int, default=8192)
    parser.add_argument("--skip-ppo", action="store_true")
    parser.add_argument("--skip-fresh", action="store_true")
    parser.add_argument("--quick", action="store_true", help="a small run (tests): few steps, N = 1, 64")
    parser.add_argument("--out", type=Path, default=ROOT / "speed" / "results")
    parser.add_argument(
        "--update-doc",
        type=Path,
        action="append",
        default=[],
        help="a Markdown file whose text between the bench_speed marker comments becomes the new table",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats, args.scalar_steps, args.sizes = 2, 500, [1, 64]
        args.budget, args.sync_budget, args.ppo_timesteps = 2_000, 500, 0
    if args.repeats < 1 or args.scalar_steps < 1 or min(args.sizes) < 1:
        raise ValueError(f"--repeats, --scalar-steps and --sizes must be >= 1, got {args}")

    results: dict = {
        "command": "python speed/bench_speed.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        "repeats": args.repeats,
        "load_start": round(os.getloadavg()[0], 2),
        "targets": TARGETS,
    }
    results["scalar"] = bench_scalar(args.scalar_steps, args.repeats)
    results["vector"] = bench_vector(ARM, args.sizes, args.repeats, args.budget, args.sync_budget)
    results["estimated_vector"] = bench_vector(
        ESTIMATED, args.sizes, args.repeats, args.budget // 4, args.sync_budget // 2
    )
    results["observer"] = bench_observer(args.repeats, max(1000, args.scalar_steps), max(args.sizes))
    if not args.skip_fresh:
        results["fresh_process"] = bench_fresh(max(1, min(args.repeats, 3)))
        results["memory"] = bench_memory()
    if not args.skip_ppo and args.ppo_timesteps > 0:
        results["ppo"] = bench_ppo(16, args.ppo_timesteps, max(1, min(args.repeats, 2)))
    results["load_end"] = round(os.getloadavg()[0], 2)
    results["checks"] = checks(results)
    text = markdown(results)
    write_text(args.out.with_suffix(".json"), json.dumps(results, indent=2) + "\n")
    write_text(args.out.with_suffix(".md"), text)
    for doc in args.update_doc:
        update_doc(doc, text)
    print(text, end="")
    return results


if __name__ == "__main__":
    main()
