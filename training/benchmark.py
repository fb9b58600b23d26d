"""``sma-gym benchmark``: every controller on the standard seeded scenarios.

`run_scenario` drives one controller through one `Scenario` (with `training.runner.run_episode`)
and returns its metrics (`training.metrics`) and trajectory; `run_benchmark` runs the
(controller × scenario) grid on a process pool (each job builds its own env and controller, so
the results equal a serial run bit for bit) and
`write_outputs` writes the Markdown and CSV tables, a JSON of every metric and, per scenario, a
plot of the controllers' angles, voltages and temperatures, each file atomically.

The classic controllers run on ``SMAArmEstimated-v0`` (EKF-UI with its default tuning, on the
nominal model, the plant possibly off it); saved RL policies under ``training/policies/<name>/``
run on the env and observer tuning their ``policy.json`` records, with the scenario's reference,
plant and noise.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import io
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from sma_gym._io import write_text
from sma_gym.plotting import save_figure
from training.cli import UsageError, add_out_argument, fraction, names, nonnegative_int, positive_int

HELP = "run every controller (and saved RL policy) on the standard scenarios; write tables and plots"

CLASSIC = ("lqr", "pole-placement", "sliding-mode", "pid", "adaptive-sliding", "mpc")
POLICY_DIR = Path(__file__).resolve().parent / "policies"
RL_PREFIX = "rl-"
WORST_BOUNDED_DEG = 45.0  # |θ − θ_ref| beyond this counts as "unbounded" (the stroke is ≈ 42°)


@dataclass(frozen=True)
class Job:
    """One benchmark run: controller name, scenario name, seed, time scale of the scenario,
    ``plant``: (field, value) overrides of the scenario's plant (the robustness study's draws),
    ``policies``: the folder whose saved policies the ``rl-<name>`` controllers name (None:
    ``POLICY_DIR``), and ``guard``: the controller under its `controllers.guard.ThermalGuard`
    (False: bare, ``--no-guard``)."""

    controller: str
    scenario: str
    seed: int = 0
    scale: float = 1.0
    plant: tuple[tuple[str, float], ...] = ()
    policies: str | None = None
    guard: bool = True


def nominal_params():
    from sma_gym.params import SMAArmParams

    return SMAArmParams()


def scenario_env_kwargs(scenario) -> dict:
    """The env keywords that a scenario sets: its plant, noise and length, no T_max termination
    (the benchmark measures the time above T_max instead), the reference given at reset."""
    kwargs = {
        "task": "hold",
        "episode_seconds": scenario.seconds,
        "params": nominal_params().replace(**scenario.plant),
        "measurement_noise_std": scenario.noise_std,
        "terminate_on_over_temperature": False,
    }
    if scenario.disturbances:
        kwargs["disturbances"] = list(scenario.disturbances)
    return kwargs


def make_env(scenario, env_id: str = "sma_gym:SMAArmEstimated-v0", **kwargs):
    """The env of a scenario: its plant, noise and length (as gym.make's time limit), the observer
    on the nominal model (with ``kwargs``' tuning, default the package's)."""
    from controllers.policy import make_env as gym_make

    kw = scenario_env_kwargs(scenario)
    if "Estimated" in env_id:
        kw["observer_params"] = nominal_params()
    kw.update(kwargs)
    return gym_make(env_id, **kw)


def policy_env_keywords(policy, overridden) -> tuple[str, dict]:
    """(env id, keywords) of a saved policy's own env: its id and keywords (its observer tuning
    among them) less those in ``overridden`` (and its length where ``overridden`` sets one)."""
    skip = set(overridden)
    if skip & {"episode_seconds", "max_episode_steps"}:
        skip |= {"episode_seconds", "max_episode_steps"}
    own = {k: v for k, v in policy.spec.env_kwargs.items() if k not in skip}
    return (policy.env_id if ":" in policy.env_id else "sma_gym:" + policy.env_id), own


def policy_env(policy, scenario):
    """The scenario's env for a saved policy: its own env and keywords, except those the scenario sets."""
    env_id, own = policy_env_keywords(policy, scenario_env_kwargs(scenario))
    return make_env(scenario, env_id=env_id, **own)


def policy_folders(root: Path | None = None) -> dict[str, Path]:
    """``{"rl-<name>": folder}`` of every saved policy (a folder with policy.json) under ``root``
    (default ``POLICY_DIR``)."""
    root = POLICY_DIR if root is None else root
    if not root.is_dir():
        return {}
    return {RL_PREFIX + p.parent.name: p.parent for p in sorted(root.glob("*/policy.json"))}


