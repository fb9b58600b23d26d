"""The plant model (docs/model.md §2), compiled by numba: its terms, ``rates`` and their Jacobian.

Every physical term is the function of :mod:`sma_gym.model_terms`, compiled here from the same
code object with its bare-name calls bound to the compiled terms (:func:`_compiled`), so the
kernels and the pure-Python callers run one formula. On top of them: :func:`select_branch`,
:func:`rates` on a held Liang–Rogers branch, :func:`jacobian` of those rates,
:func:`moving_branch_on_curve` and the memories' re-basing (return-point memory). All are
inlined into their callers at numba-IR level (≈ 15 % faster than LLVM's own choices, the same
arithmetic, so the same bits); each stays callable from Python.

State and plant-vector layout: ``STATE`` (θ, ω, T, σ, ξ) and ``SLOT`` of :mod:`sma_gym.model_terms`.

numba's cache keys a compiled kernel on its own file only: after editing this module or
model_terms, touch the modules whose kernels inline it (``sma_gym/physics.py``, the observers)
or clear their ``__pycache__``, or they run the old cached code.
"""

from __future__ import annotations

import math
import types

import numba

from sma_gym import model_terms
from sma_gym.model_terms import MARTENSITE, N_PLANT, N_STATE, OMEGA, SLOT, STATE, STRESS, TEMPERATURE, THETA

__all__ = [
    "COOLING",
    "HEATING",
    "MARTENSITE",
    "NO_BRANCH",
    "N_PLANT",
    "N_STATE",
    "OMEGA",
    "ON_CURVE_TOL",
    "SLOT",
    "STATE",
    "STRESS",
    "TEMPERATURE",
    "THETA",
    "band_end_fraction",
    "cooling_curve",
    "equivalent_voltage",
    "heat_rate",
    "heating_curve",
    "jacobian",
    "moving_branch_on_curve",
    "rates",
    "rebase_cooling_memory",
    "rebase_heating_memory",
    "rebase_memories",
    "select_branch",
    "wire_resistance",
]

NO_BRANCH, HEATING, COOLING = 0, 1, 2
ON_CURVE_TOL = 1e-6  # how far (in ξ) a point may lie off its branch's curve and still move along it

_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


def _compiled(term):
    """``term`` of model_terms compiled, its calls of other terms resolved in this module."""
    rebound = types.FunctionType(term.__code__, globals(), term.__name__, term.__defaults__)
    rebound.__doc__ = term.__doc__
    return _jit_inline(rebound)


joule_heating = _compiled(model_terms.joule_heating)
resistance_factor = _compiled(model_terms.resistance_factor)
wire_resistance = _compiled(model_terms.wire_resistance)
equivalent_voltage = _compiled(model_terms.equivalent_voltage)
convection_coefficient = _compiled(model_terms.convection_coefficient)
convective_loss = _compiled(model_terms.convective_loss)
convective_loss_dT = _compiled(model_terms.convective_loss_dT)
heat_rate = _compiled(model_terms.heat_rate)
heat_rate_dT = _compiled(model_terms.heat_rate_dT)
wire_torque = _compiled(model_terms.wire_torque)
gravity_torque = _compiled(model_terms.gravity_torque)
spring_torque = _compiled(model_terms.spring_torque)
load_torque_dtheta = _compiled(model_terms.load_torque_dtheta)
angular_acceleration = _compiled(model_terms.angular_acceleration)
elastic_stress_rate = _compiled(model_terms.elastic_stress_rate)
clip_phase = _compiled(model_terms.clip_phase)
phase_heating = _compiled(model_terms.phase_heating)
phase_cooling = _compiled(model_terms.phase_cooling)
heating_curve_temperature = _compiled(model_terms.heating_curve_temperature)
cooling_curve_temperature = _compiled(model_terms.cooling_curve_temperature)
heating_moves = _compiled(model_terms.heating_moves)
cooling_moves = _compiled(model_terms.cooling_moves)
heating_slope = _compiled(model_terms.heating_slope)
cooling_slope = _compiled(model_terms.cooling_slope)


