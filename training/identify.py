"""``sma-gym identify``: fit `SMAArmParams` fields to a logged open-loop experiment (docs/identify.md).

``sma-gym identify LOG.csv --out DIR [--fields a,b,c]`` validates the log
(`sma_gym.identification.read_log`; a bad one is refused before anything is written), fits the
fields (`sma_gym.identification.fit`, default ``DEFAULT_FIELDS``) and writes ``DIR/params.json``
(a JSON object of the fitted fields, which ``gym.make(..., params=...)``, ``observer_params=``
and ``sma-gym record --plant`` accept), ``DIR/report.md`` and ``DIR/report.json`` (each value
with its 95 % interval, the correlation matrix, which fields the log identifies and which
combinations it does not, the residual RMSE) and ``DIR/fit.png`` (the log against the fitted and
the base model). ``--validate HELD_OUT.csv`` adds how the fitted and the base model predict
another log (angle, and with a logged true temperature T and the EKF-UI's T).

``sma-gym identify --design-experiment --out FILE.csv [--seconds 150]`` writes an excitation
profile (``time_s, voltage_V``, `sma_gym.identification.design_experiment`) for ``sma-gym
record --voltage`` or a real arm.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from training.cli import UsageError, names, nonnegative_int, positive_float

HELP = "fit the plant's parameters to a logged experiment, or design one (--design-experiment)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log", nargs="?", type=Path, metavar="LOG", help="the CSV log to fit (sma-gym record)"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="the output folder (a CSV file with --design-experiment)"
    )
    parser.add_argument(
        "--fields", help="comma-separated SMAArmParams fields to fit (default h0,c_p,r_e,k_s,m_load,b)"
    )
    parser.add_argument(
        "--base", type=Path, help="a JSON object of SMAArmParams fields: the fit's start, the design's plant"
    )
    parser.add_argument(
        "--validate", type=Path, metavar="HELD_OUT", help="a second log to predict with the fit"
    )
    parser.add_argument("--no-resistance", action="store_true", help="ignore a logged resistance_Ohm column")
    parser.add_argument(
        "--design-experiment", action="store_true", help="write an excitation profile to --out"
    )
    parser.add_argument(
        "--seconds", type=positive_float, default=150.0, help="with --design-experiment (default 150)"
    )
    parser.add_argument(
        "--dt", type=positive_float, default=0.01, help="with --design-experiment: step (s, 0.01)"
    )
    parser.add_argument(
        "--seed", type=nonnegative_int, default=0, help="with --design-experiment (default 0)"
    )


def _design(args: argparse.Namespace) -> int:
    from sma_gym.identification import MIN_SECONDS, design_experiment, simulate, write_columns
    from sma_gym.params import SMAArmParams

    if args.log is not None:
        raise UsageError("--design-experiment writes a profile and reads no LOG")
    if args.seconds < MIN_SECONDS:
        raise UsageError(f"--seconds must be at least {MIN_SECONDS:g}, got {args.seconds:g}")
    from training.record import read_plant

    p = SMAArmParams(**read_plant(args.base))
    try:
        time, voltage = design_experiment(args.seconds, args.dt, args.seed, p)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    write_columns(args.out, {"time_s": time, "voltage_V": voltage})
    states = simulate(p, voltage, args.dt)
    print(
        f"sma-gym identify: excitation of {args.seconds:g} s (seed {args.seed}) in {args.out}; on the "
        f"{'base' if args.base else 'nominal'} plant peak T {states[:, 2].max():.1f} °C "
        f"(T_max {p.T_max:g}), angle "
        f"{math.degrees(states[:, 0].min()):.1f}° to {math.degrees(states[:, 0].max()):.1f}°, ξ down to "
        f"{states[:, 4].min():.2f}"
    )
    return 0


def _fields(text: str | None, base) -> tuple[str, ...]:
    from sma_gym.identification import DEFAULT_FIELDS, check_fit_fields
    from sma_gym.params import SMAArmParams

    known = [f.name for f in dataclasses.fields(SMAArmParams)]
    picked = DEFAULT_FIELDS if text is None else names(text, known, "--fields field")
    try:
        return check_fit_fields(picked, base)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


def _read(path: Path, base):
    from sma_gym.identification import LogError, read_log

    try:
        return read_log(path, base)
    except LogError as exc:
        raise UsageError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    if args.design_experiment:
        return _design(args)
    if args.log is None:
        raise UsageError("give a LOG to fit, or --design-experiment")
    from sma_gym.identification import fit
    from sma_gym.params import SMAArmParams
    from training.record import read_plant

    base = SMAArmParams(**read_plant(args.base))
    fields = _fields(args.fields, base)
    log = _read(args.log, base)
    held_out = None if args.validate is None else _read(args.validate, base)
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file; expected a folder")
    print(f"sma-gym identify: {', '.join(fields)} on {args.log} ({len(log)} rows of {log.dt:g} s)")
    result = fit(log, fields, base, progress=print, use_resistance=not args.no_resistance)
    print(f"  {result.n_evaluations} simulations in {result.seconds:.1f} s: {result.message}")
    report = build_report(result, log, held_out, args)
    write_outputs(args.out, result, report, log)
    print(markdown(report))
    print(f"params, report and plot in {args.out}/")
    return 0


def build_report(result, log, held_out, args) -> dict:
    """The report's content as a JSON-ready dict."""
    from sma_gym.identification import COLLINEARITY_LIMIT, prediction_errors

    rows = [
        {"field": f, "base": getattr(result.base, f), "fitted": getattr(result.params, f),
         "ci95_low": float(lo), "ci95_high": float(hi)}
        for f, lo, hi in zip(result.fields, result.ci_low, result.ci_high, strict=True)
    ]  # fmt: skip
    report = {
        "command": "sma-gym identify " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["identify"] else None,
        "log": str(args.log),
        "rows": len(log),
        "dt_s": log.dt,
        "resistance_used": result.used_resistance,
        "evaluations": result.n_evaluations,
        "fit_seconds": result.seconds,
        "message": result.message,
        "fields": rows,
        "rmse_deg": result.rmse_deg,
        "base_rmse_deg": result.nominal_rmse_deg,
        "correlation": np.round(result.correlation, 6).tolist(),
        "identified": result.identified(),
        "collinearity_limit": COLLINEARITY_LIMIT,
        "directions": [{"gamma": g, "weights": w} for g, w in result.directions],
        "fitted_log": prediction_errors(result.params, log),
        "base_log": prediction_errors(result.base, log),
    }
    if held_out is not None:
        report["held_out"] = {
            "log": str(args.validate),
            "fitted": prediction_errors(result.params, held_out),
            "base": prediction_errors(result.base, held_out),
        }
    return report


