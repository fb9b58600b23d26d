"""The paper's simulation study (its Figs. 3–5), importable so tests and scripts share it.

Open-loop voltage: 0 V for 2 s, 5 V for 1 s, then 1.0 + 0.15 sin(2πt/15) V until 50 s, then 0 V
until 80 s, on `SMAArm-v0` (RK4 truth, measurement noise 1e-3 rad, dt = 0.01 s). The observers
start off the truth: θ +0.02 rad, T +3 °C, σ +5 MPa, with the study's own initial covariance
``STUDY_P0`` (T variance 1 °C², not the package default). Errors are RMSE over t > 5 s.

:func:`run_sweep` runs every estimator of ``STUDY_ROWS`` on that profile and on a PWM profile of
sustained transformations (:func:`pwm_voltage`), on plants with one of ``SWEEP_FIELDS`` × 0.8 or
× 1.2 and on the nominal plant with T̂ started −3, 0, +3 °C off: RMSE after 20 s and the share of
steps inside ±2 reported standard deviations (:func:`coverage`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from observers.estimators import EKFUI_CLOSED_LOOP, Estimator, make_estimator
from sma_gym.params import SMAArmParams, as_params

__all__ = [
    "CALIBRATION_FIELDS",
    "CALIBRATION_SPREAD",
    "COVERAGE_TARGET",
    "INITIAL_OFFSET",
    "PROFILES",
    "PWM_PERIOD",
    "PWM_SCHEDULE",
    "STUDY_MISMATCH_FIELDS",
    "STUDY_P0",
    "STUDY_ROWS",
    "SWEEP_FIELDS",
    "SWEEP_OFFSETS_T",
    "SWEEP_PROFILES",
    "SWEEP_SKIP",
    "TRANSFORMATION",
    "StudyConfig",
    "StudyResult",
    "StudyRun",
    "calibration_summary",
    "coverage",
    "d_correlation",
    "estimation_metrics",
    "mismatch_params",
    "pwm_voltage",
    "run_calibration",
    "run_estimator",
    "run_resistance_study",
    "run_study",
    "run_sweep",
    "simulate_plant",
    "study_voltage",
    "sweep_cases",
    "transformation_voltage",
]

INITIAL_OFFSET = np.array([0.02, 0.0, 3.0, 5e6])  # observer start minus truth: rad, rad/s, °C, Pa
STUDY_MISMATCH_FIELDS = ("h0", "k_s", "m_load")
# the study's initial covariance per estimator (SI, as KalmanTuning.P0): its T̂ starts 3 °C off the
# truth, so P0_T = 1 °C² (the package default, 1e-4 °C², is for a start at the known cold equilibrium)
STUDY_P0 = {
    "ekf_ui": (1e-4, 1e-4, 1.0, 1e14),
    "ekf": (1e-4, 1e-4, 1.0, 1e14),
    "aekf": (1e-4, 1e-4, 1.0, 1e14, 1e-2),
}


def study_voltage(t: np.ndarray) -> np.ndarray:
    """The paper-style open-loop profile (V) at times ``t`` (s)."""
    t = np.asarray(t, dtype=np.float64)
    v = 1.0 + 0.15 * np.sin(2.0 * np.pi * t / 15.0)
    v = np.where(t < 3.0, 5.0, v)
    v = np.where(t < 2.0, 0.0, v)
    return np.where(t >= 50.0, 0.0, v)


def transformation_voltage(t: np.ndarray) -> np.ndarray:
    """A sustained transformation, like a controller's step up (V): 5 V for 1 s, 1.75 V until 3 s
    (ξ̇ ≈ −0.3 1/s for ≈ 1.5 s), 1.0 V (hold) until 10 s, then 0 V (cooling) until 20 s."""
    t = np.asarray(t, dtype=np.float64)
    return np.select([t < 1.0, t < 3.0, t < 10.0], [5.0, 1.75, 1.0], 0.0)


PWM_PERIOD = 0.5  # s
# (until t (s), duty cycle of the 5 V PWM): a fast heat-up, then held in the heating band, through
# to austenite, back into the cooling band and held there, then cooled at 0 V
PWM_SCHEDULE = ((1.0, 0.0), (2.8, 0.5), (25.0, 0.04), (35.0, 0.06), (45.0, 0.0), (65.0, 0.02))


def pwm_voltage(t: np.ndarray) -> np.ndarray:
    """A PWM profile with sustained transformations (V): 5 V pulses, period ``PWM_PERIOD``, whose
    duty cycle steps through ``PWM_SCHEDULE``: 50 % from 1 s to 2.8 s (to ≈ 77 °C), 4 % to 25 s
    (≈ 84 °C, held in the heating band), 6 % to 35 s (austenite), 0 V to 45 s, 2 % to 65 s
    (≈ 62 °C, held in the cooling band), 0 V to the end."""
    t = np.asarray(t, dtype=np.float64)
    ends = np.array([end for end, _ in PWM_SCHEDULE])
    duties = np.array([duty for _, duty in PWM_SCHEDULE] + [0.0])
    duty = duties[np.searchsorted(ends, t + 1e-9, side="right")]
    phase = t - np.floor(t / PWM_PERIOD + 1e-9) * PWM_PERIOD
    return np.where(phase < duty * PWM_PERIOD - 1e-6, 5.0, 0.0)


PROFILES = {"paper": study_voltage, "transformation": transformation_voltage, "pwm": pwm_voltage}


@dataclass(frozen=True)
class StudyConfig:
    """The study's settings: ``profile`` (a name of ``PROFILES``), ``dt`` (s), ``seconds``,
    ``noise_std`` (rad), ``seed``, ``skip`` (s excluded from the RMSE), ``d_window`` (s, the
    moving average of d̂ for the correlation), ``offset`` (observer start minus truth: rad,
    rad/s, °C, Pa)."""

    profile: str = "paper"
    dt: float = 0.01
    seconds: float = 80.0
    noise_std: float = 1e-3
    seed: int = 0
    skip: float = 5.0
    d_window: float = 0.05
    offset: tuple[float, float, float, float] = tuple(INITIAL_OFFSET)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"unknown study profile {self.profile!r}; expected one of {sorted(PROFILES)}")


# the sustained-transformation run: truth and observer both start at the cold equilibrium, as in
# the estimated env, but with the study's P0 (what the fixed-gain d̂ leaves to a free T̂)
TRANSFORMATION = StudyConfig(profile="transformation", seconds=20.0, skip=0.0, offset=(0.0, 0.0, 0.0, 0.0))


@dataclass(frozen=True)
class StudyRun:
    """One simulated run: times (N,), voltage V[k] applied over (t[k-1], t[k]], measured angle,
    true state [θ, ω, T, σ, ξ] (N, 5) and true mean ξ̇ (N,), k = 1..N (after each step)."""

    t: np.ndarray
    voltage: np.ndarray
    measured: np.ndarray
    state: np.ndarray
    xi_rate: np.ndarray
    params: SMAArmParams = field(default_factory=SMAArmParams)


def simulate_plant(
    params: SMAArmParams | Mapping[str, Any] | None = None, config: StudyConfig = StudyConfig()
) -> StudyRun:
    """Drive `SMAArmEnv` with the config's voltage profile (over-temperature termination off)."""
    from sma_gym.env import SMAArmEnv

    params = as_params(params)
    env = SMAArmEnv(
        params=params,
        dt=config.dt,
        task="hold",
        episode_seconds=config.seconds,
        measurement_noise_std=config.noise_std,
        terminate_on_over_temperature=False,
    )
    env.reset(seed=config.seed)
    n = env.max_steps
    t = np.arange(1, n + 1) * env.dt
    volts = PROFILES[config.profile](t - env.dt)  # the voltage held over (t - dt, t]
    measured, xi_rate, state = np.zeros(n), np.zeros(n), np.zeros((n, 5))
    action = np.zeros(1, dtype=np.float32)
    for k in range(n):
        action[0] = volts[k]
        obs, _, _, _, info = env.step(action)
        measured[k] = obs[0]
        state[k] = info["state"]
        xi_rate[k] = info["martensite_rate"]
    volts = volts.astype(np.float32).astype(np.float64)  # what the env applied
    return StudyRun(t, volts, measured, state, xi_rate, params)


