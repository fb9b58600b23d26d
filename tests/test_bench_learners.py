"""speed/bench_learners.py --quick: the table and the JSON, the first row the reference."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "speed"))

import bench_learners


def test_quick_run_writes_the_table_and_the_json(tmp_path, capsys):
    results = bench_learners.main(["--quick", "--out", str(tmp_path / "learners")])
    saved = json.loads((tmp_path / "learners.json").read_text())
    assert saved == json.loads(json.dumps(results))
    first, second = saved["options"]
    assert first["vs_first"] == 1.0 and first["replay_ratio"] == 1.0 and first["vec_env"] == "dummy"
    assert second["n_envs"] == 16 and second["replay_ratio"] == 2 / 16 and second["steps_per_s"] > 0
    assert second["vs_first"] == pytest.approx(second["steps_per_s"] / first["steps_per_s"])
    table = (tmp_path / "learners.md").read_text()
    assert table in capsys.readouterr().out and table.count("\n| sb3-td3") == 2


def test_the_reference_row_comes_first(tmp_path):
    with pytest.raises(SystemExit, match="starting with 1"):
        bench_learners.main(["--quick", "--only", "3", "--out", str(tmp_path / "x")])
