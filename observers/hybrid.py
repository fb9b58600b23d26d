"""The hybrid EKF: the full plant model, its Liang–Rogers branch and memories, inside the filter.

State ``x = [θ (rad), ω (rad/s), T (°C), σ (MPa), ξ (–), κ (–), λ (–)]``: the plant's five states
(σ scaled to MPa, as in :mod:`observers.core`) and two thermal factors, each a random walk,

    m_w c_p Ṫ = κ V²/R − λ h(T) A_s (T − T_amb),

κ the heating-power factor (what a wrong r_e changes) and λ the loss factor (h0); a wrong c_p
scales both alike. They enter :func:`sma_gym.model.rates` through the plant vector (1/R × κ,
h0 and h2 × λ), so the filter's model is the plant's own, term for term.

One control interval (:func:`hybrid_step`): ``n_substeps`` sub-steps, each the plant's
:func:`sma_gym.physics.rk4_step` (branch chosen by :func:`sma_gym.model.moving_branch_on_curve`
at the estimate and held, ξ clipped with σ moved by Ω Δξ, the memories re-based as the plant
re-bases them) on the mean, and
P ← F P Fᵀ + Q_sub with F = I + hA + h²A²/2, A from :func:`sma_gym.model.jacobian` at the
sub-step's start (the κ and λ columns from its ∂/∂V², the rates being affine in the heat flow),
its T, σ and ξ columns central divided differences over x̂ ± ``temperature_step`` standard
deviations on the branch the state moves along (:func:`moving_branch`: the analytic slope is zero
outside the band), each perturbed point moving only where it lies on its curve
(:func:`transformation_columns`),
and Q_T and the heating noise entering along ∂rates/∂V² (:func:`heat_flow_direction`: σ and ξ
move with T). Then the measurement update (:func:`observers.core.correct`: H = [1, 0, …], Joseph
form, gated as in the EKF family; at a band edge with no transformation seen, :func:`at_band_edge`,
P_TT kept at no less than ``edge_floor`` × its value on arrival, :func:`hold_edge_variance`), ξ moved
along P into the range the point allows (:func:`martensite_range`, :func:`project_martensite`), T
kept near the major hysteresis loop (:func:`inside_major_loop`), κ and λ clipped to [``FACTOR_MIN``,
``FACTOR_MAX``], and the memories set at the corrected point (:func:`settle_memories`).

``memory`` (``N_MEMORY``,): ``[ξ_M, ξ_A, d̂ (1/s), consecutive gated innovations, P_TT on arriving at
a band edge (°C², 0 away from one)]``; d̂
is the predicted mean ξ̇ over the last interval (the plant's ``info["martensite_rate"]``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from observers.core import _all_finite, correct
from observers.kernel import EVENT_BAD_INPUT, EVENT_GATED, EVENT_NONE, EVENT_REINIT
from sma_gym.model import (
    COOLING,
    HEATING,
    NO_BRANCH,
    ON_CURVE_TOL,
    SLOT,
    convective_loss,
    cooling_curve,
    cooling_curve_temperature,
    cooling_moves,
    elastic_stress_rate,
    equivalent_voltage,
    heat_rate,
    heating_curve,
    heating_curve_temperature,
    heating_moves,
    jacobian,
    joule_heating,
    moving_branch_on_curve,
    phase_cooling,
    phase_heating,
    rates,
    rebase_cooling_memory,
    rebase_heating_memory,
    rebase_memories,
    resistance_factor,
)
from sma_gym.physics import rk4_step

SIGMA_SCALE = 1e6  # Pa per scaled σ unit (MPa)
N_STATES = 7
THETA, OMEGA, TEMPERATURE, STRESS, MARTENSITE, HEAT_GAIN, LOSS_GAIN = range(N_STATES)
N_PLANT_STATES = 5  # θ, ω, T, σ, ξ: the plant's own
FACTOR_MIN, FACTOR_MAX = 0.7, 1.4  # bounds of κ and λ
ENVELOPE_TOL = 0.05  # only where the band is steep: near ξ = 0 or 1 the loop is flat in ξ
EDGE_XI_TOL = 0.005  # ξ within this of the end a band starts from: no transformation seen yet
ENVELOPE_MARGIN = 0.0  # °C: how far T̂ may stand outside the major loop (none: no state of the plant is there)

# memory layout
MEMORY_XI_M, MEMORY_XI_A, MEMORY_D, MEMORY_REJECTED, MEMORY_EDGE = 0, 1, 2, 3, 4
N_MEMORY = 5

# the three arrays of `constants`
SETTINGS, COUNTS, MODEL = 0, 1, 2
# settings: scalars, then three blocks of N_STATES (Q per sub-step, P0 diagonal, x0)
SET_H, SET_R, SET_GATE, SET_VMAX, SET_HEAT_NOISE, SET_DD_STEP, SET_CURVATURE, SET_EDGE = range(8)
SET_BLOCKS = 8
COUNT_SUBSTEPS, COUNT_MAX_REJECTIONS = 0, 1
N_COUNTS = 2

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


def state_scale() -> np.ndarray:
    """SI units per state unit (N_STATES,): 1, except ``SIGMA_SCALE`` Pa for σ."""
    scale = np.ones(N_STATES)
    scale[STRESS] = SIGMA_SCALE
    return scale


def make_constants(
    dt: float,
    n_substeps: int,
    R: float,
    gate: float,
    max_rejections: int,
    q_interval: np.ndarray,
    p0_diag: np.ndarray,
    x0: np.ndarray,
    model: np.ndarray,
    v_max: float,
    heating_noise: float = 0.0,
    temperature_step: float = 0.0,
    curvature_gain: float = 0.0,
    edge_floor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(settings, counts, model)`` of :func:`hybrid_step`; ``q_interval``, ``p0_diag``, ``x0``
    scaled (N_STATES,). The per-interval Q is spread evenly over the sub-steps; ``heating_noise``
    is the relative standard deviation of the Joule heating rate, white per sub-step;
    ``temperature_step`` the divided-difference step of the T, σ and ξ columns of A in standard
    deviations of each (0: the analytic Jacobian on held memories, :func:`system_matrix`);
    ``curvature_gain`` the factor on their second-order term (:func:`curvature_noise`, 0: none);
    ``edge_floor`` the share of its arrival value that P_TT keeps at a band edge
    (:func:`hold_edge_variance`, 0: off)."""
    settings = np.zeros(SET_BLOCKS + 3 * N_STATES)
    settings[SET_H] = dt / n_substeps
    settings[SET_R] = R
    settings[SET_GATE] = gate
    settings[SET_VMAX] = v_max
    settings[SET_HEAT_NOISE] = heating_noise
    settings[SET_DD_STEP] = temperature_step
    settings[SET_CURVATURE] = curvature_gain
    settings[SET_EDGE] = edge_floor
    blocks = (np.asarray(q_interval, np.float64) / n_substeps, p0_diag, x0)
    for k, block in enumerate(blocks):
        settings[SET_BLOCKS + k * N_STATES : SET_BLOCKS + (k + 1) * N_STATES] = block
    counts = np.zeros(N_COUNTS, dtype=np.int64)
    counts[COUNT_SUBSTEPS] = n_substeps
    counts[COUNT_MAX_REJECTIONS] = max_rejections
    return settings, counts, np.ascontiguousarray(model, dtype=np.float64)


