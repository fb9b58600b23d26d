"""The physics core of the SMA arm (docs/model.md §2): pure functions of plain numbers.

Every function here is compiled by numba (``cache=True``) and reads the parameters from the
float64 vector of :meth:`SMAArmParams.core_vector`, so the scalar env, the batched env and the
statics helpers run one implementation. ``NUMBA_DISABLE_JIT=1`` runs the same code as Python.

State ``x = [θ (rad), ω (rad/s), T (°C), σ (Pa), ξ (–)]``; the two Liang–Rogers memories
``mem = [ξ_M, ξ_A]`` (fraction when the present heating / cooling began).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sma_gym.rewards import reward_value

# Layout of SMAArmParams.core_vector().
INV_HEAT_CAP, INV_R, SURFACE, H0, H2, T_AMB = 0, 1, 2, 3, 4, 5
A_A, A_M, AS0, MF, C_A, C_M = 6, 7, 8, 9, 10, 11
E_MOD, OMEGA, THETA_TH, R_OVER_L0 = 12, 13, 14, 15
INV_J, DAMPING, GRAVITY_MOMENT, K_S, THETA_S0, AREA_R = 16, 17, 18, 19, 20, 21
N_CORE = 22

NO_BRANCH, HEATING, COOLING = 0, 1, 2

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
# The helpers of `advance` are inlined into their callers at numba-IR level (≈ 15 % faster than
# LLVM's own choices, the same arithmetic, so the same bits); each stays callable from Python.
_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


@_jit_inline
def heat_rate(T, V, p):
    """Ṫ (°C/s) = [V²/R − h(T) A_s (T − T_amb)] / (m_w c_p), h = h0 + h2 T²."""
    h = p[H0] + p[H2] * T * T
    return (V * V * p[INV_R] - h * p[SURFACE] * (T - p[T_AMB])) * p[INV_HEAT_CAP]


@_jit_inline
def _clip_phase(phi):
    return min(max(phi, 0.0), math.pi)


@_jit_inline
def phase_heating(T, sigma, p):
    """φ_A = a_A (T − A_s° − σ/C_A), unclipped."""
    return p[A_A] * (T - p[AS0] - sigma / p[C_A])


@_jit_inline
def phase_cooling(T, sigma, p):
    """φ_M = a_M (T − M_f − σ/C_M), unclipped."""
    return p[A_M] * (T - p[MF] - sigma / p[C_M])


@_jit_inline
def select_branch(x1, x2, x3, x4, V, p):
    """The transformation branch at a state: HEATING, COOLING or NO_BRANCH (docs/model.md §2)."""
    T_dot = heat_rate(x2, V, p)
    sigma0_dot = -p[E_MOD] * p[R_OVER_L0] * x1 + p[THETA_TH] * T_dot
    phi_a = phase_heating(x2, x3, p)
    if 0.0 < phi_a < math.pi and T_dot - sigma0_dot / p[C_A] > 0.0 and x4 > 0.0:
        return HEATING
    phi_m = phase_cooling(x2, x3, p)
    if 0.0 < phi_m < math.pi and T_dot - sigma0_dot / p[C_M] < 0.0 and x4 < 1.0:
        return COOLING
    return NO_BRANCH


@_jit_inline
def rates(x0, x1, x2, x3, V, branch, memory, p):
    """Time derivatives (θ̇, ω̇, Ṫ, σ̇, ξ̇) on a held branch with a held memory.

    ``memory`` is ξ_M on the heating branch and ξ_A on the cooling branch. The branch stays
    active only while the effective temperature T − σ/C moves in its own direction.
    """
    T_dot = heat_rate(x2, V, p)
    sigma0_dot = -p[E_MOD] * p[R_OVER_L0] * x1 + p[THETA_TH] * T_dot
    xi_T = 0.0
    xi_sigma = 0.0
    if branch == HEATING:
        if T_dot - sigma0_dot / p[C_A] > 0.0:
            phi = _clip_phase(phase_heating(x2, x3, p))
            xi_T = -0.5 * memory * p[A_A] * math.sin(phi)
            xi_sigma = -xi_T / p[C_A]
    elif branch == COOLING and T_dot - sigma0_dot / p[C_M] < 0.0:
        phi = _clip_phase(phase_cooling(x2, x3, p))
        xi_T = -0.5 * (1.0 - memory) * p[A_M] * math.sin(phi)
        xi_sigma = -xi_T / p[C_M]
    omega = p[OMEGA]
    sigma_dot = (sigma0_dot + omega * xi_T * T_dot) / (1.0 - omega * xi_sigma)
    xi_dot = xi_T * T_dot + xi_sigma * sigma_dot
    torque = (
        p[AREA_R] * max(x3, 0.0)
        - p[DAMPING] * x1
        - p[GRAVITY_MOMENT] * math.cos(x0)
        - p[K_S] * (x0 - p[THETA_S0])
    )
    return x1, torque * p[INV_J], T_dot, sigma_dot, xi_dot


@_jit_inline
def rebase_memories(T, sigma, xi, p):
    """(ξ_M, ξ_A) that put both cosine curves through the present point, φ clipped to [0, π]."""
    den_a = 0.5 * (math.cos(_clip_phase(phase_heating(T, sigma, p))) + 1.0)
    xi_m = 1.0 if den_a < 1e-12 else min(xi / den_a, 1.0)
    c = math.cos(_clip_phase(phase_cooling(T, sigma, p)))
    xi_a = 0.0 if 1.0 - c < 1e-12 else min(max((2.0 * xi - (1.0 + c)) / (1.0 - c), 0.0), xi)
    return xi_m, xi_a


@_jit_inline
def rk4_step(x, mem, V, h, p):
    """One RK4 step of length h (s), in place on ``x`` (5,) and ``mem`` (2,).

    Branch and memory are held over the step; afterwards ξ is clipped to [0, 1] (with σ moved
    by Ω Δξ so that σ stays consistent with the integral form of the constitutive law) and both
    memories are re-based.
    """
    x0, x1, x2, x3, x4 = x[0], x[1], x[2], x[3], x[4]
    branch = select_branch(x1, x2, x3, x4, V, p)
    m = mem[0] if branch == HEATING else mem[1]
    a0, a1, a2, a3, a4 = rates(x0, x1, x2, x3, V, branch, m, p)
    hh = 0.5 * h
    b0, b1, b2, b3, b4 = rates(x0 + hh * a0, x1 + hh * a1, x2 + hh * a2, x3 + hh * a3, V, branch, m, p)
    c0, c1, c2, c3, c4 = rates(x0 + hh * b0, x1 + hh * b1, x2 + hh * b2, x3 + hh * b3, V, branch, m, p)
    d0, d1, d2, d3, d4 = rates(x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3, V, branch, m, p)
    s = h / 6.0
    x0 += s * (a0 + 2.0 * (b0 + c0) + d0)
    x1 += s * (a1 + 2.0 * (b1 + c1) + d1)
    x2 += s * (a2 + 2.0 * (b2 + c2) + d2)
    x3 += s * (a3 + 2.0 * (b3 + c3) + d3)
    xi = x4 + s * (a4 + 2.0 * (b4 + c4) + d4)
    xi_clipped = min(max(xi, 0.0), 1.0)
    x3 += p[OMEGA] * (xi_clipped - xi)
    x[0], x[1], x[2], x[3], x[4] = x0, x1, x2, x3, xi_clipped
    mem[0], mem[1] = rebase_memories(x2, x3, xi_clipped, p)


@_jit
def advance(x, mem, V, n_sub, h, p):
    """``n_sub`` RK4 steps of length h at constant voltage V; returns the mean ξ̇ (1/s)."""
    xi_start = x[4]
    for _ in range(n_sub):
        rk4_step(x, mem, V, h, p)
    return (x[4] - xi_start) / (n_sub * h)


def initial_memories(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The memories [ξ_M, ξ_A] of a state that starts at rest on both curves."""
    return np.array(rebase_memories(float(x[2]), float(x[3]), float(x[4]), p))


