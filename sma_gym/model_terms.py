"""The plant model's layout and its physical terms, each written once in plain Python (docs/model.md §2).

:mod:`sma_gym.model` compiles these very functions with numba for the kernels; pure-Python
callers (the parameters, the statics, the quasi-static loop) call them here, without numba.

State ``x = [θ (rad), ω (rad/s), T (°C), σ (Pa), ξ (–)]`` at the indices of ``STATE``. The plant
vector ``p`` (float64, ``N_PLANT``) holds what the terms read, packed by name from ``PLANT_SLOTS``:
``p[SLOT.INV_R]`` is 1/R. A term calls other terms only by their bare names (see `sma_gym.model`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

STATE = namedtuple("StateLayout", ("THETA", "OMEGA", "TEMPERATURE", "STRESS", "MARTENSITE"))(0, 1, 2, 3, 4)
THETA, OMEGA, TEMPERATURE, STRESS, MARTENSITE = STATE
N_STATE = len(STATE)

# (slot, meaning and unit, value from SMAArmParams)
PLANT_SLOTS = (
    ("INV_HEAT_CAP", "1/(m_w c_p), K/J", lambda q: 1.0 / q.heat_capacity),
    ("INV_R", "1/R_M (the martensite wire's), 1/Ω", lambda q: 1.0 / q.resistance),
    ("SURFACE", "wire surface A_s, m²", lambda q: q.surface_area),
    ("H0", "convection h0, W/(m² K)", lambda q: q.h0),
    ("H2", "convection h2, W/(m² K³)", lambda q: q.h2),
    ("T_AMB", "ambient temperature, °C", lambda q: q.T_amb),
    ("A_A", "a_A = π/(A_f − A_s0), 1/°C", lambda q: math.pi / (q.A_f - q.A_s0)),
    ("A_M", "a_M = π/(M_s − M_f), 1/°C", lambda q: math.pi / (q.M_s - q.M_f)),
    ("AS0", "austenite start A_s0, °C", lambda q: q.A_s0),
    ("MF", "martensite finish M_f, °C", lambda q: q.M_f),
    ("C_A", "stress influence C_A, Pa/°C", lambda q: q.C_A),
    ("C_M", "stress influence C_M, Pa/°C", lambda q: q.C_M),
    ("E_MOD", "Young's modulus E, Pa", lambda q: q.E),
    ("TRANSFORMATION", "transformation coefficient Ω, Pa", lambda q: q.Omega),
    ("THETA_TH", "thermoelastic coefficient Θ, Pa/°C", lambda q: q.Theta),
    ("R_OVER_L0", "pulley radius over wire length r/l0, 1/rad", lambda q: q.r / q.l0),
    ("INV_J", "1/J, 1/(kg m²)", lambda q: 1.0 / q.J),
    ("DAMPING", "joint damping b + c_s, N m s/rad", lambda q: q.b + q.c_s),
    ("GRAVITY_MOMENT", "m_load g r_load, N m", lambda q: q.m_load * q.g * q.r_load),
    ("K_S", "spring stiffness k_s, N m/rad", lambda q: q.k_s),
    ("THETA_S0", "spring rest angle, rad", lambda q: q.theta_s0),
    ("AREA_R", "wire cross-section times pulley radius A r, m³", lambda q: q.cross_section * q.r),
    ("RESISTANCE_RATIO", "austenite over martensite resistance r_A/r_M, –", lambda q: q.resistivity_ratio),
    ("LATENT_HEAT_RISE", "latent heat over specific heat L/c_p, °C", lambda q: q.latent_heat / q.c_p),
    # disturbances (sma_gym.disturbances): nominal here, set per step by an env that has some
    ("EXTERNAL_TORQUE", "external torque on the joint, + lifts, N m", lambda q: 0.0),
    ("SUPPLY_FACTOR", "supply factor: the wire sees this times the commanded V (physics), –", lambda q: 1.0),
    ("SENSOR_BIAS", "bias added to the measured angle, rad", lambda q: 0.0),
)
SLOT = namedtuple("PlantSlots", [name for name, _, _ in PLANT_SLOTS])(*range(len(PLANT_SLOTS)))
N_PLANT = len(PLANT_SLOTS)


def plant_vector(params) -> np.ndarray:
    """The plant vector (N_PLANT,) of an `SMAArmParams`, slot by slot from PLANT_SLOTS."""
    return np.array([value(params) for _, _, value in PLANT_SLOTS])


# Heat balance -----------------------------------------------------------------------------------
def joule_heating(V, p):
    """Joule heating V²/R_M (W) at the wire's voltage V (V), R_M the martensite wire's resistance
    (at another ξ, V is the equivalent voltage of :func:`equivalent_voltage`)."""
    return V * V * p[SLOT.INV_R]


def resistance_factor(xi, p):
    """R(ξ)/R_M = r_A/r_M + ξ (1 − r_A/r_M) (–): the wire's resistance, linear in its phase."""
    return p[SLOT.RESISTANCE_RATIO] + xi * (1.0 - p[SLOT.RESISTANCE_RATIO])


def wire_resistance(xi, p):
    """R(ξ) = l0 (r_A + ξ (r_M − r_A)) (Ω) at martensite fraction ξ."""
    return resistance_factor(xi, p) / p[SLOT.INV_R]


def equivalent_voltage(V, xi, p):
    """The voltage (V) at which R_M dissipates what V dissipates in R(ξ): V √(R_M/R(ξ)); V itself
    (exactly) where r_A = r_M."""
    return V / math.sqrt(resistance_factor(xi, p))


