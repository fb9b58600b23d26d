"""The plant against the figures of docs/model.md §5 (default parameters, h0 = 20)."""

import numpy as np
import pytest

from sma_gym import physics, statics
from sma_gym.params import SMAArmParams
from sma_gym.quasi_static import quasi_static_loop, stroke_crossings

P = SMAArmParams()
PLANT = P.plant_vector()

STEADY = {0.5: 43.4, 0.8: 67.1, 1.0: 84.4, 1.2: 101.6, 1.5: 126.1, 2.0: 163.3, 3.0: 227.4, 5.0: 333.0}


def simulate(voltages, x=None, dt=0.01, sim_dt=1e-3, params=P):
    """Run the plant over a sequence of per-control-step voltages; return states and ξ̇ rates."""
    plant = params.plant_vector()
    x = params.cold_state() if x is None else np.array(x, dtype=float)
    memories = physics.initial_memories(x, plant)
    n_sub = round(dt / sim_dt)
    states, rates = [], []
    for v in voltages:
        rates.append(physics.advance(x, memories, float(v), n_sub, dt / n_sub, plant))
        states.append(x.copy())
    return np.array(states), np.array(rates)


@pytest.mark.parametrize("voltage", sorted(STEADY))
def test_steady_temperature_table(voltage):
    assert statics.steady_temperature(voltage, P) == pytest.approx(STEADY[voltage], abs=1.0)
    # the simulated plant settles there too (30 thermal time constants of ≈ 34 s at most)
    x = P.cold_state()
    memories = physics.initial_memories(x, PLANT)
    physics.advance(x, memories, voltage, 1_000_000, 1e-3, PLANT)
    assert x[2] == pytest.approx(STEADY[voltage], abs=1.0)


def test_holding_voltage_inverts_steady_temperature():
    for T in (40.0, 80.0, 150.0):
        assert statics.steady_temperature(statics.holding_voltage(T, P), P) == pytest.approx(T, abs=1e-6)


@pytest.fixture(scope="module")
def major_loop():
    return quasi_static_loop(P)


def test_quasi_static_loop_end_points(major_loop):
    assert major_loop.theta[0] == pytest.approx(-0.350, abs=0.005)
    assert major_loop.sigma[0] == pytest.approx(99.9e6, abs=0.2e6)
    i_hot = np.argmax(major_loop.theta)
    assert major_loop.theta[i_hot] == pytest.approx(0.388, abs=0.005)
    assert major_loop.sigma[i_hot] == pytest.approx(160e6, abs=1.5e6)
    assert np.degrees(major_loop.theta.max() - major_loop.theta[0]) == pytest.approx(42.0, abs=1.0)
    assert major_loop.theta[-1] == pytest.approx(-0.350, abs=0.005)  # back cold, no drift


def test_quasi_static_loop_crossings_and_width(major_loop):
    c = stroke_crossings(major_loop)
    np.testing.assert_allclose(c["heating"], [80.2, 85.8, 91.0], atol=1.0)
    np.testing.assert_allclose(c["cooling"], [54.3, 59.8, 65.1], atol=1.0)
    assert c["heating"][1] - c["cooling"][1] == pytest.approx(26.0, abs=1.0)


def test_branches_are_monotone(major_loop):
    up = major_loop.theta[major_loop.heating]
    down = major_loop.theta[~major_loop.heating]
    assert np.all(np.diff(up) > -1e-5)
    assert np.all(np.diff(down) < 1e-5)


