"""``sma-gym reproduce``: the paper's simulation study (its Figs. 3–5) and the RMSE tables.

Writes to ``--out`` (default ``results/reproduce``): ``fig3_states.png`` (true vs EKF-UI
estimated θ, ω, T, σ), ``fig4_errors.png`` (estimation errors, EKF-UI and the plain EKF),
``fig5_unknown_input.png`` (ξ̇ vs d̂), ``rmse.md``/``rmse.csv`` (every estimator, nominal plant),
``mismatch.md``/``mismatch.csv`` (plant h0, k_s, m_load × 0.8 and × 1.2, observers nominal) and
``transformation.md``/``.csv`` + ``transformation_errors.png`` (a sustained transformation),
``sweep.md``/``sweep.csv`` (every estimator on the paper and PWM profiles, each of h0, r_e, c_p,
k_s, m_load alone at × 0.8 and × 1.2, and T̂ started −3, 0, +3 °C off; RMSE after 20 s, ±2σ
coverage) and ``sweep_summary.md`` (T and σ RMSE pivoted: case × estimator).
The study itself is :func:`observers.study.run_study`.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from sma_gym._io import write_text
from training.cli import add_out_argument, nonnegative_int

HELP = "run the paper's observer simulation study: Figs. 3-5 equivalents and RMSE tables"

COLUMNS = (
    ("theta_deg", "θ RMSE (deg)", ".4f"),
    ("omega", "ω RMSE (rad/s)", ".4f"),
    ("T", "T RMSE (°C)", ".3f"),
    ("sigma_MPa", "σ RMSE (MPa)", ".3f"),
    ("d_corr", "corr(d̂ 50 ms, ξ̇)", ".3f"),
    ("T_max", "max abs T err (°C)", ".2f"),
    ("sigma_MPa_max", "max abs σ err (MPa)", ".2f"),
    ("events", "gated/reset steps", "d"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_argument(parser, "results/reproduce")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="measurement-noise seed (default 0)")
    parser.add_argument("--no-mismatch", action="store_true", help="skip the ±20 %% mismatch runs")
    parser.add_argument("--no-sweep", action="store_true", help="skip the mismatch and start-offset sweep")
    parser.add_argument(
        "--no-resistance", action="store_true", help="skip what the measured resistance buys each observer"
    )
    parser.add_argument(
        "--no-calibration", action="store_true", help="skip the ±2σ coverage of T under ±30 %% mismatch"
    )


def tables(rows: list[tuple[str, dict[str, dict[str, float]]]], label: str) -> tuple[str, str]:
    """(Markdown, CSV) of ``rows`` = [(scenario, {estimator: metrics})]."""
    head = ["scenario", "estimator", *(c[1] for c in COLUMNS)]
    md = [f"| {' | '.join(head)} |", "|" + "---|" * len(head)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "estimator", *(c[0] for c in COLUMNS)])
    for scenario, metrics in rows:
        for name, m in metrics.items():
            md.append(f"| {scenario} | {name} | " + " | ".join(format(m[k], f) for k, _, f in COLUMNS) + " |")
            w.writerow([scenario, name, *(repr(m[k]) for k, _, _ in COLUMNS)])
    return f"{label}\n\n" + "\n".join(md) + "\n", buf.getvalue()


SWEEP_COLUMNS = (
    ("theta_deg", "θ RMSE (deg)", ".3f"),
    ("T", "T RMSE (°C)", ".2f"),
    ("sigma_MPa", "σ RMSE (MPa)", ".2f"),
    ("cover_theta", "θ in ±2σ", ".2f"),
    ("cover_T", "T in ±2σ", ".2f"),
    ("cover_sigma", "σ in ±2σ", ".2f"),
    ("events", "gated/reset steps", "d"),
)


def sweep_tables(records: list[dict]) -> tuple[str, str, str]:
    """(Markdown, CSV, summary Markdown) of :func:`observers.study.run_sweep`'s records."""
    head = ["profile", "case", "estimator", *(c[1] for c in SWEEP_COLUMNS)]
    md = [f"| {' | '.join(head)} |", "|" + "---|" * len(head)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["profile", "case", "estimator", *(c[0] for c in SWEEP_COLUMNS)])
    for r in records:
        cells = " | ".join(format(r[k], f) for k, _, f in SWEEP_COLUMNS)
        md.append(f"| {r['profile']} | {r['case']} | {r['estimator']} | {cells} |")
        w.writerow([r["profile"], r["case"], r["estimator"], *(repr(r[k]) for k, _, _ in SWEEP_COLUMNS)])
    summary = []
    estimators = list(dict.fromkeys(r["estimator"] for r in records))
    for profile in dict.fromkeys(r["profile"] for r in records):
        for key, what in (("T", "T RMSE (°C)"), ("sigma_MPa", "σ RMSE (MPa)")):
            summary += [f"{what} after 20 s, {profile} profile:", ""]
            summary += [f"| plant, start | {' | '.join(estimators)} |", "|" + "---|" * (len(estimators) + 1)]
            cases = dict.fromkeys(r["case"] for r in records if r["profile"] == profile)
            for case in cases:
                chosen = (r for r in records if r["profile"] == profile and r["case"] == case)
                by = {r["estimator"]: r[key] for r in chosen}
                summary.append(f"| {case} | " + " | ".join(f"{by[e]:.2f}" for e in estimators) + " |")
            summary.append("")
    return "\n".join(md) + "\n", buf.getvalue(), "\n".join(summary)


