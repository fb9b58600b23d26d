"""``sma-gym benchmark --robustness N``: the plant draws, the per-controller summary, the pool
equal to a serial run, and the written outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sma_gym.env import REFERENCE_MARGIN_RAD
from sma_gym.params import SMAArmParams
from sma_gym.randomization import draw_params
from training import robustness
from training.cli import main

NOMINAL = SMAArmParams()


def test_plant_box_is_20_percent_around_the_nominal_non_temperature_fields():
    box = robustness.plant_box()
    assert set(box) == {"h0", "r_e", "c_p", "J", "b", "m_load", "k_s"}
    assert box["h0"] == pytest.approx((16.0, 24.0)) and box["J"] == pytest.approx((4.2e-4, 6.3e-4))
    assert robustness.plant_box(NOMINAL, ("Omega",), 0.5)["Omega"] == pytest.approx((-1.68e9, -0.56e9))
    with pytest.raises(ValueError, match=r"spread must be a fraction in \[0, 1\)"):
        robustness.plant_box(spread=1.5)


def test_plants_are_drawn_one_generator_each_inside_the_box():
    """Plant i is `draw_params` from default_rng([seed, i]): a longer study extends a shorter one."""
    plants = robustness.draw_plants(4, seed=5)
    box = robustness.plant_box()
    for i, plant in enumerate(plants):
        assert set(plant) == set(box)
        for name, value in plant.items():
            assert box[name][0] <= value <= box[name][1]
        rng = np.random.default_rng([5, i])  # the box in sorted field order, as the env draws it
        own, _ = draw_params(NOMINAL, dict(sorted(box.items())), 1e-3, REFERENCE_MARGIN_RAD, rng)
        assert plant == {name: getattr(own, name) for name in box}
    assert robustness.draw_plants(2, seed=5) == plants[:2]
    assert robustness.draw_plants(2, seed=6) != plants[:2]
    assert len({p["h0"] for p in plants}) == 4
    with pytest.raises(ValueError, match="integer >= 1"):
        robustness.draw_plants(0)


def _run(rmse, settles, steady, over=0.0):
    return {
        "rmse_deg": rmse,
        "steady_error_deg": steady,
        "time_over_T_max_s": over,
        "per_step": [{"settle_05_s": s} for s in settles],
    }


def test_summary_by_hand():
    """Five runs: RMSE 1 … 5 (median 3, 10/90 % 1.4 / 4.6 by linear interpolation), 3 of 10
    steps unsettled in 2 plants, one plant 0.5 s over T_max."""
    inf = math.inf
    runs = [
        _run(3.0, [1.0, 2.0], 0.1),
        _run(1.0, [inf, 2.0], 0.7),
        _run(5.0, [1.0, 2.0], 0.2, over=0.5),
        _run(2.0, [inf, inf], 0.3),
        _run(4.0, [0.0, 2.0], 0.1),
    ]
    s = robustness.summarise(runs)
    assert s["rmse_median_deg"] == 3.0
    assert s["rmse_p10_deg"] == pytest.approx(1.4) and s["rmse_p90_deg"] == pytest.approx(4.6)
    assert s["worst_steady_error_deg"] == 0.7
    assert s["steps_settled"] == pytest.approx(0.7) and s["plants_all_settled"] == pytest.approx(0.6)
    assert s["plants_over_T_max"] == pytest.approx(0.2) and s["worst_time_over_T_max_s"] == 0.5


def test_study_runs_each_drawn_plant():
    """Each plant's own wire resistance r_e: PID's energy ∑V²/R dt and RMSE differ per plant."""
    plants = robustness.draw_plants(2, seed=1)
    runs = robustness.run_study(["pid"], plants, "step-up", scale=0.1, workers=1, progress=str)
    assert list(runs) == ["pid"] and len(runs["pid"]) == 2
    assert runs["pid"][0]["energy_J"] != runs["pid"][1]["energy_J"]
    assert runs["pid"][0]["rmse_deg"] != runs["pid"][1]["rmse_deg"]


@pytest.mark.slow
def test_study_on_the_pool_equals_a_serial_run():
    plants = robustness.draw_plants(2, seed=1)
    kw = {"scenario": "step-up", "scale": 0.1, "progress": lambda line: None}
    pooled = robustness.run_study(["lqr", "pid"], plants, workers=2, **kw)
    serial = robustness.run_study(["lqr", "pid"], plants, workers=1, **kw)
    assert list(pooled) == ["lqr", "pid"]
    for name in pooled:
        for a, b in zip(pooled[name], serial[name], strict=True):
            a.pop("wall_s"), b.pop("wall_s")
            assert a == b


def test_cli_writes_the_tables_and_the_plot(tmp_path, capsys):
    argv = ["benchmark", "--robustness", "2", "--scenario", "step-up", "--scale", "0.1", "--jobs", "1"]
    assert main([*argv, "--controllers", "pid", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "robustness.md").read_text()
    assert "--robustness 2" in md and "| pid |" in md and "lqr" not in md
    data = json.loads((tmp_path / "robustness.json").read_text())
    assert len(data["plants"]) == 2 and len(data["runs"]["pid"]) == 2 and set(data["summary"]) == {"pid"}
    assert (tmp_path / "robustness.csv").read_text().startswith("controller,RMSE median °")
    assert (tmp_path / "robustness.png").stat().st_size > 0
    with pytest.raises(SystemExit) as exc:
        main(["benchmark", "--robustness", "0"])
    assert exc.value.code == 2 and "an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*argv, "--scenario", "step-up,staircase", "--out", str(tmp_path)])
    assert "runs one scenario" in capsys.readouterr().err
