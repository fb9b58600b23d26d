"""SMAArmParams: defaults of MODEL.md §4, derived quantities, validation."""

import dataclasses
import math

import pytest

from sma_gym import SMAArmParams
from sma_gym.params import as_params


def test_defaults_and_derived_quantities():
    p = SMAArmParams()
    assert p.resistance == pytest.approx(1.29)
    assert p.cross_section == pytest.approx(math.pi * 0.51e-3**2 / 4)
    assert p.wire_mass == pytest.approx(6450 * p.cross_section * 0.30)
    assert p.surface_area == pytest.approx(math.pi * 0.51e-3 * 0.30)
    assert p.sigma_cold == pytest.approx(99.9e6, rel=1e-3)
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