@_jit
def thermal_model(p, heat_gain, loss_gain, out):
    """The plant vector ``p`` with 1/R × κ and h0, h2 × λ, into ``out``."""
    for i in range(p.shape[0]):
        out[i] = p[i]
    out[SLOT.INV_R] = p[SLOT.INV_R] * heat_gain
    out[SLOT.H0] = p[SLOT.H0] * loss_gain
    out[SLOT.H2] = p[SLOT.H2] * loss_gain


@_jit
def moving_branch(plant_x, V, memories, pw):
    """(branch, memory) of the direction the state moves in, band or not: HEATING (ξ_M) while the
    effective temperature rises and ξ > 0, COOLING (ξ_A) while it falls and ξ < 1, else NO_BRANCH.
    Its slope is zero outside the band and not inside, unlike the branch of
    :func:`sma_gym.model.moving_branch_on_curve`."""
    T_dot = heat_rate(plant_x[TEMPERATURE], V, pw)
    sigma0_dot = elastic_stress_rate(plant_x[OMEGA], T_dot, pw)
    if heating_moves(T_dot, sigma0_dot, pw) and plant_x[MARTENSITE] > 0.0:
        return HEATING, memories[0]
    if cooling_moves(T_dot, sigma0_dot, pw) and plant_x[MARTENSITE] < 1.0:
        return COOLING, memories[1]
    return NO_BRANCH, 0.0