def _product(weights: dict) -> str:
    return " · ".join(f"{f}^{w:+.2f}" for f, w in weights.items())


def _errors_row(label: str, e: dict) -> str:
    t = f"{e['T_rmse_C']:.3f}" if "T_rmse_C" in e else "–"
    o = f"{e['observer_T_rmse_C']:.3f}" if "observer_T_rmse_C" in e else "–"
    return f"| {label} | {e['angle_rmse_deg']:.3f} | {t} | {o} |"


def markdown(report: dict) -> str:
    """report.md of a report dict."""
    lines = [f"# Identification of {report['log']}", ""]
    if report["command"]:
        lines += [f"`{report['command']}`", ""]
    resistance = "with the measured resistance" if report["resistance_used"] else "angle only"
    lines += [
        f"{report['rows']} rows of {report['dt_s']:g} s, {resistance}; {report['evaluations']} simulations "
        f"in {report['fit_seconds']:.1f} s ({report['message']}).",
        "",
        "| field | base | fitted | 95 % interval | fitted / base |",
        "|---|---|---|---|---|",
    ]
    for r in report["fields"]:
        lines.append(
            f"| {r['field']} | {r['base']:.5g} | {r['fitted']:.5g} | "
            f"[{r['ci95_low']:.5g}, {r['ci95_high']:.5g}] | {r['fitted'] / r['base']:.3f} |"
        )
    fields = [r["field"] for r in report["fields"]]
    lines += [
        "",
        f"Angle residual RMSE: {report['rmse_deg']:.3f}° fitted, {report['base_rmse_deg']:.3f}° with the "
        "base parameters. The intervals come from the Jacobian at the solution (s² (JᵀJ)⁻¹ in log scale); "
        "the residuals of a log are correlated in time, so they understate the uncertainty.",
        "",
        "## Correlation",
        "",
        "| | " + " | ".join(fields) + " |",
        "|---|" + "---|" * len(fields),
    ]
    for f, row in zip(fields, report["correlation"], strict=True):
        lines.append(f"| {f} | " + " | ".join(f"{v:+.2f}" for v in row) + " |")
    loose = [d for d in report["directions"] if d["gamma"] > report["collinearity_limit"]]
    lines += ["", "## Identifiability", ""]
    lines.append(
        "Identified (95 % interval within ±10 %, in no collinear direction): "
        f"{', '.join(report['identified']) or 'none'}."
    )
    lines.append("")
    if loose:
        lines.append(
            f"Not identifiable: the directions of the normalised JᵀJ with a collinearity index γ > "
            f"{report['collinearity_limit']:g} (Brun et al. 2001); the log fixes only the product along each:"
        )
        lines.append("")
        lines += [f"- {_product(d['weights'])} (γ = {d['gamma']:.3g})" for d in loose]
    else:
        lines.append(f"Every direction of the normalised JᵀJ has γ ≤ {report['collinearity_limit']:g}.")
    lines += ["", "| model | angle RMSE ° | T RMSE °C | EKF-UI T RMSE °C |", "|---|---|---|---|"]
    lines.append(_errors_row("fitted, this log", report["fitted_log"]))
    lines.append(_errors_row("base, this log", report["base_log"]))
    if "held_out" in report:
        h = report["held_out"]
        lines.append(_errors_row(f"fitted, held out ({h['log']})", h["fitted"]))
        lines.append(_errors_row(f"base, held out ({h['log']})", h["base"]))
    lines += ["", "![the log against the fitted and the base model](fit.png)", ""]
    return "\n".join(lines)


