"""Numba-compiled arithmetic of the Kalman estimators (docs/model.md §3): pure functions on arrays.

One implementation serves the EKF-UI of the paper, the plain EKF (d̂ ≡ 0) and the augmented-state
EKF (ξ̇ carried as a random-walk fifth state). Their model is the plant's
(:func:`sma_gym.physics.rates`) with the transformation switched off, ``NO_BRANCH``, plus the
unknown input d (1/s) entering σ̇ as Ω d; ``constants[COUNTS][COUNT_INPUT]`` says where d comes
from (``INPUT_NONE``, ``INPUT_SLIDING``: the filter memory, ``INPUT_STATE``: the fifth state).

**State scaling.** σ is carried in MPa inside ``x`` and ``P`` (``SIGMA_SCALE`` Pa per unit;
:func:`state_scale`), which keeps the covariance well conditioned (P_θθ ≈ 1e-6 rad²,
P_σσ ≈ 1e14 Pa² otherwise). Only :func:`scaled_rates`, :func:`model_jacobian_entries` and
:func:`write_estimate` convert.

**Per-filter arrays** (slices of batched arrays work): ``x`` (n,) and ``P`` (n, n), scaled;
``memory`` (``N_MEMORY``,): ``[d̂ (1/s) of the sliding mode, consecutive gated innovations]``;
``constants`` = ``(settings, counts, model)`` from :func:`make_constants`: float64 tuning
(layout ``SET_*``), int64 counts (layout ``COUNT_*``) and the observer's
:meth:`SMAArmParams.plant_vector`.

:func:`filter_step` does one control interval in place and returns an event code of
:mod:`observers.kernel`; it and :func:`write_estimate` are the estimators' compiled kernel.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from observers.kernel import EVENT_BAD_INPUT, EVENT_GATED, EVENT_NONE, EVENT_REINIT
from sma_gym.model import NO_BRANCH, SLOT, heat_rate_dT, load_torque_dtheta, rates

SIGMA_SCALE = 1e6  # Pa per scaled σ unit (MPa)

# filter memory layout
MEMORY_D, MEMORY_REJECTED = 0, 1
N_MEMORY = 2

# where the unknown input d comes from
INPUT_NONE, INPUT_SLIDING, INPUT_STATE = 0, 1, 2

# the three arrays of `constants`
SETTINGS, COUNTS, MODEL = 0, 1, 2
# settings layout: scalars, then three blocks of n entries (Q per sub-step, P0 diagonal, x0)
SET_H, SET_R, SET_RHO, SET_EPS, SET_GATE, SET_VMAX = 0, 1, 2, 3, 4, 5
SET_BLOCKS = 6
# counts layout
COUNT_SUBSTEPS, COUNT_MAX_REJECTIONS, COUNT_INPUT = 0, 1, 2
N_COUNTS = 3

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
# the bodies below take the state size n: called with a literal 4 or 5 and inlined, their loops are
# unrolled and their tuples held in registers
_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


def state_scale(n: int) -> np.ndarray:
    """SI units per scaled unit of each state (n,): 1, except ``SIGMA_SCALE`` Pa for σ."""
    scale = np.ones(n)
    scale[3] = SIGMA_SCALE
    return scale


def make_constants(
    n: int,
    unknown_input: int,
    dt: float,
    n_substeps: int,
    R: float,
    rho: float,
    epsilon: float,
    gate: float,
    max_rejections: int,
    q_interval: np.ndarray,
    p0_diag: np.ndarray,
    x0: np.ndarray,
    model: np.ndarray,
    v_max: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(settings, counts, model)`` of :func:`filter_step`; ``q_interval``, ``p0_diag``, ``x0`` scaled.

    ``unknown_input``: ``INPUT_NONE`` (plain EKF), ``INPUT_SLIDING`` (d̂ = −ρ sat(e, ε), n = 4) or
    ``INPUT_STATE`` (d the fifth state, n = 5). The per-interval Q is spread evenly over the
    ``n_substeps`` Euler sub-steps of length dt / n_substeps. Voltages are clipped to
    [0, ``v_max``] (V).
    """
    settings = np.zeros(SET_BLOCKS + 3 * n)
    settings[SET_H] = dt / n_substeps
    settings[SET_R] = R
    settings[SET_RHO] = rho
    settings[SET_EPS] = epsilon
    settings[SET_GATE] = gate
    settings[SET_VMAX] = v_max
    settings[SET_BLOCKS : SET_BLOCKS + n] = np.asarray(q_interval, dtype=np.float64) / n_substeps
    settings[SET_BLOCKS + n : SET_BLOCKS + 2 * n] = p0_diag
    settings[SET_BLOCKS + 2 * n : SET_BLOCKS + 3 * n] = x0
    counts = np.zeros(N_COUNTS, dtype=np.int64)
    counts[COUNT_SUBSTEPS] = n_substeps
    counts[COUNT_MAX_REJECTIONS] = max_rejections
    if (unknown_input == INPUT_STATE) != (n == 5):
        raise ValueError(
            f"the unknown input is the fifth state exactly when n = 5, got n={n}, {unknown_input=}"
        )
    counts[COUNT_INPUT] = unknown_input
    return settings, counts, np.ascontiguousarray(model, dtype=np.float64)


