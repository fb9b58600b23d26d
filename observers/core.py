"""Numba-compiled filter arithmetic of the observers (docs/model.md §3): pure functions on arrays.

One implementation serves every estimator: the EKF-UI of the paper, the plain EKF (d̂ ≡ 0) and
the augmented-state EKF (ξ̇ carried as a random-walk fifth state). The dimension n of the state
array selects the model: n = 4 is ``[θ, ω, T, σ]`` with d̂ held in the filter memory, n = 5 is
``[θ, ω, T, σ, d]``.

**Internal units.** σ is carried in MPa inside ``x`` and ``P`` (``SIGMA_SCALE`` Pa per unit),
which keeps the covariance well conditioned (P_θθ ≈ 1e-6 rad², P_σσ ≈ 1e14 Pa² otherwise).
The wrappers in :mod:`observers.estimators` convert to and from SI.

**Per-filter arrays** (slices of batched arrays work):

- ``x`` (n,): the estimate, internal units;
- ``P`` (n, n): its covariance, internal units;
- ``mem`` (``N_MEM``,): ``[d̂ (1/s), consecutive gated innovations, last normalised innovation]``;
- ``cfg``: the tuning vector built by :func:`make_config` (layout ``CFG_*`` below);
- ``p``: :meth:`SMAArmParams.core_vector` of the observer's model.

:func:`filter_step` does one control interval in place and returns an event code
(``EVENT_NONE``, ``EVENT_GATED``, ``EVENT_REINIT``, or ``EVENT_BAD_INPUT`` for a non-finite
voltage or measurement, which changes nothing). A finite voltage outside [0, V_max] is clipped
to it, as the plant's supply does (``cfg[CFG_VMAX]``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sma_gym.physics import (
    AREA_R,
    DAMPING,
    E_MOD,
    GRAVITY_MOMENT,
    H0,
    H2,
    INV_HEAT_CAP,
    INV_J,
    K_S,
    OMEGA,
    R_OVER_L0,
    SURFACE,
    T_AMB,
    THETA_S0,
    THETA_TH,
    heat_rate,
)

SIGMA_SCALE = 1e6  # Pa per internal σ unit (MPa)

# filter memory layout
MEM_D, MEM_REJECTED, MEM_NIS = 0, 1, 2
N_MEM = 3

# event codes returned by filter_step
EVENT_NONE, EVENT_GATED, EVENT_REINIT, EVENT_BAD_INPUT = 0, 1, 2, -1

# cfg layout: scalars, then three blocks of n entries (Q per sub-step, P0 diagonal, x0)
CFG_H, CFG_NSUB, CFG_R, CFG_RHO, CFG_EPS, CFG_GATE, CFG_MAXREJ, CFG_UI, CFG_VMAX = 0, 1, 2, 3, 4, 5, 6, 7, 8
CFG_BLOCKS = 9

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


def make_config(
    n: int,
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
    v_max: float = math.inf,
) -> np.ndarray:
    """The cfg vector of :func:`filter_step`; ``q_interval``, ``p0_diag``, ``x0`` in internal units.

    ``rho`` = 0 turns the sliding-mode unknown input off (plain EKF). The per-interval Q is spread
    evenly over the ``n_substeps`` Euler sub-steps of length dt / n_substeps. Voltages are
    clipped to [0, ``v_max``] (V).
    """
    cfg = np.zeros(CFG_BLOCKS + 3 * n)
    cfg[CFG_H] = dt / n_substeps
    cfg[CFG_NSUB] = n_substeps
    cfg[CFG_R] = R
    cfg[CFG_RHO] = rho
    cfg[CFG_EPS] = epsilon
    cfg[CFG_GATE] = gate
    cfg[CFG_MAXREJ] = max_rejections
    cfg[CFG_UI] = 1.0 if (n == 4 and rho > 0.0) else 0.0
    cfg[CFG_VMAX] = v_max
    cfg[CFG_BLOCKS : CFG_BLOCKS + n] = np.asarray(q_interval, dtype=np.float64) / n_substeps
    cfg[CFG_BLOCKS + n : CFG_BLOCKS + 2 * n] = p0_diag
    cfg[CFG_BLOCKS + 2 * n : CFG_BLOCKS + 3 * n] = x0
    return cfg


@_jit
def heat_rate_dT(T, p):
    """∂Ṫ/∂T (1/s) = −A_s [h(T) + 2 h2 T (T − T_amb)] / (m_w c_p)."""
    h = p[H0] + p[H2] * T * T
    return -p[SURFACE] * (h + 2.0 * p[H2] * T * (T - p[T_AMB])) * p[INV_HEAT_CAP]


@_jit
def model_rates(th, om, T, s, V, p):
    """The observer model's (θ̇, ω̇, Ṫ, σ̇₀/SIGMA_SCALE) without the unknown input, σ = s MPa."""
    T_dot = heat_rate(T, V, p)
    torque = (
        p[AREA_R] * s * SIGMA_SCALE
        - p[DAMPING] * om
        - p[GRAVITY_MOMENT] * math.cos(th)
        - p[K_S] * (th - p[THETA_S0])
    )
    s_dot = (-p[E_MOD] * p[R_OVER_L0] * om + p[THETA_TH] * T_dot) / SIGMA_SCALE
    return om, torque * p[INV_J], T_dot, s_dot


