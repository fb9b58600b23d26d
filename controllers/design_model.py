"""Design models of the classic controllers: operating points and linearisations of the plant.

Everything comes from the plant's own code: operating points from the quasi-static loop of
:mod:`sma_gym.quasi_static` (driven through the plant model), holding voltages from
:mod:`sma_gym.statics`, and the linearisation from the model's analytic Jacobian
(:func:`sma_gym.model.jacobian`) with the transformation branch held active.
The phase fraction ξ is algebraic on a held branch (it follows T and σ), so the design state is
``x = [θ (rad), ω (rad/s), T (°C), σ (Pa)]`` and the input is the electrical power variable
``u = V²`` (V²), in which the plant is affine. `state_space` exports a linearisation as a
python-control ``StateSpace`` with named signals, continuous or sampled with a zero-order hold.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from sma_gym import model
from sma_gym._coerce import is_real
from sma_gym.model import MARTENSITE
from sma_gym.params import SMAArmParams
from sma_gym.quasi_static import quasi_static_loop
from sma_gym.statics import holding_voltage

__all__ = [
    "BRANCHES",
    "OperatingPoint",
    "band_entry_temperature",
    "branch_curve",
    "heating_band_start",
    "linearise",
    "operating_point",
    "reduce_stress",
    "state_space",
]

BRANCHES = ("heating", "cooling")
LOOP_RATE = 0.2  # °C/s: the quasi-static ramp of the design loop (0.1 gives the same curves to 0.1 °C)
_BRANCH_CODE = {"heating": model.HEATING, "cooling": model.COOLING}


def check_branch(branch: str) -> str:
    if branch not in BRANCHES:
        raise ValueError(f"branch must be one of {BRANCHES}, got {branch!r}")
    return branch


@dataclass(frozen=True)
class BranchCurve:
    """One branch of the major quasi-static loop, sorted by increasing angle.

    theta (rad), temperature (°C), sigma (Pa), xi (–), each (n,), strictly increasing theta.
    """

    theta: np.ndarray
    temperature: np.ndarray
    sigma: np.ndarray
    xi: np.ndarray

    @functools.cached_property
    def _slope_table(self) -> tuple[np.ndarray, np.ndarray]:
        order = np.argsort(self.temperature, kind="stable")
        t = self.temperature[order]
        grid = np.arange(t[0], t[-1] + 0.5, 0.5)
        return grid, np.gradient(np.interp(grid, t, self.theta[order]), grid)

    def slope(self, temperature: float) -> float:
        """dθ/dT (rad/°C) of the branch at T (°C), on a 0.5 °C grid; 0 outside its band."""
        grid, slope = self._slope_table
        return float(np.interp(temperature, grid, slope, left=0.0, right=0.0))

    def at(self, theta: float) -> tuple[float, float, float]:
        """(T °C, σ Pa, ξ) on this branch at angle θ (rad), clamped to the branch's ends."""
        t = min(max(theta, self.theta[0]), self.theta[-1])
        return (
            float(np.interp(t, self.theta, self.temperature)),
            float(np.interp(t, self.theta, self.sigma)),
            float(np.interp(t, self.theta, self.xi)),
        )


@functools.lru_cache(maxsize=8)
def _major_loop(params: SMAArmParams):
    return quasi_static_loop(params, T_top=params.A_f + 40.0, T_bottom=params.T_amb + 1.0, rate=LOOP_RATE)