def test_minor_loop_neither_jumps_nor_leaves_envelope(major_loop):
    minor = quasi_static_loop(P, T_reverse=86.0, T_bottom=56.0, T_top=110.0)
    assert np.max(np.abs(np.diff(minor.theta))) < 2e-3  # no jump at the reversals (rad per 10 ms)
    heat = major_loop.heating
    order_h = np.argsort(major_loop.temperature[heat])
    order_c = np.argsort(major_loop.temperature[~heat])
    lower = np.interp(
        minor.temperature, major_loop.temperature[heat][order_h], major_loop.theta[heat][order_h]
    )
    upper = np.interp(
        minor.temperature, major_loop.temperature[~heat][order_c], major_loop.theta[~heat][order_c]
    )
    assert np.all(minor.theta >= lower - 5e-3)
    assert np.all(minor.theta <= upper + 5e-3)
    # it is a real minor loop: after the reversal at 86 °C the arm came down but not to the cold end
    i_rev = np.argmax(~minor.heating)
    assert minor.theta[i_rev] > -0.1
    assert minor.theta[~minor.heating].min() > minor.theta[0] + 0.05


def test_converges_as_sim_dt_shrinks():
    profile = np.r_[np.full(100, 5.0), np.full(200, 1.05), np.full(300, 0.0), np.full(100, 3.0)]
    coarse, _ = simulate(profile, sim_dt=1e-3)
    fine, _ = simulate(profile, sim_dt=0.25e-3)
    assert np.max(np.abs(coarse[:, 0] - fine[:, 0])) < 2e-3  # rad
    assert np.max(np.abs(coarse[:, 2] - fine[:, 2])) < 0.05  # °C
    assert np.max(np.abs(coarse[:, 3] - fine[:, 3])) < 2e6  # Pa
    assert np.max(np.abs(coarse[:, 4] - fine[:, 4])) < 5e-3


def test_mechanical_mode_frequency_and_damping():
    def f(x):
        return np.array(physics.rates(x[0], x[1], P.T_amb, x[2], 0.0, physics.NO_BRANCH, 0.0, PLANT))[
            [0, 1, 3]
        ]

    x0 = np.array([P.theta_cold, 0.0, P.sigma_cold])
    steps = np.array([1e-6, 1e-5, 1e2])
    jac = np.column_stack(
        [(f(x0 + s * e) - f(x0 - s * e)) / (2 * s) for s, e in zip(steps, np.eye(3), strict=True)]
    )
    lam = np.linalg.eigvals(jac)
    lam = lam[np.abs(lam.imag) > 0][0]
    assert abs(lam) == pytest.approx(61.0, abs=1.5)  # rad/s
    assert -lam.real / abs(lam) == pytest.approx(0.47, abs=0.02)


def test_static_stroke_voltages():
    assert statics.steady_temperature(0.92, P) == pytest.approx(P.A_s0 + P.sigma_cold / P.C_A, abs=1.0)
    t_finish = P.A_f + statics.equilibrium_stress(0.0, 93.5, P) / P.C_A
    assert statics.steady_temperature(1.10, P) == pytest.approx(t_finish, abs=1.0)


def test_transformation_rates_and_cooling_time():
    _, rates = simulate(np.full(300, 5.0))
    assert np.max(np.abs(rates)) == pytest.approx(4.0, abs=0.5)
    hot, _ = simulate(np.full(6000, 1.15))
    states, rates = simulate(np.zeros(3000), x=hot[-1])
    half = 0.5 * (hot[-1, 0] + P.theta_cold)
    seconds_to_half = (np.argmax(states[:, 0] <= half) + 1) * 0.01
    assert seconds_to_half == pytest.approx(20.0, abs=3.0)
    assert np.max(np.abs(rates)) == pytest.approx(0.1, abs=0.03)


def test_stress_stays_consistent_with_integral_constitutive_law():
    """σ − σ_c = −E (r/l0)(θ − θ_c) + Ω (ξ − 1) + Θ (T − T_amb), also through ξ clipping."""
    states, _ = simulate(np.r_[np.full(150, 5.0), np.zeros(300), np.full(100, 2.0)])
    th, T, sigma, xi = states[:, 0], states[:, 2], states[:, 3], states[:, 4]
    predicted = (
        P.sigma_cold - P.E * P.r / P.l0 * (th - P.theta_cold) + P.Omega * (xi - 1) + P.Theta * (T - P.T_amb)
    )
    np.testing.assert_allclose(sigma, predicted, atol=1e3)
