"""Learning curves over seeds: IQM with stratified bootstrap bands against agent steps and wall
time, and the final-return table with the probability of improvement."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from training import rl_plots
from training.stats import iqm, probability_of_improvement


def write_run(folder: Path, rows: list[tuple[int, float, float]]) -> Path:
    folder.mkdir(parents=True)
    path = folder / "evaluations.csv"
    text = "timesteps,wall_seconds,mean_return\n" + "".join(f"{t},{w},{r}\n" for t, w, r in rows)
    path.write_text(text)
    return path


def run(steps, wall, returns) -> dict[str, np.ndarray]:
    return {"timesteps": np.array(steps), "wall_seconds": np.array(wall), "mean_return": np.array(returns)}


def test_seed_groups_strip_the_seed_tail(tmp_path):
    paths = [tmp_path / f"{n}/evaluations.csv" for n in ("td3-a-s0", "td3-a-s12", "ppo-s1", "plain")]
    groups = rl_plots.seed_groups(paths)
    assert {k: len(v) for k, v in groups.items()} == {"td3-a": 2, "ppo": 1, "plain": 1}


def test_band_over_common_steps_is_the_iqm_with_a_ci_around_it(tmp_path):
    runs = [run([10, 20, 30], [1, 2, 3], np.array([1.0, 2.0, 3.0]) * (k + 1) ** 2) for k in range(5)]
    runs[4] = {k: v[:2] for k, v in runs[4].items()}  # a shorter run: only the steps all share
    grid, centre, low, high = rl_plots.curve_band(runs)
    assert grid.tolist() == [10.0, 20.0]
    at_20 = [2.0, 8.0, 18.0, 32.0, 50.0]
    assert centre[1] == pytest.approx(iqm(at_20)) and iqm(at_20) != pytest.approx(np.mean(at_20))
    assert np.all(low <= centre) and np.all(centre <= high) and np.all(high - low > 0)


def test_band_against_wall_time_holds_each_runs_latest_return():
    fast = run([1.0, 2.0], [1.0, 2.0], [0.0, 10.0])
    slow = run([1.0, 2.0], [1.5, 4.0], [5.0, 7.0])
    grid, centre, _, _ = rl_plots.curve_band([fast, slow], "wall_seconds", points=3)
    assert grid.tolist() == [1.5, 1.75, 2.0]
    assert centre.tolist() == [2.5, 2.5, 7.5]  # fast jumps to 10 at 2 s, slow still holds 5
    with pytest.raises(ValueError, match=r"x must be one of .*'steps'"):
        rl_plots.curve_band([fast], "steps")


def test_improvement_table_and_the_bands_command(tmp_path, capsys):
    for seed, scale in enumerate((1.0, 2.0, 3.0)):
        write_run(tmp_path / f"good-s{seed}", [(10, 1.0, 5.0 * scale), (20, 2.0, 10.0 * scale)])
        write_run(tmp_path / f"bad-s{seed}", [(10, 1.5, 1.0 * scale), (20, 3.0, 4.0 * scale)])
    paths = sorted(str(p) for p in tmp_path.glob("*/evaluations.csv"))
    png = tmp_path / "bands.png"
    assert rl_plots.main([*paths, "-o", str(png), "--bands", "--x", "wall_seconds"]) == 0
    assert png.stat().st_size > 1000
    table = capsys.readouterr().out
    good, bad = np.array([10.0, 20.0, 30.0]), np.array([4.0, 8.0, 12.0])
    assert probability_of_improvement(good, bad) == pytest.approx(8 / 9)
    rows = {line.split(" | ")[0][2:]: line for line in table.splitlines()[2:]}
    assert rows["good"].startswith("| good | 3 | 20.0 [") and rows["good"].endswith("| 0.89 | – |")
    assert rows["bad"].endswith("| – | 0.11 |")


def write_results(folder: Path, rmse: dict[str, float]) -> Path:
    import json

    folder.mkdir(parents=True)
    rows = [
        {"scenario": s, "controller": "rl", "metrics": {"rmse_deg": v, "steady_error_deg": v / 2}}
        for s, v in rmse.items()
    ]
    (folder / "results.json").write_text(json.dumps(rows))
    return folder / "results.json"


def test_scores_table_over_seeds_with_scenarios_as_strata(tmp_path, capsys):
    a_stair = [1.0, 2, 3, 10]  # IQM 2.5, mean 4
    paths = [
        write_results(tmp_path / f"a-s{i}", {"staircase": a_stair[i], "mismatch": 10.0 + i}) for i in range(4)
    ] + [write_results(tmp_path / f"b-s{i}", {"staircase": 2.5 + i, "mismatch": 9.5}) for i in range(4)]
    scores = rl_plots.benchmark_scores(paths)
    assert scores["a"]["rmse_deg"] == {"staircase": [1.0, 2, 3, 10], "mismatch": [10.0, 11, 12, 13]}
    assert rl_plots.main([*map(str, paths), "--scores"]) == 0
    rows = {tuple(line.split(" | ")[:2]): line for line in capsys.readouterr().out.splitlines()[2:]}
    # staircase: a lower than b in 11 of 16 pairs; mismatch: never; the mean over the two strata
    p = 11 / 32
    a_lower = [[-1.0, -2, -3, -10], [-10.0, -11, -12, -13]]
    assert probability_of_improvement(a_lower, [[-2.5, -3.5, -4.5, -5.5], [-9.5] * 4]) == pytest.approx(p)
    row_a = rows[("| a", "rmse_deg")]
    assert row_a.startswith("| a | rmse_deg | 4 | 2.50 [") and row_a.endswith(f"| – | {p:.2f} |")
    assert rows[("| b", "rmse_deg")].endswith(f"| {1 - p:.2f} | – |")
    with pytest.raises(SystemExit):
        rl_plots.main([str(paths[0])])  # a plot needs -o
