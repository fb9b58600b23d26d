"""`MPC`: model-predictive control on the estimate with explicit input, temperature and stress limits.

The prediction model is the scheduled design model of `controllers.state_feedback` (the plant's
`model.rates` linearised on its active branch at a rest point, σ eliminated, ZOH at the control
period, the angle-error integrator appended): x = [θ − θ*, ω, T − T*, z], u = V² (V²). At each
step, on the design point nearest θ_ref of the present branch, it solves the condensed QP over
the horizon N (δu_k = u_k − u_hold)

    min  Σ_{k=1}^{N-1} x_kᵀ Q x_k + x_Nᵀ P x_N + Σ_{k=0}^{N-1} R δu_k²
    s.t. 0 ≤ u_hold + δu_k ≤ u_cap                                  (V in [0, V_max], heating cap)
         T* + b + x_k[T] ≤ T_limit − margin                         (the estimate's temperature)
         [τ_load(θ*) + τ_load'(θ*) x_k[θ] + b x_k[ω]] / (A r) ≤ σ_max − stress_margin     (σ)

(the stress from the arm's torque balance without its inertia term: the algebraic σ of the
reduced model extrapolates the transformation linearly and is far off a few °C away), with P the
Riccati solution of the same (Q, R), so that without active constraints the first move
is LQR's (−K x₀). The QP is solved by OSQP (sparse ADMM, one factorisation per design point
reused every step, warm-started from the last solution, at most ``max_iter`` iterations per
solve, so the same seed gives the same moves bit for bit); where the unconstrained optimum of
the horizon meets every row it is the solution, taken without calling OSQP. If the solver stops without a
solution, the LQR move is used with a one-step guard on the temperature row. A limit row that
even u = 0 cannot meet over the horizon is relaxed to what u = 0 gives, so the QP
always has a feasible point. The on-line parts (branch scheduling, aim, learnt offset b, heating
cap, anti-windup) are those of `controllers.state_feedback.ScheduledStateFeedback`; the integrator
also stops while a limit row binds (the reference is then out of reach within the limit).
The reference is first clipped to the steady range of the model under the temperature row
(`sma_gym.reach.steady_range` at T_limit − margin): aimed beyond it, the design point and its
rest temperature lie past the limit, the linearisation is far off where the wire can be, and
the law stalls short of the band instead of going as far as the limit allows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.base import unwrapped_params
from controllers.guard import DEFAULT_GUARD, guarded
from controllers.state_feedback import DEFAULT_Q, DEFAULT_R, N_DESIGN, N_SCHEDULE, ScheduledStateFeedback
from sma_gym._coerce import is_integer, is_real
from sma_gym.model_terms import load_torque_dtheta

__all__ = ["MPC", "MPCLimits", "SolveStats"]

TEMPERATURE_ROW = 2  # the T row of the design state
INPUT_TOLERANCE = 1e-9  # V²: how far past an active input bound the move is returned
DUAL_TOLERANCE = 1e-7  # a multiplier above this marks its row active
# Pa: the stress rows are enforced where the rest stress at the aim comes this close to the limit
STRESS_WINDOW = 10e6


@dataclass(frozen=True)
class MPCLimits:
    """temperature (°C): the limit on T̂, held ``temperature_margin`` (°C) below; stress (Pa): the
    limit on σ, held ``stress_margin`` (Pa) below."""

    temperature: float
    stress: float
    temperature_margin: float = 2.0
    stress_margin: float = 5e6

    def __post_init__(self) -> None:
        for name in ("temperature", "stress", "temperature_margin", "stress_margin"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if self.temperature_margin < 0 or self.stress_margin < 0:
            raise ValueError(f"margins must be >= 0, got {self.temperature_margin!r}, {self.stress_margin!r}")


@dataclass
class SolveStats:
    """solves, fallbacks (solver stopped without a solution), total and worst QP wall time (s),
    and the worst QP time on this thread's CPU clock (s; without the time the OS ran others)."""

    solves: int = 0
    fallbacks: int = 0
    unconstrained: int = 0  # steps whose unconstrained optimum met every row: no QP solved
    total_s: float = 0.0
    worst_s: float = 0.0
    worst_cpu_s: float = 0.0

    @property
    def mean_s(self) -> float:
        return self.total_s / max(self.solves, 1)


