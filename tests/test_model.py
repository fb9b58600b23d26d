"""The plant model: its plant vector, its terms against hand-computed values, its Jacobian."""

import math

import numpy as np
import pytest

from sma_gym import SMAArmParams, model, model_terms
from sma_gym.model import (
    COOLING,
    HEATING,
    MARTENSITE,
    N_STATE,
    NO_BRANCH,
    OMEGA,
    SLOT,
    STRESS,
    TEMPERATURE,
    THETA,
)

P = SMAArmParams()
PLANT = P.plant_vector()


def test_plant_vector_holds_the_named_quantities():
    area_r = math.pi * 0.51e-3**2 / 4 * 6.0e-3
    expected = {
        "INV_R": 1 / (4.3 * 0.30),
        "AREA_R": area_r,
        "GRAVITY_MOMENT": 0.030 * 9.81 * 0.15,
        "A_A": math.pi / 10.0,
        "A_M": math.pi / 10.0,
        "TRANSFORMATION": -1.12e9,
        "DAMPING": 0.03,
        "INV_HEAT_CAP": 1 / (6450 * math.pi * 0.51e-3**2 / 4 * 0.30 * 837.4),
    }
    for name, value in expected.items():
        assert PLANT[getattr(SLOT, name)] == pytest.approx(value, rel=1e-12), name
    assert PLANT.shape == (model.N_PLANT,)
    # a field lands in its own slot only
    changed = SMAArmParams(k_s=0.2).plant_vector() != PLANT
    assert np.flatnonzero(changed).tolist() == [SLOT.K_S]


def test_each_band_sets_its_own_phase_constant():
    """docs/model.md §2: a_A = π/(A_f − A_s°) from the heating band, a_M = π/(M_s − M_f) from the
    cooling band. Unequal bands (10 °C heating, 8 °C cooling) tell them apart; the values are
    written out: π/10 = 0.3141592653589793, π/8 = 0.39269908169872414."""
    p = SMAArmParams(M_s=50.0, M_f=42.0).plant_vector()  # A_s0, A_f: 68, 78 °C
    assert p[SLOT.A_A] == pytest.approx(0.3141592653589793, rel=1e-15)
    assert p[SLOT.A_M] == pytest.approx(0.39269908169872414, rel=1e-15)
    # σ/C = 1.03e8/10.3e6 = 10 °C: φ_A = a_A (83 − 68 − 10) = π/2, φ_M = a_M (56 − 42 − 10) = π/2
    assert model_terms.phase_heating(83.0, 1.03e8, p) == pytest.approx(1.5707963267948966, rel=1e-15)
    assert model_terms.phase_cooling(56.0, 1.03e8, p) == pytest.approx(1.5707963267948966, rel=1e-15)
    # at φ = π/2: heating −½ ξ_M a_A = −0.3 π/10, cooling −½ (1 − ξ_A) a_M = −0.4 π/8
    assert model.heating_slope(math.pi / 2, 0.6, p) == pytest.approx(-0.09424777960769379, rel=1e-14)
    assert model.cooling_slope(math.pi / 2, 0.2, p) == pytest.approx(-0.15707963267948966, rel=1e-14)


def test_terms_against_hand_values():
    # 5 V on 1.29 Ω: 19.38 W; at 100 °C: (20 + 1e-3·100²) W/(m² K) · π d l0 · 75 K
    assert model.joule_heating(5.0, PLANT) == pytest.approx(25 / 1.29, rel=1e-12)
    assert model_terms.convective_loss(100.0, PLANT) == pytest.approx(30.0 * math.pi * 0.51e-3 * 0.30 * 75.0)
    # the cold equilibrium is a rest point: no torque, no heating at 0 V
    x = P.cold_state()
    r = model.rates(*x[:MARTENSITE], 0.0, NO_BRANCH, 0.0, PLANT)
    assert r[OMEGA] == pytest.approx(0.0, abs=1e-9)
    assert r[TEMPERATURE] == 0.0
    # a slack wire pulls nothing: ω̇ is the load torque over J
    r = model.rates(0.3, 0.0, 25.0, -5e6, 0.0, NO_BRANCH, 0.0, PLANT)
    load = 0.030 * 9.81 * 0.15 * math.cos(0.3) + 0.10 * (0.3 + 1.16)
    assert r[OMEGA] == pytest.approx(-load / 5.25e-4, rel=1e-12)


def test_each_term_is_compiled_from_its_one_source():
    for name in (
        "heat_rate",
        "convective_loss",
        "angular_acceleration",
        "elastic_stress_rate",
        "heating_slope",
    ):
        assert getattr(model, name).py_func.__code__ is getattr(model_terms, name).__code__


def _states():
    """(state, V, branch, memory): off every branch, inside each band both ways, a slack wire."""
    return [
        (np.array([-0.2, 0.1, 40.0, 9e7, 1.0]), 2.0, NO_BRANCH, 0.0),
        (np.array([-0.2, 0.05, 80.0, 1.0e8, 0.6]), 4.5, HEATING, 0.9),
        (np.array([0.1, -0.02, 60.0, 1.2e8, 0.4]), 0.3, COOLING, 0.2),
        (np.array([0.1, -0.3, 60.0, 1.2e8, 0.4]), 4.0, COOLING, 0.2),  # heating: the branch is held off
        (np.array([0.4, 0.2, 30.0, -1e6, 0.0]), 1.0, NO_BRANCH, 0.0),
    ]


@pytest.mark.parametrize("case", range(5))
def test_jacobian_matches_finite_differences(case):
    x, V, branch, memory = _states()[case]
    plant = PLANT
    A, B = np.empty((N_STATE, N_STATE)), np.empty(N_STATE)
    model.jacobian(x, V, branch, memory, plant, A, B)

    def f(y, volts):
        return np.array(
            model.rates(y[THETA], y[OMEGA], y[TEMPERATURE], y[STRESS], volts, branch, memory, plant)
        )

    scale = np.array([1e-6, 1e-6, 1e-5, 1.0, 1e-6])
    for j in range(N_STATE):
        dx = np.zeros(N_STATE)
        dx[j] = scale[j]
        column = (f(x + dx, V) - f(x - dx, V)) / (2 * scale[j])
        row_scale = np.abs(A).max(axis=1)
        assert np.all(np.abs(A[:, j] - column) <= 1e-6 * np.abs(column) + 1e-9 * row_scale), (
            j,
            A[:, j],
            column,
        )
    dV = 1e-6
    np.testing.assert_allclose(2 * V * B, (f(x, V + dV) - f(x, V - dV)) / (2 * dV), rtol=1e-6, atol=1e-12)
    if branch != NO_BRANCH and case != 3:
        assert A[MARTENSITE, TEMPERATURE] != 0.0  # the branch is really active in these cases