@functools.lru_cache(maxsize=16)
def branch_curve(params: SMAArmParams, branch: str) -> BranchCurve:
    """The heating or cooling branch of the plant's major loop (cached per parameter set)."""
    check_branch(branch)
    loop = _major_loop(params)
    mask = loop.heating if branch == "heating" else ~loop.heating
    theta, temp, sigma, xi = loop.theta[mask], loop.temperature[mask], loop.sigma[mask], loop.xi[mask]
    if branch == "cooling":
        theta, temp, sigma, xi = theta[::-1], temp[::-1], sigma[::-1], xi[::-1]
    # keep the samples where the angle strictly rises: the transformation band of the branch
    keep = np.concatenate([[True], np.diff(theta) > 1e-9])
    keep &= theta >= np.maximum.accumulate(theta)
    theta, temp, sigma, xi = theta[keep], temp[keep], sigma[keep], xi[keep]
    if theta.size < 10:
        raise ValueError(f"the {branch} branch of the quasi-static loop has no stroke for {params}")
    return BranchCurve(theta, temp, sigma, xi)


def heating_band_start(params: SMAArmParams, fraction: float = 0.05) -> float:
    """T (°C) where the heating branch of the major loop has made ``fraction`` of its stroke."""
    curve = branch_curve(params, "heating")
    rising = curve.theta >= curve.theta[0] + fraction * (curve.theta[-1] - curve.theta[0])
    return float(curve.temperature[np.argmax(rising)])


ESTIMATE_LAG_C = 3.0  # °C: how far T̂ may trail the wire as the heating band begins


def band_entry_temperature(params: SMAArmParams) -> float:
    """T̂ (°C) above which a law treats the wire as inside the heating band: where the branch has
    made 5 % of its stroke, less ``ESTIMATE_LAG_C`` for the estimate's lag."""
    return heating_band_start(params) - ESTIMATE_LAG_C


@dataclass(frozen=True)
class OperatingPoint:
    """A rest point of the plant on a transformation branch.

    theta (rad), temperature (°C), sigma (Pa), xi (–), power u = V² (V²) that holds it, the
    branch name and the Liang–Rogers memory of that branch (ξ_M heating, ξ_A cooling).
    """

    theta: float
    temperature: float
    sigma: float
    xi: float
    power: float
    branch: str
    memory: float

    @property
    def state(self) -> np.ndarray:
        """The design state [θ, ω, T, σ] at this point (ω = 0)."""
        return np.array([self.theta, 0.0, self.temperature, self.sigma])

    @property
    def voltage(self) -> float:
        """The holding voltage √u (V)."""
        return math.sqrt(self.power)


def operating_point(params: SMAArmParams, theta: float, branch: str) -> OperatingPoint:
    """The rest point at angle θ (rad) on the major loop's ``branch`` ("heating" / "cooling")."""
    if not math.isfinite(theta):
        raise ValueError(f"operating-point angle must be finite (rad), got {theta!r}")
    curve = branch_curve(params, check_branch(branch))
    temperature, sigma, xi = curve.at(theta)
    theta_c = min(max(theta, curve.theta[0]), curve.theta[-1])
    xi_m, xi_a = model.rebase_memories(temperature, sigma, xi, params.plant_vector())
    memory = xi_m if branch == "heating" else xi_a
    power = holding_voltage(temperature, params) ** 2
    return OperatingPoint(theta_c, temperature, sigma, xi, power, branch, float(memory))