def run_estimator(
    estimator: Estimator | str,
    trajectory: StudyRun,
    observer_params: SMAArmParams | Mapping[str, Any] | None = None,
    offset: np.ndarray = INITIAL_OFFSET,
    **tuning: Any,
) -> dict[str, np.ndarray]:
    """Run an estimator (an instance, or a name of ``ESTIMATORS`` built with ``observer_params``,
    default the trajectory's params, and ``tuning``, whose ``P0`` defaults to ``STUDY_P0``) over
    ``trajectory``, started at the cold equilibrium of the truth plus ``offset``. Returns
    :meth:`Estimator.run`'s arrays."""
    if isinstance(estimator, str):
        params = trajectory.params if observer_params is None else as_params(observer_params)
        dt = float(trajectory.t[0])
        tuning = {"P0": STUDY_P0[estimator], **tuning} if estimator in STUDY_P0 else tuning
        estimator = make_estimator(estimator, params, dt, **tuning)
    estimator.reset(x0=trajectory.params.cold_state()[:4] + offset)
    return estimator.run(trajectory.voltage, trajectory.measured)


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x.copy()
    c = np.cumsum(np.concatenate([np.zeros(n), x]))
    out = (c[n:] - c[:-n]) / n
    out[: n - 1] = c[n : 2 * n - 1] / np.arange(1, n)  # partial windows at the start
    return out


