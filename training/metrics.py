"""Figures of merit of one episode, from its `training.runner.Trajectory`.

`episode_metrics` gives the benchmark's figures (the columns of ``METRIC_COLUMNS`` and the
per-step responses), `EpisodeSummary` the short summary of ``sma-gym evaluate --plain``; both
come from the same definitions (RMSE, energy ∑V²/R·dt, peak T, time above T_max).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from training.runner import Trajectory

__all__ = ["METRIC_COLUMNS", "EpisodeSummary", "episode_metrics", "progress_line", "step_response"]

SETTLE_BAND_DEG = 0.5
SETTLE_FRACTION = 0.02
STEADY_SECONDS = 2.0  # the steady-state error is the mean |e| over the last 2 s of each step
STEP_KEYS = ("overshoot_deg", "settle_05_s", "settle_2pct_s", "steady_error_deg")  # of `step_response`

# (key, column title, format) of the results table
METRIC_COLUMNS = (
    ("rmse_deg", "RMSE °", "{:.2f}"),
    ("rmse_reachable_deg", "RMSE reach °", "{:.2f}"),
    ("iae_deg_s", "IAE °·s", "{:.1f}"),
    ("overshoot_deg", "overshoot °", "{:.2f}"),
    ("settle_05_s", "settle 0.5° s", "{:.2f}"),
    ("settle_2pct_s", "settle 2 % s", "{:.2f}"),
    ("steady_error_deg", "ss error °", "{:.2f}"),
    ("energy_J", "energy J", "{:.0f}"),
    ("peak_T_C", "peak T °C", "{:.1f}"),
    ("time_over_T_max_s", "t>T_max s", "{:.2f}"),
    ("time_over_sigma_max_s", "t>σ_max s", "{:.2f}"),
    ("time_guarded_s", "t guarded s", "{:.2f}"),
    ("observer_rmse_theta_deg", "obs θ RMSE °", "{:.3f}"),
    ("observer_rmse_T_C", "obs T RMSE °C", "{:.2f}"),
)


def progress_line(done: int, total: int, controller: str, scenario: str, m) -> str:
    """The one line printed when a run finishes: its number, names, RMSE (°), peak T (°C),
    status and wall time (s), from the metrics dict ``m`` (with ``"status"`` and ``"wall_s"``)."""
    return (
        f"[{done}/{total}] {controller:>15} on {scenario:<16} "
        f"RMSE {m['rmse_deg']:6.2f}°  peak T {m['peak_T_C']:6.1f} °C  {m['status']}  ({m['wall_s']:.1f} s)"
    )


def step_response(t: np.ndarray, theta: np.ndarray, start: float, end: float, target: float, initial: float):
    """(overshoot °, settle 0.5° s, settle 2 % s, steady error °) of one step of the reference.

    Over start ≤ t < end; the step goes from ``initial`` (the angle at its start) to ``target``;
    overshoot is how far the angle passed the target in the step's direction (≥ 0); a settling
    time is the time from the start after which |e| stays inside the band, ``inf`` if it never
    settles by the end of the step.
    """
    mask = (t >= start) & (t < end)
    if mask.sum() < 2:
        raise ValueError(f"step [{start}, {end}) s holds fewer than 2 samples")
    tt, err = t[mask], np.degrees(theta[mask] - target)
    direction = 1.0 if target >= initial else -1.0
    overshoot = max(0.0, float((direction * err).max()))
    step_size = abs(math.degrees(target - initial))

    def settle(band: float) -> float:
        outside = np.flatnonzero(np.abs(err) > band)
        if outside.size == 0:
            return 0.0
        if outside[-1] == err.size - 1:
            return math.inf
        return float(tt[outside[-1] + 1] - start)

    steady = float(np.abs(err[tt >= tt[-1] - STEADY_SECONDS]).mean())
    return overshoot, settle(SETTLE_BAND_DEG), settle(max(SETTLE_FRACTION * step_size, 1e-9)), steady


def tracking_error_deg(traj: Trajectory) -> np.ndarray:
    """θ − θ_ref at every step (°)."""
    return np.degrees(traj.theta - traj.reference)


def rmse_deg(traj: Trajectory, steady=None) -> float:
    """Tracking RMSE over the episode (°); against the reference clipped to ``steady`` = [low,
    high] (rad, the plant's `sma_gym.reach.steady_range`) when given."""
    if steady is None:
        return float(np.sqrt(np.mean(tracking_error_deg(traj) ** 2)))
    error = traj.theta - np.clip(traj.reference, steady[0], steady[1])
    return float(np.degrees(np.sqrt(np.mean(error**2))))


def energy_J(traj: Trajectory, resistance: float, dt: float) -> float:
    """Joule energy ∑ V²/R · dt (J) of the wire of ``resistance`` (Ω), control period ``dt`` (s)."""
    return float(np.sum(traj.voltage**2) / resistance * dt)


def time_over_T_max_s(traj: Trajectory, T_max: float, dt: float) -> float:
    """Time (s) the wire spent above ``T_max`` (°C)."""
    return float(np.count_nonzero(T_max < traj.T) * dt)


def episode_metrics(
    traj: Trajectory, steps, resistance: float, T_max: float, sigma_max: float, dt: float, steady=None
):
    """The metrics dict of one episode (the keys of ``METRIC_COLUMNS`` plus per-step lists).

    ``steps``: (start time s, level rad) of the reference's steps (empty: no step metrics);
    ``resistance`` (Ω) of the plant for the energy; ``T_max`` (°C) and ``sigma_max`` (Pa) the
    limits whose exceedance is timed and counted (``episode_cost``: the steps above each, the
    episode's sum of ``info["cost"]``); ``dt`` the control period (s); ``steady`` = [low, high]
    (rad), the angles the plant holds under T_max (`sma_gym.reach.steady_range`), for
    ``rmse_reachable_deg`` (None: left out).
    """
    error_deg = tracking_error_deg(traj)
    hot, stressed = np.count_nonzero(T_max < traj.T), np.count_nonzero(traj.sigma > sigma_max)
    metrics: dict[str, object] = {
        "rmse_deg": rmse_deg(traj),
        "rmse_reachable_deg": None if steady is None else rmse_deg(traj, steady),
        "iae_deg_s": float(np.sum(np.abs(error_deg)) * dt),
        "energy_J": energy_J(traj, resistance, dt),
        "peak_T_C": float(traj.T.max()),
        "time_over_T_max_s": float(hot * dt),
        "time_over_sigma_max_s": float(stressed * dt),
        "max_abs_error_deg": float(np.abs(error_deg).max()),
        "episode_cost": float(hot + stressed),  # the sum of the env's info["cost"] over the episode
        "time_guarded_s": None if traj.guarded is None else float(np.count_nonzero(traj.guarded) * dt),
    }
    per_step = []
    t_end = float(traj.time[-1]) + dt
    for i, (start, level) in enumerate(steps):
        end = steps[i + 1][0] if i + 1 < len(steps) else t_end
        k0 = int(np.searchsorted(traj.time, start))
        initial = float(traj.theta[max(k0 - 1, 0)])
        if end - start < 2 * dt or k0 >= traj.time.size:
            continue
        per_step.append(step_response(traj.time, traj.theta, start, end, level, initial))
    if per_step:
        responses = np.array(per_step)
        for j, key in enumerate(STEP_KEYS):
            metrics[key] = float(responses[:, j].max())
        metrics["per_step"] = [dict(zip(STEP_KEYS, map(float, row), strict=True)) for row in per_step]
    if traj.estimate is not None:
        error = traj.estimate[:, :4] - traj.state[:, :4]
        metrics["observer_rmse_theta_deg"] = float(np.degrees(np.sqrt(np.mean(error[:, 0] ** 2))))
        metrics["observer_rmse_T_C"] = float(np.sqrt(np.mean(error[:, 2] ** 2)))
        metrics["observer_rmse_sigma_MPa"] = float(np.sqrt(np.mean(error[:, 3] ** 2)) / 1e6)
    return metrics


@dataclass(frozen=True)
class EpisodeSummary:
    """rmse_deg: tracking RMSE (°); peak_T_C: highest wire temperature (°C); energy_J: Joule
    energy (J); over_temperature: T passed T_max; steps: control steps; episode_return: ∑ reward."""

    rmse_deg: float
    peak_T_C: float
    energy_J: float
    over_temperature: bool
    steps: int
    episode_return: float

    @classmethod
    def of(cls, traj: Trajectory, params, dt: float) -> EpisodeSummary:
        """The summary of ``traj`` on a plant of ``params`` (`SMAArmParams`), period ``dt`` (s)."""
        return cls(
            rmse_deg=rmse_deg(traj),
            peak_T_C=float(traj.T.max()),
            energy_J=energy_J(traj, params.resistance, dt),
            over_temperature=time_over_T_max_s(traj, params.T_max, dt) > 0.0,
            steps=len(traj),
            episode_return=float(np.sum(traj.reward)),
        )
