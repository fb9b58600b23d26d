"""SMAArmParams: defaults, derived quantities, validation; what RK4 can integrate; start states."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from sma_gym import SMAArmEnv, SMAArmParams, physics, statics
from sma_gym._coerce import FieldError
from sma_gym.params import as_params


def test_defaults_and_derived_quantities():
    """Hand-computed from the defaults d = 0.51 mm, l0 = 0.30 m, r_e = 4.3 Ω/m, ρ = 6450 kg/m³,
    m_load = 0.030 kg, r_load = 0.15 m, k_s = 0.10 N·m/rad, θ_s0 = −1.16 rad, θ_cold = −0.35 rad,
    r = 6 mm."""
    p = SMAArmParams()
    assert p.resistance == pytest.approx(1.29)  # 4.3 Ω/m · 0.30 m
    # A = π d²/4 = π · 2.601e-7 / 4 = 8.17128e-7 / 4 = 2.04282e-7 m²
    assert p.cross_section == pytest.approx(2.04282e-7, rel=1e-5)
    # m = ρ A l0 = 6450 · 2.04282e-7 · 0.30 = 1.317619e-3 · 0.30 = 3.95286e-4 kg
    assert p.wire_mass == pytest.approx(3.95286e-4, rel=1e-5)
    # A_c = π d l0 = π · 1.53e-4 = 4.80664e-4 m²
    assert p.surface_area == pytest.approx(4.80664e-4, rel=1e-5)
    # τ(θ_cold) = m_load g r_load cos(−0.35) + k_s (−0.35 + 1.16)
    #           = 0.044145 · 0.939373 + 0.10 · 0.81 = 0.0414686 + 0.081 = 0.1224686 N·m
    # σ_cold = τ / (A r) = 0.1224686 / (2.04282e-7 · 6e-3) = 0.1224686 / 1.225692e-9 = 99.918 MPa
    assert p.sigma_cold == pytest.approx(99.918e6, rel=1e-5)
    assert p.V_max / p.resistance == pytest.approx(3.9, abs=0.05)  # 5 V → 3.9 A
    assert p.Omega == pytest.approx(-1.12e9)


def test_frozen_and_replace():
    p = SMAArmParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.h0 = 40.0
    q = p.replace(h0=40.0)
    assert q.h0 == 40.0 and p.h0 == 20.0
    assert dataclasses.replace(p, k_s=0.2).k_s == 0.2


def test_every_field_is_documented_with_a_unit():
    doc = SMAArmParams.__doc__
    for f in dataclasses.fields(SMAArmParams):
        assert f"| {f.name}" in doc or f", {f.name}" in doc, f.name


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"d": 0.0}, "d must be > 0"),
        ({"h0": -1.0}, "h0"),
        ({"A_f": 60.0}, "A_f > A_s0"),
        ({"h0": 0.0, "h2": 0.0}, "convection"),
        ({"M_f": 60.0}, "M_s > M_f"),
        ({"Omega": 1e9}, "Omega"),
        ({"E": float("inf")}, "finite"),
        ({"J": "heavy"}, "real number"),
        ({"theta_s0": 5.0}, r"tension .* = -402.7 MPa, need > 0, finite \(theta_cold=-0.35, theta_s0=5.0"),
        ({"T_amb": -300.0}, r"T_amb must be above absolute zero \(-273.15 °C\), got -300.0"),
        ({"T_amb": 45.0}, "T_amb must be below M_f and A_s0.*T_amb=45.0, M_f=42.0"),
        ({"T_amb": 70.0}, "T_amb must be below M_f and A_s0"),
        ({"T_max": 25.0}, "T_max must be above T_amb, got T_max=25.0, T_amb=25.0"),
        ({"T_max": 20.0, "T_amb": 21.0}, "T_max must be above T_amb"),
        ({"theta_cold": 3.5}, r"theta_cold must be in \(-pi, pi\)"),
    ],
)
def test_validation_names_the_value(changes, match):
    with pytest.raises((ValueError, TypeError), match=match):
        SMAArmParams(**changes)


def test_as_params():
    assert as_params(None) == SMAArmParams()
    assert as_params({"h0": 40}).h0 == 40.0
    with pytest.raises(ValueError, match="unknown"):
        as_params({"h00": 40})
    with pytest.raises(TypeError):
        as_params(3.0)


def test_validation_errors_carry_fields_and_a_rule():
    with pytest.raises(FieldError) as err:
        SMAArmParams(A_f=60.0)
    assert err.value.fields == ("A_s0", "A_f") and err.value.rule == "A_f > A_s0"
    with pytest.raises(FieldError) as err:
        SMAArmParams(d=-1.0)
    assert err.value.fields == ("d",)


def test_with_t_amb_just_below_m_f_cooling_still_ends_at_the_cold_state():
    """T_amb < M_f is why the cold start (ξ = 1) is where the plant returns after a full stroke."""
    p = SMAArmParams(T_amb=41.5)
    plant = p.plant_vector()
    x = p.cold_state()
    memories = physics.initial_memories(x, plant)
    physics.advance(x, memories, 5.0, 3000, 1e-3, plant)
    assert x[4] < 0.01
    physics.advance(x, memories, 0.0, 400_000, 1e-3, plant)
    assert x[4] > 1.0 - 1e-6 and x[0] == pytest.approx(p.theta_cold, abs=1e-3)


# Integrability ---------------------------------------------------------------------------------
LIMIT = statics.RK4_REAL_LIMIT / (statics.RK4_SAFETY * 1e-3)  # 1/s at sim_dt = 1 ms


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"c_s": 1.9}, r"\(b \+ c_s\)/J = 3676 1/s \(b=0.03, c_s=1.9, J=0.000525\) exceeds 1392 1/s"),
        ({"c_p": 0.008}, r"thermal mode .* = 5.1\d+e\+04 1/s at T = 333 °C .*c_p=0.008.* exceeds 1392 1/s"),
        ({"J": 1e-12}, r"\(b \+ c_s\)/J = 3e\+10 1/s .*J=1e-12\) exceeds 1392 1/s"),
        ({"J": 5e-7, "b": 0.0}, r"wire-arm mode .* = 199\d rad/s .*J=5e-07\) exceeds 1392 rad/s"),
        ({"A_f": 68.3}, r"band A_f - A_s0 = 0.3 °C .* at least 0.585\d °C"),
        ({"M_s": 42.05}, "band M_s - M_f"),
    ],
)
def test_what_rk4_cannot_integrate_is_refused_with_parameter_and_bound(changes, match):
    with pytest.raises(ValueError, match=match):
        SMAArmEnv(params=changes)
    with pytest.raises(ValueError, match=match):
        statics.check_integrable(SMAArmParams(**changes), 1e-3)


def test_a_smaller_sim_dt_integrates_what_1_ms_cannot():
    statics.check_integrable(SMAArmParams(c_s=1.9), 2.5e-4)
    SMAArmEnv(params={"c_s": 1.9}, sim_dt=2.5e-4)


def _final_state(params, h, seconds=1.0, volts=5.0):
    plant = params.plant_vector()
    x = params.cold_state()
    memories = physics.initial_memories(x, plant)
    physics.advance(x, memories, volts, round(seconds / h), h, plant)
    return x


def _goes_wrong(params, h, i, tol):
    """1 s at 5 V at step h is non-finite or its state ``x[i]`` is off the run at h/10 by ``tol``."""
    x, fine = _final_state(params, h), _final_state(params, h / 10)
    return not (np.isfinite(x).all() and abs(x[i] - fine[i]) < tol)


@pytest.mark.parametrize(
    ("field", "i", "tol", "rate_of", "check"),
    [
        ("c_s", 0, 0.01, lambda v: (0.03 + v) / 5.25e-4, lambda p: statics.check_integrable(p, 1e-3)),
        (
            "c_p",
            2,
            1.0,
            lambda v: statics._thermal_rate(SMAArmParams(c_p=v), 333.04),
            lambda p: statics._check_thermal(p, 1e-3, p.T_amb, statics.steady_temperature(5.0, p)),
        ),
    ],
)
def test_the_bound_sits_between_stable_and_unstable(field, i, tol, rate_of, check):
    """Just inside the refused bound the plant runs right; 1.1× past RK4's own limit it goes wrong.
    (A c_p that small is also refused for jumping the transformation bands.)"""
    from scipy.optimize import brentq

    def value_at(rate):
        return brentq(lambda v: rate_of(v) - rate, 1e-9, 1e3)

    inside = SMAArmParams(**{field: value_at(0.99 * LIMIT)})
    check(inside)
    assert not _goes_wrong(inside, 1e-3, i, tol)
    outside = SMAArmParams(**{field: value_at(1.1 * statics.RK4_REAL_LIMIT / 1e-3)})
    assert _goes_wrong(outside, 1e-3, i, tol)
    with pytest.raises(FieldError):
        check(outside)


def test_defaults_and_the_benchmark_mismatch_plants_are_integrable():
    from training.scenarios import MISMATCH, MISMATCH_FIELDS

    p = SMAArmParams()
    for signs in itertools.product((-1.0, 1.0), repeat=len(MISMATCH_FIELDS)):
        changes = zip(MISMATCH_FIELDS, signs, strict=True)
        q = p.replace(**{f: getattr(p, f) * (1 + MISMATCH * s) for f, s in changes})
        statics.check_integrable(q, 1e-3)
        low, high = statics.reachable_range(q, 0.05)
        assert low < high


# Equilibria with a long stroke -------------------------------------------------------------------
def test_equilibrium_bracket_holds_a_hot_angle_past_vertical():
    p = SMAArmParams(E=57.14e9, Omega=-1.4546e9, l0=0.3897, r=0.00472)  # stroke ≈ 2 rad
    hot = statics.hot_angle(p)
    assert hot > math.pi / 2
    theta = statics.equilibrium_angle(0.0, 100.0, p)
    residual = statics.constitutive_stress(theta, 0.0, 100.0, p) - p.holding_stress(theta)
    assert abs(residual) < 1e-2  # Pa
    assert statics.reachable_range(p, 0.05)[1] == pytest.approx(hot - 0.05)


def test_a_stroke_past_pi_is_a_clear_error():
    with pytest.raises(FieldError, match=r"hot angle .* outside \(-pi, pi\).*E, Omega|stroke"):
        statics.reachable_range(SMAArmParams(Omega=-3e9, r=3e-3), 0.05)


def test_equilibrium_angle_matches_the_old_bracket_on_defaults():
    p = SMAArmParams()
    assert statics.hot_angle(p) == pytest.approx(0.3822, abs=1e-4)
    assert statics.equilibrium_angle(1.0, p.T_amb, p) == pytest.approx(p.theta_cold, abs=1e-9)


# Start states ----------------------------------------------------------------------------------
def consistent(theta, T, xi):
    p = SMAArmParams()
    return [theta, 0.0, T, statics.constitutive_stress(theta, xi, T, p), xi]


@pytest.mark.parametrize(
    ("state", "match"),
    [
        ([0.0, 0.0, 25.0], "5 finite numbers"),
        (consistent(0.1, -280.0, 0.5), "absolute zero"),
        (consistent(0.1, 70.0, 1.5), r"ξ must be in \[0, 1\], got 1.5"),
        (consistent(0.1, 70.0, -0.1), r"ξ must be in \[0, 1\]"),
        (consistent(4.0, 70.0, 0.5), r"θ must be in \[-pi, pi\]"),
        ([0.1, 0.0, 70.0, 1.3e8, 0.4], r"σ = 130000000.0 Pa contradicts.* = 1216\d+\.\d+ Pa .*tol.* 1e\+03"),
        (consistent(0.1, 5e4, 0.5), "out of reach of the integrator: the thermal mode"),
        (["a", 0, 0, 0, 0], "5 finite numbers"),
    ],
)
def test_bad_start_states_are_refused(state, match):
    with pytest.raises(ValueError, match=match):
        SMAArmEnv().reset(seed=0, options={"state": state})


def test_a_state_on_the_law_is_accepted_within_the_tolerance():
    env = SMAArmEnv()
    x = consistent(0.1, 70.0, 0.4)
    for offset in (0.0, 999.0, -999.0):
        _, info = env.reset(seed=0, options={"state": [*x[:3], x[3] + offset, x[4]]})
        assert info["state"][3] == x[3] + offset
    with pytest.raises(ValueError, match="contradicts"):
        env.reset(seed=0, options={"state": [*x[:3], x[3] + 1.01e3, x[4]]})


def test_every_state_the_plant_reaches_is_a_valid_start_state():
    """RK4 keeps the integrated law (it is linear in the state) to rounding, ξ clipping included."""
    env = SMAArmEnv(task="steps", terminate_on_over_temperature=False)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    states = []
    for k in range(3000):
        volts = 5.0 if k % 700 < 150 else rng.uniform(0.0, 1.5)
        *_, info = env.step(np.array([volts], dtype=np.float32))
        states.append(info["state"])
    states = np.array(states)
    assert states[:, 4].min() < 1e-3 and states[:, 4].max() == 1.0  # the whole stroke, both ways
    p = env.episode_params
    drift = max(abs(x[3] - statics.constitutive_stress(x[0], x[4], x[2], p)) for x in states)
    assert drift < 1.0  # Pa, far inside the 1 kPa tolerance
    for x in states[::500]:
        env.reset(options={"state": x})
