"""The plant integrator of the SMA arm and the batched kernels of the vector env (docs/model.md §2).

The equations are :mod:`sma_gym.model` (state layout ``STATE``, plant vector ``SLOT``, rates,
Jacobian); this module integrates them: :func:`rk4_step` and :func:`advance` on one arm, then the
vector env's kernels. Every function is compiled by numba (``cache=True``) and reads the
parameters from the plant vector of :meth:`SMAArmParams.plant_vector`, so the scalar env and the
batched env run one implementation. ``NUMBA_DISABLE_JIT=1`` runs the same
code as Python.

The two Liang–Rogers ``memories`` are ``[ξ_M, ξ_A]`` (fraction when the present heating / cooling
began).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sma_gym.model import (
    COOLING,
    HEATING,
    N_PLANT,
    NO_BRANCH,
    SLOT,
    STATE,
    heat_rate,
    rates,
    rebase_memories,
    select_branch,
)
from sma_gym.rewards import reward_value

__all__ = [
    "COOLING",
    "HEATING",
    "NO_BRANCH",
    "N_CORE",
    "advance",
    "heat_rate",
    "initial_memories",
    "rates",
    "rebase_memories",
    "rk4_step",
    "select_branch",
    "step_batch",
    "step_batch_serial",
    "step_env",
]

N_CORE = N_PLANT  # the plant vector's length under the vector env's name
# The plant-vector slots under their flat names, as observers/core.py imports them (Ω is OMEGA there).
INV_HEAT_CAP, INV_R, SURFACE, H0, H2, T_AMB = (SLOT.INV_HEAT_CAP, SLOT.INV_R, SLOT.SURFACE, SLOT.H0, SLOT.H2,
                                               SLOT.T_AMB)  # fmt: skip
E_MOD, OMEGA, THETA_TH, R_OVER_L0 = SLOT.E_MOD, SLOT.TRANSFORMATION, SLOT.THETA_TH, SLOT.R_OVER_L0
INV_J, DAMPING, GRAVITY_MOMENT = SLOT.INV_J, SLOT.DAMPING, SLOT.GRAVITY_MOMENT
K_S, THETA_S0, AREA_R = SLOT.K_S, SLOT.THETA_S0, SLOT.AREA_R

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
_jit_inline = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


@_jit_inline
def rk4_step(x, memories, V, h, p):
    """One RK4 step of length h (s), in place on the state ``x`` (5,) and ``memories`` (2,).

    Branch and memory are held over the step; afterwards ξ is clipped to [0, 1] (with σ moved
    by Ω Δξ so that σ stays consistent with the integral form of the constitutive law) and both
    memories are re-based.
    """
    theta, omega, temperature, stress, xi = (
        x[STATE.THETA], x[STATE.OMEGA], x[STATE.TEMPERATURE], x[STATE.STRESS], x[STATE.MARTENSITE],
    )  # fmt: skip
    branch = select_branch(omega, temperature, stress, xi, V, p)
    m = memories[0] if branch == HEATING else memories[1]
    a0, a1, a2, a3, a4 = rates(theta, omega, temperature, stress, V, branch, m, p)
    hh = 0.5 * h
    b0, b1, b2, b3, b4 = rates(
        theta + hh * a0, omega + hh * a1, temperature + hh * a2, stress + hh * a3, V, branch, m, p
    )
    c0, c1, c2, c3, c4 = rates(
        theta + hh * b0, omega + hh * b1, temperature + hh * b2, stress + hh * b3, V, branch, m, p
    )
    d0, d1, d2, d3, d4 = rates(
        theta + h * c0, omega + h * c1, temperature + h * c2, stress + h * c3, V, branch, m, p
    )
    s = h / 6.0
    theta += s * (a0 + 2.0 * (b0 + c0) + d0)
    omega += s * (a1 + 2.0 * (b1 + c1) + d1)
    temperature += s * (a2 + 2.0 * (b2 + c2) + d2)
    stress += s * (a3 + 2.0 * (b3 + c3) + d3)
    xi_new = xi + s * (a4 + 2.0 * (b4 + c4) + d4)
    xi_clipped = min(max(xi_new, 0.0), 1.0)
    stress += p[SLOT.TRANSFORMATION] * (xi_clipped - xi_new)
    x[STATE.THETA], x[STATE.OMEGA], x[STATE.TEMPERATURE], x[STATE.STRESS] = theta, omega, temperature, stress
    x[STATE.MARTENSITE] = xi_clipped
    memories[0], memories[1] = rebase_memories(temperature, stress, xi_clipped, p)


@_jit
def advance(x, memories, V, n_sub, h, p):
    """``n_sub`` RK4 steps of length h at constant voltage V; returns the mean ξ̇ (1/s)."""
    xi_start = x[STATE.MARTENSITE]
    for _ in range(n_sub):
        rk4_step(x, memories, V, h, p)
    return (x[STATE.MARTENSITE] - xi_start) / (n_sub * h)


def initial_memories(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The memories [ξ_M, ξ_A] of a state that starts at rest on both curves."""
    return np.array(
        rebase_memories(float(x[STATE.TEMPERATURE]), float(x[STATE.STRESS]), float(x[STATE.MARTENSITE]), p)
    )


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
