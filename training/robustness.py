"""``sma-gym benchmark --robustness N``: a Monte Carlo of the controllers over N perturbed plants.

Plant i (i = 0 … N − 1) is drawn from its own generator ``default_rng([seed, i])`` by
`sma_gym.randomization.draw_params` (uniform in the box, rejection of invalid plants), so the
first plants of a larger study are those of a smaller one. The box is ±``SPREAD`` around the
nominal value of each of ``FIELDS``, the scenarios' `MISMATCH_FIELDS` (heat loss, resistance,
heat capacity, inertia, damping, load, spring; the transformation temperatures stay, as in the
`mismatch` scenario). Every controller runs the scenario (default ``staircase``) on every plant
with the benchmark's env (`training.benchmark`: EKF-UI and controller on the nominal model), on
the benchmark's process pool; its figures come from `training.metrics` through
`training.benchmark.run_scenario`. `summarise` reduces them per controller, `write_outputs`
writes robustness.md / .csv / .json and a box plot of the RMSE, each atomically.
"""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

import numpy as np

from sma_gym._io import write_text
from training import benchmark
from training.scenarios import MISMATCH_FIELDS

__all__ = ["FIELDS", "SPREAD", "SUMMARY_COLUMNS", "draw_plants", "plant_box", "run_study", "summarise"]

SPREAD = 0.2
FIELDS = MISMATCH_FIELDS
DEFAULT_SCENARIO = "staircase"
SIM_DT = 1e-3  # s, the env's default RK4 step: each draw must be integrable at it

# (key, column title, format) of the summary table, one row per controller
SUMMARY_COLUMNS = (
    ("rmse_median_deg", "RMSE median °", "{:.2f}"),
    ("rmse_p10_deg", "RMSE 10 % °", "{:.2f}"),
    ("rmse_p90_deg", "RMSE 90 % °", "{:.2f}"),
    ("worst_steady_error_deg", "worst ss error °", "{:.2f}"),
    ("steps_settled", "steps settled", "{:.1%}"),
    ("plants_all_settled", "plants all settled", "{:.1%}"),
    ("plants_over_T_max", "plants over T_max", "{:.1%}"),
    ("worst_time_over_T_max_s", "worst t>T_max s", "{:.2f}"),
)


def plant_box(params=None, fields=FIELDS, spread: float = SPREAD) -> dict[str, tuple[float, float]]:
    """{field: ((1 − spread) v, (1 + spread) v)} around the nominal values v of ``params``."""
    from sma_gym.levels import spread_box

    return spread_box(benchmark.nominal_params() if params is None else params, fields, spread)


def draw_plants(n: int, seed: int = 0, params=None, fields=FIELDS, spread: float = SPREAD) -> list[dict]:
    """N valid plants as {field: value} overrides of ``params`` (default nominal), plant i from
    ``default_rng([seed, i])`` (`sma_gym.randomization.draw_params`, the env's checks)."""
    from sma_gym.env import REFERENCE_MARGIN_RAD
    from sma_gym.randomization import check_randomize, draw_params

    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"the number of plants must be an integer >= 1, got {n!r}")
    params = benchmark.nominal_params() if params is None else params
    box = check_randomize(plant_box(params, fields, spread), params, SIM_DT, REFERENCE_MARGIN_RAD)
    plants = []
    for i in range(n):
        drawn, _ = draw_params(params, box, SIM_DT, REFERENCE_MARGIN_RAD, np.random.default_rng([seed, i]))
        plants.append({name: getattr(drawn, name) for name in box})
    return plants


def run_metrics_only(job):
    """`training.benchmark`'s run of ``job`` without its trajectory (what the pool sends back)."""
    job, metrics, _ = benchmark._run_job(job)
    return job, metrics, None


def run_study(controllers, plants, scenario: str = DEFAULT_SCENARIO, seed: int = 0, scale: float = 1.0,
              workers: int = 2, progress=print, policies: str | None = None, guard: bool = True):  # fmt: skip
    """Every controller on every plant of ``plants`` (overrides), on ``workers`` processes; the
    ``rl-<name>`` ones from the folder ``policies`` (None: the shipped ones); each under its
    thermal guard unless ``guard`` is False. Returns
    {controller: [metrics per plant]} in the order of ``plants``; equal to a serial run."""
    jobs = [
        benchmark.Job(c, scenario, seed, scale, tuple(sorted(plant.items())), policies, guard)
        for plant in plants
        for c in controllers
    ]
    results = benchmark.run_benchmark(jobs, workers=workers, progress=progress, run_job=run_metrics_only)
    by_controller: dict[str, list[dict]] = {c: [] for c in controllers}
    for job, metrics, _ in results:
        by_controller[job.controller].append(metrics)
    return by_controller


def _settled(metrics: dict) -> np.ndarray:
    """Per step of one run: it settled into 0.5° (a finite settling time)."""
    return np.isfinite([step["settle_05_s"] for step in metrics["per_step"]])