class _PointQP:
    """The condensed QP of one design point and its OSQP solver (set up once)."""

    def __init__(self, design, Q, R, P, horizon, stress_row, solver_settings):
        import osqp
        import scipy.sparse as sp

        Phi, Gamma = design.Phi, design.Gamma
        n, N = N_DESIGN, horizon
        Sx = np.zeros((N * n, n))  # x_k = Φ^k x0 + Σ_j Φ^{k-1-j} Γ δu_j, k = 1..N
        Su = np.zeros((N * n, N))
        power = np.eye(n)
        for k in range(N):
            power = Phi @ power
            Sx[k * n : (k + 1) * n] = power
            for j in range(k + 1):
                Su[k * n : (k + 1) * n, j] = (np.linalg.matrix_power(Phi, k - j) @ Gamma)[:, 0]
        Qbar = np.kron(np.eye(N), Q)
        Qbar[-n:, -n:] = P
        H = Su.T @ Qbar @ Su + R * np.eye(N)
        # whiten the cost: δu = L⁻ᵀ w with H = L Lᵀ, so OSQP sees ½ wᵀw + (L⁻¹ F x0)ᵀ w (θ's weight
        # is 1e6 times T's: ADMM on H itself needs hundreds of iterations)
        L = np.linalg.cholesky(H)
        self.from_w = np.linalg.inv(L).T  # δu = from_w @ w
        self.F = np.linalg.solve(L, Su.T @ Qbar @ Sx)  # q = F x0
        self.T_u, self.T_x = Su[TEMPERATURE_ROW::n], Sx[TEMPERATURE_ROW::n]
        self.s_u = sum(stress_row[i] * Su[i::n] for i in range(n))  # ∂σ_k/∂δu (Pa/V²), (N, N)
        self.s_x = sum(stress_row[i] * Sx[i::n] for i in range(n))  # ∂σ_k/∂x0, (N, 4)
        A = np.vstack([np.eye(N), self.T_u, self.s_u]) @ self.from_w
        self.row_scale = 1.0 / np.linalg.norm(A, axis=1)  # unit rows: V², °C and Pa rows alike
        A *= self.row_scale[:, None]
        self.horizon = N
        self.solved = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
        self.solver = osqp.OSQP()
        n_rows = A.shape[0]
        self.solver.setup(
            sp.identity(N, format="csc"), np.zeros(N), sp.csc_matrix(A), -np.inf * np.ones(n_rows),
            np.inf * np.ones(n_rows), **solver_settings,
        )  # fmt: skip
        self.solve()  # the first solve factorises the KKT matrix: pay for it at design time

    def solve(self):
        """OSQP's solve, its result returned whatever its status."""
        return self.solver.solve(raise_error=False)