def write_outputs(folder: Path, result, report: dict, log) -> None:
    """params.json, report.json, report.md and fit.png under ``folder``, each atomically."""
    from sma_gym._io import write_text

    write_text(folder / "params.json", json.dumps(result.fitted(), indent=2) + "\n")
    write_text(folder / "report.json", json.dumps(report, indent=2) + "\n")
    write_text(folder / "report.md", markdown(report))
    plot_fit(folder / "fit.png", result, log)


def plot_fit(path: Path, result, log) -> None:
    """The log's voltage, angle (and true T) against the fitted and the base model."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from sma_gym.identification import simulate
    from sma_gym.plotting import save_figure

    fitted, base = simulate(result.params, log.voltage, log.dt), simulate(result.base, log.voltage, log.dt)
    t = log.time
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8), constrained_layout=True)
    axes[0].step(t, log.voltage, where="pre", color="C1")
    axes[0].set_ylabel("V (V)")
    axes[1].plot(t, np.degrees(log.theta), color="0.3", lw=0.8, label="measured")
    axes[1].plot(t, np.degrees(fitted[:, 0]), color="C0", label="fitted model")
    axes[1].plot(t, np.degrees(base[:, 0]), "--", color="C3", label="base model")
    axes[1].set_ylabel("θ (deg)")
    axes[1].legend(loc="best")
    if "T_C" in log.truth:
        axes[2].plot(t, log.truth["T_C"], color="0.3", lw=0.8, label="true (simulation)")
    axes[2].plot(t, fitted[:, 2], color="C0", label="fitted model")
    axes[2].plot(t, base[:, 2], "--", color="C3", label="base model")
    axes[2].set_ylabel("T (°C)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="best")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"sma-gym identify: {', '.join(result.fields)}")
    save_figure(fig, path)