def d_correlation(d_hat: np.ndarray, xi_rate: np.ndarray, window_steps: int) -> float:
    """Pearson correlation of the moving average (``window_steps``) of d̂ with the true ξ̇."""
    a = _moving_average(np.asarray(d_hat, dtype=np.float64), window_steps)
    b = np.asarray(xi_rate, dtype=np.float64)
    if np.std(a) == 0.0 or np.std(b) == 0.0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def estimation_metrics(
    result: Mapping[str, np.ndarray], trajectory: StudyRun, config: StudyConfig = StudyConfig()
) -> dict[str, float]:
    """RMSE over t > ``skip`` of θ (deg), ω (rad/s), T (°C), σ (MPa); max |error| of the same;
    d̂–ξ̇ correlation; number of gated/re-initialised steps."""
    est, truth = result["estimate"], trajectory.state
    mask = trajectory.t > config.skip
    err = est[mask, :4] - truth[mask, :4]
    scale = np.array([180.0 / np.pi, 1.0, 1.0, 1e-6])
    rmse = np.sqrt(np.mean(err**2, axis=0)) * scale
    peak = np.max(np.abs(err), axis=0) * scale
    steps = max(1, round(config.d_window / config.dt))
    corr = d_correlation(est[mask, 4], trajectory.xi_rate[mask], steps)
    return {
        "theta_deg": float(rmse[0]),
        "omega": float(rmse[1]),
        "T": float(rmse[2]),
        "sigma_MPa": float(rmse[3]),
        "theta_deg_max": float(peak[0]),
        "T_max": float(peak[2]),
        "sigma_MPa_max": float(peak[3]),
        "d_corr": corr,
        "events": int(np.count_nonzero(result["event"])),
        "finite": bool(np.isfinite(est).all()),
    }


def mismatch_params(factor: float, base: SMAArmParams | None = None) -> SMAArmParams:
    """``base`` with h0, k_s and m_load multiplied by ``factor`` (the plant of the mismatch runs)."""
    base = SMAArmParams() if base is None else base
    return base.replace(**{name: getattr(base, name) * factor for name in STUDY_MISMATCH_FIELDS})


# name in the tables -> (estimator, tuning overrides)
STUDY_ROWS: dict[str, tuple[str, dict[str, Any]]] = {
    "EKF-UI (paper)": ("ekf_ui", {}),
    "EKF-UI (closed-loop preset)": ("ekf_ui", dict(EKFUI_CLOSED_LOOP)),
    "EKF (d̂ ≡ 0, same Q)": ("ekf", {}),
    "EKF (d̂ ≡ 0, own tuning)": ("ekf", {"Q": (1e-10, 1e-5, 1e-10, 1e12)}),
    "AEKF (ξ̇ random-walk state)": ("aekf", {}),
    "hybrid EKF (full model, thermal factors)": ("hybrid_ekf", {}),
}
MISMATCH_FACTORS = (0.8, 1.2)


@dataclass(frozen=True)
class StudyResult:
    """The nominal run (trajectory, per-row estimator output and metrics) and the mismatch runs
    (plant factor -> trajectory, per-row output and metrics)."""

    config: StudyConfig
    nominal: StudyRun
    outputs: dict[str, dict[str, np.ndarray]]
    metrics: dict[str, dict[str, float]]
    mismatch: dict[float, StudyRun]
    mismatch_outputs: dict[float, dict[str, dict[str, np.ndarray]]]
    mismatch_metrics: dict[float, dict[str, dict[str, float]]]


