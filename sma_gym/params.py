"""Physical parameters of the SMA-wire arm (docs/model.md §4).

Source tags: [D] Dynalloy Flexinol datasheet TCF1140, [L] SMA literature (Elahinia &
Ashrafiuon 2002, Liang & Rogers 1990), [C] chosen for a 48 g arm on a 5 V supply.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sma_gym._coerce import ABSOLUTE_ZERO, FieldError, check_fields, coerce_dataclass
from sma_gym.model_terms import SLOT, load_torque, plant_vector, wire_resistance

__all__ = ["ABSOLUTE_ZERO", "PRESETS", "SMAArmParams", "as_params"]

POSITIVE_FIELDS = (
    "d", "l0", "rho", "c_p", "r_e", "resistivity_ratio", "C_A", "C_M", "E", "r", "J", "V_max", "sigma_max",
)  # fmt: skip

# Named parameter sets: field overrides of the defaults (docs/model.md §4 gives each source).
PRESETS: dict[str, dict[str, float]] = {
    "paper": {},  # the reconstruction of the paper's model: the defaults
    "flexinol-0.020-lt": {
        # Dynalloy TCF1140: resistivity 80 µΩ cm martensite, 100 µΩ cm austenite
        "resistivity_ratio": 100.0 / 80.0,
        # Dynalloy TCF1140: latent heat of transformation 5.78 cal/g
        "latent_heat": 5.78 * 4184.0,
        # fitted so that the wire relaxes in Dynalloy's cooling time of the 0.020" LT wire, 16.8 s
        # (sma_gym.quasi_static.relaxation_time: 16.8 s at h0 = 113, 27.0 s at the default 20)
        "h0": 113.0,
    },
}


@dataclass(frozen=True)
class SMAArmParams:
    """Parameters of the wire, the arm and the supply. SI units, temperatures in °C.

    | field | default | unit | source | meaning |
    |---|---|---|---|---|
    | d | 0.51e-3 | m | [D] | wire diameter (0.020") |
    | l0 | 0.30 | m | [C] | wire length |
    | rho | 6450 | kg/m³ | [D] | density |
    | c_p | 837.4 | J/(kg K) | [D] | specific heat |
    | r_e | 4.3 | Ω/m | [D] | resistance per length of the martensite wire, r_M (R = 1.29 Ω) |
    | resistivity_ratio | 1.0 | – | [C] | r_A/r_M, R(ξ) = l0 r_e (r_A/r_M + ξ (1 − r_A/r_M)); 1: constant R |
    | latent_heat | 0.0 | J/kg | [C] | latent heat L of the transformation (0: the paper's model) |
    | h0 | 20 | W/(m² K) | [L] | convection coefficient, constant part (40: "calibrated") |
    | h2 | 1e-3 | W/(m² K³) | [L] | convection, quadratic part: h = h0 + h2 T² (T in °C) |
    | T_amb | 25 | °C | [C] | ambient temperature |
    | A_s0, A_f | 68, 78 | °C | [D] | austenite start / finish at zero stress (LT alloy) |
    | M_s, M_f | 52, 42 | °C | [D] | martensite start / finish at zero stress |
    | C_A, C_M | 10.3e6 | Pa/°C | [L] | stress influence coefficients |
    | E | 75e9 | Pa | [L] | Young's modulus |
    | Omega | −1.12e9 | Pa | [L] | phase-transformation coefficient (−E ε0, ε0 ≈ 1.49 %) |
    | Theta | 0.55e6 | Pa/°C | [L] | thermoelastic coefficient |
    | r | 6.0e-3 | m | [C] | pulley radius |
    | J | 5.25e-4 | kg m² | [C] | arm inertia about the joint |
    | b | 0.03 | N m s/rad | [C] | joint viscous damping |
    | m_load, r_load | 0.030, 0.15 | kg, m | [C] | gravity load and its lever arm |
    | g | 9.81 | m/s² | | gravitational acceleration |
    | k_s | 0.10 | N m/rad | [C] | torsion-spring stiffness |
    | theta_s0 | −1.16 | rad | [C] | torsion-spring rest angle (preload) |
    | c_s | 0 | N m s/rad | [C] | torsion-spring damping |
    | theta_cold | −0.35 | rad | [C] | arm angle of the cold equilibrium (ξ = 1, T = T_amb) |
    | V_max | 5.0 | V | [C] | supply voltage |
    | T_max | 120 | °C | [C] | safety limit (Flexinol loses its memory when overheated) |
    | sigma_max | 172e6 | Pa | [D] | recommended maximum stress |

    The constructor refuses, with a `ValueError` (or `TypeError`) naming the fields and the
    bound: a non-finite or non-real field, a size ≤ 0 (sigma_max too), A_f ≤ A_s0, M_s ≤ M_f,
    Ω ≥ 0, T_amb at or below −273.15 °C or not below both M_f and A_s0 (the cold start must be
    fully martensitic),
    T_max ≤ T_amb, |theta_cold| ≥ π, and sigma_cold ≤ 0 (a wire in compression at the cold
    equilibrium). What RK4 at a given step can integrate is `sma_gym.statics.check_integrable`.

    Derived quantities (`resistance`, `wire_mass`, `surface_area`, `cross_section`, ...) are
    properties. `SMAArmParams().replace(h0=40.0)` gives a variant; `SMAArmParams.preset(name)` a
    named set (`PRESETS`: "paper", the defaults; "flexinol-0.020-lt", the wire's datasheet).
    """

    d: float = 0.51e-3
    l0: float = 0.30
    rho: float = 6450.0
    c_p: float = 837.4
    r_e: float = 4.3
    resistivity_ratio: float = 1.0
    latent_heat: float = 0.0
    h0: float = 20.0
    h2: float = 1e-3
    T_amb: float = 25.0
    A_s0: float = 68.0
    A_f: float = 78.0
    M_s: float = 52.0
    M_f: float = 42.0
    C_A: float = 10.3e6
    C_M: float = 10.3e6
    E: float = 75e9
    Omega: float = -1.12e9
    Theta: float = 0.55e6
    r: float = 6.0e-3
    J: float = 5.25e-4
    b: float = 0.03
    m_load: float = 0.030
    r_load: float = 0.15
    g: float = 9.81
    k_s: float = 0.10
    theta_s0: float = -1.16
    c_s: float = 0.0
    theta_cold: float = -0.35
    V_max: float = 5.0
    T_max: float = 120.0
    sigma_max: float = 172e6

    def __post_init__(self) -> None:
        check_fields(
            self,
            "SMAArmParams",
            positive=POSITIVE_FIELDS,
            nonnegative=("h0", "h2", "b", "m_load", "r_load", "g", "k_s", "c_s", "latent_heat"),
        )
        for ok, fields, rule, message in self._order_rules():
            _require(ok, fields, rule, message)
        sizes = ("d", "r", "l0", "rho", "c_p", "r_e")
        values = ", ".join(f"{n}={getattr(self, n)}" for n in sizes)
        _require(
            min(self.cross_section * self.r, self.heat_capacity, self.resistance) > 0, sizes,
            "wire sizes representable", f"the wire's A r, m_w c_p or R underflows to 0 for {values}",
        )  # fmt: skip
        _require(
            0 < self.sigma_cold < math.inf,
            ("theta_cold", "theta_s0", "k_s", "m_load", "r_load", "g", "d", "r"),
            "sigma_cold > 0",
            "the wire must be in tension at the cold equilibrium: sigma_cold = (m_load g r_load cos "
            f"theta_cold + k_s (theta_cold - theta_s0))/(A r) = {self.sigma_cold / 1e6:.4g} MPa, "
            "need > 0, finite "
            f"(theta_cold={self.theta_cold}, theta_s0={self.theta_s0}, k_s={self.k_s}, m_load={self.m_load}, "
            f"d={self.d}, r={self.r})",
        )  # fmt: skip

    def _order_rules(self) -> list[tuple[bool, tuple[str, ...], str, str]]:
        """(holds, fields, rule, message) for the sign and ordering conditions, checked in order.

        The cold equilibrium is fully martensitic at T_amb: T_amb < M_f (and < A_s0) holds it for
        every tensile stress, since stress only raises the transformation temperatures. T_max need
        only lie above T_amb: below A_f + σ/C_A (≈ 93 °C) it cuts the top of the stroke off.
        """
        p = self
        return [
            (p.h0 + p.h2 > 0, ("h0", "h2"), "h0 + h2 > 0",
             f"the wire needs some convection: h0 + h2 > 0, got h0={p.h0}, h2={p.h2}"),
            (p.A_f > p.A_s0, ("A_s0", "A_f"), "A_f > A_s0",
             f"need A_f > A_s0, got A_s0={p.A_s0}, A_f={p.A_f}"),
            (p.M_s > p.M_f, ("M_f", "M_s"), "M_s > M_f", f"need M_s > M_f, got M_f={p.M_f}, M_s={p.M_s}"),
            (p.Omega < 0, ("Omega",), "Omega < 0", f"Omega must be < 0 (the wire contracts), got {p.Omega}"),
            (p.T_amb > ABSOLUTE_ZERO, ("T_amb",), "T_amb > -273.15",
             f"T_amb must be above absolute zero ({ABSOLUTE_ZERO} °C), got {p.T_amb}"),
            (p.T_amb < min(p.M_f, p.A_s0), ("T_amb", "M_f", "A_s0"), "T_amb < M_f, A_s0",
             f"T_amb must be below M_f and A_s0 (the cold start is fully martensitic), got T_amb={p.T_amb}, "
             f"M_f={p.M_f}, A_s0={p.A_s0}"),
            (p.T_max > p.T_amb, ("T_max", "T_amb"), "T_max > T_amb",
             f"T_max must be above T_amb, got T_max={p.T_max}, T_amb={p.T_amb}"),
            (-math.pi < p.theta_cold < math.pi, ("theta_cold",), "theta_cold in (-pi, pi)",
             f"theta_cold must be in (-pi, pi) rad, got {p.theta_cold}"),
        ]  # fmt: skip

    @classmethod
    def preset(cls, name: str, **changes: float) -> SMAArmParams:
        """The named parameter set of ``PRESETS`` (docs/model.md §4), with ``changes`` on top."""
        if name not in PRESETS:
            raise ValueError(f"unknown SMAArmParams preset {name!r}; known: {', '.join(sorted(PRESETS))}")
        return cls(**{**PRESETS[name], **changes})

    def replace(self, **changes: float) -> SMAArmParams:
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    # Derived quantities --------------------------------------------------------------------
    @property
    def cross_section(self) -> float:
        """Wire cross-section π d²/4 (m²)."""
        return math.pi * self.d * self.d / 4.0

    @property
    def resistance(self) -> float:
        """Whole-wire electrical resistance of the martensite wire, r_e l0 (Ω)."""
        return self.r_e * self.l0

    def wire_resistance(self, xi: float) -> float:
        """Whole-wire resistance R(ξ) = l0 (r_A + ξ (r_M − r_A)) (Ω) at martensite fraction ξ."""
        return float(wire_resistance(xi, self.plant))

    @property
    def wire_mass(self) -> float:
        """Wire mass ρ (π d²/4) l0 (kg)."""
        return self.rho * self.cross_section * self.l0

    @property
    def surface_area(self) -> float:
        """Lateral surface π d l0 (m²)."""
        return math.pi * self.d * self.l0

    @property
    def heat_capacity(self) -> float:
        """Wire heat capacity m_w c_p (J/K)."""
        return self.wire_mass * self.c_p

    @property
    def squared_voltage_per_heating_rate(self) -> float:
        """V² (V²) that heats the wire at 1 °C/s with no loss, m_w c_p R (V² s/K): the inverse of the
        Joule term of the heat balance, which controllers invert to turn a heating rate into V²."""
        return self.heat_capacity * self.resistance

    def holding_stress(self, theta: float) -> float:
        """Wire stress (Pa) that holds the arm still at θ (rad): the load torque over A r."""
        # in Python floats: an overflow gives inf (refused by the checks), not a numpy warning
        return float(load_torque(theta, self.plant)) / float(self.plant[SLOT.AREA_R])

    @property
    def sigma_cold(self) -> float:
        """Wire stress at the cold equilibrium θ = theta_cold, ω = 0 (Pa)."""
        return self.holding_stress(self.theta_cold)

    def cold_state(self) -> np.ndarray:
        """Cold equilibrium `[θ, ω, T, σ, ξ]` = `[theta_cold, 0, T_amb, sigma_cold, 1]`."""
        return np.array([self.theta_cold, 0.0, self.T_amb, self.sigma_cold, 1.0])

    @functools.cached_property
    def plant(self) -> np.ndarray:
        """The plant vector, read-only and cached (`plant_vector` gives a writable copy)."""
        vector = plant_vector(self)
        vector.flags.writeable = False
        return vector

    def plant_vector(self) -> np.ndarray:
        """The float64 plant vector the model reads, packed by name (`sma_gym.model_terms.PLANT_SLOTS`)."""
        return self.plant.copy()


def _require(ok: bool, fields: tuple[str, ...], rule: str, message: str) -> None:
    if not ok:
        raise FieldError(f"SMAArmParams: {message}", fields=fields, rule=rule)


def as_params(value: SMAArmParams | Mapping[str, Any] | None) -> SMAArmParams:
    """Accept an `SMAArmParams`, a dict of field overrides, or None (defaults)."""
    return coerce_dataclass(SMAArmParams, value, "SMAArmParams")