@_jit
def on_its_curve(point, branch, memories, pw):
    """Whether ``point`` (5,) lies on the curve of ``branch`` with the held ``memories`` [ξ_M, ξ_A]
    (:func:`sma_gym.model.moving_branch_on_curve`'s test); NO_BRANCH has none."""
    temperature, stress, xi = point[TEMPERATURE], point[STRESS], point[MARTENSITE]
    if branch == HEATING:
        return heating_curve(temperature, stress, memories[0], pw) <= xi + ON_CURVE_TOL
    if branch == COOLING:
        return cooling_curve(temperature, stress, memories[1], pw) >= xi - ON_CURVE_TOL
    return False


@_jit
def rates_on_curve(point, V, branch, memories, pw, rebase=False):
    """:func:`sma_gym.model.rates` at ``point`` (5,) on ``branch`` with the held ``memories``
    [ξ_M, ξ_A], or without transformation where the point lies off the branch's curve (it holds
    there, :func:`sma_gym.model.moving_branch_on_curve`). With ``rebase`` the point moves along
    the branch's curve through itself instead (its memory re-based there)."""
    temperature, stress, xi = point[TEMPERATURE], point[STRESS], point[MARTENSITE]
    if rebase and branch != NO_BRANCH:
        memory = rebase_memories(temperature, stress, xi, pw)[0 if branch == HEATING else 1]
        return rates(point[THETA], point[OMEGA], temperature, stress, V, branch, memory, pw)
    if branch == HEATING:
        memory = memories[0]
        if heating_curve(temperature, stress, memory, pw) > xi + ON_CURVE_TOL:
            branch = NO_BRANCH
    else:
        memory = memories[1]
        if branch == COOLING and cooling_curve(temperature, stress, memory, pw) < xi - ON_CURVE_TOL:
            branch = NO_BRANCH
    return rates(point[THETA], point[OMEGA], temperature, stress, V, branch, memory, pw)


@_jit
def transformation_columns(plant_x, V, branch, steps, pw, A5, curvature, memories):
    """Columns T, σ, ξ of A5 (SI) as central divided differences of :func:`sma_gym.model.rates`
    over x ± ``steps`` (°C, Pa, –; ξ± clipped to [0, 1]) on ``branch`` (:func:`moving_branch`),
    each perturbed point moving along its curve only where it lies on it with the held
    ``memories`` (:func:`rates_on_curve`): a statistical linearisation that sees the band from a
    step away where the analytic slope is zero, and the return point from a step away where a
    point holds (on a wire that holds, a warmer T moves nothing until its curve is met). A column
    whose step is 0 is left. Row j of ``curvature`` (5 × 5) gets the second difference
    f(x + δ_j) + f(x − δ_j) − 2 f(x) of the rates along state j (0 where a clip made the steps
    unequal), for :func:`curvature_noise`."""
    moving = on_its_curve(plant_x, branch, memories, pw)
    centre = rates_on_curve(plant_x, V, branch, memories, pw)
    up = np.empty(N_PLANT_STATES)
    down = np.empty(N_PLANT_STATES)
    point = np.empty(N_PLANT_STATES)
    for col in (TEMPERATURE, STRESS, MARTENSITE):
        for i in range(N_PLANT_STATES):
            curvature[col, i] = 0.0
        if steps[col] <= 0.0:
            continue
        lo = plant_x[col] - steps[col]
        hi = plant_x[col] + steps[col]
        if col == MARTENSITE:
            lo, hi = max(lo, 0.0), min(hi, 1.0)
        if not hi > lo:
            continue
        for value, out in ((hi, up), (lo, down)):
            for i in range(N_PLANT_STATES):
                point[i] = plant_x[i]
            point[col] = value
            r = rates_on_curve(point, V, branch, memories, pw, moving)
            for i in range(N_PLANT_STATES):
                out[i] = r[i]
        symmetric = hi - plant_x[col] == plant_x[col] - lo
        for i in range(N_PLANT_STATES):
            A5[i, col] = (up[i] - down[i]) / (hi - lo)
            if symmetric:
                curvature[col, i] = up[i] + down[i] - 2.0 * centre[i]


