"""sma_gym.identification: the replay, the excitation design, the fit and its identifiability."""

import math
import time

import gymnasium as gym
import numpy as np
import pytest

from sma_gym.identification import (
    COLLINEARITY_LIMIT,
    ExperimentLog,
    design_experiment,
    draw_plant,
    fit,
    prediction_errors,
    simulate,
)
from sma_gym.params import SMAArmParams


def _log(params, voltage, dt=0.01, seed=0, resistance=False) -> ExperimentLog:
    """A log of ``voltage`` on ``params`` with the env's sensor noise (1 mrad, 2 mΩ)."""
    rng = np.random.default_rng(seed)
    states = simulate(params, voltage, dt)
    theta = states[:, 0] + 1e-3 * rng.standard_normal(len(voltage))
    r = params.wire_resistance(1.0) + 2e-3 * rng.standard_normal(len(voltage)) if resistance else None
    time_ = dt * np.arange(1, len(voltage) + 1)
    return ExperimentLog(time_, voltage, theta, dt, r, {"T_C": states[:, 2]})


def test_replay_equals_the_env_bit_for_bit():
    p = SMAArmParams().replace(h0=25.0, k_s=0.09)
    _, voltage = design_experiment(8.0, seed=3)
    env = gym.make("sma_gym:SMAArm-v0", params=p, task="hold", terminate_on_over_temperature=False)
    env.reset(seed=0)
    states = [env.step(np.array([v]))[4]["state"] for v in voltage]
    np.testing.assert_array_equal(np.array(states), simulate(p, voltage, 0.01))


def test_designed_experiment_crosses_both_branches_below_T_max_and_is_seeded():
    p = SMAArmParams()
    t, v = design_experiment(150.0, seed=0)
    states = simulate(p, v, 0.01)
    assert (
        t.shape == v.shape == (15000,) and t[0] == pytest.approx(0.01) and np.all((v >= 0) & (v <= p.V_max))
    )
    assert states[:, 2].max() < p.T_max
    xi = states[:, 4]
    assert xi.min() < 0.01  # the heating branch run through to austenite
    after = np.flatnonzero(xi < 0.01)[0]
    assert xi[after:].max() > 0.99  # and the cooling branch back to martensite afterwards
    assert (v == 0).mean() > 0.4 and len(np.unique(v)) > 5  # cool-downs and varied levels
    again = design_experiment(150.0, seed=0)[1]
    assert again.tobytes() == v.tobytes()
    assert not np.array_equal(design_experiment(150.0, seed=1)[1], v)


def test_two_fields_are_recovered_from_a_short_log():
    truth = SMAArmParams().replace(h0=23.0, k_s=0.088)
    _, voltage = design_experiment(40.0, seed=2)
    log = _log(truth, voltage)
    t0 = time.perf_counter()
    result = fit(log, ("h0", "k_s"))
    assert time.perf_counter() - t0 < 20.0
    assert result.params.h0 == pytest.approx(23.0, rel=0.01)
    assert result.params.k_s == pytest.approx(0.088, rel=0.01)
    assert result.nominal_rmse_deg > 1.0 and result.rmse_deg < 0.07  # the sensor noise is 0.057°
    for f, lo, hi in zip(result.fields, result.ci_low, result.ci_high, strict=True):
        assert lo < getattr(result.params, f) < hi
    assert sorted(result.identified()) == ["h0", "k_s"]


def test_the_thermal_fields_combine_without_a_resistance_and_separate_with_it():
    # V²/R and h A (T − T_amb) over m c_p: from the angle alone only two products of h0, c_p, r_e
    truth = SMAArmParams().replace(h0=22.0, c_p=900.0, r_e=4.0)
    _, voltage = design_experiment(30.0, seed=4)
    fields = ("h0", "c_p", "r_e")
    angle_only = fit(_log(truth, voltage), fields)
    loose = angle_only.unidentified_directions()
    assert loose and loose[0][0] > COLLINEARITY_LIMIT and set(loose[0][1]) == set(fields)
    assert angle_only.identified() == []
    assert abs(angle_only.correlation[0, 2]) > 0.95
    with_r = fit(_log(truth, voltage, resistance=True), fields)
    assert with_r.used_resistance and with_r.params.r_e == pytest.approx(4.0, rel=1e-3)
    assert "r_e" in with_r.identified()
    assert with_r.params.c_p == pytest.approx(900.0, rel=0.01)


@pytest.mark.slow
def test_a_fit_on_an_unseen_plant_predicts_a_held_out_profile(tmp_path):
    # plants the project has not seen: the six default fields drawn within ±20 %
    nominal = SMAArmParams()
    fields = ("h0", "c_p", "r_e", "k_s", "m_load", "b")
    for seed in (11, 12):
        truth = draw_plant(fields, 0.2, seed)
        log = _log(truth, design_experiment(150.0, seed=0)[1], seed=seed)
        t0 = time.perf_counter()
        result = fit(log, fields)
        assert time.perf_counter() - t0 < 300.0
        held_out = _log(truth, design_experiment(150.0, seed=1)[1], seed=seed + 100)
        fitted, base = prediction_errors(result.params, held_out), prediction_errors(nominal, held_out)
        assert fitted["angle_rmse_deg"] <= 0.5 and fitted["T_rmse_C"] <= 3.0
        assert base["angle_rmse_deg"] > 2.0 and base["T_rmse_C"] > 3.0
        assert fitted["observer_T_rmse_C"] < base["observer_T_rmse_C"]
        assert math.isfinite(result.rmse_deg)
