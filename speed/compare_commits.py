"""Speed of two or more checkouts side by side, in one run: the rows of ``bench_speed.py``.

Usage: ``python speed/compare_commits.py [--base eca3aa2] [--refs HEAD] [--rounds 5]``.
Each ``--base`` / ``--refs`` git ref gets a read-only worktree under ``--worktrees`` (made
once with ``git worktree add --detach``, reused after), and the working tree itself is the
last column ("working tree"). Every round runs one worker process per checkout, one after the
other, each timing every row ``--repeats`` times with that checkout's ``sma_gym`` (the timing
code of ``speed/timing.py`` is the same for all; the scalar envs' repeats interleaved); a
row's figure is its best over repeats and rounds, so that a machine that other jobs slow down
at times slows each checkout alike. A first round per
checkout, not counted, fills its numba cache.

Rows: the scalar envs through ``gym.make`` (steps per wall second and per CPU second of the
process, and their ratios to Pendulum-v1 in the same process: the ratio per CPU second is the
figure that moves least with the load) and the native vector envs at each
``--sizes`` N (env-steps per wall second and per CPU second × the cores the kernel uses); with
``--sync``, also a ``SyncVectorEnv`` of the scalar env. The table gives each checkout's figure
and its ratio to the base; rows more than ``--tolerance`` slower than the base are marked.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent
PARALLEL_MIN_ENVS = 64  # the vector envs' kernels use both cores from this many arms on
WORKING_TREE = "working tree"


# Worker: one round of every row for the sma_gym of one checkout ------------------------------
def worker(tree: Path, spec: dict) -> dict:
    """Time every row once with ``tree``'s ``sma_gym`` (put first on ``sys.path``)."""
    sys.path.insert(0, str(tree))
    sys.path.insert(1, str(HERE))
    import sma_gym

    if Path(sma_gym.__file__).resolve().parents[1] != tree.resolve():
        raise RuntimeError(f"imported {sma_gym.__file__}, not the sma_gym of {tree}")
    from timing import ARM, ESTIMATED, PENDULUM, ScalarRun, VectorRun, vector_steps

    rows: dict[str, float] = {}
    repeats = spec["repeats"]
    scalar = {env_id: ScalarRun(env_id) for env_id in (PENDULUM, ARM, ESTIMATED)}
    steps = spec["scalar_steps"] // repeats
    for _ in range(repeats):  # interleaved, so that a load peak slows the three alike
        for env_id, run in scalar.items():
            name = env_id.split(":")[-1]
            c0 = time.process_time()
            wall = run(steps)
            cpu = steps / max(time.process_time() - c0, 1e-9)
            for row, value in ((f"scalar {name} steps/s", wall), (f"scalar {name} steps per CPU-s", cpu)):
                rows[row] = max(rows.get(row, 0.0), value)
    for env_id in (ARM, ESTIMATED):
        name = env_id.split(":")[-1]
        for unit in ("steps/s", "steps per CPU-s"):
            ratio = rows[f"scalar {name} {unit}"] / rows[f"scalar Pendulum-v1 {unit}"]
            rows[f"scalar {name} vs Pendulum-v1 ({unit})"] = ratio
    for env_id in (ARM, ESTIMATED):
        name = env_id.split(":")[-1]
        for n in spec["sizes"]:
            run = VectorRun(env_id, n, "vector_entry_point")
            rates = [run(vector_steps(n, spec["budget"] // repeats, 5, 5000)) for _ in range(repeats)]
            cores = min(2, os.cpu_count() or 1) if n >= PARALLEL_MIN_ENVS else 1
            rows[f"vector {name} N={n} env-steps/s"] = max(wall for wall, _ in rates)
            rows[f"vector {name} N={n} env-steps per CPU-s × cores"] = cores * max(cpu for _, cpu in rates)
            run.env.close()
            if spec["sync"]:
                run = VectorRun(env_id, n, "sync")
                steps = vector_steps(n, spec["sync_budget"] // repeats, 3, 2000)
                rates = [run(steps) for _ in range(repeats)]
                rows[f"sync {name} N={n} env-steps/s"] = max(wall for wall, _ in rates)
                rows[f"sync {name} N={n} env-steps per CPU-s"] = max(cpu for _, cpu in rates)  # one core
                run.env.close()
    return rows


# Parent: worktrees, alternating rounds, the table ---------------------------------------------
def worktree(ref: str, parent: Path) -> Path:
    """A read-only checkout of ``ref`` under ``parent`` (made once, by ``git worktree add``)."""
    commit = subprocess.run(
        ["git", "rev-parse", "--short", ref], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    path = parent / f"sma-gym-{commit}"
    if not path.exists():
        parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["git", "worktree", "add", "--detach", str(path), commit], cwd=ROOT, check=True)
    return path


def run_worker(tree: Path, spec: dict) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(tree), json.dumps(spec)]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    if done.returncode:
        raise RuntimeError(f"worker for {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(trees: dict[str, Path], spec: dict, rounds: int) -> dict[str, dict[str, float]]:
    """{checkout label: {row: best over ``rounds``}}, the checkouts run in turn in each round."""
    for tree in trees.values():
        warm_up = {**spec, "scalar_steps": 1000, "budget": 5000, "sync_budget": 1000, "repeats": 1}
        run_worker(tree, warm_up)  # fills the numba cache, not counted
    best: dict[str, dict[str, float]] = {label: {} for label in trees}
    for _ in range(rounds):
        for label, tree in trees.items():
            for row, value in run_worker(tree, spec).items():
                best[label][row] = max(best[label].get(row, 0.0), value)
    return best


def markdown(best: dict[str, dict[str, float]], tolerance: float, command: str) -> str:
    labels = list(best)
    base = labels[0]
    ratio_heads = " | ".join(f"{lab} / base" for lab in labels[1:])
    head = "| row | " + " | ".join(labels) + " | " + ratio_heads + " |"
    lines = [f"Command: `{command}`; best of each round's figure.", "", head]
    lines.append("|---|" + "---:|" * (2 * len(labels) - 1))
    slower = []
    for row in best[base]:
        values = [best[lab].get(row, float("nan")) for lab in labels]
        ratios = [v / values[0] for v in values[1:]]
        fmt = "{:.3f}×" if "vs Pendulum" in row else "{:,.0f}"
        cells = [fmt.format(v) for v in values]
        marks = []
        for lab, r in zip(labels[1:], ratios, strict=True):
            marks.append(f"{r:.3f}" + (" **slower**" if r < 1.0 - tolerance else ""))
            if r < 1.0 - tolerance:
                slower.append(f"{row} ({lab})")
        lines.append(f"| {row} | " + " | ".join(cells) + " | " + " | ".join(marks) + " |")
    verdict = ", ".join(slower) or "none"
    lines += ["", f"Base: {base}. Rows more than {tolerance:.0%} slower than it: {verdict}."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(worker(Path(argv[1]), json.loads(argv[2]))))
        return {}
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="eca3aa2", help="the git ref the others are compared with")
    parser.add_argument("--refs", nargs="*", default=[], help="more git refs, columns after the base")
    parser.add_argument("--no-working-tree", action="store_true", help="leave out the working tree column")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=4, help="timed repeats of a row per round (best kept)")
    parser.add_argument("--scalar-steps", type=int, default=20_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--budget", type=int, default=400_000, help="native env-steps per row and round")
    parser.add_argument("--sync", action="store_true", help="also time SyncVectorEnv rows")
    parser.add_argument("--sync-budget", type=int, default=20_000)
    parser.add_argument("--tolerance", type=float, default=0.05)
    parser.add_argument("--worktrees", type=Path, default=Path("/tmp/sma-gym-compare"))
    parser.add_argument("--out", type=Path, help="also write the table (OUT.md) and figures (OUT.json)")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.repeats < 1:
        raise SystemExit(f"--rounds and --repeats must be >= 1, got {args.rounds}, {args.repeats}")
    trees = {}
    for ref in (args.base, *args.refs):
        path = worktree(ref, args.worktrees)
        commit = path.name.removeprefix("sma-gym-")
        trees[ref if ref == commit else f"{ref} ({commit})"] = path
    if not args.no_working_tree:
        trees[WORKING_TREE] = ROOT
    spec = {"scalar_steps": args.scalar_steps, "sizes": args.sizes, "budget": args.budget,
            "sync": args.sync, "sync_budget": args.sync_budget, "repeats": args.repeats}  # fmt: skip
    best = compare(trees, spec, args.rounds)
    command = "python speed/compare_commits.py " + " ".join(argv)
    table = markdown(best, args.tolerance, command.strip())
    print(table)
    if args.out is not None:
        from sma_gym._io import write_text

        write_text(args.out.with_suffix(".md"), table + "\n")
        write_text(args.out.with_suffix(".json"), json.dumps(best, indent=2) + "\n")
    return best


if __name__ == "__main__":
    main()
