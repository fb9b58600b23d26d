"""The sweep's tables and plots, from the finished cells' records.

Per section (``evaluate``, ``train``): ``cells-<kind>.csv`` (one row per finished cell: its
labels and metrics), ``summary-<kind>.csv`` and a Markdown table in ``summary.md`` (one row per
group of the spec's ``group_by``), and ``plots/<kind>-<metric>.png``. With more than one seed a
group's value is the interquartile mean over its cells with a stratified bootstrap interval
(`training.stats`: the strata are the cells' labels on the axes outside ``group_by``, resampled
over seeds); with one seed it is the mean over the group's cells, without an interval.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sma_gym._io import write_text
from training import stats
from training.sweep.spec import EVALUATE_AXES, TRAIN_AXES, Section, SweepSpec

__all__ = ["group_rows", "write_tables"]

AXES = {"evaluate": EVALUATE_AXES, "train": TRAIN_AXES}


def _number(value: Any) -> float:
    """A metric as a float: numbers as they are, "inf"/"-inf" as ±inf, anything else nan."""
    if isinstance(value, str):
        return {"inf": math.inf, "-inf": -math.inf}.get(value, math.nan)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def group_rows(section: Section, records: Mapping[str, dict], bootstrap: Mapping[str, Any]) -> list[dict]:
    """One dict per group of ``section`` (in the spec's order): the group's labels, ``cells``
    (finished), ``failed`` and, per metric, ``value`` with ``ci_low``/``ci_high`` (None without
    seeds or with a non-finite value) and ``statistic`` ("IQM" or "mean")."""
    seeds = {c.labels["seed"] for c in section.cells}
    strata_axes = [a for a in AXES[section.kind] if a not in section.group_by and a != "seed"]
    groups: dict[tuple, list] = {}
    for cell in section.cells:
        groups.setdefault(tuple(cell.labels[a] for a in section.group_by), []).append(cell)
    rows = []
    for key, cells in groups.items():
        done = [c for c in cells if records.get(c.name, {}).get("status") == "ok"]
        row: dict[str, Any] = dict(zip(section.group_by, key, strict=True))
        row.update(cells=len(done), failed=len(cells) - len(done), metrics={})
        for metric in section.metrics:
            row["metrics"][metric] = _statistic(done, records, metric, strata_axes, len(seeds) > 1, bootstrap)
        rows.append(row)
    return rows


def _statistic(cells, records, metric: str, strata_axes, with_seeds: bool, bootstrap) -> dict[str, Any]:
    strata: dict[tuple, list[float]] = {}
    for c in cells:
        strata.setdefault(tuple(c.labels[a] for a in strata_axes), []).append(
            _number(records[c.name]["metrics"].get(metric))
        )
    values = [v for s in strata.values() for v in s]
    out = {"value": None, "ci_low": None, "ci_high": None, "statistic": "IQM" if with_seeds else "mean"}
    if not values or not all(map(math.isfinite, values)):  # none, or a step that never settled: "–"
        return out
    if not with_seeds:
        out["value"] = float(np.mean(values))
        return out
    groups = list(strata.values())
    out["value"] = stats.iqm(groups)
    out["ci_low"], out["ci_high"] = stats.stratified_bootstrap_ci(
        groups, stats.iqm, bootstrap["resamples"], bootstrap["confidence"], bootstrap["seed"]
    )
    return out


def _fmt(value: float | None) -> str:
    if value is None:
        return "–"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.4g}"


def _markdown(section: Section, rows: list[dict], bootstrap) -> str:
    stat = rows[0]["metrics"][section.metrics[0]]["statistic"] if rows else "mean"
    ci = f" [{bootstrap['confidence']:.0%} CI]" if stat == "IQM" else ""
    head = [*section.group_by, "cells", *(f"{m} {stat}{ci}" for m in section.metrics)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        values = []
        for m in section.metrics:
            s = row["metrics"][m]
            interval = f" [{_fmt(s['ci_low'])}, {_fmt(s['ci_high'])}]" if s["ci_low"] is not None else ""
            values.append(_fmt(s["value"]) + interval)
        count = f"{row['cells']}" + (f" ({row['failed']} failed)" if row["failed"] else "")
        lines.append("| " + " | ".join([*(str(row[a]) for a in section.group_by), count, *values]) + " |")
    return "\n".join(lines) + "\n"


def _csv(header: list[str], rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _summary_csv(section: Section, rows: list[dict]) -> str:
    header = [*section.group_by, "cells", "failed"]
    for m in section.metrics:
        header += [m, f"{m}_ci_low", f"{m}_ci_high", f"{m}_statistic"]
    body = []
    for row in rows:
        line = [row[a] for a in section.group_by] + [row["cells"], row["failed"]]
        for m in section.metrics:
            s = row["metrics"][m]
            line += [*("" if s[k] is None else s[k] for k in ("value", "ci_low", "ci_high")), s["statistic"]]
        body.append(line)
    return _csv(header, body)


def _cells_csv(section: Section, records: Mapping[str, dict]) -> str:
    axes = AXES[section.kind]
    done = [c for c in section.cells if records.get(c.name, {}).get("status") == "ok"]
    keys = sorted(
        {k for c in done for k, v in records[c.name]["metrics"].items() if not isinstance(v, (list, dict))}
    )
    body = [
        [c.name, *(c.labels[a] for a in axes), *(records[c.name]["metrics"].get(k, "") for k in keys)]
        for c in done
    ]
    return _csv(["cell", *axes, *keys], body)


def _plot(section: Section, rows: list[dict], metric: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sma_gym.plotting import save_figure

    shown = [r for r in rows if r["metrics"][metric]["value"] is not None]
    if not shown:
        return
    labels = [" / ".join(str(r[a]) for a in section.group_by) or "all" for r in shown]
    values = np.array([r["metrics"][metric]["value"] for r in shown])
    low = np.array(
        [
            r["metrics"][metric]["ci_low"] if r["metrics"][metric]["ci_low"] is not None else v
            for r, v in zip(shown, values, strict=True)
        ]
    )
    high = np.array(
        [
            r["metrics"][metric]["ci_high"] if r["metrics"][metric]["ci_high"] is not None else v
            for r, v in zip(shown, values, strict=True)
        ]
    )
    fig, ax = plt.subplots(figsize=(6.5, 0.45 * len(shown) + 1.2))
    y = np.arange(len(shown))
    ax.errorbar(values, y, xerr=[values - low, high - values], fmt="o", capsize=3)
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xlabel(f"{metric} ({shown[0]['metrics'][metric]['statistic']})")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def write_tables(spec: SweepSpec, records: Mapping[str, dict], out: Path, plots: bool = True) -> str:
    """Write every section's tables (and plots) under ``out``; return the Markdown."""
    parts = []
    for section in spec.sections:
        rows = group_rows(section, records, spec.bootstrap)
        title = f"## {spec.name}: {section.kind} ({len(section.cells)} cells)\n\n"
        parts.append(title + _markdown(section, rows, spec.bootstrap))
        write_text(out / f"summary-{section.kind}.csv", _summary_csv(section, rows))
        write_text(out / f"cells-{section.kind}.csv", _cells_csv(section, records))
        if plots:
            for metric in section.metrics:
                _plot(section, rows, metric, out / "plots" / f"{section.kind}-{metric}.png")
    md = "\n".join(parts)
    write_text(out / "summary.md", md)
    return md
