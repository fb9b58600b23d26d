"""Grid search of the observers' tuning on the study of ``sma-gym reproduce`` (dt = 0.01 s).

Usage: ``PYTHONPATH=. python scripts/tune_observer.py [--observer ekf_ui|ekf|aekf] [--top N]
[--seeds 0 1 2]``. Every combination of the grid below runs on the nominal plant (noise 1e-3 rad,
one trajectory per seed) and on the ±20 % h0/k_s/m_load plants; it prints the best ``--top``
combinations by their margins to the accuracy targets (θ 0.05°, T 1 °C, σ 2 MPa, d̂–ξ̇
correlation 0.8; see :func:`score`). The shipped Q, ρ and ε in ``observers/estimators.py`` are
the winners of this script; ``observers.EKFUI_CLOSED_LOOP`` is the winner with ``--transformation``
(see ``docs/observers.md``). P0 is not searched: every run starts with the study's own
``observers.study.STUDY_P0`` (P0_T = 1 °C², as the study starts T̂ 3 °C off), not the package
default (P0_T = 1e-4 °C², for a start at the known cold equilibrium).
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from observers.study import (
    TRANSFORMATION,
    StudyConfig,
    estimation_metrics,
    mismatch_params,
    run_estimator,
    simulate_plant,
)

GRIDS = {
    "ekf_ui": {
        "rho": [1.5, 2.0, 3.0],
        "epsilon": [0.03, 0.04, 0.05, 0.06, 0.08],
        "Q_omega": [1e-4, 1e-3],
        "Q_sigma": [1e9, 1e10, 3e10, 1e11, 3e11],
    },
    "ekf": {"Q_omega": [1e-5, 1e-4, 1e-3], "Q_sigma": [1e10, 1e11, 1e12, 1e13]},
    "aekf": {
        "Q_omega": [1e-5, 1e-4, 1e-3],
        "Q_sigma": [1e6, 1e8, 1e10],
        "Q_d": [1e-4, 3e-4, 1e-3, 3e-3, 1e-2],
    },
}
LIMITS = {"theta_deg": 0.05, "T": 1.0, "sigma_MPa": 2.0}


def tuning_of(observer: str, combo: dict[str, float]) -> dict[str, object]:
    """Estimator keywords of one grid point (Q_θ and Q_T stay at 1e-10: trust the thermal model)."""
    q = [1e-10, combo["Q_omega"], 1e-10, combo["Q_sigma"]]
    if observer == "aekf":
        q.append(combo["Q_d"])
    kw: dict[str, object] = {"Q": tuple(q)}
    if observer == "ekf_ui":
        kw["rho"], kw["epsilon"] = combo["rho"], combo["epsilon"]
    return kw


def score(nominal: list[dict], mismatch: list[dict], observer: str, transformation: dict | None) -> float:
    """Margins to the accuracy targets on the nominal runs (mean over seeds): the ratios θ/0.05°,
    T/1 °C, σ/2 MPa and, with an unknown-input estimate, (1 − corr)/(1 − 0.8); the score is their
    largest plus their mean (the worst margin, and all of them), plus 0.1 × the mismatch runs'
    worst θ/0.05° (their T and σ errors are model bias that tuning cannot remove), plus 100 for
    a run that diverged, gated or re-initialised. Lower is better. With ``transformation`` (the
    sustained-transformation run's metrics) its largest |T̂ − T| / 1 °C joins the ratios."""
    ratios = [float(np.mean([m[key] for m in nominal])) / limit for key, limit in LIMITS.items()]
    if observer != "ekf":
        ratios.append((1.0 - float(np.mean([m["d_corr"] for m in nominal]))) / 0.2)
    if transformation is not None:
        ratios.append(transformation["T_max"] / LIMITS["T"])
    mismatch_theta = max(m["theta_deg"] for m in mismatch) / LIMITS["theta_deg"]
    s = max(ratios) + float(np.mean(ratios)) + 0.1 * mismatch_theta
    if any(not m["finite"] or m["events"] for m in nominal + mismatch):
        s += 100.0
    return s if math.isfinite(s) else math.inf


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--observer", choices=sorted(GRIDS), default="ekf_ui")
    parser.add_argument("--top", type=int, default=8)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument(
        "--transformation",
        action="store_true",
        help="also score the worst T error of the sustained-transformation run (closed-loop-like use)",
    )
    args = parser.parse_args(argv)

    configs = [StudyConfig(seed=s) for s in args.seeds]
    nominal_runs = [simulate_plant(None, c) for c in configs]
    mismatch_runs = [simulate_plant(mismatch_params(f), configs[0]) for f in (0.8, 1.2)]
    nominal_params = nominal_runs[0].params
    transformation_run = simulate_plant(None, TRANSFORMATION)
    start = np.asarray(TRANSFORMATION.offset)
    grid = GRIDS[args.observer]
    rows = []
    for values in itertools.product(*grid.values()):
        combo = dict(zip(grid, values, strict=True))
        kw = tuning_of(args.observer, combo)
        nom = [
            estimation_metrics(run_estimator(args.observer, tr, **kw), tr, c)
            for tr, c in zip(nominal_runs, configs, strict=True)
        ]
        mis = [
            estimation_metrics(run_estimator(args.observer, tr, nominal_params, **kw), tr, configs[0])
            for tr in mismatch_runs
        ]
        tra = estimation_metrics(
            run_estimator(args.observer, transformation_run, offset=start, **kw),
            transformation_run,
            TRANSFORMATION,
        )
        s = score(nom, mis, args.observer, tra if args.transformation else None)
        rows.append((s, combo, nom, mis, tra))
    rows.sort(key=lambda r: r[0])
    print(f"{args.observer}: {len(rows)} combinations, seeds {args.seeds}; best {args.top}:")
    head = "score  " + " ".join(f"{k:>9}" for k in grid)
    print(head + "   θ°      T °C   σ MPa   corr | mismatch θ°  T °C   σ MPa | transf. max T err °C")
    for s, combo, nom, mis, tra in rows[: args.top]:
        n = {k: np.mean([m[k] for m in nom]) for k in ("theta_deg", "T", "sigma_MPa", "d_corr")}
        mm = {k: max(m[k] for m in mis) for k in ("theta_deg", "T", "sigma_MPa")}
        cells = " ".join(f"{v:>9.3g}" for v in combo.values())
        print(
            f"{s:5.2f}  {cells}  {n['theta_deg']:.4f}  {n['T']:.3f}  {n['sigma_MPa']:.3f}  "
            f"{n['d_corr']:.3f} | {mm['theta_deg']:.4f}  {mm['T']:.2f}  {mm['sigma_MPa']:.2f} | "
            f"{tra['T_max']:.2f}"
        )


if __name__ == "__main__":
    main()