@_jit
def scaled_rates(th, om, T, s, V, p):
    """(θ̇, ω̇, Ṫ, σ̇/SIGMA_SCALE) of the plant with no transformation branch, at σ = s MPa,
    without the unknown input."""
    th_dot, om_dot, T_dot, sigma_dot, _ = rates(th, om, T, s * SIGMA_SCALE, V, NO_BRANCH, 0.0, p)
    return th_dot, om_dot, T_dot, sigma_dot / SIGMA_SCALE


@_jit
def model_jacobian_entries(th, T, s, p):
    """The non-constant entries ``(a10, a11, a13, a22, a31, a32, a34)`` of the Jacobian
    A = ∂ẋ/∂x of :func:`scaled_rates` plus the unknown input, x = (θ, ω, T, σ (MPa), d), at
    θ = ``th``, T = ``T``, σ = ``s`` MPa (a13 = 0 for a slack wire, s ≤ 0); a01 = 1, the rest 0.
    The sparse form of the plant's Jacobian (``sma_gym.model.jacobian``) with no branch, from the
    same term derivatives (its dense form costs ≈ 2× the whole filter step)."""
    a22 = heat_rate_dT(T, p)
    a10 = -load_torque_dtheta(th, p) * p[SLOT.INV_J]
    a11 = -p[SLOT.DAMPING] * p[SLOT.INV_J]
    a13 = (p[SLOT.AREA_R] if s > 0.0 else 0.0) * SIGMA_SCALE * p[SLOT.INV_J]
    a31 = -p[SLOT.E_MOD] * p[SLOT.R_OVER_L0] / SIGMA_SCALE
    a32 = p[SLOT.THETA_TH] * a22 / SIGMA_SCALE
    a34 = p[SLOT.TRANSFORMATION] / SIGMA_SCALE
    return a10, a11, a13, a22, a31, a32, a34


@_jit
def euler_matrix(x, h, p, F):
    """F = I + h·A of one Euler sub-step at ``x`` (scaled, n = 4 or 5), written into ``F`` (n, n)."""
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            F[i, j] = 0.0
        F[i, i] = 1.0
    a10, a11, a13, a22, a31, a32, a34 = model_jacobian_entries(x[0], x[2], x[3], p)
    F[0, 1] = h
    F[1, 0] = h * a10
    F[1, 1] += h * a11
    F[1, 3] = h * a13
    F[2, 2] += h * a22
    F[3, 1] = h * a31
    F[3, 2] = h * a32
    if n > 4:  # d is the fifth state
        F[3, 4] = h * a34


@_jit
def _column_of_ap(P, c, augmented, a10, a11, a13, a22, a31, a32, a34):
    """Column ``c`` of M = A P as a 5-tuple (entry 4 is 0; rows of A as in :func:`predict`)."""
    p1 = P[1, c]
    m3 = a31 * p1 + a32 * P[2, c]
    if augmented:
        m3 += a34 * P[4, c]
    return (p1, a10 * P[0, c] + a11 * p1 + a13 * P[3, c], a22 * P[2, c], m3, 0.0)


@_jit
def predict(x, P, d, V, settings, counts, p):
    """:func:`predict_n` for a state of 4 or 5 entries (``x`` (n,), ``P`` (n, n))."""
    if x.shape[0] == 4:
        predict_n(x, P, d, V, settings, counts, p, 4)
    elif x.shape[0] == 5:
        predict_n(x, P, d, V, settings, counts, p, 5)
    else:
        raise ValueError("predict: the state must have 4 or 5 entries")