def rl_available() -> str | None:
    """None when SB3 and torch import, else the reason why not."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as exc:
        return f"stable-baselines3/torch not importable ({exc})"
    return None


def build_controller(name: str, scenario, policies: str | Path | None = None, guard: bool = True):
    """(controller, env) for a job: the controller designed on the nominal model, or the saved
    policy ``rl-<name>`` of the folder ``policies`` (None: ``POLICY_DIR``); under its thermal
    guard unless ``guard`` is False."""
    if name.startswith(RL_PREFIX):
        policy = load_policy(name, policies, guard)
        return policy, policy_env(policy, scenario)
    if name not in CLASSIC:
        raise ValueError(f"unknown controller {name!r}; expected one of {CLASSIC} or {RL_PREFIX}<policy>")
    return designed_controller(name, guard), make_env(scenario)


def load_policy(name: str, policies: str | Path | None = None, guard: bool = True):
    """The saved policy ``rl-<name>`` of the folder ``policies`` (None: ``POLICY_DIR``), torch on
    one thread, under its thermal guard unless ``guard`` is False."""
    import controllers
    from controllers.guard import DEFAULT_GUARD

    root = POLICY_DIR if policies is None else Path(policies)
    folder = policy_folders(root).get(name)
    if folder is None:
        raise ValueError(f"no saved policy {name!r} under {root}")
    import torch

    torch.set_num_threads(1)
    return controllers.PolicyController.load(folder, guard=DEFAULT_GUARD if guard else None)


@functools.cache
def designed_controller(name: str, guard: bool = True):
    """The classic controller ``name`` designed on the nominal model (under its thermal guard
    unless ``guard`` is False), once per process: every episode starts with its ``reset``, which
    clears all it learnt (a reused controller acts as a new one, bit for bit)."""
    from controllers.guard import DEFAULT_GUARD
    from sma_gym.env import SMAArmEnv

    nominal = SMAArmEnv(params=nominal_params())
    return classic_builders()[name](nominal, guard=DEFAULT_GUARD if guard else None)


def classic_builders() -> dict:
    """{benchmark name: ``from_env`` builder} of the classic controllers, in ``CLASSIC``'s order."""
    import controllers

    return {
        "lqr": controllers.LQR.from_env,
        "pole-placement": controllers.PolePlacement.from_env,
        "sliding-mode": controllers.SlidingMode.from_env,
        "pid": controllers.PID.from_env,
        "adaptive-sliding": controllers.AdaptiveSlidingMode.from_env,
        "mpc": controllers.MPC.from_env,
    }


def run_scenario(controller, scenario, env, seed: int = 0):
    """``controller`` through ``scenario`` on ``env`` (see `make_env`) once, the reference given
    at reset; returns (metrics dict with its ``"status"``, `Trajectory`)."""
    from sma_gym.reach import steady_range
    from training.metrics import episode_metrics
    from training.runner import run_episode

    traj = run_episode(env, controller, seed, {"reference": scenario.reference})
    p = env.unwrapped.episode_params
    dt = env.unwrapped.dt
    metrics = episode_metrics(traj, scenario.steps, p.resistance, p.T_max, p.sigma_max, dt, steady_range(p))
    if scenario.events:
        from training.scenarios import recovery

        metrics["recovery"] = recovery(scenario, metrics, traj, nominal_params())
    metrics["status"] = status(metrics)
    return metrics, traj


def job_scenario(job: Job):
    """The `Scenario` of ``job``: its name, seed and time scale, on the nominal model."""
    from training.scenarios import make_scenario

    scenario = make_scenario(job.scenario, seed=job.seed, params=nominal_params(), scale=job.scale)
    if not job.plant:
        return scenario
    return dataclasses.replace(scenario, plant={**scenario.plant, **dict(job.plant)})


def timed_run(job: Job, scenario, controller, env):
    """`run_scenario` of ``job`` on ``env``, which it then closes; returns (job, metrics with its
    ``"wall_s"``, trajectory dict): one row of the results."""
    t0 = time.perf_counter()
    metrics, traj = run_scenario(controller, scenario, env, seed=job.seed)
    metrics["wall_s"] = time.perf_counter() - t0
    env.close()
    return job, metrics, traj.as_dict()


def status(m: dict) -> str:
    """ "ok" or what went wrong: over T_max, unbounded, a step that never settled to 0.5°; with
    disturbance events (``m["recovery"]``), the first step only, then how each event recovered."""
    from training.scenarios import recovery_notes

    problems = []
    if m["time_over_T_max_s"] > 0:
        problems.append("over T_max")
    if m["max_abs_error_deg"] > WORST_BOUNDED_DEG:
        problems.append("unbounded")
    events = m.get("recovery")
    if math.isinf(m["per_step"][0]["settle_05_s"] if events else m.get("settle_05_s", 0.0)):
        problems.append("not settled")
    text = ", ".join(problems) or "ok"
    return "; ".join([text, *recovery_notes(events)]) if events else text