@_jit
def curvature_noise(P, curvature, h, gain):
    """P += Σ_j c_j c_jᵀ over the rows j of ``curvature`` (SI rates), c_j = gain h curvature_j in
    scaled units: the second-order term of a divided-difference filter (Nørgaard, Poulsen and Ravn,
    *New developments in state estimation for nonlinear systems*), the variance of what the secant
    of :func:`transformation_columns` leaves out, largest at a band edge; ``gain`` includes its
    √(s² − 1)/(2 s²) for a step of s standard deviations."""
    c = np.empty(N_PLANT_STATES)
    for j in (TEMPERATURE, STRESS, MARTENSITE):
        for i in range(N_PLANT_STATES):
            c[i] = gain * h * curvature[j, i] / (SIGMA_SCALE if i == STRESS else 1.0)
        for a in range(N_PLANT_STATES):
            for b in range(N_PLANT_STATES):
                P[a, b] += c[a] * c[b]


@_jit
def system_matrix(plant_x, V, branch, memory, p, pw, A5, B5, A, steps=None, dd_branch=NO_BRANCH,
                  curvature=None, memories=None):  # fmt: skip
    """A = ∂ẋ/∂x (N_STATES², scaled units) at the SI plant state ``plant_x`` (5,) on the held
    branch, ``pw`` the thermal model: the plant block from :func:`sma_gym.model.jacobian`, the κ
    and λ columns from its ∂/∂V² (the rates depend on the heat flow q = κV²/R − λ loss only).
    With ``steps`` (5,: °C, Pa, – for T, σ, ξ) the T, σ and ξ columns are the divided differences
    of :func:`transformation_columns` on ``dd_branch`` and the held ``memories`` [ξ_M, ξ_A]
    instead, their second differences into ``curvature`` (5 × 5). ``V`` is the equivalent voltage
    at ξ̂ (:func:`sma_gym.model.equivalent_voltage`); the ξ column adds what ξ does through the
    resistance R(ξ) at the held supply voltage (0 where r_A = r_M)."""
    jacobian(plant_x, V, branch, memory, pw, A5, B5)
    # ξ also sets the resistance: ∂(V²)/∂ξ of the equivalent voltage V, at a given supply voltage
    ratio = pw[SLOT.RESISTANCE_RATIO]
    dpower_dxi = -V * V * (1.0 - ratio) / resistance_factor(plant_x[MARTENSITE], pw)
    if steps is not None:
        if curvature is None:
            curvature = np.empty((N_PLANT_STATES, N_PLANT_STATES))
        transformation_columns(plant_x, V, dd_branch, steps, pw, A5, curvature, memories)
    for i in range(N_STATES):
        for j in range(N_STATES):
            A[i, j] = 0.0
    for i in range(N_PLANT_STATES):
        si = SIGMA_SCALE if i == STRESS else 1.0
        for j in range(N_PLANT_STATES):
            sj = SIGMA_SCALE if j == STRESS else 1.0
            A[i, j] = A5[i, j] * sj / si
        A[i, MARTENSITE] += B5[i] * dpower_dxi / si
        per_watt = B5[i] / pw[SLOT.INV_R] / si  # ∂rate_i/∂q
        A[i, HEAT_GAIN] = per_watt * joule_heating(V, p)
        A[i, LOSS_GAIN] = -per_watt * convective_loss(plant_x[TEMPERATURE], p)


