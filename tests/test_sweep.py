"""sma-gym sweep without Ray: the spec, the serial engine, resume, failures, Ctrl-C, the tables."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from training import stats
from training.cli import UsageError, main
from training.sweep import aggregate, cells, engine
from training.sweep.spec import SpecError, load_spec, parse_spec

REPO = Path(__file__).resolve().parents[1]
TINY_EVALUATE = {
    "controllers": ["pid"],
    "plants": {"nominal": {}, "heavy": {"m_load": 0.06}},
    "scenarios": ["step-up"],
    "seeds": [0, 1],
    "scale": 0.1,
}
TINY_TRAIN = {
    "algos": ["td3"],
    "variants": {"raw": {"env": "SMAArm-v0"}},
    "n_timesteps": 160,
    "eval_freq": 160,
    "checkpoint_freq": 50,
    "eval_episodes": 1,
    "hyperparams": {
        "tiny": {
            "learning_starts": 50,
            "buffer_size": 500,
            "batch_size": 16,
            "train_freq": 4,
            "gradient_steps": 1,
        }
    },
    "evaluation": {"seeds": [1], "env_kwargs": {"episode_seconds": 3}},
}


def write_spec(tmp_path: Path, table: dict) -> Path:
    path = tmp_path / "spec.yml"
    path.write_text(yaml.safe_dump(table))
    return path


def sweep_argv(tmp_path: Path, table: dict, *flags: str) -> list[str]:
    """``sma-gym sweep`` of ``table`` (written to tmp_path), serially, into tmp_path/out."""
    spec = str(write_spec(tmp_path, table))
    return ["sweep", spec, "--serial", "--out", str(tmp_path / "out"), "--no-plots", *flags]


def sweep(tmp_path: Path, table: dict, *flags: str) -> int:
    return main(sweep_argv(tmp_path, table, *flags))


def record(tmp_path: Path, name: str) -> dict:
    return json.loads((tmp_path / "out" / name / "metrics.json").read_text())


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"evaluate": {**TINY_EVALUATE, "controllers": ["lqrr"]}},
            r"evaluate.controllers: expected one of lqr",
        ),
        (
            {"evaluate": {**TINY_EVALUATE, "seeds": [0, -1]}},
            r"evaluate.seeds: expected a non-empty list of distinct",
        ),
        (
            {"evaluate": {**TINY_EVALUATE, "plants": {"x": {"mass": 1}}}},
            r"evaluate.plants.x: expected an SMAArmParams field",
        ),
        ({"evaluate": {**TINY_EVALUATE, "plants": {"a/b": {}}}}, r"expected a name of letters"),
        (
            {"evaluate": {**TINY_EVALUATE, "scale": 2}},
            r"evaluate.scale: expected a number in \(0, 1\], got 2",
        ),
        ({"evaluate": {**TINY_EVALUATE, "group_by": ["seed"]}}, r"evaluate.group_by: expected axis names"),
        ({"evaluate": {**TINY_EVALUATE, "colour": 1}}, r"evaluate: unknown key\(s\) 'colour'"),
        (
            {"train": {**TINY_TRAIN, "algos": ["dqn"]}},
            r"train.algos: expected one of ppo, sac, td3, ppo_lstm, got 'dqn'",
        ),
        (
            {"train": {**TINY_TRAIN, "variants": {"v": {"algos": ["lstm"]}}}},
            r"train.variants.v.algos: expected one of ppo, sac, td3, ppo_lstm, got 'lstm'",
        ),
        (
            {"train": {**TINY_TRAIN, "variants": {"v": {"env": "Pong-v9"}}}},
            r"train.variants.v.env: expected a registered",
        ),
        ({"train": {**TINY_TRAIN, "n_timesteps": 0}}, r"train.n_timesteps: expected an integer >= 1, got 0"),
        ({"name": "x"}, r"expected an evaluate: or a train: section"),
        ({"evaluat": {}}, r"unknown key\(s\) 'evaluat'"),
    ],
)
def test_spec_errors_name_the_key_and_the_value(table, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(table, "spec.yml")


def test_spec_grid_and_cell_names():
    spec = parse_spec({"evaluate": TINY_EVALUATE, "train": {**TINY_TRAIN, "seeds": [0, 1, 2]}})
    names = [c.name for c in spec.cells]
    assert names[:2] == ["evaluate-pid-nominal-step-up-s0", "evaluate-pid-nominal-step-up-s1"]
    assert len(names) == 4 + 3 and len(set(names)) == len(names)
    assert spec.sections[1].cells[0].config["hyperparams"]["learning_starts"] == 50


def test_a_variant_with_its_own_algos_is_trained_with_those_only():
    variants = {"est": {}, "mem": {"env": "SMAArm-v0", "obs_wrapper": "angle", "algos": ["ppo_lstm"]}}
    spec = parse_spec({"train": {**TINY_TRAIN, "algos": ["td3", "sac"], "variants": variants}})
    names = [c.name for c in spec.cells]
    assert names == ["train-td3-est-none-tiny-s0", "train-sac-est-none-tiny-s0",
                     "train-ppo_lstm-mem-none-tiny-s0"]  # fmt: skip
    config = spec.cells[-1].config
    assert config["algo"] == "ppo_lstm" and config["obs_wrapper"] == "angle" and "algos" not in config


def test_shipped_specs_parse():
    for path in sorted((REPO / "sweeps").glob("*.yml")):
        spec = load_spec(path)
        assert spec.cells or spec.template.cells, path


def test_missing_spec_file(tmp_path):
    with pytest.raises(SpecError, match="cannot read the sweep spec"):
        load_spec(tmp_path / "none.yml")


def test_serial_sweep_resume_and_tables(tmp_path, monkeypatch):
    assert sweep(tmp_path, {"name": "t", "evaluate": TINY_EVALUATE}) == 0
    first = record(tmp_path, "evaluate-pid-heavy-step-up-s1")
    assert first["status"] == "ok" and first["metrics"]["rmse_deg"] > 0
    assert first["cell"]["config"]["plant"] == {"m_load": 0.06}
    assert not list((tmp_path / "out").rglob(".*.tmp*"))  # atomic writes leave no temporary file
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "| pid | heavy | step-up | 2 |" in summary and "IQM [95% CI]" in summary
    # a fresh run refuses the folder; --resume runs only the cell whose record is gone
    with pytest.raises(SystemExit):
        sweep(tmp_path, {"name": "t", "evaluate": TINY_EVALUATE})
    (tmp_path / "out" / "evaluate-pid-nominal-step-up-s0" / "metrics.json").unlink()
    ran = []
    real = engine.execute_cell
    monkeypatch.setattr(
        engine, "execute_cell", lambda cell, folder: ran.append(cell["name"]) or real(cell, folder)
    )
    assert sweep(tmp_path, {"name": "t", "evaluate": TINY_EVALUATE}, "--resume") == 0
    assert ran == ["evaluate-pid-nominal-step-up-s0"]
    assert record(tmp_path, "evaluate-pid-heavy-step-up-s1") == first  # kept as it was
    assert sweep(tmp_path, {"name": "t", "evaluate": TINY_EVALUATE}, "--resume") == 0
    assert ran == ["evaluate-pid-nominal-step-up-s0"]  # nothing left to do


def test_resume_refuses_a_changed_cell(tmp_path):
    table = {"name": "t", "evaluate": {**TINY_EVALUATE, "seeds": [0], "plants": {"nominal": {}}}}
    assert sweep(tmp_path, table) == 0
    table["evaluate"]["scale"] = 0.2
    with pytest.raises(SystemExit):
        sweep(tmp_path, table, "--resume")


def test_a_failing_cell_is_reported_and_the_others_finish(tmp_path, capsys):
    table = {
        "name": "t",
        "evaluate": {**TINY_EVALUATE, "seeds": [0], "plants": {"bad": {"m_load": -1.0}, "nominal": {}}},
    }
    assert sweep(tmp_path, table) == 1
    err = json.loads((tmp_path / "out" / "evaluate-pid-bad-step-up-s0" / "error.json").read_text())
    assert err["status"] == "failed" and "m_load" in err["error"] and "Traceback" in err["traceback"]
    assert record(tmp_path, "evaluate-pid-nominal-step-up-s0")["status"] == "ok"
    out = capsys.readouterr().out
    assert (
        "FAILED  evaluate-pid-bad-step-up-s0: FieldError: SMAArmParams.m_load must be >= 0" in out
        and "1 failed" in out
    )
    assert "| pid | bad | step-up | 0 (1 failed) |" in (tmp_path / "out" / "summary.md").read_text()


def test_ctrl_c_keeps_the_finished_cells(tmp_path, monkeypatch):
    real, calls = cells.RUNNERS["evaluate"], []

    def interrupted_second(config, folder):
        calls.append(folder.name)
        if len(calls) == 2:
            raise KeyboardInterrupt  # inside the cell, as Ctrl-C arrives
        return real(config, folder)

    monkeypatch.setitem(cells.RUNNERS, "evaluate", interrupted_second)
    table = {"name": "t", "evaluate": {**TINY_EVALUATE, "plants": {"nominal": {}}}}
    assert sweep(tmp_path, table) == 130
    assert record(tmp_path, calls[0])["status"] == "ok"
    assert not (tmp_path / "out" / calls[1] / "metrics.json").exists()
    monkeypatch.setitem(cells.RUNNERS, "evaluate", real)
    assert sweep(tmp_path, table, "--resume") == 0


def test_training_cell_continues_from_its_checkpoint(tmp_path):
    from training.train import train

    (cell,) = parse_spec({"train": TINY_TRAIN}).cells
    folder = tmp_path / cell.name
    # an earlier attempt that died after its checkpoint at 100 steps
    train(cells._train_config({**cell.config, "n_timesteps": 100}, folder / "run"))
    result = cells.execute_cell(cell.as_dict(), str(folder))
    assert result["status"] == "ok", result.get("traceback")
    assert result["info"]["resumed_from_timesteps"] == 100 and result["metrics"]["timesteps"] == 160
    assert (folder / "run" / "best" / "policy.json").is_file()
    rows = (folder / "run" / "evaluations.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [100, 160]  # the first attempt's evaluation kept


def test_progress_line_counts_and_estimates():
    now = [0.0]
    lines = []
    progress = engine.Progress(10, 2, lines.append, clock=lambda: now[0])
    progress.started(3)
    now[0] = 30.0
    progress.finished("a", {"status": "ok", "info": {"wall_s": 30.0}})
    now[0] = 40.0
    progress.finished("b", {"status": "failed", "error": "ValueError: x"})
    assert (
        lines[-1] == "[sweep] 3/10 done, 1 running, 1 failed; elapsed 0:00:40, ETA 0:02:00"
    )  # 6 left × 20 s
    assert "  FAILED  b: ValueError: x" in lines


def test_groups_use_iqm_and_bootstrap_with_seeds():
    spec = parse_spec({"evaluate": {**TINY_EVALUATE, "seeds": [0, 1, 2, 3], "group_by": ["controller"]}})
    section = spec.sections[0]
    values = {c.name: float(i) for i, c in enumerate(section.cells)}
    records = {n: {"status": "ok", "metrics": {"rmse_deg": v}} for n, v in values.items()}
    (row,) = aggregate.group_rows(section, records, spec.bootstrap)
    s = row["metrics"]["rmse_deg"]
    strata = [[0.0, 1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 7.0]]  # the plants, resampled over seeds
    assert s["statistic"] == "IQM" and s["value"] == stats.iqm(strata) == 3.5
    assert (s["ci_low"], s["ci_high"]) == stats.stratified_bootstrap_ci(strata, stats.iqm, 2000, 0.95, 0)
    one_seed = parse_spec({"evaluate": {**TINY_EVALUATE, "seeds": [0]}}).sections[0]
    rows = aggregate.group_rows(
        one_seed,
        {c.name: {"status": "ok", "metrics": {"rmse_deg": 2.0}} for c in one_seed.cells},
        spec.bootstrap,
    )
    assert rows[0]["metrics"]["rmse_deg"] == {
        "value": 2.0,
        "ci_low": None,
        "ci_high": None,
        "statistic": "mean",
    }
    exact = {"value": 1 / 3, "ci_low": 0.0, "ci_high": 0.5, "statistic": "IQM"}
    fake = {"controller": "pid", "cells": 8, "failed": 0, "metrics": dict.fromkeys(section.metrics, exact)}
    lines = aggregate._summary_csv(section, [fake]).splitlines()  # full precision, a bound of 0 kept
    assert lines[1].startswith("pid,8,0,0.3333333333333333,0.0,0.5,IQM,")


def test_ray_missing_is_a_usage_error(monkeypatch, tmp_path):
    from training.sweep import make_backend

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    args = type("Args", (), {"serial": False, "address": None, "max_concurrent": None})()
    with pytest.raises(UsageError, match=r"Ray is not installed: pip install -e '.\[distributed\]'"):
        make_backend(args)


def test_help_does_not_import_ray():
    code = (
        "import sys; from training.cli import build_parser; build_parser(); assert 'ray' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_a_record_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    import sma_gym._io

    (cell,) = parse_spec({"evaluate": {**TINY_EVALUATE, "seeds": [0], "plants": {"nominal": {}}}}).cells

    def crash(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(sma_gym._io.os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        engine._store(tmp_path, cell, {"status": "ok", "metrics": {"rmse_deg": 1.0}, "info": {}})
    assert list((tmp_path / cell.name).iterdir()) == []  # no record, no temporary file
    assert engine.finished_record(tmp_path, cell) is None