@_jit_inline
def select_branch(omega, temperature, stress, xi, V, p):
    """The transformation branch at a state: HEATING, COOLING or NO_BRANCH (docs/model.md §2)."""
    T_dot = heat_rate(temperature, V, p)
    sigma0_dot = elastic_stress_rate(omega, T_dot, p)
    phi_a = phase_heating(temperature, stress, p)
    if 0.0 < phi_a < math.pi and heating_moves(T_dot, sigma0_dot, p) and xi > 0.0:
        return HEATING
    phi_m = phase_cooling(temperature, stress, p)
    if 0.0 < phi_m < math.pi and cooling_moves(T_dot, sigma0_dot, p) and xi < 1.0:
        return COOLING
    return NO_BRANCH


@_jit_inline
def branch_slope(temperature, stress, T_dot, sigma0_dot, branch, memory, p):
    """∂ξ/∂T (1/°C) of the held branch; 0 off it or against its direction.

    ``memory`` is ξ_M on the heating branch and ξ_A on the cooling branch; ∂ξ/∂σ is
    −(∂ξ/∂T)/C with C of :func:`branch_stress_coefficient`.
    """
    if branch == HEATING:
        if heating_moves(T_dot, sigma0_dot, p):
            return heating_slope(clip_phase(phase_heating(temperature, stress, p)), memory, p)
    elif branch == COOLING and cooling_moves(T_dot, sigma0_dot, p):
        return cooling_slope(clip_phase(phase_cooling(temperature, stress, p)), memory, p)
    return 0.0


@_jit_inline
def branch_stress_coefficient(branch, p):
    """C_A on the heating branch, else C_M (Pa/°C)."""
    return p[SLOT.C_A] if branch == HEATING else p[SLOT.C_M]


@_jit_inline
def rates(theta, omega, temperature, stress, V, branch, memory, p):
    """Time derivatives (θ̇, ω̇, Ṫ, σ̇, ξ̇) on a held branch with a held memory.

    The branch stays active only while the effective temperature T − σ/C moves in its own
    direction (judged on the rates without transformation); NO_BRANCH gives the model without
    transformation (ξ̇ = 0). With a latent heat L, m_w c_p Ṫ gains m_w L ξ̇ (absorbed M → A,
    released A → M): Ṫ = Ṫ₀ + (L/c_p) ξ̇, with ξ̇ = α Ṫ + β linear in Ṫ on the branch, solved for Ṫ.
    """
    T_dot = heat_rate(temperature, V, p)
    sigma0_dot = elastic_stress_rate(omega, T_dot, p)
    omega_dot = angular_acceleration(theta, omega, stress, p)
    if branch == NO_BRANCH:  # no transformation: σ̇ = σ̇₀ and ξ̇ = 0, what the general form gives
        return omega, omega_dot, T_dot, sigma0_dot, 0.0
    xi_T = branch_slope(temperature, stress, T_dot, sigma0_dot, branch, memory, p)
    xi_sigma = -xi_T / branch_stress_coefficient(branch, p)
    transformation = p[SLOT.TRANSFORMATION]
    den = 1.0 - transformation * xi_sigma
    latent = p[SLOT.LATENT_HEAT_RISE]
    if latent != 0.0:
        alpha = xi_T + xi_sigma * (p[SLOT.THETA_TH] + transformation * xi_T) / den
        beta = xi_sigma * elastic_stress_rate(omega, 0.0, p) / den
        T_dot = (T_dot + latent * beta) / (1.0 - latent * alpha)
        sigma0_dot = elastic_stress_rate(omega, T_dot, p)
    sigma_dot = (sigma0_dot + transformation * xi_T * T_dot) / den
    xi_dot = xi_T * T_dot + xi_sigma * sigma_dot
    return omega, omega_dot, T_dot, sigma_dot, xi_dot