@_jit
def model_jacobian(x, h, p, F):
    """F = I + h·A of one Euler sub-step at ``x`` (docs/model.md §3), written into ``F`` (n, n)."""
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            F[i, j] = 0.0
        F[i, i] = 1.0
    th, T = x[0], x[2]
    a22 = heat_rate_dT(T, p)
    F[0, 1] = h
    F[1, 0] = h * (p[GRAVITY_MOMENT] * math.sin(th) - p[K_S]) * p[INV_J]
    F[1, 1] = 1.0 - h * p[DAMPING] * p[INV_J]
    F[1, 3] = h * p[AREA_R] * SIGMA_SCALE * p[INV_J]
    F[2, 2] = 1.0 + h * a22
    F[3, 1] = -h * p[E_MOD] * p[R_OVER_L0] / SIGMA_SCALE
    F[3, 2] = h * p[THETA_TH] * a22 / SIGMA_SCALE
    if n == 5:
        F[3, 4] = h * p[OMEGA] / SIGMA_SCALE


@_jit
def predict(x, P, d, V, cfg, p):
    """Time update over one control interval: ``n_sub`` Euler sub-steps at voltage V, in place.

    x ← f(x, V) + φ d, P ← F P Fᵀ + Q_sub at every sub-step, φ = [0, 0, 0, Ω h]ᵀ. For n = 5 the
    unknown input is the state x[4] (a random walk) and ``d`` is ignored. F = I + h A is used
    through the sparsity of A: F P Fᵀ = P + h (M + Mᵀ) + h² M Aᵀ with M = A P.
    """
    n = x.shape[0]
    h = cfg[CFG_H]
    M = np.empty((n, n))
    for _ in range(int(cfg[CFG_NSUB])):
        th, T = x[0], x[2]
        a22 = heat_rate_dT(T, p)
        a10 = (p[GRAVITY_MOMENT] * math.sin(th) - p[K_S]) * p[INV_J]
        a11 = -p[DAMPING] * p[INV_J]
        a13 = p[AREA_R] * SIGMA_SCALE * p[INV_J]
        a31 = -p[E_MOD] * p[R_OVER_L0] / SIGMA_SCALE
        a32 = p[THETA_TH] * a22 / SIGMA_SCALE
        a34 = p[OMEGA] / SIGMA_SCALE if n == 5 else 0.0
        r0, r1, r2, r3 = model_rates(th, x[1], T, x[3], V, p)
        dd = x[4] if n == 5 else d
        x[0] += h * r0
        x[1] += h * r1
        x[2] += h * r2
        x[3] += h * (r3 + p[OMEGA] * dd / SIGMA_SCALE)
        # M = A P, row by row (the rows of A)
        for j in range(n):
            M[0, j] = P[1, j]
            M[1, j] = a10 * P[0, j] + a11 * P[1, j] + a13 * P[3, j]
            M[2, j] = a22 * P[2, j]
            M[3, j] = a31 * P[1, j] + a32 * P[2, j]
            if n == 5:
                M[3, j] += a34 * P[4, j]
                M[4, j] = 0.0
        hh = h * h
        for i in range(n):
            # (M Aᵀ)[i, j] = Σ_k M[i, k] A[j, k]
            m0, m1, m2, m3 = M[i, 0], M[i, 1], M[i, 2], M[i, 3]
            m4 = M[i, 4] if n == 5 else 0.0
            mat = (m1, a10 * m0 + a11 * m1 + a13 * m3, a22 * m2, a31 * m1 + a32 * m2 + a34 * m4, 0.0)
            for j in range(i, n):
                v = P[i, j] + h * (M[i, j] + M[j, i]) + hh * mat[j]
                P[i, j] = v
                P[j, i] = v
        for i in range(n):
            P[i, i] += cfg[CFG_BLOCKS + i]