def run_study(config: StudyConfig = StudyConfig(), mismatch: bool = True) -> StudyResult:
    """Every estimator of ``STUDY_ROWS`` on the nominal plant and, with ``mismatch``, on plants
    whose h0, k_s and m_load are × ``MISMATCH_FACTORS`` while the observers keep the nominal
    parameters."""
    nominal_params = SMAArmParams()
    nominal = simulate_plant(nominal_params, config)
    offset = np.asarray(config.offset, dtype=np.float64)
    outputs = {
        row: run_estimator(name, nominal, offset=offset, **kw) for row, (name, kw) in STUDY_ROWS.items()
    }
    metrics = {row: estimation_metrics(out, nominal, config) for row, out in outputs.items()}
    plants, mis_out, mis_metrics = {}, {}, {}
    for factor in MISMATCH_FACTORS if mismatch else ():
        tr = simulate_plant(mismatch_params(factor, nominal_params), config)
        plants[factor] = tr
        # started, as in the nominal run, at the truth's initial state plus the offset
        mis_out[factor] = {
            row: run_estimator(name, tr, nominal_params, offset, **kw)
            for row, (name, kw) in STUDY_ROWS.items()
        }
        mis_metrics[factor] = {row: estimation_metrics(o, tr, config) for row, o in mis_out[factor].items()}
    return StudyResult(config, nominal, outputs, metrics, plants, mis_out, mis_metrics)


# The sweep of `sma-gym reproduce`: every estimator on both profiles, each plant parameter alone
# at × 0.8 and × 1.2 (observers nominal), and the nominal plant with T̂ started −3, 0, +3 °C off.
SWEEP_PROFILES = ("paper", "pwm")
SWEEP_FIELDS = ("h0", "r_e", "c_p", "k_s", "m_load")
SWEEP_OFFSETS_T = (-3.0, 0.0, 3.0)
SWEEP_SKIP = 20.0  # s: the targets are RMSE after the first 20 s


def coverage(result: Mapping[str, np.ndarray], trajectory: StudyRun, skip: float = 0.0) -> dict[str, float]:
    """Share of the steps after ``skip`` (s) whose error of θ, T and σ lies inside ±2 reported
    standard deviations (an honest filter: ≈ 0.95)."""
    mask = trajectory.t > skip
    err = np.abs(result["estimate"][mask, :4] - trajectory.state[mask, :4])
    inside = err <= 2.0 * result["std"][mask]
    return {f"cover_{name}": float(inside[:, i].mean()) for i, name in ((0, "theta"), (2, "T"), (3, "sigma"))}


def sweep_cases() -> list[tuple[str, dict[str, float], float]]:
    """``[(label, plant factors, T offset °C)]`` of the sweep: the nominal plant at each offset,
    then each field of ``SWEEP_FIELDS`` at × 0.8 and × 1.2 with the study's +3 °C offset."""
    cases = [(f"nominal, T̂ start {dT:+g} °C", {}, dT) for dT in SWEEP_OFFSETS_T]
    for name in SWEEP_FIELDS:
        cases += [(f"{name} × {f:g}", {name: f}, float(INITIAL_OFFSET[2])) for f in MISMATCH_FACTORS]
    return cases


def run_sweep(
    profiles: tuple[str, ...] = SWEEP_PROFILES, seed: int = 0, rows: Mapping[str, tuple] | None = None
) -> list[dict[str, Any]]:
    """Every row of ``STUDY_ROWS`` (or ``rows``) on every case of :func:`sweep_cases` and profile:
    one record per run with ``profile``, ``case``, ``estimator`` and the metrics of
    :func:`estimation_metrics` (after ``SWEEP_SKIP``) plus :func:`coverage` (whole run)."""
    rows = STUDY_ROWS if rows is None else rows
    nominal = SMAArmParams()
    records = []
    for profile in profiles:
        config = StudyConfig(profile=profile, seed=seed, skip=SWEEP_SKIP)
        for label, factors, dT in sweep_cases():
            plant = nominal.replace(**{k: getattr(nominal, k) * f for k, f in factors.items()})
            trajectory = simulate_plant(plant, config)
            offset = INITIAL_OFFSET.copy()
            offset[2] = dT
            for row, (name, kw) in rows.items():
                out = run_estimator(name, trajectory, nominal, offset, **kw)
                metrics = {**estimation_metrics(out, trajectory, config), **coverage(out, trajectory)}
                records.append({"profile": profile, "case": label, "estimator": row, **metrics})
    return records


CALIBRATION_FIELDS = ("h0", "r_e", "c_p")  # the thermal fields a thermal decision would lean on
CALIBRATION_SPREAD = 0.3
COVERAGE_TARGET = 0.9  # a ±2σ band that holds the truth this often could carry a safety decision