# Batched kernels of the vector env -------------------------------------------------------------
# Reward weights, in the order of `sma_gym.rewards.reward_value`.
W_TRACKING, W_SCALE, W_POWER, W_OVER_T, W_BAND, W_TERMINATION = 0, 1, 2, 3, 4, 5
N_WEIGHTS = 6

_reward_value = _jit(reward_value)


@_jit
def observe_env(i, x, noise, k, ref_values, limits, noise_std, obs, ref_now):
    """The scalar env's observation of arm ``i`` at its step ``k[i]``, into ``obs[i]`` (float32
    ``[θ + noise_std·w, θ_ref]`` clipped to [−π, π]) and ``ref_now[i]`` (θ_ref, rad, float64).

    ``noise[i]`` holds two blocks of NOISE_CHUNK standard normal draws: step k reads draw
    k mod NOISE_CHUNK of block (k // NOISE_CHUNK) mod 2 (the caller refills the other block).
    Clipping before the float32 cast gives the same float32 as the scalar env's clip after it.
    """
    chunk = noise.shape[1] // 2
    kk = k[i]
    theta = x[i, 0] + noise_std * noise[i, ((kk // chunk) % 2) * chunk + kk % chunk]
    ref = ref_values[i, min(kk, int(limits[i, 2]))]
    ref_now[i] = ref
    obs[i, 0] = min(max(theta, -math.pi), math.pi)
    obs[i, 1] = min(max(ref, -math.pi), math.pi)


@_jit
def observe_rows(rows, x, noise, k, ref_values, limits, noise_std, obs, ref_now):
    """:func:`observe_env` for the arms ``rows`` (after resets)."""
    for i in rows:
        observe_env(i, x, noise, k, ref_values, limits, noise_std, obs, ref_now)


@_jit
def step_env(i, x, mem, V, active, n_sub, h, core, limits, ref_values, k, w, terminate, noise, noise_std, out,
             flags, obs, ref_now):  # fmt: skip
    """Step arm ``i`` of a batch by one control period, in place (the body of `step_batch`).

    Runs the scalar :func:`advance` on row i, then the env's bookkeeping: step counter ``k``,
    ``out[i] = [mean ξ̇ (1/s), reward]``, ``flags[i] = [finite, terminated, truncated]`` and the
    observation (:func:`observe_env`). Rows with ``active[i]`` False are left alone (flags
    [True, False, False]). ``limits[i] = [V_max (V), T_max (°C), max_steps]``.
    """
    if not active[i]:
        flags[i, 0], flags[i, 1], flags[i, 2] = True, False, False
        return
    xi = x[i]
    out[i, 0] = advance(xi, mem[i], V[i], n_sub, h, core[i])
    k[i] += 1
    t_max = limits[i, 1]
    max_steps = int(limits[i, 2])
    finite = math.isfinite(xi[0]) and math.isfinite(xi[1]) and math.isfinite(xi[2]) and math.isfinite(xi[3])
    terminated = finite and xi[2] > t_max and terminate
    error = xi[0] - ref_values[i, min(k[i], max_steps)]
    out[i, 1] = _reward_value(
        error, V[i], xi[2], terminated, w[W_TRACKING], w[W_SCALE], w[W_POWER], w[W_OVER_T],
        w[W_BAND], w[W_TERMINATION], limits[i, 0], t_max,
    )  # fmt: skip
    flags[i, 0] = finite
    flags[i, 1] = terminated
    flags[i, 2] = k[i] >= max_steps
    observe_env(i, x, noise, k, ref_values, limits, noise_std, obs, ref_now)


@numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)
def step_batch(x, mem, V, active, n_sub, h, core, limits, ref_values, k, w, terminate, noise, noise_std, out,
               flags, obs, ref_now):  # fmt: skip
    """:func:`step_env` for every arm of the batch, spread over the cores (``numba.prange``).

    Shapes: x (N, 5), mem (N, 2), V (N,) volts, active (N,) bool, core (N, N_CORE), limits (N, 3),
    ref_values (N, max_steps + 1) rad, k (N,) int64, w (N_WEIGHTS,), noise (N, 2 NOISE_CHUNK),
    out (N, 2), flags (N, 3) bool, obs (N, 2) float32, ref_now (N,).
    """
    for i in numba.prange(x.shape[0]):
        step_env(i, x, mem, V, active, n_sub, h, core, limits, ref_values, k, w, terminate, noise, noise_std,
                 out, flags, obs, ref_now)  # fmt: skip


@_jit
def step_batch_serial(x, mem, V, active, n_sub, h, core, limits, ref_values, k, w, terminate, noise,
                      noise_std, out, flags, obs, ref_now):  # fmt: skip
    """:func:`step_batch` on one core: cheaper for small batches (no thread start-up)."""
    for i in range(x.shape[0]):
        step_env(i, x, mem, V, active, n_sub, h, core, limits, ref_values, k, w, terminate, noise, noise_std,
                 out, flags, obs, ref_now)  # fmt: skip
