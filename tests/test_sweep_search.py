"""The search: section: Optuna trials as sweep cells, their table, and a resumed study."""

import json

import pytest
from test_sweep import TINY_TRAIN, sweep_argv

from training.cli import main
from training.sweep import engine
from training.sweep.search import open_study
from training.sweep.spec import SpecError, parse_spec

optuna = pytest.importorskip("optuna")  # in the [distributed] extra

SEARCH = {
    "n_trials": 2,
    "trials_at_once": 1,
    "sampler": "random",
    "seed": 3,
    "space": {"learning_rate": {"low": 1e-4, "high": 1e-2, "log": True}, "gamma": {"choices": [0.9, 0.98]}},
}


def test_search_errors():
    with pytest.raises(SpecError, match=r"search.space.gamma: expected numbers low < high"):
        parse_spec({"train": TINY_TRAIN, "search": {**SEARCH, "space": {"gamma": {"low": 1, "high": 0}}}})
    with pytest.raises(SpecError, match=r"search: needs a train: section"):
        parse_spec({"evaluate": {"controllers": ["pid"]}, "search": SEARCH})
    with pytest.raises(SpecError, match=r"must hold one algorithm"):
        parse_spec({"train": {**TINY_TRAIN, "algos": ["td3", "sac"]}, "search": SEARCH})


@pytest.mark.slow  # three tiny trainings, ≈ 7 s
def test_search_runs_trials_and_resumes_an_interrupted_one(tmp_path, monkeypatch):
    table = {"name": "s", "train": TINY_TRAIN, "search": SEARCH}
    argv = sweep_argv(tmp_path, table)
    real, calls = engine.execute_cell, []

    def interrupt_second(cell, folder):
        calls.append(cell["name"])
        if cell["name"] == "trial0001-s0" and calls.count("trial0001-s0") == 1:
            raise KeyboardInterrupt
        return real(cell, folder)

    monkeypatch.setattr(engine, "execute_cell", interrupt_second)
    assert main(argv) == 130
    spec = parse_spec(table)
    study = open_study(spec, tmp_path / "out", resume=True)
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING]
    params = study.trials[1].params
    assert main([*argv, "--resume"]) == 0
    study = open_study(spec, tmp_path / "out", resume=True)
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2  # no third trial
    assert study.trials[1].params == params
    rerun = json.loads((tmp_path / "out" / "search" / "trial0001-s0" / "metrics.json").read_text())
    assert rerun["cell"]["config"]["hyperparams"]["gamma"] == params["gamma"]
    assert study.trials[1].value == rerun["metrics"]["rmse_deg"]
    assert calls == ["trial0000-s0", "trial0001-s0", "trial0001-s0"]
    table_md = (tmp_path / "out" / "search" / "trials.md").read_text()
    assert table_md.splitlines()[0] == "| trial | state | rmse_deg | gamma | learning_rate |"