@_jit_inline
def predict_n(x, P, d, V, settings, counts, p, n):
    """Time update over one control interval: ``n_sub`` Euler sub-steps at voltage V, in place.

    x ← f(x, V) + φ d, P ← F P Fᵀ + Q_sub at every sub-step, φ = [0, 0, 0, Ω h]ᵀ. With
    ``INPUT_STATE`` the unknown input is the state x[4] (a random walk) and ``d`` is ignored.
    F = I + h A is used through the sparsity of A: F P Fᵀ = P + h (M + Mᵀ) + h² M Aᵀ, M = A P.
    M is a tuple of its columns (no array is allocated); ``n`` = 4 or 5 is the state size.
    """
    h = settings[SET_H]
    augmented = counts[COUNT_INPUT] == INPUT_STATE
    hh = h * h
    for _ in range(counts[COUNT_SUBSTEPS]):
        th, T = x[0], x[2]
        a10, a11, a13, a22, a31, a32, a34 = model_jacobian_entries(th, T, x[3], p)
        if not augmented:
            a34 = 0.0
        r0, r1, r2, r3 = scaled_rates(th, x[1], T, x[3], V, p)
        dd = x[4] if augmented else d
        x[0] += h * r0
        x[1] += h * r1
        x[2] += h * r2
        x[3] += h * (r3 + p[SLOT.TRANSFORMATION] * dd / SIGMA_SCALE)
        # M = A P by columns, M[i, j] = columns[j][i], from P before this sub-step's update
        a = (a10, a11, a13, a22, a31, a32, a34)
        c0 = _column_of_ap(P, 0, augmented, *a)
        c1 = _column_of_ap(P, 1, augmented, *a)
        c2 = _column_of_ap(P, 2, augmented, *a)
        c3 = _column_of_ap(P, 3, augmented, *a)
        c4 = _column_of_ap(P, 4, augmented, *a) if augmented else (0.0, 0.0, 0.0, 0.0, 0.0)
        columns = (c0, c1, c2, c3, c4)
        for i in range(n):
            # (M Aᵀ)[i, j] = Σ_k M[i, k] A[j, k]
            row = (c0[i], c1[i], c2[i], c3[i], c4[i])  # M[i, :]
            m0, m1, m2, m3 = row[0], row[1], row[2], row[3]
            m4 = row[4] if augmented else 0.0
            mat = (m1, a10 * m0 + a11 * m1 + a13 * m3, a22 * m2, a31 * m1 + a32 * m2 + a34 * m4, 0.0)
            column_i = columns[i]  # M[:, i]
            for j in range(i, n):
                v = P[i, j] + h * (row[j] + column_i[j]) + hh * mat[j]
                P[i, j] = v
                P[j, i] = v
        for i in range(n):
            P[i, i] += settings[SET_BLOCKS + i]


@_jit
def correct(x, P, e, R):
    """:func:`correct_n` for a state of any size n (``x`` (n,), ``P`` (n, n))."""
    n = x.shape[0]
    if n == 4:
        correct_n(x, P, e, R, 4)
    elif n == 5:
        correct_n(x, P, e, R, 5)
    else:
        correct_n(x, P, e, R, n)


@_jit_inline
def correct_n(x, P, e, R, n):
    """Measurement update with H = [1, 0, …], Joseph form, in place; ``e`` = y − θ̂ (prior).

    P ← (I − K H) P (I − K H)ᵀ + K R Kᵀ, K = P[:, 0] / S, with A = (I − K H) P = P − K P[0, :].
    No array is allocated: K and A are formed entry by entry from the prior P, whose entries the
    update reads before it writes them (rows and, within a row, columns last to first; row and
    column 0, which K and A read, are written last). ``n``: the state size.
    """
    S = P[0, 0] + R
    for i in range(n):
        x[i] += P[i, 0] / S * e
    for i in range(n - 1, -1, -1):
        k_i = P[i, 0] / S
        a_i0 = P[i, 0] - k_i * P[0, 0]  # A[i, 0]
        p_0i = P[0, i]
        for j in range(n - 1, i - 1, -1):
            k_j = P[j, 0] / S
            a_ij = P[i, j] - k_i * P[0, j]
            a_ji = P[j, i] - k_j * p_0i
            a_j0 = P[j, 0] - k_j * P[0, 0]
            v = 0.5 * ((a_ij - a_i0 * k_j) + (a_ji - a_j0 * k_i)) + k_i * R * k_j
            P[i, j] = v
            P[j, i] = v


@_jit
def saturation(s, eps):
    """sat(s, ε): s/ε inside |s| ≤ ε, sign(s) outside (paper eq. 12)."""
    if s > eps:
        return 1.0
    if s < -eps:
        return -1.0
    return s / eps