@_jit
def matmul(A, B, out):
    """out = A B for square matrices, in place."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@_jit
def propagate_covariance(P, A, h, q_sub, omega_scaled, q_heating, heat_direction):
    """P ← F P Fᵀ + Q_sub, F = I + hA + h²A²/2, in place (symmetric). Q_sub is diag(q_sub), but for
    two correlated noises: T's variance q_sub[T] plus ``q_heating`` (°C²) enters along
    ``heat_direction`` (δx per °C of T, :func:`heat_flow_direction`), an unmodelled heat flow
    moving σ and ξ with T as the rates do; ξ's variance q_sub[ξ] enters along (δσ, δξ) = (Ω, 1) δξ,
    an unmodelled transformation moving σ by Ω δξ (``omega_scaled`` = Ω in MPa)."""
    n = P.shape[0]
    F = np.empty((n, n))
    matmul(A, A, F)
    for i in range(n):
        for j in range(n):
            F[i, j] = h * A[i, j] + 0.5 * h * h * F[i, j] + (1.0 if i == j else 0.0)
    FP = np.empty((n, n))
    matmul(F, P, FP)
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += FP[i, k] * F[j, k]
            if i == j and i != MARTENSITE and i != TEMPERATURE:
                s += q_sub[i]
            P[i, j] = s
            P[j, i] = s
    q_heat = q_sub[TEMPERATURE] + q_heating
    for i in range(n):
        for j in range(n):
            P[i, j] += q_heat * heat_direction[i] * heat_direction[j]
    q_xi = q_sub[MARTENSITE]
    P[MARTENSITE, MARTENSITE] += q_xi
    P[STRESS, STRESS] += omega_scaled * omega_scaled * q_xi
    P[STRESS, MARTENSITE] += omega_scaled * q_xi
    P[MARTENSITE, STRESS] = P[STRESS, MARTENSITE]


@_jit
def heat_flow_direction(B5, out):
    """δx (N_STATES, scaled) per °C of T that an extra heat flow moves the plant states by: the
    column ∂rates/∂V² (``B5``) over its T entry (e_T where the heat flow moves nothing)."""
    for i in range(N_STATES):
        out[i] = 0.0
    if B5[TEMPERATURE] == 0.0:
        out[TEMPERATURE] = 1.0
        return
    for i in range(N_PLANT_STATES):
        out[i] = B5[i] / B5[TEMPERATURE] / (SIGMA_SCALE if i == STRESS else 1.0)


@_jit
def at_band_edge(temperature, stress, xi, step, p):
    """Whether the point (T °C, σ Pa, ξ) stands at the start of a band with no transformation
    seen: ξ within ``EDGE_XI_TOL`` of 1 and the heating band's start A_s + σ/C_A between T − ``step``
    and T + ``step`` (°C), or ξ within it of 0 and the cooling band's start M_s + σ/C_M there."""
    if not step > 0.0:
        return False
    if xi >= 1.0 - EDGE_XI_TOL and phase_heating(temperature - step, stress, p) <= 0.0 < phase_heating(
        temperature + step, stress, p
    ):
        return True
    return xi <= EDGE_XI_TOL and phase_cooling(temperature - step, stress, p) < math.pi <= phase_cooling(
        temperature + step, stress, p
    )


@_jit
def note_band_edge(x, P, memory, settings, p):
    """``memory[MEMORY_EDGE]``: P_TT (°C²) when the estimate arrived at a band edge
    (:func:`at_band_edge`, step ``temperature_step`` deviations of T̂), kept while it stays
    there, 0 elsewhere."""
    step = settings[SET_DD_STEP] * math.sqrt(max(P[TEMPERATURE, TEMPERATURE], 0.0))
    if settings[SET_EDGE] <= 0.0 or not at_band_edge(
        x[TEMPERATURE], x[STRESS] * SIGMA_SCALE, x[MARTENSITE], step, p
    ):
        memory[MEMORY_EDGE] = 0.0
    elif memory[MEMORY_EDGE] <= 0.0:
        memory[MEMORY_EDGE] = P[TEMPERATURE, TEMPERATURE]


