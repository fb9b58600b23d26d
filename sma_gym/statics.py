"""Static relations of the arm and the limits of its integration.

Steady temperatures, equilibrium angles and the reachable range follow from docs/model.md §2 with
every rate set to zero. The constitutive law integrates to
σ − σ_c = −E (r/l0)(θ − θ_c) + Ω (ξ − 1) + Θ (T − T_amb), so with the torque balance
A r σ = m g r_load cos θ + k_s (θ − θ_s0) an equilibrium angle follows from (ξ, T) alone.

:func:`check_integrable` and :func:`check_state` refuse what fixed-step RK4 at ``sim_dt``
cannot integrate: every linear mode of the plant must satisfy |λ| ≤ 2.785 / (2 sim_dt), half of
RK4's real-axis limit. RK4's stability region contains the whole left half-disc of radius 2.6,
so the factor 2 keeps every mode, damped or oscillating, well inside it.
"""

from __future__ import annotations

import math

import numpy as np

from sma_gym._coerce import FieldError, check_temperature, checked_real
from sma_gym.model_terms import convective_loss, heat_rate_dT, joule_heating
from sma_gym.params import SMAArmParams

__all__ = [
    "BAND_STEPS",
    "RK4_REAL_LIMIT",
    "RK4_SAFETY",
    "STATE_SIGMA_TOL",
    "check_integrable",
    "check_state",
    "constitutive_stress",
    "equilibrium_angle",
    "equilibrium_stress",
    "holding_voltage",
    "hot_angle",
    "reachable_range",
    "steady_temperature",
]

RK4_REAL_LIMIT = 2.785  # RK4 is stable for real λ h in [−2.785, 0]
RK4_SAFETY = 2.0  # the modes must stay this factor inside that limit
BAND_STEPS = 10  # a transformation band spans at least this many RK4 steps of the fastest heating/cooling
MAX_HEATING = 1e6  # °C: a steady temperature further above T_amb is refused as unphysical
# the fields that set the static stroke (the torque balance, the constitutive law and A_f's shift)
STROKE_FIELDS = ("E", "Omega", "Theta", "l0", "r", "d", "m_load", "g", "r_load", "k_s", "theta_s0",
                 "theta_cold", "T_amb", "A_f", "C_A")  # fmt: skip
# the fields of the fastest rate of temperature change V_max²/(R m_w c_p)
HEATING_FIELDS = ("V_max", "r_e", "l0", "d", "rho", "c_p")
STATE_SIGMA_TOL = 1e3  # Pa: how far a start state's σ may sit off the constitutive law (plus 1e-9 relative)


def steady_temperature(voltage: float, params: SMAArmParams) -> float:
    """T_ss (°C) where the convective loss h(T) A_s (T − T_amb) equals the Joule heating V²/R."""
    from scipy.optimize import brentq

    plant = params.plant
    power = joule_heating(voltage, plant)

    def balance(T: float) -> float:
        return convective_loss(T, plant) - power

    if power == 0.0:
        return params.T_amb
    hi = params.T_amb + 1.0
    while balance(hi) < 0.0:
        hi = params.T_amb + 2.0 * (hi - params.T_amb)
        if hi > params.T_amb + MAX_HEATING:
            raise FieldError(
                f"{voltage} V would heat the wire more than {MAX_HEATING:g} °C above T_amb "
                f"(h0={params.h0}, h2={params.h2}, r_e={params.r_e}; expected a lower V_max)",
                fields=("h0", "h2", "r_e", "V_max"),
                rule="a finite steady temperature",
            )
    return brentq(balance, params.T_amb, hi, xtol=1e-10)


def supply_voltage(power: float, params: SMAArmParams) -> float:
    """The voltage √(P R) (V) whose Joule heating is ``power`` (W); 0 for P ≤ 0."""
    return math.sqrt(max(power, 0.0) * params.resistance)


def holding_voltage(temperature: float, params: SMAArmParams) -> float:
    """Voltage (V) whose steady temperature is ``temperature`` (°C); 0 at or below T_amb."""
    return supply_voltage(convective_loss(temperature, params.plant), params)