def summarise(runs: list[dict]) -> dict[str, float]:
    """The figures of ``SUMMARY_COLUMNS`` of one controller's runs (one metrics dict per plant)."""
    rmse = np.array([m["rmse_deg"] for m in runs])
    settled = [_settled(m) for m in runs]
    over = np.array([m["time_over_T_max_s"] for m in runs])
    return {
        "rmse_median_deg": float(np.median(rmse)),
        "rmse_p10_deg": float(np.percentile(rmse, 10)),
        "rmse_p90_deg": float(np.percentile(rmse, 90)),
        "worst_steady_error_deg": max(m["steady_error_deg"] for m in runs),
        "steps_settled": float(np.concatenate(settled).mean()),
        "plants_all_settled": float(np.mean([s.all() for s in settled])),
        "plants_over_T_max": float(np.mean(over > 0)),
        "worst_time_over_T_max_s": float(over.max()),
    }


def summary_table(by_controller: dict[str, list[dict]]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the summary, one row per controller."""
    header = ["controller", *(title for _, title, _ in SUMMARY_COLUMNS)]
    rows = []
    for name, runs in by_controller.items():
        s = summarise(runs)
        rows.append([name, *(fmt.format(s[key]) for key, _, fmt in SUMMARY_COLUMNS)])
    return header, rows


def plot_rmse(by_controller: dict[str, list[dict]], title: str, path: Path) -> None:
    """Box plot of the RMSE (°) and the worst steady error (°) per controller; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sma_gym.plotting import save_figure

    names = list(by_controller)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, key, label in (
        (axes[0], "rmse_deg", "RMSE (°)"),
        (axes[1], "steady_error_deg", "worst ss error (°)"),
    ):
        ax.boxplot([[m[key] for m in by_controller[n]] for n in names], whis=(10, 90))
        ax.set_xticks(range(1, len(names) + 1), names, rotation=20)
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[1].axhline(0.5, color="k", ls="--", lw=0.8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def write_outputs(by_controller, plants, box, out: Path, about: dict, plots: bool = True) -> str:
    """robustness.md, .csv, .json (and .png) in ``out``; returns the Markdown."""
    header, rows = summary_table(by_controller)
    note = (
        f"Command: `{about['command']}`  \nMachine: {about['machine']}\n\n"
        f"{len(plants)} plants, each field uniform in ±{about['spread']:.0%} of nominal ({', '.join(box)}); "
        f"scenario `{about['scenario']}`; observer and controllers on the nominal model.\n\n"
    )
    md = note + benchmark.markdown(header, rows)
    write_text(out / "robustness.md", md)
    buf = io.StringIO()
    csv.writer(buf).writerows([header, *rows])
    write_text(out / "robustness.csv", buf.getvalue())
    payload = {
        **about,
        "box": box,
        "plants": plants,
        "summary": {name: summarise(runs) for name, runs in by_controller.items()},
        "runs": by_controller,
    }
    write_text(out / "robustness.json", json.dumps(benchmark._jsonable(payload), indent=1, allow_nan=False))
    if plots:
        plot_rmse(
            by_controller,
            f"sma-gym robustness: {len(plants)} plants, {about['scenario']}",
            out / "robustness.png",
        )
    return md


def run(args) -> int:
    """The ``--robustness N`` branch of ``sma-gym benchmark``: the classic controllers, and the
    saved policies of ``--policies`` when it is given (the shipped ones only when named)."""
    from training.cli import UsageError, names
    from training.scenarios import scenario_names

    given, root = benchmark.policy_root(args)
    known = list(benchmark.CLASSIC) + list(benchmark.policy_folders(root))
    default = known if given is not None else list(benchmark.CLASSIC)
    controllers = default if args.controller is None else names(args.controller, known, "controller")
    scenarios = names(args.scenario or DEFAULT_SCENARIO, scenario_names(), "scenario")
    if len(scenarios) != 1:
        raise UsageError(f"--robustness runs one scenario, got {len(scenarios)}: {', '.join(scenarios)}")
    (scenario,) = scenarios
    plants = draw_plants(args.robustness, seed=args.seed)
    print(
        f"sma-gym benchmark --robustness {args.robustness}: {len(controllers)} controllers × {len(plants)} "
        f"plants on {scenario}, {args.jobs} processes"
    )
    t0 = time.perf_counter()
    by_controller = run_study(
        controllers, plants, scenario, args.seed, args.scale, args.jobs, policies=given,
        guard=not args.no_guard,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    about = {
        "command": benchmark.command_line(args),
        "machine": benchmark.machine_description(),
        "scenario": scenario,
        "seed": args.seed,
        "spread": SPREAD,
        "wall_s": wall,
    }
    md = write_outputs(by_controller, plants, plant_box(), args.out, about, plots=not args.no_plots)
    print()
    print(md)
    print(f"{len(plants) * len(controllers)} runs in {wall:.1f} s; tables and plot in {args.out}/")
    return 0
