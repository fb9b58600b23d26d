"""The scripts under ``scripts/``: the observer tuning's score, the observability study's table
and its reuse of finished runs, the hysteresis figure."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import observability_study  # noqa: E402
import tune_observer  # noqa: E402


def test_tune_observer_score_by_hand():
    """Every nominal error at its target: ratios 1, so max + mean = 2; the mismatch θ at twice
    its target adds 0.1 × 2; a gated step adds 100; a d̂–ξ̇ correlation of 0.9 is ratio 0.5."""
    at_target = {"theta_deg": 0.05, "T": 1.0, "sigma_MPa": 2.0, "d_corr": 0.8, "finite": True, "events": 0}
    mismatch = [{**at_target, "theta_deg": 0.1}]
    assert tune_observer.score([at_target], mismatch, "ekf", None) == pytest.approx(2.2)
    gated = [{**mismatch[0], "events": 1}]
    assert tune_observer.score([at_target], gated, "ekf", None) == pytest.approx(102.2)
    better_corr = {**at_target, "d_corr": 0.9}
    assert tune_observer.score([better_corr], mismatch, "ekf_ui", None) == pytest.approx(1 + 3.5 / 4 + 0.2)
    assert tune_observer.score([at_target], mismatch, "ekf", {"T_max": 3.0}) == pytest.approx(3 + 6 / 4 + 0.2)
    assert math.isinf(tune_observer.score([{**at_target, "T": math.nan}], mismatch, "ekf", None))
    kw = tune_observer.tuning_of("aekf", {"Q_omega": 1e-4, "Q_sigma": 1e8, "Q_d": 1e-3})
    assert kw == {"Q": (1e-10, 1e-4, 1e-10, 1e8, 1e-3)}


def study_row(variant: str, seed: int, rmse: float, algo: str = "ppo") -> dict:
    return {
        "variant": variant, "algo": algo, "seed": seed, "timesteps": 1000,
        "train_seconds": 10.0 * (seed + 1), "rmse_deg": rmse, "peak_T": 80.0 + seed,
        "over_temperature": seed, "mean_return": 100.0 * (seed + 1),
    }  # fmt: skip


def test_observability_table_is_the_iqm_and_the_probability_of_improvement():
    rows = [study_row("raw", 0, 1.0), study_row("raw", 1, 3.0), study_row("raw", 2, 2.0)]
    rows += [study_row("oracle", 0, 0.5), study_row("oracle", 1, 2.5), study_row("lstm", 0, 4.0, "ppo_lstm")]
    lqr = {"rmse_deg": 2.5, "peak_T": 90.0, "over_temperature": 0, "mean_return": 123.4}
    lines = observability_study.table(rows, 1000, lqr).splitlines()
    row = {line.split(":")[0][2:]: line.split(" | ")[1:] for line in lines if line.startswith("| ")}
    assert lines[2].endswith("| P(lower than raw) | P(lower than oracle) | P(lower than lstm) |")
    # fewer than 4 seeds: the IQM is the mean; peak T the highest, over-T the sum
    from training.stats import stratified_bootstrap_ci

    low, high = stratified_bootstrap_ci([1.0, 3.0, 2.0], seed=0)
    assert 1.0 <= low < 2.0 < high <= 3.0
    assert row["raw"][:3] == ["PPO", "3", f"2.00 [{low:.2f}, {high:.2f}]"]
    assert row["raw"][3:] == ["1.00, 3.00, 2.00", "82.0", "3", "–", "0.33", "1.00 |"]
    # oracle below raw in 4 of the 6 pairs (0.5 < 1, 2, 3; 2.5 < 3); the LSTM variant is RecurrentPPO
    assert row["oracle"][6:] == ["0.67", "–", "1.00 |"]
    assert row["lstm"][0] == "RecurrentPPO" and row["lstm"][6:] == ["0.00", "0.00", "– |"]
    assert "ekf_ui" not in row  # no runs, no row
    assert lines[-1].split(" | ")[1:7] == ["–", "–", "2.50", "–", "90.0", "0"]  # the LQR reference


def test_observability_study_reuses_finished_runs(tmp_path, monkeypatch, capsys):
    """A run folder with its study.json is not trained again; the tables come from the records."""
    pytest.importorskip("torch")

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(observability_study, "train", no_training)
    monkeypatch.setattr(observability_study, "lqr_reference", lambda: None)
    for seed, rmse in ((0, 1.0), (1, 3.0)):
        folder = tmp_path / f"raw-s{seed}"
        folder.mkdir()
        (folder / "study.json").write_text(json.dumps(study_row("raw", seed, rmse)))
    argv = ["--variants", "raw", "--seeds", "0", "1", "--out", str(tmp_path)]
    argv += ["--table", str(tmp_path / "t.md")]
    assert observability_study.main(argv) == 0
    assert (tmp_path / "runs.csv").read_text().splitlines()[1].startswith("raw,ppo,0,1000,10.0,1.0,")
    assert "| 2.00 [1.00, 3.00] |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "t.md").read_text() == (tmp_path / "table.md").read_text()
    assert "2.00 [1.00, 3.00]" in capsys.readouterr().out


def test_observability_lqr_reference_stays_below_T_max():
    reference = observability_study.lqr_reference()
    assert reference["over_temperature"] == 0 and reference["peak_T"] < 120.0
    assert 0 < reference["rmse_deg"] < 45.0


def test_plot_hysteresis_heats_through_the_stroke_above_where_it_cools(tmp_path, capsys):
    """The loop's heating branch crosses 10, 50 and 90 % of the stroke at higher temperatures
    than the cooling branch: the hysteresis."""
    import plot_hysteresis

    plot_hysteresis.main(["--out", str(tmp_path / "loop.png")])
    lines = capsys.readouterr().out.splitlines()
    crossings = {
        line.split(":")[0].strip(): [float(t) for t in line.split(" at ")[1].split(" °C")[0].split(" / ")]
        for line in lines[:2]
    }
    heating, cooling = crossings["heating"], crossings["cooling"]
    assert heating == sorted(heating) and cooling == sorted(cooling)
    assert all(h - c > 10.0 for h, c in zip(heating, cooling, strict=True))
    assert (tmp_path / "loop.png").read_bytes()[:4] == b"\x89PNG"