def _run_job(job: Job):
    scenario = job_scenario(job)
    return timed_run(job, scenario, *build_controller(job.controller, scenario, job.policies, job.guard))


def run_benchmark(jobs, workers: int = 2, progress=print, run_job=_run_job):
    """Run ``jobs`` (a list of `Job`) on ``workers`` processes (1: in this process).

    Returns ``[(job, metrics, trajectory dict)]`` in the order of ``jobs``; ``progress`` gets one
    line per finished job; ``run_job`` (a module-level function, for the pool) runs one job.
    """
    from training.metrics import progress_line

    jobs = list(jobs)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results = [None] * len(jobs)
    done = 0

    def report(i, res):
        nonlocal done
        done += 1
        results[i] = res
        progress(progress_line(done, len(jobs), res[0].controller, res[0].scenario, res[1]))

    if workers == 1:
        for i, job in enumerate(jobs):
            report(i, run_job(job))
    else:
        import multiprocessing

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                report(futures[fut], fut.result())
    return results


# ---------------------------------------------------------------------------------------------
def _fmt(value, fmt: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and math.isinf(value):
        return "never"
    return fmt.format(value)


def results_table(results) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the results table, one row per (scenario, controller)."""
    from training.metrics import METRIC_COLUMNS

    header = ["scenario", "controller", *(title for _, title, _ in METRIC_COLUMNS), "status"]
    rows = []
    for job, m, _ in sorted(results, key=lambda r: (_order(r[0].scenario), r[0].controller)):
        rows.append(
            [job.scenario, job.controller, *(_fmt(m.get(k), f) for k, _, f in METRIC_COLUMNS), m["status"]]
        )
    return header, rows


def _order(scenario: str) -> int:
    from training.scenarios import scenario_names

    names = scenario_names()
    return names.index(scenario) if scenario in names else len(names)


def markdown(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def plot_scenario(scenario_name: str, entries, path: Path) -> None:
    """Overlay the controllers' θ (with θ_ref), V and T on one scenario; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for i, (name, traj) in enumerate(entries):
        t = traj["time"]
        if i == 0:
            axes[0].plot(t, np.degrees(traj["reference"]), "k--", lw=1.2, label="θ_ref")
        axes[0].plot(t, np.degrees(traj["theta"]), lw=1.0, label=name)
        axes[1].plot(t, traj["voltage"], lw=0.8, label=name)
        axes[2].plot(t, traj["T"], lw=1.0, label=name)
    axes[0].set_ylabel("θ (°)")
    axes[1].set_ylabel("V (V)")
    axes[2].set_ylabel("T (°C)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title(f"sma-gym benchmark: {scenario_name}")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def write_outputs(results, out: Path, plots: bool = True, machine: str = "", command: str = "") -> str:
    """Write results.md, results.csv, results.json and <scenario>.png to ``out``; returns the Markdown."""
    header, rows = results_table(results)
    md = markdown(header, rows)
    note = f"Command: `{command}`  \nMachine: {machine}\n\n" if command or machine else ""
    write_text(out / "results.md", note + md)
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(header)
    writer.writerows(rows)
    write_text(out / "results.csv", buf.getvalue())
    payload = [
        {"controller": j.controller, "scenario": j.scenario, "seed": j.seed, "scale": j.scale, "metrics": m}
        for j, m, _ in results
    ]
    write_text(out / "results.json", json.dumps(_jsonable(payload), indent=1, allow_nan=False))
    if plots:
        by_scenario: dict[str, list] = {}
        for j, _, traj in results:
            by_scenario.setdefault(j.scenario, []).append((j.controller, traj))
        for name, entries in by_scenario.items():
            plot_scenario(name, entries, out / f"{name}.png")
    return md


def _jsonable(x):
    """``x`` with numpy numbers as floats and ±inf (a step that never settled) as "inf"/"-inf"."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, bool, int)) or x is None:
        return x
    x = float(x)
    return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")


def machine_description() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


# ---------------------------------------------------------------------------------------------
def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """--scenario, --seed, --scale and --no-guard: which scenarios, with which seed, how
    shortened, and whether the controllers run bare (benchmark and evaluate)."""
    parser.add_argument("--scenario", help="comma-separated benchmark scenarios (default: the whole suite)")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="scenario and noise seed (default 0)")
    parser.add_argument(
        "--scale", type=fraction, default=1.0, help="shorten every scenario by this factor in (0, 1]"
    )
    parser.add_argument(
        "--no-guard", action="store_true",
        help="run every controller and policy bare, without the thermal guard that keeps the wire under "
        "T_max (on by default): what the law alone does",
    )  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument(
        "--controller", "--controllers", dest="controller",
        help="comma-separated controllers (default: all, RL policies too; --robustness: the classic "
        "ones and those of --policies)",
    )  # fmt: skip
    parser.add_argument(
        "--robustness", type=positive_int, metavar="N",
        help="Monte Carlo instead: every controller on N plants drawn ±20 %% around the nominal one, on one "
        "scenario (default staircase); writes robustness.md/.csv/.json/.png",
    )  # fmt: skip
    parser.add_argument(
        "--policies", metavar="DIR",
        help="folder of saved policies (DIR/<name>/policy.json, benchmarked as rl-<name>; default "
        "training/policies; a sma-gym train run folder gives rl-best and rl-final); with --robustness "
        "they join the default controllers",
    )  # fmt: skip
    parser.add_argument(
        "--score", action="store_true",
        help="one normalised score per difficulty level instead (0 = zero voltage, 1 = pid; the levels "
        "SMAArmEasy-v0, SMAArmMedium-v0, SMAArmHard-v0); writes score.md/.json",
    )  # fmt: skip
    parser.add_argument("--levels", help="with --score: comma-separated levels (default: easy,medium,hard)")
    parser.add_argument(
        "--episodes", type=positive_int, default=5, help="with --score: seeded episodes per level (default 5)"
    )
    add_out_argument(parser, "results/benchmark")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--no-plots", action="store_true", help="skip the per-scenario plots")
    parser.add_argument("--no-rl", action="store_true", help="skip saved RL policies")


def command_line(args: argparse.Namespace) -> str:
    """The ``sma-gym benchmark`` command that gives ``args`` (for the results' header)."""
    parts = ["sma-gym benchmark"]
    for flag, value, default in (
        ("--scenario", args.scenario, None),
        ("--controller", args.controller, None),
        ("--policies", getattr(args, "policies", None), None),
        ("--out", str(args.out), "results/benchmark"),
        ("--seed", args.seed, 0),
        ("--jobs", args.jobs, 2),
        ("--scale", args.scale, 1.0),
        ("--robustness", getattr(args, "robustness", None), None),
    ):
        if value != default:
            parts += [flag, str(value)]
    flags = (("--no-plots", args.no_plots), ("--no-rl", args.no_rl), ("--no-guard", args.no_guard))
    parts += [flag for flag, on in flags if on]
    return " ".join(parts)


def policy_root(args: argparse.Namespace) -> tuple[str | None, Path]:
    """(``--policies`` as given or None, the folder of saved policies), after the checks that the
    benchmark and its ``--robustness`` study share (``--jobs``, ``--policies``, ``--no-rl``)."""
    if args.jobs < 1:
        raise UsageError(f"--jobs must be an integer >= 1, got {args.jobs}")
    given = getattr(args, "policies", None)
    root = POLICY_DIR if given is None else Path(given)
    if given is not None and not root.is_dir():
        raise UsageError(f"--policies {given}: no such folder (expected a folder of saved policies)")
    if given is not None and args.no_rl:
        raise UsageError(f"--policies {given} names saved policies and --no-rl skips them: give one of them")
    return given, root


def run(args: argparse.Namespace) -> int:
    """The standard benchmark (``sma-gym benchmark`` without ``--robustness``)."""
    from training.scenarios import scenario_names

    given, root = policy_root(args)
    scenarios = names(args.scenario, scenario_names(), "scenario")
    known = list(CLASSIC)
    if not args.no_rl:
        policies = policy_folders(root)
        reason = rl_available() if policies else None
        if not policies:
            print(f"note: no saved RL policies under {root}; benchmarking the classic controllers")
        elif reason:
            print(f"note: skipping {len(policies)} RL policies: {reason}")
        else:
            known += list(policies)
    controllers_ = names(args.controller, known, "controller")
    jobs = [
        Job(c, s, args.seed, args.scale, policies=given, guard=not args.no_guard)
        for s in scenarios
        for c in controllers_
    ]
    print(
        f"sma-gym benchmark: {len(controllers_)} controllers × {len(scenarios)} scenarios, "
        f"{args.jobs} processes"
    )
    t0 = time.perf_counter()
    results = run_benchmark(jobs, workers=args.jobs)
    command = command_line(args)
    md = write_outputs(
        results, args.out, plots=not args.no_plots, machine=machine_description(), command=command
    )
    print()
    print(md)
    print(f"{len(jobs)} runs in {time.perf_counter() - t0:.1f} s; tables and plots in {args.out}/")
    return 0