def constitutive_stress(theta: float, xi: float, temperature: float, params: SMAArmParams) -> float:
    """σ (Pa) of the integrated constitutive law at θ (rad), ξ and T (°C), from the cold equilibrium."""
    d_theta = theta - params.theta_cold
    return (
        params.sigma_cold
        - params.E * params.r / params.l0 * d_theta
        + params.Omega * (xi - 1.0)
        + params.Theta * (temperature - params.T_amb)
    )


def equilibrium_angle(xi: float, temperature: float, params: SMAArmParams) -> float:
    """Arm angle (rad) at rest with martensite fraction ξ and wire temperature T (°C).

    The root lies between the two angles where the law meets the torque stress with cos θ
    replaced by +1 and by −1 (the residual is bounded by two parallel lines that fall with
    slope E r/l0 + k_s/(A r)), so the bracket always holds it, however long the stroke.
    """
    from scipy.optimize import brentq

    def residual(theta: float) -> float:
        return constitutive_stress(theta, xi, temperature, params) - params.holding_stress(theta)

    ar = params.cross_section * params.r
    slope = params.E * params.r / params.l0 + params.k_s / ar
    base = constitutive_stress(0.0, xi, temperature, params) + params.k_s * params.theta_s0 / ar
    gravity = params.m_load * params.g * params.r_load / ar
    lo, hi = (base - gravity) / slope, (base + gravity) / slope
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise FieldError(
            f"no finite equilibrium angle at ξ={xi}, T={temperature} °C: the stress terms overflow "
            f"(E={params.E}, Omega={params.Omega}, Theta={params.Theta}, C_A={params.C_A}, k_s={params.k_s})",
            fields=("E", "Omega", "Theta", "C_A", "k_s"),
            rule="a finite equilibrium",
        )
    pad = 1e-9 * (1.0 + abs(lo) + abs(hi))  # rounding: the residual is ≥ slope·pad > 0 beyond
    return brentq(residual, lo - pad, hi + pad, xtol=1e-12)


def equilibrium_stress(xi: float, temperature: float, params: SMAArmParams) -> float:
    """Wire stress (Pa) at the equilibrium of :func:`equilibrium_angle`."""
    return params.holding_stress(equilibrium_angle(xi, temperature, params))


def hot_angle(params: SMAArmParams) -> float:
    """Angle (rad) of the fully austenitic arm (ξ = 0) just past A_f at its stress."""
    theta = equilibrium_angle(0.0, params.A_f, params)
    for _ in range(3):  # A_f shifted by the hot stress, a quickly converging fixed point
        t_finish = params.A_f + params.holding_stress(theta) / params.C_A
        theta = equilibrium_angle(0.0, t_finish, params)
    return theta


def reachable_range(params: SMAArmParams, margin: float = 0.05) -> np.ndarray:
    """[low, high] (rad): the static stroke from the cold to the hot angle, less ``margin``.

    Raises `FieldError` (a ValueError) when the stroke is empty or leaves the observable
    angles (−π, π).
    """
    hot = hot_angle(params)
    if not -math.pi < hot < math.pi:
        raise FieldError(
            f"the hot angle {hot:.4g} rad of these parameters lies outside (-pi, pi): the static stroke, "
            f"set by {', '.join(STROKE_FIELDS)}, is too long (the transformation strain alone gives "
            f"-Omega/E * l0/r = {-params.Omega / params.E * params.l0 / params.r:.3f} rad)",
            fields=STROKE_FIELDS,
            rule="hot angle in (-pi, pi)",
        )
    low, high = params.theta_cold + margin, hot - margin
    if not low < high:
        raise FieldError(
            f"margin {margin} rad leaves no reachable range for these parameters: expected the cold "
            f"angle below the hot one by more than 2 × margin, got theta_cold={params.theta_cold}, hot "
            f"angle {hot:.4f} rad (the stroke is set by {', '.join(STROKE_FIELDS)})",
            fields=STROKE_FIELDS,
            rule="a non-empty reachable range",
        )
    return np.array([low, high])