@_jit
def hold_edge_variance(P, memory, settings):
    """P_TT kept ≥ ``edge_floor`` × the variance it had on arriving at the band edge: below an
    edge the angle says only that T is not past it, a one-sided fact that the Gaussian update
    would read, step after step, as a measurement of T at the edge."""
    floor = settings[SET_EDGE] * memory[MEMORY_EDGE]
    if floor > P[TEMPERATURE, TEMPERATURE]:
        P[TEMPERATURE, TEMPERATURE] = floor


@_jit
def predict(x, P, memory, V, settings, counts, p):
    """Time update over one control interval at voltage V, in place; returns False if the
    prediction stopped being finite."""
    h = settings[SET_H]
    q_sub = settings[SET_BLOCKS : SET_BLOCKS + N_STATES]
    pw = np.empty(p.shape[0])
    thermal_model(p, x[HEAT_GAIN], x[LOSS_GAIN], pw)
    note_band_edge(x, P, memory, settings, p)
    plant_x = np.empty(N_PLANT_STATES)
    memories = np.empty(2)
    memories[0], memories[1] = memory[MEMORY_XI_M], memory[MEMORY_XI_A]
    A5 = np.empty((N_PLANT_STATES, N_PLANT_STATES))
    B5 = np.empty(N_PLANT_STATES)
    A = np.empty((N_STATES, N_STATES))
    heat_direction = np.empty(N_STATES)
    xi_start = x[MARTENSITE]
    n_sub = counts[COUNT_SUBSTEPS]
    dd_scale = settings[SET_DD_STEP]
    steps = np.zeros(N_PLANT_STATES)
    curvature = np.zeros((N_PLANT_STATES, N_PLANT_STATES))
    gain = 0.0
    if dd_scale > 1.0:
        gain = settings[SET_CURVATURE] * math.sqrt(dd_scale * dd_scale - 1.0) / (2.0 * dd_scale * dd_scale)
    # white noise on the Joule heating, relative: its share of the T variance per sub-step
    heating_step = settings[SET_HEAT_NOISE] * h * joule_heating(V, p) * p[SLOT.INV_HEAT_CAP]
    q_heating = heating_step * heating_step
    for _ in range(n_sub):
        for i in range(N_PLANT_STATES):
            plant_x[i] = x[i]
        plant_x[STRESS] *= SIGMA_SCALE
        v_eq = equivalent_voltage(V, plant_x[MARTENSITE], pw)  # R(ξ̂), as the plant's rk4_step holds it
        branch = moving_branch_on_curve(
            plant_x[OMEGA], plant_x[TEMPERATURE], plant_x[STRESS], plant_x[MARTENSITE], v_eq, memories[0],
            memories[1], pw,
        )  # fmt: skip
        held = memories[0] if branch == HEATING else memories[1]
        if dd_scale > 0.0:  # steps of dd_scale standard deviations of T̂, σ̂ (Pa) and ξ̂
            for i in (TEMPERATURE, STRESS, MARTENSITE):
                steps[i] = dd_scale * math.sqrt(max(P[i, i], 0.0))
            steps[STRESS] *= SIGMA_SCALE
            dd_branch = moving_branch(plant_x, v_eq, memories, pw)[0]
            system_matrix(
                plant_x, v_eq, branch, held, p, pw, A5, B5, A, steps, dd_branch, curvature, memories
            )
        else:
            system_matrix(plant_x, v_eq, branch, held, p, pw, A5, B5, A)
        heat_flow_direction(B5, heat_direction)
        rk4_step(plant_x, memories, V, h, pw)
        for i in range(N_PLANT_STATES):
            x[i] = plant_x[i]
        x[STRESS] /= SIGMA_SCALE
        propagate_covariance(P, A, h, q_sub, p[SLOT.TRANSFORMATION] / SIGMA_SCALE, q_heating, heat_direction)
        if gain > 0.0 and dd_scale > 0.0:
            curvature_noise(P, curvature, h, gain)
    memory[MEMORY_XI_M], memory[MEMORY_XI_A] = memories[0], memories[1]
    memory[MEMORY_D] = (x[MARTENSITE] - xi_start) / (n_sub * h)
    return math.isfinite(memory[MEMORY_D]) and math.isfinite(x[TEMPERATURE])