@_jit
def correct(x, P, e, R):
    """Measurement update with H = [1, 0, …], Joseph form, in place; ``e`` = y − θ̂ (prior)."""
    n = x.shape[0]
    S = P[0, 0] + R
    K = np.empty(n)
    for i in range(n):
        K[i] = P[i, 0] / S
    for i in range(n):
        x[i] += K[i] * e
    # (I − K H) P (I − K H)ᵀ + K R Kᵀ, with (I − K H) P = P − K P[0, :]
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            A[i, j] = P[i, j] - K[i] * P[0, j]
    for i in range(n):
        for j in range(i, n):
            v = 0.5 * ((A[i, j] - A[i, 0] * K[j]) + (A[j, i] - A[j, 0] * K[i])) + K[i] * R * K[j]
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
def reinitialise(x, P, mem, y, cfg, keep):
    """Restart from the measurement: θ̂ = y, ω̂ = 0, d̂ = 0, P = diag(P0); T̂ and σ̂ kept if
    ``keep`` (after gated innovations), else back to the reset guess (after a non-finite step)."""
    n = x.shape[0]
    x0 = CFG_BLOCKS + 2 * n
    p0 = CFG_BLOCKS + n
    x[0] = y
    x[1] = 0.0
    for i in range(2, n):
        if not (keep and math.isfinite(x[i])):
            x[i] = cfg[x0 + i]
    if n == 5:
        x[4] = 0.0
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.0
        P[i, i] = cfg[p0 + i]
    mem[MEM_D] = 0.0
    mem[MEM_REJECTED] = 0.0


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
def filter_step(x, P, mem, y, V, cfg, p):
    """One control interval of the EKF-UI / EKF / augmented EKF, in place; returns an event code.

    A non-finite ``y`` or ``V`` returns EVENT_BAD_INPUT and changes nothing; V is clipped to
    [0, V_max] (the model is even in V: −5 V would heat like +5 V). Time update with the held d̂
    (paper eq. 6), innovation e = y − θ̂_{k+1|k} (eq. 7), normalised by √(P_θθ + R). If |e|/√S
    exceeds ``gate`` (> 0) the update is skipped (EVENT_GATED); after ``max_rejections`` gated
    steps in a row, or if the estimate stops being finite, the filter restarts from y
    (EVENT_REINIT). Otherwise the Joseph-form update (eq. 5) and, with the unknown input on,
    d̂ = −ρ sat(e, ε) for the next interval (eqs. 11–12).
    """
    if not (math.isfinite(y) and math.isfinite(V)):
        return EVENT_BAD_INPUT
    V = min(max(V, 0.0), cfg[CFG_VMAX])
    predict(x, P, mem[MEM_D], V, cfg, p)
    e = y - x[0]
    S = P[0, 0] + cfg[CFG_R]
    event = EVENT_NONE
    if not (math.isfinite(e) and S > 0.0 and _all_finite(x, P)):
        reinitialise(x, P, mem, y, cfg, False)
        mem[MEM_NIS] = 0.0
        return EVENT_REINIT
    z = e / math.sqrt(S)
    mem[MEM_NIS] = z
    gate = cfg[CFG_GATE]
    if gate > 0.0 and abs(z) > gate:
        mem[MEM_REJECTED] += 1.0
        if mem[MEM_REJECTED] >= cfg[CFG_MAXREJ]:
            reinitialise(x, P, mem, y, cfg, True)
            return EVENT_REINIT
        return EVENT_GATED
    mem[MEM_REJECTED] = 0.0
    correct(x, P, e, cfg[CFG_R])
    if cfg[CFG_UI] > 0.0:
        mem[MEM_D] = -cfg[CFG_RHO] * saturation(e, cfg[CFG_EPS])
    if not _all_finite(x, P):
        reinitialise(x, P, mem, y, cfg, False)
        event = EVENT_REINIT
    return event