# Integrability of fixed-step RK4 ----------------------------------------------------------------
def _rate_limit(sim_dt: float) -> float:
    return RK4_REAL_LIMIT / (RK4_SAFETY * sim_dt)


def _thermal_rate(params: SMAArmParams, temperature: float) -> float:
    """|∂Ṫ/∂T| (1/s) at T (°C): A_s [h(T) + 2 h2 T (T − T_amb)] / (m_w c_p)."""
    return abs(float(heat_rate_dT(temperature, params.plant)))


def _check_thermal(params: SMAArmParams, sim_dt: float, t_low: float, t_high: float) -> None:
    """|∂Ṫ/∂T| ≤ the limit over [t_low, t_high] (a convex quadratic: the ends and its vertex)."""
    vertex = params.T_amb / 3.0
    points = [t_low, t_high] + ([vertex] if t_low < vertex < t_high else [])
    worst = max(points, key=lambda T: _thermal_rate(params, T))
    rate, limit = _thermal_rate(params, worst), _rate_limit(sim_dt)
    if not rate <= limit:
        raise FieldError(
            f"the thermal mode |dTdot/dT| = A_s (h(T) + 2 h2 T (T - T_amb))/(m_w c_p) = {rate:.4g} 1/s at "
            f"T = {worst:.4g} °C (h0={params.h0}, h2={params.h2}, c_p={params.c_p}, rho={params.rho}, "
            f"d={params.d}) exceeds {limit:.4g} 1/s = {RK4_REAL_LIMIT}/({RK4_SAFETY:g} sim_dt), the RK4 "
            f"stability bound at sim_dt={sim_dt} s: reduce sim_dt or change those parameters",
            fields=("h0", "h2", "c_p", "rho", "d"),
            rule="thermal mode within the RK4 bound",
        )


def check_integrable(params: SMAArmParams, sim_dt: float) -> None:
    """Raise `FieldError` (a ValueError) unless RK4 at ``sim_dt`` (s) is stable on ``params``.

    Three linear modes, each held to |λ| ≤ 2.785/(2 sim_dt):
    the joint damping (b + c_s)/J, the wire–arm mode ω_n = √((A r² E/l0 + k_s + m g r_load)/J)
    (|λ| ≤ max(ω_n, (b + c_s)/J) for the damped pair) and the thermal mode |∂Ṫ/∂T| from T_amb
    up to the steady temperature at V_max (:func:`check_state` covers hotter start states).
    Each transformation band must also span BAND_STEPS steps of the fastest temperature change,
    or a step would jump it.
    """
    limit = _rate_limit(sim_dt)
    p = params
    damping = (p.b + p.c_s) / p.J
    if not damping <= limit:
        raise FieldError(
            f"the joint damping (b + c_s)/J = {damping:.4g} 1/s (b={p.b}, c_s={p.c_s}, J={p.J}) exceeds "
            f"{limit:.4g} 1/s = {RK4_REAL_LIMIT}/({RK4_SAFETY:g} sim_dt), the RK4 stability bound at "
            f"sim_dt={sim_dt} s: reduce sim_dt or change those parameters",
            fields=("b", "c_s", "J"),
            rule="joint damping within the RK4 bound",
        )
    stiffness = p.cross_section * p.r * p.r * p.E / p.l0 + p.k_s + p.m_load * p.g * p.r_load
    omega_n = math.sqrt(stiffness / p.J)
    if not omega_n <= limit:
        raise FieldError(
            f"the wire-arm mode sqrt((A r^2 E/l0 + k_s + m_load g r_load)/J) = {omega_n:.4g} rad/s "
            f"(E={p.E}, d={p.d}, r={p.r}, l0={p.l0}, k_s={p.k_s}, J={p.J}) exceeds {limit:.4g} rad/s = "
            f"{RK4_REAL_LIMIT}/({RK4_SAFETY:g} sim_dt), the RK4 stability bound at sim_dt={sim_dt} s: "
            "reduce sim_dt or change those parameters",
            fields=("E", "d", "r", "l0", "k_s", "J"),
            rule="wire-arm mode within the RK4 bound",
        )
    top = steady_temperature(p.V_max, p)  # no voltage heats a wire from T_amb past it
    _check_thermal(p, sim_dt, p.T_amb, top)
    _check_bands(p, sim_dt)