@_jit
def inside_major_loop(temperature, stress, xi, p):
    """T (°C) moved, at fixed σ (Pa) and ξ, to within ``ENVELOPE_MARGIN`` of the major hysteresis
    loop: no warmer than the major heating curve and no colder than the major cooling curve put
    that ξ, plus the margin (docs/model.md §2; a point outside the loop is no state of the plant).
    Unchanged inside it."""
    if xi > ENVELOPE_TOL:  # the heating curve is flat at ξ = 0: any T beyond A_f is on it
        hottest = heating_curve_temperature(xi, stress, p)
        temperature = min(temperature, hottest + ENVELOPE_MARGIN)
    if xi < 1.0 - ENVELOPE_TOL:  # the cooling curve is flat at ξ = 1: any T below M_f is on it
        coldest = cooling_curve_temperature(xi, stress, p)
        temperature = max(temperature, coldest - ENVELOPE_MARGIN)
    return temperature


@_jit
def martensite_range(temperature, stress, p):
    """(ξ_min, ξ_max) that a point (T °C, σ Pa) allows: [0, 1], but ξ = 0 past the end of the heating
    band (φ_A ≥ π: every path there heats through the band, which ends in austenite) and ξ = 1
    below the end of the cooling band (φ_M ≤ 0, all martensite)."""
    xi_max = 0.0 if phase_heating(temperature, stress, p) >= math.pi else 1.0
    xi_min = 1.0 if phase_cooling(temperature, stress, p) <= 0.0 else 0.0
    return xi_min, xi_max


@_jit
def project_into(x, P, i, low, high):
    """Move the mean along P's column i so that x_i lies in [low, high]: the violated bound as a
    noise-free measurement of state i, the other states moving by their correlations (the
    estimate projection of a constrained Kalman filter); P is kept. Returns whether it moved."""
    bound = min(max(x[i], low), high)
    if bound == x[i]:
        return False
    if P[i, i] > 0.0:
        gain = (bound - x[i]) / P[i, i]
        for k in range(x.shape[0]):
            x[k] += P[k, i] * gain
    x[i] = bound
    return True


@_jit
def project_martensite(x, P, p):
    """:func:`project_into` for ξ̂ and :func:`martensite_range`: past the end of the heating band a
    leftover ξ̂ is moved to 0, T̂ and σ̂ with it. Returns whether it moved."""
    xi_min, xi_max = martensite_range(x[TEMPERATURE], x[STRESS] * SIGMA_SCALE, p)
    return project_into(x, P, MARTENSITE, xi_min, xi_max)


@_jit
def settle_memories(temperature, stress, xi, moved, memory, p):
    """The memories at a corrected point (T °C, σ Pa, ξ), in place on ``memory``. If the
    prediction moved ξ (``moved``), the point is on the curve of the branch that moved it, and the
    other memory is re-based as the plant re-bases it after such a step: both curves through the
    point. Else each memory is kept, moved only as far as the point requires: the heating curve
    no lower than ξ, the cooling curve no higher (every state of the plant lies so)."""
    xi_m = rebase_heating_memory(temperature, stress, xi, p)
    xi_a = rebase_cooling_memory(temperature, stress, xi, p)
    if not moved:
        xi_m = max(memory[MEMORY_XI_M], xi_m)
        xi_a = min(memory[MEMORY_XI_A], xi_a)
    memory[MEMORY_XI_M], memory[MEMORY_XI_A] = xi_m, xi_a