@_jit
def write_estimate(x, P, mem, out, out_std):
    """SI estimate ``[θ̂, ω̂, T̂, σ̂ (Pa), d̂]`` into ``out`` (5,) and √diag P (SI, 4) into ``out_std``."""
    out[0] = x[0]
    out[1] = x[1]
    out[2] = x[2]
    out[3] = x[3] * SIGMA_SCALE
    out[4] = x[4] if x.shape[0] == 5 else mem[MEM_D]
    out_std[0] = math.sqrt(max(P[0, 0], 0.0))
    out_std[1] = math.sqrt(max(P[1, 1], 0.0))
    out_std[2] = math.sqrt(max(P[2, 2], 0.0))
    out_std[3] = math.sqrt(max(P[3, 3], 0.0)) * SIGMA_SCALE


@_jit
def run_filter(x, P, mem, ys, Vs, cfg, p, est, std, events):
    """Run :func:`filter_step` over ``Vs[k]`` (applied over interval k) and ``ys[k]`` (measured at
    its end); SI estimates into ``est`` (N, 5), ``std`` (N, 4), event codes into ``events`` (N,).
    Stops at the first non-finite input and returns its index (N if none)."""
    for k in range(ys.shape[0]):
        ev = filter_step(x, P, mem, ys[k], Vs[k], cfg, p)
        if ev == EVENT_BAD_INPUT:
            return k
        events[k] = ev
        write_estimate(x, P, mem, est[k], std[k])
    return ys.shape[0]


@_jit
def run_filter_covariances(x, P, mem, ys, Vs, cfg, p, covs):
    """Like :func:`run_filter` but keeps every posterior covariance (internal units) in ``covs``
    (N, n, n); returns the number of gated or re-initialised steps (-1 on a non-finite input)."""
    flagged = 0
    for k in range(ys.shape[0]):
        ev = filter_step(x, P, mem, ys[k], Vs[k], cfg, p)
        if ev == EVENT_BAD_INPUT:
            return -1
        if ev != EVENT_NONE:
            flagged += 1
        covs[k] = P
    return flagged


@_jit
def estimate_arrays(x, P, mem):
    """Freshly allocated ``(est, std)`` of :func:`write_estimate`."""
    est = np.empty(5)
    std = np.empty(4)
    write_estimate(x, P, mem, est, std)
    return est, std


@_jit
def step_and_observe(x, P, mem, y, V, ref, cfg, p, low, high):
    """:func:`filter_step`, then the estimated-state observation, in one call (the wrapper's step).

    Returns ``(event, obs, est, std)``: ``obs`` float32 ``[θ̂, ω̂, T̂, σ̂ (MPa), d̂, θ_ref]`` clipped
    to ``[low, high]``, ``est`` and ``std`` as :func:`write_estimate` (SI), all freshly allocated.
    """
    event = filter_step(x, P, mem, y, V, cfg, p)
    est, std = estimate_arrays(x, P, mem)
    obs = np.empty(6, dtype=np.float32)
    for i in range(6):
        v = ref if i == 5 else (est[i] / SIGMA_SCALE if i == 3 else est[i])
        obs[i] = min(max(v, low[i]), high[i])
    return event, obs, est, std