def _check_bands(p: SMAArmParams, sim_dt: float) -> None:
    """Each transformation band takes at least BAND_STEPS RK4 steps to cross at the fastest rate
    of temperature change, V_max²/(R m_w c_p): full-power heating, and convection at the steady
    temperature of V_max. A step that jumps a band skips its transformation (the branch is
    chosen at the start of the step)."""
    rate = p.V_max * p.V_max / p.resistance / p.heat_capacity
    need = BAND_STEPS * sim_dt * rate
    for low, high in (("A_s0", "A_f"), ("M_f", "M_s")):
        width = getattr(p, high) - getattr(p, low)
        if not width >= need:
            raise FieldError(
                f"the transformation band {high} - {low} = {width:.4g} °C is crossed in under {BAND_STEPS} "
                f"RK4 steps (V_max^2/(R m_w c_p) = {rate:.4g} °C/s, set by {', '.join(HEATING_FIELDS)}, "
                f"at sim_dt={sim_dt} s); it must be at least {need:.4g} °C: reduce sim_dt or widen the band",
                fields=(low, high, *HEATING_FIELDS),
                rule=f"{high} - {low} resolved by the integrator",
            )


def check_state(state, params: SMAArmParams, sim_dt: float) -> np.ndarray:
    """A start state [θ, ω, T, σ, ξ] as a fresh float64 array, or ValueError saying what is wrong.

    θ in [−π, π] (the observable angles), T above −273.15 °C and where RK4 at ``sim_dt`` is
    stable, |ω| ≤ 2π/sim_dt (at most a turn per RK4 step), ξ in [0, 1], and σ on the integrated
    constitutive law (:func:`constitutive_stress`) within STATE_SIGMA_TOL = 1 kPa plus 1e-9 of
    the law's largest term.
    """
    try:
        x = np.array(state, dtype=np.float64)
    except (TypeError, ValueError):
        x = None
    if x is None or x.shape != (5,) or not np.isfinite(x).all():
        raise ValueError(f"options['state'] must be 5 finite numbers [θ, ω, T, σ, ξ], got {state!r}")
    theta, omega, T, sigma, xi = (float(v) for v in x)
    if not -math.pi <= theta <= math.pi:
        raise ValueError(f"options['state'] θ must be in [-pi, pi] rad, got {theta}")
    check_temperature("options['state'] T", T)
    max_omega = 2.0 * math.pi / sim_dt
    checked_real(
        "options['state'] ω", omega, lambda w: abs(w) <= max_omega,
        f"an angular speed within ±2π/sim_dt = ±{max_omega:.6g} rad/s (faster, the arm crosses all of "
        f"[-pi, pi] in one RK4 step of sim_dt={sim_dt} s)",
    )  # fmt: skip
    if not 0.0 <= xi <= 1.0:
        raise ValueError(f"options['state'] ξ must be in [0, 1], got {xi}")
    expected = constitutive_stress(theta, xi, T, params)
    scale = max(
        abs(params.sigma_cold),
        abs(params.E * params.r / params.l0 * (theta - params.theta_cold)),
        abs(params.Omega * (xi - 1.0)),
        abs(params.Theta * (T - params.T_amb)),
    )
    tol = STATE_SIGMA_TOL + 1e-9 * scale
    if not abs(sigma - expected) <= tol:
        raise ValueError(
            f"options['state'] σ = {sigma!r} Pa contradicts the constitutive law of this episode's "
            f"parameters: σ_c − E (r/l0)(θ − θ_c) + Ω (ξ − 1) + Θ (T − T_amb) = {expected!r} Pa "
            f"at θ={theta}, ξ={xi}, T={T} (tolerance {tol:.3g} Pa)"
        )
    try:
        _check_thermal(params, sim_dt, min(T, params.T_amb), max(T, params.T_amb))
    except FieldError as err:
        raise ValueError(f"options['state'] T = {T} °C is out of reach of the integrator: {err}") from None
    return x