@_jit
def settle(x, P, memory, p, rebase=False):
    """ξ into :func:`martensite_range` (:func:`project_martensite`), T into the major loop, κ and λ
    into [FACTOR_MIN, FACTOR_MAX], memories at the point (:func:`settle_memories`; re-based through
    it with ``rebase``, or where the last prediction moved ξ)."""
    project_martensite(x, P, p)
    x[MARTENSITE] = min(max(x[MARTENSITE], 0.0), 1.0)
    x[TEMPERATURE] = inside_major_loop(x[TEMPERATURE], x[STRESS] * SIGMA_SCALE, x[MARTENSITE], p)
    for i in (HEAT_GAIN, LOSS_GAIN):
        project_into(x, P, i, FACTOR_MIN, FACTOR_MAX)
    x[MARTENSITE] = min(max(x[MARTENSITE], 0.0), 1.0)
    moved = rebase or memory[MEMORY_D] != 0.0
    settle_memories(x[TEMPERATURE], x[STRESS] * SIGMA_SCALE, x[MARTENSITE], moved, memory, p)


@_jit
def reinitialise(x, P, memory, y, settings, keep, p):
    """Restart from the measurement: θ̂ = y, ω̂ = 0, P = diag(P0), d̂ = 0; T̂, σ̂, ξ̂, κ̂, λ̂ kept if
    ``keep`` (after gated innovations) and finite, else back to the reset guess."""
    p0 = SET_BLOCKS + N_STATES
    x0 = SET_BLOCKS + 2 * N_STATES
    x[THETA] = y
    x[OMEGA] = 0.0
    for i in range(TEMPERATURE, N_STATES):
        if not (keep and math.isfinite(x[i])):
            x[i] = settings[x0 + i]
    for i in range(N_STATES):
        for j in range(N_STATES):
            P[i, j] = 0.0
        P[i, i] = settings[p0 + i]
    settle(x, P, memory, p, True)
    memory[MEMORY_D] = 0.0
    memory[MEMORY_REJECTED] = 0.0
    memory[MEMORY_EDGE] = 0.0


@_jit
def hybrid_step(x, P, memory, y, V, constants):
    """One control interval of the hybrid EKF, in place; returns an event code of
    :mod:`observers.kernel` (the gating and restart rules of :func:`observers.core.filter_step`)."""
    settings, counts, p = constants
    if not (math.isfinite(y) and math.isfinite(V)):
        return EVENT_BAD_INPUT
    V = min(max(V, 0.0), settings[SET_VMAX])
    finite = predict(x, P, memory, V, settings, counts, p)
    e = y - x[THETA]
    R = settings[SET_R]
    S = P[0, 0] + R
    if not (finite and math.isfinite(e) and S > 0.0 and _all_finite(x, P)):
        reinitialise(x, P, memory, y, settings, False, p)
        return EVENT_REINIT
    gate = settings[SET_GATE]
    if gate > 0.0 and abs(e / math.sqrt(S)) > gate:
        memory[MEMORY_REJECTED] += 1.0
        if memory[MEMORY_REJECTED] >= counts[COUNT_MAX_REJECTIONS]:
            reinitialise(x, P, memory, y, settings, True, p)
            return EVENT_REINIT
        settle(x, P, memory, p)
        return EVENT_GATED
    memory[MEMORY_REJECTED] = 0.0
    correct(x, P, e, R)
    hold_edge_variance(P, memory, settings)
    if not _all_finite(x, P):
        reinitialise(x, P, memory, y, settings, False, p)
        return EVENT_REINIT
    settle(x, P, memory, p)
    return EVENT_NONE


@_jit
def hybrid_estimate(x, P, memory, constants, estimate, estimate_std):
    """SI ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂ = ξ̇̂]`` into ``estimate`` (5,), √diag P of θ..σ (SI) into ``estimate_std``."""
    for i in range(4):
        scale = SIGMA_SCALE if i == STRESS else 1.0
        estimate[i] = x[i] * scale
        estimate_std[i] = math.sqrt(max(P[i, i], 0.0)) * scale
    estimate[4] = memory[MEMORY_D]