class MPC(ScheduledStateFeedback):
    """Constrained MPC on the scheduled design model, solved by OSQP; build it with `from_env`."""

    def __init__(self, params, designs, dt, qps, limits: MPCLimits, **kwargs) -> None:
        from sma_gym.reach import steady_range

        self.qps, self.limits = qps, limits
        self.stats = SolveStats()
        # the angles the model holds at rest within the temperature row: the aim stays inside
        self.steady_range = steady_range(params, limits.temperature - limits.temperature_margin)
        super().__init__(params, designs, dt, **kwargs)

    def _reachable_reference(self, ref: float) -> float:
        return min(max(ref, self.steady_range[0]), self.steady_range[1])

    @classmethod
    def from_env(
        cls,
        env,
        Q: Sequence[float] | None = None,
        R: float | None = None,
        horizon: int = 20,
        temperature_limit: float | None = None,
        temperature_margin: float = 2.0,
        stress_margin: float = 5e6,
        solve_time_limit: float | None = None,
        max_iter: int = 400,
        dt: float | None = None,
        n_schedule: int = N_SCHEDULE,
        guard=DEFAULT_GUARD,
        **kwargs,
    ) -> MPC:
        """Design from ``env.unwrapped.params``.

        Q (4,) and R as `controllers.LQR` (the same defaults); ``horizon`` N (steps of ``dt``);
        ``temperature_limit`` (°C, default the plant's T_max) held ``temperature_margin`` (°C)
        below; σ held ``stress_margin`` (Pa) below σ_max; ``max_iter`` bounds each OSQP solve
        (deterministically: 400 iterations of this 20-variable QP take < 1 ms of CPU, see
        docs/controllers.md); ``solve_time_limit`` (s) adds a wall-clock limit, which makes the
        moves depend on the machine's load (None, the default: off). Further keywords go to the
        on-line law (`controllers.state_feedback.StateFeedbackTuning` fields, ``state_key``).
        Under a `controllers.guard.ThermalGuard` to the same ``temperature_limit`` (``guard=None``:
        bare, only the MPC's own constraint on its estimate).
        """
        import control

        if not (is_integer(horizon) and 2 <= horizon <= 200):
            raise ValueError(f"horizon must be an integer number of steps in [2, 200], got {horizon!r}")
        if solve_time_limit is not None and not (
            math.isfinite(solve_time_limit) and 0 < solve_time_limit <= 0.05
        ):
            raise ValueError(f"solve_time_limit must be None or in (0, 0.05] s, got {solve_time_limit!r}")
        if not (is_integer(max_iter) and max_iter >= 10):
            raise ValueError(f"max_iter must be an integer >= 10, got {max_iter!r}")
        params = unwrapped_params(env)
        limit = params.T_max if temperature_limit is None else temperature_limit
        limits = MPCLimits(limit, params.sigma_max, temperature_margin, stress_margin)
        Qm = np.diag(np.asarray(DEFAULT_Q if Q is None else Q, dtype=np.float64))
        Rm = float(DEFAULT_R if R is None else R)
        if Qm.shape != (N_DESIGN, N_DESIGN) or (np.diag(Qm) < 0).any() or not np.isfinite(Qm).all():
            raise ValueError(f"Q must be {N_DESIGN} finite weights >= 0, got {Q!r}")
        if not (math.isfinite(Rm) and Rm > 0):
            raise ValueError(f"R must be a finite number > 0 (1/V⁴), got {R!r}")
        riccati = {}

        def gain(Phi, Gamma):
            K, S, _ = control.dlqr(Phi, Gamma, Qm, np.array([[Rm]]), method="scipy")
            riccati[id(Phi)] = S
            return K

        # the LQR schedule (its designs, period and on-line tuning), built as the plain on-line law
        design = ScheduledStateFeedback._design.__func__
        probe = design(ScheduledStateFeedback, env, gain, dt, n_schedule, **kwargs)
        settings = {
            "verbose": False, "warm_starting": True, "polishing": False, "eps_abs": 1e-3,
            "eps_rel": 1e-3, "max_iter": max_iter,
        }  # fmt: skip
        if solve_time_limit is not None:
            settings["time_limit"] = solve_time_limit
        qps = []
        area_r = params.cross_section * params.r
        # σ from the torque balance without the inertia term: A r σ ≈ load torque(θ) + b ω
        damping = (params.b + params.c_s) / area_r
        stress_row = lambda theta: np.array(  # noqa: E731
            [float(load_torque_dtheta(theta, params.plant)) / area_r, damping, 0.0, 0.0]
        )
        for d in probe.designs:
            qps.append(_PointQP(d, Qm, Rm, riccati[id(d.Phi)], horizon, stress_row(d.theta), settings))
        tuning = probe.tuning
        mpc = cls(params, probe.designs, probe.dt, qps, limits, state_key=probe.state_key, tuning=tuning)
        return guarded(mpc, env, guard, temperature_limit)

    def _nearest(self, ref: float) -> _PointQP:
        best, qp = math.inf, None
        for d, q in zip(self.designs, self.qps, strict=True):
            if d.branch == self.branch and abs(d.theta - ref) < best:
                best, qp = abs(d.theta - ref), q
        return qp

    def _power(self, K, dx, op, u_max, ref):
        qp = self._nearest(ref)
        N = qp.horizon
        lo, hi = -op.power, max(u_max - op.power, -op.power)
        lowest = np.full(N, lo)  # δu of u = 0 over the horizon: the coolest, least-stressed inputs
        T_bound = self.limits.temperature - self.limits.temperature_margin - op.temperature - self.offset
        T_upper = np.maximum(T_bound - qp.T_x @ dx, qp.T_u @ lowest + 1e-6)
        stress_room = self.limits.stress - self.limits.stress_margin - self.params.holding_stress(op.theta)
        if stress_room < STRESS_WINDOW:
            s_upper = np.maximum(stress_room - qp.s_x @ dx, qp.s_u @ lowest + 1e-6)
        else:  # far from σ_max: the rows' linear extrapolation, not the stress, would bind first
            s_upper = np.full(N, np.inf)
        q = qp.F @ dx
        free = qp.from_w @ -q  # the unconstrained optimum's moves (w = −q in the whitened cost)
        if (
            lo <= free.min() and free.max() <= hi and (qp.T_u @ free <= T_upper).all()
            and (qp.s_u @ free <= s_upper).all()
        ):  # fmt: skip
            # no row binds: that optimum is the QP's solution (exactly, where OSQP stops at 1e-3)
            self.stats.unconstrained += 1
            self.limit_active = False
            return op.power + float(free[0])
        l = np.concatenate([np.full(N, lo), np.full(2 * N, -np.inf)])
        u = np.concatenate([np.full(N, hi), T_upper, s_upper])
        t0, cpu0 = time.perf_counter(), time.thread_time()
        qp.solver.update(q=q, l=l * qp.row_scale, u=u * qp.row_scale)
        result = qp.solve()
        elapsed, cpu = time.perf_counter() - t0, time.thread_time() - cpu0
        stats = self.stats
        stats.solves += 1
        stats.total_s += elapsed
        stats.worst_s, stats.worst_cpu_s = max(stats.worst_s, elapsed), max(stats.worst_cpu_s, cpu)
        if result.info.status_val in qp.solved:
            du = float(qp.from_w[0] @ result.x)
            # the active set from the multipliers: the first move's box row, and any limit row
            first, limits = result.y[0], result.y[N:]
            pushes_up, pushes_down = first > DUAL_TOLERANCE, first < -DUAL_TOLERANCE
            self.limit_active = bool((limits > DUAL_TOLERANCE).any())
        else:  # no solution in time: LQR's move, guarded one step ahead on the temperature row
            self.stats.fallbacks += 1
            du = min(-float(K @ dx), float(T_upper[0]) / max(qp.T_u[0, 0], 1e-12))
            pushes_up, pushes_down = du >= hi, du <= lo
            self.limit_active = du < -float(K @ dx)
        # on an input bound the move pushes into it: the on-line law's anti-windup then sees the
        # saturation, as it does LQR's clipped move
        if pushes_up:
            du = max(du, hi) + INPUT_TOLERANCE
        elif pushes_down:
            du = min(du, lo) - INPUT_TOLERANCE
        return op.power + du
