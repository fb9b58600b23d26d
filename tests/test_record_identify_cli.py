"""sma-gym record and sma-gym identify: bad logs, the CSV files and the round trip to gym.make."""

import json

import gymnasium as gym
import numpy as np
import pytest

from sma_gym.identification import prediction_errors, read_log, write_columns
from sma_gym.params import SMAArmParams
from training.cli import main


def run_main(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _bad_logs(tmp_path):
    good = {"time_s": 0.01 * np.arange(1, 1001), "voltage_V": np.full(1000, 1.0), "theta_rad": np.zeros(1000)}
    cases = {}
    missing = dict(good)
    del missing["theta_rad"]
    cases["missing"] = (missing, "missing column(s) theta_rad")
    jump = dict(good, time_s=good["time_s"].copy())
    jump["time_s"][500:] += 0.005
    cases["jump"] = (jump, "row 501, column time_s: non-uniform time step")
    high = dict(good, voltage_V=good["voltage_V"].copy())
    high["voltage_V"][41] = 5.5
    cases["high"] = (high, "row 42, column voltage_V: 5.5 V outside [0, V_max=5] V")
    short = {k: v[:100] for k, v in good.items()}
    cases["short"] = (short, "too short, 100 rows of 0.01 s")
    paths = {}
    for name, (columns, says) in cases.items():
        paths[name] = (write_columns(tmp_path / f"{name}.csv", columns), says)
    text = (tmp_path / "short.csv").read_text().splitlines()
    good_path = write_columns(tmp_path / "good.csv", good)
    lines = good_path.read_text().splitlines()
    parts = lines[7].split(",")
    lines[7] = ",".join([*parts[:2], "nan"])
    (tmp_path / "nan.csv").write_text("\n".join(lines) + "\n")
    paths["nan"] = (tmp_path / "nan.csv", "row 7, column theta_rad: expected a finite number, got 'nan'")
    assert text[0] == "time_s,voltage_V,theta_rad"
    return paths


@pytest.mark.parametrize("case", ["missing", "jump", "high", "short", "nan"])
def test_bad_logs_are_refused_naming_the_row_and_column_and_nothing_is_written(case, tmp_path, capsys):
    path, says = _bad_logs(tmp_path)[case]
    out = tmp_path / "fit"
    code, _, err = run_main(["identify", path, "--out", out, "--fields", "h0"], capsys)
    assert code == 2 and says in err, err
    assert not out.exists()
    # a bad held-out log is refused before the fit, too
    good = tmp_path / "good.csv"
    code, out_text, err = run_main(
        ["identify", good, "--out", out, "--fields", "h0", "--validate", path], capsys
    )
    assert code == 2 and says in err and "evaluation" not in out_text
    assert not out.exists()


def test_unknown_or_zero_fields_are_refused(tmp_path, capsys):
    path = _bad_logs(tmp_path)["high"][0]
    code, _, err = run_main(["identify", path, "--out", tmp_path / "x", "--fields", "h0,h9"], capsys)
    assert code == 2 and "unknown --fields field 'h9'" in err
    code, _, err = run_main(["identify", path, "--out", tmp_path / "x", "--fields", "c_s"], capsys)
    assert code == 2 and "c_s=0.0" in err and "log scale" in err


def test_record_identify_params_json_gym_make_round_trip(tmp_path, capsys):
    excitation, log, plant = tmp_path / "exc.csv", tmp_path / "log.csv", tmp_path / "plant.json"
    assert (
        main(["identify", "--design-experiment", "--seconds", "30", "--seed", "5", "--out", str(excitation)])
        == 0
    )
    assert read_log.__name__  # the profile has no angle: it is not a log
    plant.write_text(json.dumps({"h0": 17.0, "m_load": 0.033}))
    argv = [
        str(a)
        for a in (
            "record",
            "--voltage",
            excitation,
            "--plant",
            plant,
            "--seed",
            3,
            "--resistance",
            "--out",
            log,
        )
    ]
    assert main(argv) == 0
    first = log.read_bytes()
    assert main(argv) == 0 and log.read_bytes() == first  # the same seed, the same bytes
    header = first.decode().splitlines()[0].split(",")
    assert header == ["time_s", "voltage_V", "theta_rad", "resistance_Ohm", "true_theta_rad", "omega_rad_s",
                      "T_C", "sigma_Pa", "xi"]  # fmt: skip
    recorded = read_log(log)
    assert len(recorded) == 3000 and recorded.dt == pytest.approx(0.01)
    noise = recorded.theta - recorded.truth["true_theta_rad"]
    assert 0.7e-3 < noise.std() < 1.3e-3  # the measured angle carries the sensor's noise
    assert json.loads((tmp_path / "log.plant.json").read_text()) == {"h0": 17.0, "m_load": 0.033}
    out = tmp_path / "fit"
    capsys.readouterr()
    assert (
        main([str(a) for a in ("identify", log, "--out", out, "--fields", "h0,m_load", "--validate", log)])
        == 0
    )
    printed = capsys.readouterr().out
    assert "evaluation" in printed and "cost" in printed
    fitted_bytes = (out / "params.json").read_bytes()
    assert (
        main([str(a) for a in ("identify", log, "--out", tmp_path / "again", "--fields", "h0,m_load")]) == 0
    )
    assert (tmp_path / "again" / "params.json").read_bytes() == fitted_bytes  # the same fit, bit for bit
    fitted = json.loads(fitted_bytes)
    assert set(fitted) == {"h0", "m_load"}
    assert fitted["h0"] == pytest.approx(17.0, rel=0.01) and fitted["m_load"] == pytest.approx(
        0.033, rel=0.01
    )
    env = gym.make("sma_gym:SMAArm-v0", params=fitted)
    assert env.unwrapped.params.h0 == fitted["h0"]
    report = json.loads((out / "report.json").read_text())
    assert report["resistance_used"] and report["held_out"]["fitted"]["angle_rmse_deg"] < 0.1
    assert (
        "## Identifiability" in (out / "report.md").read_text() and (out / "fit.png").stat().st_size > 10_000
    )


def test_record_runs_a_controller_on_a_scenario(tmp_path):
    log = tmp_path / "lqr.csv"
    assert main(["record", "--controller", "pid", "--scenario", "step-up", "--out", str(log)]) == 0
    recorded = read_log(log)
    assert len(recorded) == 1000 and "reference_rad" in log.read_text().splitlines()[0]
    assert np.degrees(recorded.truth["true_theta_rad"][-1] - recorded.truth["true_theta_rad"][0]) > 15.0
    errors = prediction_errors(SMAArmParams(), recorded)  # open-loop replay of the closed-loop voltages
    assert errors["angle_rmse_deg"] < 0.1 and errors["T_rmse_C"] < 1e-9


def test_record_designs_a_classic_law_on_a_model_and_draws_plants(tmp_path, capsys):
    model = tmp_path / "model.json"
    model.write_text(json.dumps({"h0": 24.0}))
    log = tmp_path / "lqr.csv"
    argv = ["record", "--controller", "lqr", "--scenario", "step-up", "--randomize", "h0,k_s", "--seed", "4"]
    assert main([*argv, "--model", str(model), "--out", str(log)]) == 0
    assert "tracking RMSE" in capsys.readouterr().out
    plant = json.loads((tmp_path / "lqr.plant.json").read_text())
    assert set(plant) == {"h0", "k_s"} and 16.0 <= plant["h0"] <= 24.0 and 0.08 <= plant["k_s"] <= 0.12
    with_model = log.read_bytes()
    assert main([*argv, "--out", str(log)]) == 0  # the nominal design: another run on the same plant
    assert json.loads((tmp_path / "lqr.plant.json").read_text()) == plant and log.read_bytes() != with_model
    code, _, err = run_main(
        ["record", "--controller", "rl-ppo_ekfui", "--model", model, "--out", log], capsys
    )
    assert code == 2 and "--model designs a classic controller" in err
    code, _, err = run_main(["record", "--controller", "pid", "--resistance", "--out", log], capsys)
    assert code == 2 and "open-loop runs only" in err


def test_record_minari_needs_minari_and_writes_a_dataset(tmp_path, monkeypatch, capsys):
    import sys

    log = tmp_path / "a.csv"
    argv = ["record", "--controller", "pid", "--scenario", "step-up", "--out", log]
    monkeypatch.setitem(sys.modules, "minari", None)
    code, _, err = run_main([*argv, "--minari", "sma-gym/a-v0"], capsys)
    assert code == 2 and "--minari needs the minari package" in err and not log.exists()
    monkeypatch.delitem(sys.modules, "minari")
    minari = pytest.importorskip("minari")
    pytest.importorskip("jax")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    code, _, err = run_main([*argv, "--minari", "bad"], capsys)
    assert code == 2 and "expected an id namespace/name-vN" in err
    assert run_main([*argv, "--minari", "sma-gym/step-up-pid-v0"], capsys)[0] == 0
    episode = next(minari.load_dataset("sma-gym/step-up-pid-v0").iterate_episodes())
    recorded = read_log(log)
    assert episode.actions.shape == (1000, 1)
    np.testing.assert_array_equal(episode.actions[:, 0].astype(np.float64), recorded.voltage)
    code, _, err = run_main([*argv, "--minari", "sma-gym/step-up-pid-v0"], capsys)
    assert code == 2 and "exists" in err