def convection_coefficient(T, p):
    """h(T) = h0 + h2 T² (W/(m² K)) at T (°C)."""
    return p[SLOT.H0] + p[SLOT.H2] * T * T


def convective_loss(T, p):
    """Convective loss h(T) A_s (T − T_amb) (W) at T (°C)."""
    return convection_coefficient(T, p) * p[SLOT.SURFACE] * (T - p[SLOT.T_AMB])


def convective_loss_dT(T, p):
    """∂/∂T of the convective loss, A_s [h(T) + 2 h2 T (T − T_amb)] (W/K)."""
    return p[SLOT.SURFACE] * (convection_coefficient(T, p) + 2.0 * p[SLOT.H2] * T * (T - p[SLOT.T_AMB]))


def heat_rate(T, V, p):
    """Ṫ (°C/s) = [V²/R − h(T) A_s (T − T_amb)] / (m_w c_p)."""
    return (joule_heating(V, p) - convective_loss(T, p)) * p[SLOT.INV_HEAT_CAP]


def heat_rate_dT(T, p):
    """∂Ṫ/∂T (1/s) = −A_s [h(T) + 2 h2 T (T − T_amb)] / (m_w c_p)."""
    return -convective_loss_dT(T, p) * p[SLOT.INV_HEAT_CAP]


# Torque balance ---------------------------------------------------------------------------------
def wire_torque(sigma, p):
    """A r max(σ, 0) (N m): a slack wire pulls nothing."""
    return p[SLOT.AREA_R] * max(sigma, 0.0)


def gravity_torque(theta, p):
    """m_load g r_load cos θ (N m)."""
    return p[SLOT.GRAVITY_MOMENT] * math.cos(theta)


def spring_torque(theta, p):
    """k_s (θ − θ_s0) (N m)."""
    return p[SLOT.K_S] * (theta - p[SLOT.THETA_S0])


def load_torque(theta, p):
    """Gravity plus spring torque (N m) at θ (rad): what the wire holds at rest."""
    return gravity_torque(theta, p) + spring_torque(theta, p)


def load_torque_dtheta(theta, p):
    """∂(load torque)/∂θ (N m/rad) = −m_load g r_load sin θ + k_s."""
    return -p[SLOT.GRAVITY_MOMENT] * math.sin(theta) + p[SLOT.K_S]


def angular_acceleration(theta, omega, sigma, p):
    """ω̇ (rad/s²) = [A r max(σ, 0) − (b + c_s) ω − m g r_load cos θ − k_s (θ − θ_s0) + τ_ext] / J."""
    torque = (
        wire_torque(sigma, p) - p[SLOT.DAMPING] * omega - gravity_torque(theta, p) - spring_torque(theta, p)
    ) + p[SLOT.EXTERNAL_TORQUE]
    return torque * p[SLOT.INV_J]


# Stress and the Liang–Rogers branches ---------------------------------------------------------
def elastic_stress_rate(omega, T_dot, p):
    """σ̇ without transformation (Pa/s) = −E (r/l0) ω + Θ Ṫ."""
    return -p[SLOT.E_MOD] * p[SLOT.R_OVER_L0] * omega + p[SLOT.THETA_TH] * T_dot


def clip_phase(phi):
    """φ clipped to [0, π] (rad)."""
    return min(max(phi, 0.0), math.pi)


def phase_heating(T, sigma, p):
    """φ_A = a_A (T − A_s° − σ/C_A) (rad), unclipped."""
    return p[SLOT.A_A] * (T - p[SLOT.AS0] - sigma / p[SLOT.C_A])


def phase_cooling(T, sigma, p):
    """φ_M = a_M (T − M_f − σ/C_M) (rad), unclipped."""
    return p[SLOT.A_M] * (T - p[SLOT.MF] - sigma / p[SLOT.C_M])


def heating_curve_temperature(xi, sigma, p):
    """T (°C) where the major heating curve (ξ_M = 1) puts ξ at stress σ (Pa): the inverse of
    ξ = ½ (cos φ_A + 1), A_s0 + σ/C_A + acos(2ξ − 1)/a_A, for 0 ≤ ξ ≤ 1."""
    return p[SLOT.AS0] + sigma / p[SLOT.C_A] + math.acos(2.0 * xi - 1.0) / p[SLOT.A_A]


def cooling_curve_temperature(xi, sigma, p):
    """T (°C) where the major cooling curve (ξ_A = 0) puts ξ at stress σ (Pa): M_f + σ/C_M +
    acos(2ξ − 1)/a_M, for 0 ≤ ξ ≤ 1."""
    return p[SLOT.MF] + sigma / p[SLOT.C_M] + math.acos(2.0 * xi - 1.0) / p[SLOT.A_M]


def heating_moves(T_dot, sigma0_dot, p):
    """Whether the effective temperature T − σ/C_A rises (the heating branch's direction)."""
    return T_dot - sigma0_dot / p[SLOT.C_A] > 0.0


def cooling_moves(T_dot, sigma0_dot, p):
    """Whether the effective temperature T − σ/C_M falls (the cooling branch's direction)."""
    return T_dot - sigma0_dot / p[SLOT.C_M] < 0.0


def heating_slope(phi, memory, p):
    """∂ξ/∂T (1/°C) on the heating branch at clipped phase φ_A, memory ξ_M: −½ ξ_M a_A sin φ_A."""
    return -0.5 * memory * p[SLOT.A_A] * math.sin(phi)


def cooling_slope(phi, memory, p):
    """∂ξ/∂T (1/°C) on the cooling branch at clipped phase φ_M, memory ξ_A: −½ (1 − ξ_A) a_M sin φ_M."""
    return -0.5 * (1.0 - memory) * p[SLOT.A_M] * math.sin(phi)