def linearise(params: SMAArmParams, op: OperatingPoint) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A (4×4), B (4×1)) of ẋ = f(x, u) at ``op`` with the branch active.

    The plant model's Jacobian (:func:`sma_gym.model.jacobian`) in ``[θ, ω, T, σ]`` and u = V².
    The transformation branch is active only while it moves in its own direction, and a rest
    point sits exactly on that switch, so the Jacobian is taken about a point that moves slowly
    along the branch: the power is offset by 0.5 % in the branch's direction (heating: more,
    cooling: less).
    """
    sign = 1.0 if op.branch == "heating" else -1.0
    u0 = op.power * (1.0 + sign * 5e-3) if op.power > 0 else 0.0
    x = np.zeros(model.N_STATE)
    x[:MARTENSITE], x[MARTENSITE] = op.state, op.xi
    A, B = np.empty((model.N_STATE, model.N_STATE)), np.empty(model.N_STATE)
    model.jacobian(x, math.sqrt(u0), _BRANCH_CODE[op.branch], op.memory, params.plant_vector(), A, B)
    A, B = A[:MARTENSITE, :MARTENSITE].copy(), B[:MARTENSITE].reshape(4, 1).copy()
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        raise ValueError(f"linearisation at {op} is not finite")
    return A, B


def reduce_stress(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eliminate σ from a linearisation of :func:`linearise`: (A (3×3), B (3×1)) in ``[θ, ω, T]``.

    On a held branch the rate form integrates to an algebraic stress σ = h(θ, T) (the
    constitutive law with ξ = ξ(T, σ) of the branch, the memory fixed); in the 4-state model
    this shows as a mode ``σ − h(θ, T)`` with an eigenvalue at 0 that no input moves. Its
    slopes are read off the 4-state model: ∂h/∂θ = ∂σ̇/∂ω (the wire's stretch) and
    ∂h/∂T = (∂σ̇/∂u)/(∂Ṫ/∂u) (the stress per degree on the branch).
    """
    if A.shape != (4, 4) or B.shape != (4, 1) or B[2, 0] == 0.0:
        raise ValueError(f"expected a 4-state linearisation with ∂Ṫ/∂u != 0, got A {A.shape}, B {B.shape}")
    dh_dtheta, dh_dT = A[3, 1], B[3, 0] / B[2, 0]
    Ar = np.array(
        [
            [0.0, 1.0, 0.0],
            [A[1, 0] + A[1, 3] * dh_dtheta, A[1, 1], A[1, 3] * dh_dT],
            [0.0, 0.0, A[2, 2]],
        ]
    )
    return Ar, np.array([[0.0], [0.0], [B[2, 0]]])


STATE_NAMES = ("theta", "omega", "T", "sigma")  # rad, rad/s, °C, Pa


def state_space(
    params: SMAArmParams | None = None,
    theta: float | None = None,
    *,
    branch: str = "heating",
    op: OperatingPoint | None = None,
    dt: float | None = None,
    reduced: bool = False,
):
    """The plant linearised at a rest point as a python-control ``StateSpace``.

    The rest point is ``op`` (an `OperatingPoint`, any T, σ, ξ, memory and holding power), else
    the rest point at angle ``theta`` (rad; None: mid-stroke) on the major loop's ``branch``
    ("heating" or "cooling"), with the branch held active (`linearise`). States ``theta`` (rad),
    ``omega`` (rad/s), ``T`` (°C), ``sigma`` (Pa), or without ``sigma`` when ``reduced`` (σ
    eliminated by `reduce_stress`: the model the `controllers.LQR` and `controllers.PolePlacement`
    gains are designed on); input ``u`` = V² (V², the deviation from the holding power); output
    ``theta`` (rad). The signals are deviations from the rest point. Continuous time, or sampled
    with a zero-order hold over ``dt`` (s) (``control.c2d(..., method='zoh')``, scipy's path).
    """
    import control

    params = SMAArmParams() if params is None else params
    if op is None:
        if theta is None:
            curve = branch_curve(params, check_branch(branch))
            theta = 0.5 * float(curve.theta[0] + curve.theta[-1])
        op = operating_point(params, theta, branch)
    elif theta is not None:
        raise ValueError(f"give theta or op, not both (theta={theta!r}, op={op!r})")
    if dt is not None and not (is_real(dt) and 0 < dt < math.inf):
        raise ValueError(f"dt must be None (continuous) or a sampling period > 0 (s), got {dt!r}")
    A, B = linearise(params, op)
    if reduced:
        A, B = reduce_stress(A, B)
    n = A.shape[0]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    name = f"sma_arm_{op.branch}"
    sys = control.ss(A, B, C, np.zeros((1, 1)), states=list(STATE_NAMES[:n]), inputs=["u"], outputs=["theta"],
                     name=name)  # fmt: skip
    return sys if dt is None else control.c2d(sys, float(dt), method="zoh", name=name)