@_jit_inline
def jacobian(x, V, branch, memory, p, A, B):
    """∂rates/∂x into ``A`` (N_STATE, N_STATE) and ∂rates/∂(V²) into ``B`` (N_STATE,), in place.

    Analytic, for the branch held as in :func:`rates` (its direction test and φ clip taken as
    fixed: a clipped phase has zero slope). ξ enters no rate at a given V, so column MARTENSITE
    is zero (with r_A ≠ r_M the plant's ξ enters through the equivalent voltage, which the caller
    gives). The plant is affine in the power variable V², so ∂rates/∂V = 2 V B. The latent heat
    is left out (exact at its default, 0).
    """
    theta, omega, temperature, stress = x[THETA], x[OMEGA], x[TEMPERATURE], x[STRESS]
    for i in range(N_STATE):
        B[i] = 0.0
        for j in range(N_STATE):
            A[i, j] = 0.0
    T_dot = heat_rate(temperature, V, p)
    sigma0_dot = elastic_stress_rate(omega, T_dot, p)
    dTdot_dT = heat_rate_dT(temperature, p)
    dTdot_du = p[SLOT.INV_R] * p[SLOT.INV_HEAT_CAP]
    # slope and phase derivatives of the held branch
    xi_T = branch_slope(temperature, stress, T_dot, sigma0_dot, branch, memory, p)
    c = branch_stress_coefficient(branch, p)
    xi_sigma = -xi_T / c
    dxiT_dT = 0.0
    dxiT_dsigma = 0.0
    if xi_T != 0.0:  # an active branch (a zero slope has zero derivatives: ξ_M = 0 or ξ_A = 1)
        if branch == HEATING:
            phi, a, k = phase_heating(temperature, stress, p), p[SLOT.A_A], memory
        else:
            phi, a, k = phase_cooling(temperature, stress, p), p[SLOT.A_M], 1.0 - memory
        if 0.0 < phi < math.pi:
            dxiT_dphi = -0.5 * k * a * math.cos(phi)
            dxiT_dT = dxiT_dphi * a
            dxiT_dsigma = -dxiT_dphi * a / c
    # σ̇ = N / D, N = σ̇₀ + Ω ξ_T Ṫ, D = 1 − Ω ξ_σ, ξ_σ = −ξ_T / C; ξ̇ = ξ_T Ṫ + ξ_σ σ̇
    transformation = p[SLOT.TRANSFORMATION]
    den = 1.0 - transformation * xi_sigma
    sigma_dot = rates(theta, omega, temperature, stress, V, branch, memory, p)[STRESS]
    # derivatives of (Ṫ, σ̇₀, ξ_T) by (ω, T, σ, u)
    dsigma0 = (
        -p[SLOT.E_MOD] * p[SLOT.R_OVER_L0],
        p[SLOT.THETA_TH] * dTdot_dT,
        0.0,
        p[SLOT.THETA_TH] * dTdot_du,
    )
    dTdot = (0.0, dTdot_dT, 0.0, dTdot_du)
    dxiT = (0.0, dxiT_dT, dxiT_dsigma, 0.0)
    for q in range(4):
        dxis = -dxiT[q] / c
        dnum = dsigma0[q] + transformation * (dxiT[q] * T_dot + xi_T * dTdot[q])
        dsig = (dnum + sigma_dot * transformation * dxis) / den
        dxi = dxiT[q] * T_dot + xi_T * dTdot[q] + dxis * sigma_dot + xi_sigma * dsig
        if q < 3:
            A[TEMPERATURE, OMEGA + q] = dTdot[q]
            A[STRESS, OMEGA + q] = dsig
            A[MARTENSITE, OMEGA + q] = dxi
        else:
            B[TEMPERATURE] = dTdot[q]
            B[STRESS] = dsig
            B[MARTENSITE] = dxi
    A[THETA, OMEGA] = 1.0
    A[OMEGA, THETA] = -load_torque_dtheta(theta, p) * p[SLOT.INV_J]
    A[OMEGA, OMEGA] = -p[SLOT.DAMPING] * p[SLOT.INV_J]
    A[OMEGA, STRESS] = (p[SLOT.AREA_R] if stress > 0.0 else 0.0) * p[SLOT.INV_J]