def _caption_table(caption: str, head: str, align: str, rows) -> str:
    """Markdown: ``caption``, a blank line, the header ``head`` with the alignment row ``align``,
    then ``rows`` (each a list of cells)."""
    lines = [caption, "", head, align, *("| " + " | ".join(cells) + " |" for cells in rows)]
    return "\n".join(lines) + "\n"


def resistance_table(records: list[dict]) -> str:
    """Markdown of :func:`observers.study.run_resistance_study`."""
    caption = (
        "The measured resistance (`sma-gym reproduce`): T and σ RMSE after 20 s without / with "
        "`resistance_power` (the observer's Joule heating from the measured resistance), each field "
        "alone × 0.8 / × 1.2, the observers nominal and started at the cold state."
    )
    rows = ([r["profile"], r["case"], r["estimator"], *(f"{r[k]:.2f}" for k in
             ("T", "T_resistance", "sigma_MPa", "sigma_MPa_resistance"))] for r in records)  # fmt: skip
    head = "| profile | plant | estimator | T RMSE °C | with R | σ RMSE MPa | with R |"
    return _caption_table(caption, head, "|---|---|---|---:|---:|---:|---:|", rows)


def calibration_table(summary: list[dict]) -> str:
    """Markdown of :func:`observers.study.calibration_summary`."""
    from observers.study import CALIBRATION_FIELDS, CALIBRATION_SPREAD, COVERAGE_TARGET

    fields = ", ".join(CALIBRATION_FIELDS)
    caption = (
        f"Calibration of σ_T (`sma-gym reproduce`): each of {fields} alone × (1 ± {CALIBRATION_SPREAD:g}), "
        "paper and PWM profiles, the observers nominal and started on the truth; coverage: the share of "
        f"steps with |T̂ − T| ≤ 2 σ_T (calibrated: the worst ≥ {COVERAGE_TARGET:g}); NEES: the mean of "
        "(T̂ − T)²/σ_T² (1 for an honest σ). The thermal guard uses no observer's σ."
    )
    rows = ([s["estimator"], f"{s['worst_cover_T']:.3f}", f"{s['mean_cover_T']:.3f}",
             f"{s['worst_nees_T']:.3g}", "yes" if s["calibrated"] else "no"] for s in summary)  # fmt: skip
    head = "| estimator | worst coverage | mean coverage | worst NEES | calibrated |"
    return _caption_table(caption, head, "|---|---:|---:|---:|---|", rows)


def plot_figures(result, out: Path) -> list[Path]:
    """Figs. 3–5 equivalents of the nominal run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from observers.study import _moving_average
    from sma_gym.plotting import save_figure

    tr = result.nominal
    t = tr.t
    ui = result.outputs["EKF-UI (paper)"]["estimate"]
    ekf = result.outputs["EKF (d̂ ≡ 0, same Q)"]["estimate"]
    aekf = result.outputs["AEKF (ξ̇ random-walk state)"]["estimate"]
    scale = np.array([180 / np.pi, 1.0, 1.0, 1e-6])
    labels = ["θ (deg)", "ω (rad/s)", "T (°C)", "σ (MPa)"]
    paths = []

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9), constrained_layout=True)
    for i, ax in enumerate(axes):
        ax.plot(t, tr.state[:, i] * scale[i], color="k", lw=1.2, label="true")
        ax.plot(t, ui[:, i] * scale[i], "--", color="C0", lw=1.0, label="EKF-UI")
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 3: true vs EKF-UI estimated states (noise 1e-3 rad, dt = 10 ms)")
    paths.append(save_figure(fig, out / "fig3_states.png"))

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9), constrained_layout=True)
    for i, ax in enumerate(axes):
        ax.plot(t, (tr.state[:, i] - ekf[:, i]) * scale[i], color="C1", lw=0.8, label="EKF (d̂ ≡ 0)")
        ax.plot(t, (tr.state[:, i] - ui[:, i]) * scale[i], color="C0", lw=0.8, label="EKF-UI")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel("error " + labels[i])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 4: estimation errors e = x − x̂")
    paths.append(save_figure(fig, out / "fig4_errors.png"))

    steps = max(1, round(result.config.d_window / result.config.dt))
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), constrained_layout=True)
    for ax in axes:
        ax.plot(t, aekf[:, 4], color="C2", lw=0.6, alpha=0.7, label="AEKF ξ̇ state")
        ax.plot(t, _moving_average(ui[:, 4], steps), color="C0", lw=0.6, label="EKF-UI d̂ (50 ms mean)")
        ax.plot(t, tr.xi_rate, color="k", lw=1.4, zorder=3, label="true ξ̇")
        ax.set_ylabel("ξ̇ (1/s)")
        ax.grid(alpha=0.3)
    axes[1].set_xlim(5.0, t[-1])
    lo, hi = np.percentile(tr.xi_rate[t > 5.0], [0.5, 99.5])
    pad = 0.3 * (hi - lo) + 1e-3
    axes[1].set_ylim(lo - pad, hi + pad)
    axes[1].set_title("t > 5 s, zoomed", fontsize=9)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Fig. 5: martensite fraction rate ξ̇ vs the unknown-input estimate d̂")
    paths.append(save_figure(fig, out / "fig5_unknown_input.png"))
    return paths


def plot_transformation(result, out: Path) -> Path:
    """T and σ errors of every estimator through the sustained transformation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sma_gym.plotting import save_figure

    tr = result.nominal
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7), constrained_layout=True)
    axes[0].plot(tr.t, tr.xi_rate, color="k", lw=1.2, label="true ξ̇")
    for i, (name, res) in enumerate(result.outputs.items()):
        err = res["estimate"] - tr.state
        axes[1].plot(tr.t, err[:, 2], color=f"C{i}", lw=0.9, label=name)
        axes[2].plot(tr.t, err[:, 3] / 1e6, color=f"C{i}", lw=0.6)
        if name.startswith(("EKF-UI", "AEKF")):
            axes[0].plot(tr.t, res["estimate"][:, 4], color=f"C{i}", lw=0.6, alpha=0.8, label=f"d̂ {name}")
    axes[0].set_ylabel("ξ̇ (1/s)")
    axes[1].set_ylabel("T̂ − T (°C)")
    axes[2].set_ylabel("σ̂ − σ (MPa)")
    axes[0].legend(loc="best", fontsize=7)
    axes[1].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Sustained transformation: what a fixed-gain d̂ leaves to the Kalman gain")
    return save_figure(fig, out / "transformation_errors.png")