@_jit
def reinitialise(x, P, memory, y, settings, keep):
    """Restart from the measurement: θ̂ = y, ω̂ = 0, d̂ = 0, P = diag(P0); T̂ and σ̂ kept if
    ``keep`` (after gated innovations), else back to the reset guess (after a non-finite step)."""
    n = x.shape[0]
    x0 = SET_BLOCKS + 2 * n
    p0 = SET_BLOCKS + n
    x[0] = y
    x[1] = 0.0
    for i in range(2, 4):
        if not (keep and math.isfinite(x[i])):
            x[i] = settings[x0 + i]
    for i in range(4, n):
        x[i] = 0.0
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.0
        P[i, i] = settings[p0 + i]
    memory[MEMORY_D] = 0.0
    memory[MEMORY_REJECTED] = 0.0


@_jit
def _all_finite(x, P):
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return False
        for j in range(n):
            if not math.isfinite(P[i, j]):
                return False
    return P[0, 0] > 0.0


@_jit
def filter_step(x, P, memory, y, V, constants):
    """:func:`filter_step_n` for the state size of ``x`` (4 or 5): the estimators' compiled step."""
    if x.shape[0] == 4:
        return filter_step_n(x, P, memory, y, V, constants, 4)
    if x.shape[0] == 5:
        return filter_step_n(x, P, memory, y, V, constants, 5)
    raise ValueError("filter_step: the state must have 4 or 5 entries")


@_jit_inline
def filter_step_n(x, P, memory, y, V, constants, n):
    """One control interval of the EKF-UI / EKF / augmented EKF, in place; returns an event code.

    A non-finite ``y`` or ``V`` returns EVENT_BAD_INPUT and changes nothing; V is clipped to
    [0, V_max] (the model is even in V: −5 V would heat like +5 V). Time update with the held d̂
    (paper eq. 6), innovation e = y − θ̂_{k+1|k} (eq. 7), normalised by √(P_θθ + R). If |e|/√S
    exceeds ``gate`` (> 0) the update is skipped (EVENT_GATED); after ``max_rejections`` gated
    steps in a row, or if the estimate stops being finite, the filter restarts from y
    (EVENT_REINIT). Otherwise the Joseph-form update (eq. 5) and, with the sliding-mode input,
    d̂ = −ρ sat(e, ε) for the next interval (eqs. 11–12).
    """
    settings, counts, p = constants
    if not (math.isfinite(y) and math.isfinite(V)):
        return EVENT_BAD_INPUT
    V = min(max(V, 0.0), settings[SET_VMAX])
    predict_n(x, P, memory[MEMORY_D], V, settings, counts, p, n)
    e = y - x[0]
    R = settings[SET_R]
    S = P[0, 0] + R
    if not (math.isfinite(e) and S > 0.0 and _all_finite(x, P)):
        reinitialise(x, P, memory, y, settings, False)
        return EVENT_REINIT
    gate = settings[SET_GATE]
    if gate > 0.0 and abs(e / math.sqrt(S)) > gate:
        memory[MEMORY_REJECTED] += 1.0
        if memory[MEMORY_REJECTED] >= counts[COUNT_MAX_REJECTIONS]:
            reinitialise(x, P, memory, y, settings, True)
            return EVENT_REINIT
        return EVENT_GATED
    memory[MEMORY_REJECTED] = 0.0
    correct_n(x, P, e, R, n)
    if counts[COUNT_INPUT] == INPUT_SLIDING:
        memory[MEMORY_D] = -settings[SET_RHO] * saturation(e, settings[SET_EPS])
    if not _all_finite(x, P):
        reinitialise(x, P, memory, y, settings, False)
        return EVENT_REINIT
    return EVENT_NONE


@_jit
def write_estimate(x, P, memory, constants, estimate, estimate_std):
    """SI ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` into ``estimate`` (5,) and √diag P (SI, 4) into ``estimate_std``."""
    estimate[0] = x[0]
    estimate[1] = x[1]
    estimate[2] = x[2]
    estimate[3] = x[3] * SIGMA_SCALE
    estimate[4] = x[4] if constants[COUNTS][COUNT_INPUT] == INPUT_STATE else memory[MEMORY_D]
    estimate_std[0] = math.sqrt(max(P[0, 0], 0.0))
    estimate_std[1] = math.sqrt(max(P[1, 1], 0.0))
    estimate_std[2] = math.sqrt(max(P[2, 2], 0.0))
    estimate_std[3] = math.sqrt(max(P[3, 3], 0.0)) * SIGMA_SCALE