def run_calibration(
    spread: float = CALIBRATION_SPREAD, profiles: tuple[str, ...] = SWEEP_PROFILES, seed: int = 0,
    rows: Mapping[str, tuple] | None = None, fields: tuple[str, ...] = CALIBRATION_FIELDS,
) -> list[dict[str, Any]]:  # fmt: skip
    """Every row of ``STUDY_ROWS`` (or ``rows``) on plants with one of ``fields`` at
    × (1 ± ``spread``), the observers nominal and started on the truth: per run ``profile``,
    ``case``, ``estimator``, ``cover_T`` (share of the steps with |T̂ − T| ≤ 2 σ_T, whole run) and
    ``nees_T`` (the mean of (T̂ − T)²/σ_T², 1 for a filter whose σ is right)."""
    rows = STUDY_ROWS if rows is None else rows
    nominal = SMAArmParams()
    records = []
    for profile in profiles:
        config = StudyConfig(profile=profile, seed=seed)
        for name in fields:
            for factor in (1.0 - spread, 1.0 + spread):
                plant = nominal.replace(**{name: getattr(nominal, name) * factor})
                trajectory = simulate_plant(plant, config)
                for row, (estimator, kw) in rows.items():
                    out = run_estimator(estimator, trajectory, nominal, np.zeros(4), **kw)
                    error = out["estimate"][:, 2] - trajectory.state[:, 2]
                    sigma = out["std"][:, 2]
                    records.append({
                        "profile": profile, "case": f"{name} × {factor:g}", "estimator": row,
                        "cover_T": float(np.mean(np.abs(error) <= 2.0 * sigma)),
                        "nees_T": float(np.mean(error**2 / np.maximum(sigma, 1e-300) ** 2)),
                    })  # fmt: skip
    return records


def calibration_summary(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per estimator of `run_calibration`'s records: the worst and mean ``cover_T``, the worst
    ``nees_T`` and ``calibrated`` (the worst coverage ≥ ``COVERAGE_TARGET``)."""
    summary = []
    for estimator in dict.fromkeys(r["estimator"] for r in records):
        mine = [r for r in records if r["estimator"] == estimator]
        worst = min(r["cover_T"] for r in mine)
        summary.append({
            "estimator": estimator, "worst_cover_T": worst,
            "mean_cover_T": float(np.mean([r["cover_T"] for r in mine])),
            "worst_nees_T": max(r["nees_T"] for r in mine), "calibrated": worst >= COVERAGE_TARGET,
        })  # fmt: skip
    return summary


RESISTANCE_ROWS = {"EKF-UI (paper)": "ekf_ui", "EKF": "ekf", "AEKF": "aekf", "hybrid EKF": "hybrid_ekf"}


def run_resistance_study(
    profiles: tuple[str, ...] = SWEEP_PROFILES, seed: int = 0,
    rows: Mapping[str, str] = RESISTANCE_ROWS, factors: tuple[float, ...] = MISMATCH_FACTORS,
) -> list[dict[str, Any]]:  # fmt: skip
    """What the measured resistance buys each estimator: the study's profiles on plants with one
    of ``CALIBRATION_FIELDS`` × each of ``factors``, through `SMAArmEstimated-v0` with
    ``observe_resistance`` (2 mΩ noise), without and with ``resistance_power``, the observer
    nominal and started at the cold state; per run T RMSE (°C) and σ RMSE (MPa) after
    ``SWEEP_SKIP``, ``T``/``sigma_MPa`` without and ``T_resistance``/``sigma_MPa_resistance`` with."""
    import gymnasium as gym

    nominal = SMAArmParams()
    records = []
    for profile in profiles:
        config = StudyConfig(profile=profile, seed=seed, skip=SWEEP_SKIP)
        t = np.arange(1, round(config.seconds / config.dt) + 1) * config.dt
        volts = PROFILES[profile](t - config.dt).astype(np.float32)
        for name in CALIBRATION_FIELDS:
            for factor in factors:
                plant = nominal.replace(**{name: getattr(nominal, name) * factor})
                for row, estimator in rows.items():
                    figures = {}
                    for suffix, power in (("", False), ("_resistance", True)):
                        env = gym.make(
                            "sma_gym:SMAArmEstimated-v0", params=plant, observer_params=nominal,
                            observer=estimator,
                            observe_resistance=True, resistance_power=power, task="hold", dt=config.dt,
                            max_episode_steps=t.size, measurement_noise_std=config.noise_std,
                            terminate_on_over_temperature=False,
                        )  # fmt: skip
                        env.reset(seed=seed)
                        errors = np.zeros((t.size, 2))
                        for k in range(t.size):
                            *_, info = env.step(volts[k : k + 1])
                            errors[k] = info["estimate"][2:4] - info["state"][2:4]
                        late = errors[t > config.skip]
                        figures[f"T{suffix}"] = float(np.sqrt(np.mean(late[:, 0] ** 2)))
                        figures[f"sigma_MPa{suffix}"] = float(np.sqrt(np.mean(late[:, 1] ** 2)) / 1e6)
                    case = f"{name} × {factor:g}"
                    records.append({"profile": profile, "case": case, "estimator": row, **figures})
    return records