@_jit_inline
def clipped_phase_cos(phi):
    """cos of φ clipped to [0, π]: 1 and −1 at the clip, which is what cos(0) and cos(π) round to."""
    if phi <= 0.0:
        return 1.0
    if phi >= math.pi:
        return -1.0
    return math.cos(phi)


@_jit_inline
def heating_curve(temperature, stress, memory, p):
    """ξ on the heating curve through the memory ξ_M at (T °C, σ Pa): ξ_M (cos φ_A + 1)/2, φ_A clipped."""
    return 0.5 * memory * (clipped_phase_cos(phase_heating(temperature, stress, p)) + 1.0)


@_jit_inline
def cooling_curve(temperature, stress, memory, p):
    """ξ on the cooling curve through the memory ξ_A at (T °C, σ Pa): ((1 − ξ_A)/2) cos φ_M + (1 + ξ_A)/2."""
    c = clipped_phase_cos(phase_cooling(temperature, stress, p))
    return 0.5 * (1.0 - memory) * c + 0.5 * (1.0 + memory)


@_jit_inline
def moving_branch_on_curve(omega, temperature, stress, xi, V, xi_m, xi_a, p):
    """The branch that moves ξ over the next step: :func:`select_branch`'s, if the present point
    lies on its curve (heating curve ≤ ξ + ``ON_CURVE_TOL``, cooling curve ≥ ξ − ``ON_CURVE_TOL``),
    else NO_BRANCH: the wire was heated (cooled) further before and ξ holds until the curve comes
    back to it (return-point memory, docs/model.md §2)."""
    branch = select_branch(omega, temperature, stress, xi, V, p)
    if branch == HEATING and heating_curve(temperature, stress, xi_m, p) > xi + ON_CURVE_TOL:
        return NO_BRANCH
    if branch == COOLING and cooling_curve(temperature, stress, xi_a, p) < xi - ON_CURVE_TOL:
        return NO_BRANCH
    return branch


@_jit_inline
def rebase_heating_memory(temperature, stress, xi, p):
    """ξ_M that puts the heating curve through the point (T °C, σ Pa, ξ), in [0, 1]."""
    den = 0.5 * (clipped_phase_cos(phase_heating(temperature, stress, p)) + 1.0)
    return 1.0 if den < 1e-12 else min(xi / den, 1.0)


@_jit_inline
def rebase_cooling_memory(temperature, stress, xi, p):
    """ξ_A that puts the cooling curve through the point (T °C, σ Pa, ξ), in [0, ξ]."""
    c = clipped_phase_cos(phase_cooling(temperature, stress, p))
    return 0.0 if 1.0 - c < 1e-12 else min(max((2.0 * xi - (1.0 + c)) / (1.0 - c), 0.0), xi)


@_jit_inline
def rebase_memories(temperature, stress, xi, p):
    """(ξ_M, ξ_A) that put both cosine curves through the present point, φ clipped to [0, π]: the
    memories of a state at rest on both curves (a reset, an operating point)."""
    xi_m = rebase_heating_memory(temperature, stress, xi, p)
    return xi_m, rebase_cooling_memory(temperature, stress, xi, p)


@_jit_inline
def band_end_fraction(temperature, stress, xi, branch, p):
    """ξ after a step on ``branch``, set to the band's end value where the step ended past it (0
    past the heating band, φ_A ≥ π; 1 past the cooling band, φ_M ≤ 0), where every curve of the
    branch ends whatever its memory; else ``xi`` unchanged."""
    if branch == HEATING and phase_heating(temperature, stress, p) >= math.pi:
        return 0.0
    if branch == COOLING and phase_cooling(temperature, stress, p) <= 0.0:
        return 1.0
    return xi