def run(args: argparse.Namespace) -> int:
    import time

    from observers.study import STUDY_MISMATCH_FIELDS, TRANSFORMATION, StudyConfig, run_study

    start = time.perf_counter()
    config = StudyConfig(seed=args.seed)
    result = run_study(config, mismatch=not args.no_mismatch)
    out: Path = args.out
    fields = ", ".join(STUDY_MISMATCH_FIELDS)
    md, csv_text = tables(
        [("nominal", result.metrics)],
        f"Observer RMSE over t > {config.skip:g} s, measurement noise {config.noise_std:g} rad, "
        f"dt = {config.dt:g} s, seed {config.seed} (`sma-gym reproduce`).",
    )
    write_text(out / "rmse.md", md)
    write_text(out / "rmse.csv", csv_text)
    print(md)
    if result.mismatch_metrics:
        rows = [(f"plant {fields} × {f:g}", m) for f, m in result.mismatch_metrics.items()]
        md, csv_text = tables(rows, f"Model mismatch: the plant's {fields} scaled, the observers nominal.")
        write_text(out / "mismatch.md", md)
        write_text(out / "mismatch.csv", csv_text)
        print(md)
    transformation = run_study(TRANSFORMATION, mismatch=False)
    md, csv_text = tables(
        [("sustained transformation", transformation.metrics)],
        "Sustained transformation (5 V for 1 s, 1.75 V until 3 s, 1 V until 10 s, 0 V until 20 s), "
        "observers started at the true cold equilibrium with the study's P0 (T variance 1 °C²); "
        "errors over the whole run.",
    )
    write_text(out / "transformation.md", md)
    write_text(out / "transformation.csv", csv_text)
    print(md)
    if not args.no_sweep:
        from observers.study import run_sweep

        md, csv_text, summary = sweep_tables(run_sweep(seed=args.seed))
        label = (
            "Mismatch and start-offset sweep (`sma-gym reproduce`): RMSE after 20 s, seed "
            f"{config.seed}; each plant parameter alone × 0.8 / × 1.2 with T̂ started +3 °C off, and the "
            "nominal plant with T̂ started −3, 0, +3 °C off (θ̂ +0.02 rad, σ̂ +5 MPa); share of all steps "
            "inside ±2 reported standard deviations."
        )
        write_text(out / "sweep.md", f"{label}\n\n{md}")
        write_text(out / "sweep.csv", csv_text)
        write_text(out / "sweep_summary.md", summary)
        print(summary)
    if not args.no_resistance:
        from observers.study import run_resistance_study

        md = resistance_table(run_resistance_study(seed=args.seed))
        write_text(out / "resistance.md", md)
        print(md)
    if not args.no_calibration:
        from observers.study import calibration_summary, run_calibration

        md = calibration_table(calibration_summary(run_calibration(seed=args.seed)))
        write_text(out / "calibration.md", md)
        print(md)
    for path in [*plot_figures(result, out), plot_transformation(transformation, out)]:
        print(f"  figure: {path}")
    print(f"done in {time.perf_counter() - start:.1f} s; tables in {out}")
    return 0
