"""From a logged experiment on an arm to its `SMAArmParams` (docs/identify.md).

A log is a CSV file with a header, one row per control period: ``time_s`` (s, uniform steps),
``voltage_V`` (V, the voltage held over the period that ends at ``time_s``) and ``theta_rad``
(rad, the angle measured at its end); optionally ``resistance_Ohm`` (Ω, the wire's measured
resistance at the same instant) and, in simulation, the true state ``true_theta_rad``,
``omega_rad_s``, ``T_C``, ``sigma_Pa``, ``xi`` (`LOG_COLUMNS`). The arm is at rest in its cold
equilibrium one period before the first row.

- `read_log` validates a log before anything uses it (`LogError` names the row and column);
- `simulate` replays the logged voltages through the plant model, bit for bit as `SMAArmEnv`
  steps it (:func:`sma_gym.physics.advance` at the env's sub-step);
- `fit` fits chosen fields with ``scipy.optimize.least_squares`` in log scale,
  x = log(p / p_base), bounded to ``FIT_BOUND``; residual: simulated − measured angle (and
  resistance, when logged), each over its sensor's noise (``ANGLE_SCALE``, ``RESISTANCE_SCALE``);
- `FitResult` carries the 95 % intervals from the Jacobian at the solution, the correlation
  matrix and the directions the log does not pin down;
- `design_experiment` builds an open-loop voltage profile that crosses both transformation
  branches and cools fully in between, kept below T_max on the nominal plant.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from sma_gym import physics
from sma_gym._coerce import is_real
from sma_gym._io import write_text
from sma_gym.model_terms import STATE, wire_resistance
from sma_gym.params import SMAArmParams, as_params

__all__ = [
    "ANGLE_SCALE",
    "DEFAULT_FIELDS",
    "LOG_COLUMNS",
    "REQUIRED_COLUMNS",
    "TRUE_COLUMNS",
    "ExperimentLog",
    "FitResult",
    "LogError",
    "design_experiment",
    "draw_plant",
    "fit",
    "prediction_errors",
    "read_log",
    "read_voltage_profile",
    "simulate",
    "substeps",
    "write_columns",
]

REQUIRED_COLUMNS = ("time_s", "voltage_V", "theta_rad")
RESISTANCE_COLUMN = "resistance_Ohm"
TRUE_COLUMNS = ("true_theta_rad", "omega_rad_s", "T_C", "sigma_Pa", "xi")  # the state [θ, ω, T, σ, ξ]
LOG_COLUMNS = (*REQUIRED_COLUMNS, RESISTANCE_COLUMN, *TRUE_COLUMNS)
# the fields a datasheet does not give: convection, specific heat, resistance, spring, load, damping
DEFAULT_FIELDS = ("h0", "c_p", "r_e", "k_s", "m_load", "b")
FIT_BOUND = math.log(3.0)  # |log(p / p_base)| <= this: each field within a factor 3 of its start
ANGLE_SCALE = 1e-3  # rad: the residual unit of the angle (the env's default sensor noise)
RESISTANCE_SCALE = 2e-3  # Ω: the residual unit of the resistance (the env's default sensor noise)
MIN_SECONDS = 5.0  # a shorter log cannot show a heating and a cooling
MAX_SIM_DT = 1e-3  # s: the plant's integration step at most (docs/model.md §2)
IDENTIFIED_LOG_HALF_WIDTH = math.log(1.1)  # a field whose 95 % interval is within ±10 % is identified
COLLINEARITY_LIMIT = 15.0  # a direction of the normalised JᵀJ with γ above this is not identifiable


class LogError(ValueError):
    """A log that cannot be used: the message names the file, the row (1 = the first data row)
    and the column."""


@dataclass(frozen=True)
class ExperimentLog:
    """A validated log: ``time`` (s), ``voltage`` (V), ``theta`` measured (rad), ``resistance``
    (Ω) or None, ``truth`` {column: array} of the `TRUE_COLUMNS` present, ``dt`` (s)."""

    time: np.ndarray
    voltage: np.ndarray
    theta: np.ndarray
    dt: float
    resistance: np.ndarray | None = None
    truth: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    source: str = "log"

    def __len__(self) -> int:
        return int(self.time.size)


def _read_table(path: str | Path, required: Sequence[str]) -> tuple[dict[str, np.ndarray], str]:
    """{column: float array} of a CSV with a header, every ``required`` column present and every
    value a finite number; else `LogError` naming the row and column."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise LogError(f"{path}: cannot read it ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise LogError(f"{path}: not a UTF-8 CSV file ({exc})") from exc
    if not rows:
        raise LogError(f"{path}: empty; expected a header with {', '.join(required)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise LogError(f"{path}: missing column(s) {', '.join(missing)}; the header has {', '.join(header)}")
    wanted = [c for c in header if c in LOG_COLUMNS]
    columns = {c: np.empty(len(rows) - 1) for c in wanted}
    index = {c: header.index(c) for c in wanted}
    for r, row in enumerate(rows[1:], start=1):
        if len(row) != len(header):
            raise LogError(f"{path}: row {r} has {len(row)} values, the header {len(header)}")
        for c in wanted:
            text = row[index[c]]
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise LogError(f"{path}: row {r}, column {c}: expected a finite number, got {text!r}")
            columns[c][r - 1] = value
    return columns, str(path)


def read_voltage_profile(
    path: str | Path, params: SMAArmParams | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """(time s, voltage V, dt s) of a CSV with ``time_s`` and ``voltage_V``, validated as `read_log`
    validates a log."""
    columns, source = _read_table(path, ("time_s", "voltage_V"))
    dt = _check_columns(columns, source, as_params(params))
    return columns["time_s"], columns["voltage_V"], dt


def _check_columns(columns: Mapping[str, np.ndarray], source: str, p: SMAArmParams) -> float:
    t, v = columns["time_s"], columns["voltage_V"]
    if t.size < 2:
        raise LogError(f"{source}: {t.size} data row(s); expected at least {MIN_SECONDS:g} s of rows")
    steps = np.diff(t)
    dt = float(f"{np.median(steps):.9g}")  # 0.01, not the 0.009999999999999787 of a difference
    if not dt > 0:
        raise LogError(f"{source}: time_s must increase, median step {dt!r} s")
    bad = np.flatnonzero(np.abs(steps - dt) > 1e-6 * dt)
    if bad.size:
        r = int(bad[0]) + 2
        raise LogError(
            f"{source}: row {r}, column time_s: non-uniform time step {float(steps[bad[0]])!r} s "
            f"(from {float(t[r - 2])!r} to {float(t[r - 1])!r}); expected every step {dt!r} s"
        )
    if dt * t.size < MIN_SECONDS:
        raise LogError(f"{source}: too short, {t.size} rows of {dt:g} s; expected at least {MIN_SECONDS:g} s")
    out = np.flatnonzero((v < 0.0) | (v > p.V_max))
    if out.size:
        r = int(out[0]) + 1
        raise LogError(
            f"{source}: row {r}, column voltage_V: {float(v[out[0]])!r} V outside [0, V_max={p.V_max:g}] V"
        )
    return dt


def read_log(path: str | Path, params: SMAArmParams | Mapping | None = None) -> ExperimentLog:
    """The validated log of ``path`` (see the module doc); ``params`` gives V_max (default the
    nominal 5 V). Raises `LogError` for a missing column, a value that is not a finite number, a
    non-uniform time step, a log shorter than ``MIN_SECONDS`` or a voltage outside [0, V_max]."""
    columns, source = _read_table(path, REQUIRED_COLUMNS)
    dt = _check_columns(columns, source, as_params(params))
    truth = {c: columns[c] for c in TRUE_COLUMNS if c in columns}
    return ExperimentLog(
        columns["time_s"], columns["voltage_V"], columns["theta_rad"], dt,
        columns.get(RESISTANCE_COLUMN), truth, source,
    )  # fmt: skip


def write_columns(path: str | Path, columns: Mapping[str, np.ndarray]) -> Path:
    """Write ``columns`` (name → 1-D array, one length) as a CSV with a header, atomically; each
    value in the shortest form that reads back to the same float64."""
    names = list(columns)
    arrays = [np.asarray(columns[n], dtype=np.float64) for n in names]
    if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
        raise ValueError(f"columns must be 1-D arrays of one length, got {[a.shape for a in arrays]}")
    lines = [",".join(names)]
    lines += [",".join(map(repr, row)) for row in zip(*(a.tolist() for a in arrays), strict=True)]
    return write_text(path, "\n".join(lines) + "\n")


def substeps(dt: float) -> tuple[int, float]:
    """(n, h): the RK4 steps per control period ``dt`` (s) and their length, h = dt/n <= 1 ms."""
    if not (is_real(dt) and 0 < dt < math.inf):
        raise ValueError(f"dt must be a finite control period > 0 (s), got {dt!r}")
    n = max(1, math.ceil(dt / MAX_SIM_DT - 1e-9))
    return n, dt / n


@numba.njit(cache=True, fastmath=False, nogil=True)
def _replay(x, memories, voltages, n_sub, h, p, out):
    for k in range(voltages.shape[0]):
        physics.advance(x, memories, voltages[k], n_sub, h, p)
        out[k, :] = x


def simulate(params: SMAArmParams, voltage: np.ndarray, dt: float) -> np.ndarray:
    """The true states [θ, ω, T, σ, ξ] (n, 5) after each period of ``voltage`` (V, held over
    ``dt`` s each), from the cold equilibrium: what `SMAArmEnv` with ``params``, ``dt`` and its
    default ``sim_dt`` (1 ms, `substeps`) records in ``info["state"]``, bit for bit."""
    n_sub, h = substeps(dt)
    p = params.plant_vector()
    x = params.cold_state()
    memories = physics.initial_memories(x, p)
    out = np.empty((len(voltage), 5))
    _replay(x, memories, np.ascontiguousarray(voltage, dtype=np.float64), n_sub, h, p, out)
    return out


# ---------------------------------------------------------------------------------------------
def check_fit_fields(fields: Sequence[str], base: SMAArmParams) -> tuple[str, ...]:
    """``fields`` as a tuple, after checking that each names a field of `SMAArmParams` whose base
    value is > 0 (fitted in log scale), without repeats."""
    known = [f.name for f in dataclasses.fields(SMAArmParams)]
    fields = tuple(fields)
    unknown = [f for f in fields if f not in known]
    if unknown or not fields:
        raise ValueError(f"unknown SMAArmParams field(s) {unknown or list(fields)}; expected some of {known}")
    if len(set(fields)) != len(fields):
        raise ValueError(f"fields named twice: {list(fields)}")
    bad = [f"{f}={getattr(base, f)!r}" for f in fields if not getattr(base, f) > 0]
    if bad:
        raise ValueError(f"fields are fitted in log scale and need a base value > 0, got {', '.join(bad)}")
    return fields


@dataclass(frozen=True)
class FitResult:
    """What `fit` found. ``fields``; ``base`` and ``params`` (the fitted `SMAArmParams`);
    ``x`` log(p / p_base) (n,); ``ci_low``/``ci_high`` 95 % intervals of each field (its unit);
    ``correlation`` (n, n); ``directions``: `collinearity` of the Jacobian at the solution;
    ``rmse_deg``, ``nominal_rmse_deg``: the angle residual of the fit and of ``base``;
    ``residual_std``: the residual's std in its units (``ANGLE_SCALE``); ``n_evaluations``: the
    simulations run (the Jacobian's finite differences included), ``seconds``, ``message`` of
    least_squares; ``used_resistance``: a logged resistance was fitted."""

    fields: tuple[str, ...]
    base: SMAArmParams
    params: SMAArmParams
    x: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    correlation: np.ndarray
    directions: list
    rmse_deg: float
    nominal_rmse_deg: float
    residual_std: float
    n_evaluations: int
    seconds: float
    message: str
    used_resistance: bool

    def fitted(self) -> dict[str, float]:
        """{field: fitted value}: the overrides that `gym.make(..., params=...)` accepts."""
        return {f: float(getattr(self.params, f)) for f in self.fields}

    def unidentified_directions(self) -> list:
        """[(γ, {field: weight})] of the directions with a collinearity index γ above
        ``COLLINEARITY_LIMIT``: products Π p_f^weight that the log does not pin down."""
        return [(g, w) for g, w in self.directions if g > COLLINEARITY_LIMIT]

    def identified(self) -> list[str]:
        """The fields in no unidentified direction (weight >= 0.2) whose 95 % interval lies within
        ±10 % of the value."""
        loose = {f for _, w in self.unidentified_directions() for f, v in w.items() if abs(v) >= 0.2}
        half = 0.5 * (np.log(self.ci_high) - np.log(self.ci_low))
        return [
            f
            for f, w in zip(self.fields, half, strict=True)
            if w <= IDENTIFIED_LOG_HALF_WIDTH and f not in loose
        ]


def _candidate(base: SMAArmParams, fields: Sequence[str], x: np.ndarray) -> SMAArmParams:
    return base.replace(**{f: getattr(base, f) * math.exp(v) for f, v in zip(fields, x, strict=True)})


def residuals(params: SMAArmParams, log: ExperimentLog, use_resistance: bool = True) -> np.ndarray:
    """(simulated − measured angle)/``ANGLE_SCALE``, then, with a logged resistance and
    ``use_resistance``, (simulated − measured R)/``RESISTANCE_SCALE``."""
    states = simulate(params, log.voltage, log.dt)
    r = (states[:, STATE.THETA] - log.theta) / ANGLE_SCALE
    if use_resistance and log.resistance is not None:
        model_r = wire_resistance(states[:, STATE.MARTENSITE], params.plant)
        r = np.concatenate([r, (model_r - log.resistance) / RESISTANCE_SCALE])
    return r


def _rmse_deg(params: SMAArmParams, log: ExperimentLog, states: np.ndarray | None = None) -> float:
    """The RMSE (°) of the angle ``params`` simulate (or ``states`` hold) against the measured one."""
    theta = (simulate(params, log.voltage, log.dt) if states is None else states)[:, STATE.THETA]
    return float(np.degrees(np.sqrt(np.mean((theta - log.theta) ** 2))))


def fit(
    log: ExperimentLog,
    fields: Sequence[str] = DEFAULT_FIELDS,
    base: SMAArmParams | Mapping | None = None,
    progress: Callable[[str], object] | None = None,
    max_evaluations: int = 400,
    use_resistance: bool = True,
) -> FitResult:
    """Fit ``fields`` of ``base`` (default the nominal params) to ``log`` (see the module doc).

    ``progress`` gets one line per simulation that lowers the cost by more than 0.01 %;
    ``max_evaluations`` bounds least_squares' evaluations (its Jacobian's not counted). The
    covariance of x is s² (JᵀJ)⁻¹ (pseudo-inverse), J the Jacobian of the scaled residual at the
    solution and s² its variance; the intervals are x ± 1.96 std mapped back, p_base·exp(·). The
    residuals of a log are correlated in time, so the intervals are a lower bound on the
    uncertainty.
    """
    from scipy.optimize import least_squares

    base = as_params(base)
    fields = check_fit_fields(fields, base)
    with_r = use_resistance and log.resistance is not None
    n_res = len(log) * (2 if with_r else 1)
    penalty = np.full(n_res, 1e3)
    best = [math.inf, 0]

    def fun(x):
        best[1] += 1
        try:
            r = residuals(_candidate(base, fields, x), log, with_r)
        except ValueError:  # a candidate the params refuse (bounds keep this rare)
            return penalty
        if not np.isfinite(r).all():
            return penalty
        cost = 0.5 * float(r @ r)
        if cost < best[0] * (1.0 - 1e-4) and progress is not None:
            shown = ", ".join(
                f"{f}={getattr(base, f) * math.exp(v):.5g}" for f, v in zip(fields, x, strict=True)
            )
            progress(f"  evaluation {best[1]}: cost {cost:.6g} ({shown})")
        best[0] = min(best[0], cost)
        return r

    n = len(fields)
    t0 = _time.perf_counter()
    sol = least_squares(
        fun, np.zeros(n), bounds=(-FIT_BOUND, FIT_BOUND), method="trf", x_scale=1.0, diff_step=1e-4,
        max_nfev=max_evaluations,
    )  # fmt: skip
    seconds = _time.perf_counter() - t0
    J, r = sol.jac, sol.fun
    dof = max(r.size - n, 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(J.T @ J, rcond=1e-12, hermitian=True)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    scale = np.where(std > 0, std, 1.0)
    correlation = cov / np.outer(scale, scale)
    directions = collinearity(J, fields)
    values = np.array([getattr(base, f) for f in fields])
    low, high = values * np.exp(sol.x - 1.96 * std), values * np.exp(sol.x + 1.96 * std)
    fitted = _candidate(base, fields, sol.x)
    return FitResult(
        fields, base, fitted, sol.x.copy(), low, high,
        correlation, directions, _rmse_deg(fitted, log), _rmse_deg(base, log),
        math.sqrt(s2) * ANGLE_SCALE, best[1], seconds, str(sol.message), with_r,
    )  # fmt: skip


def collinearity(J: np.ndarray, fields: Sequence[str]) -> list:
    """[(collinearity index γ, {field: weight})] of the eigenvectors of the normalised JᵀJ, the
    largest γ first (Brun, Reichert & Künsch 2001, *Water Resour. Res.* 37(4)): J's columns scaled
    to unit length, γ = 1/√λ of each eigenvalue λ. A direction with γ > ``COLLINEARITY_LIMIT``
    is a combination of fields whose effects on the residual (nearly) cancel: the log pins down
    the fields' values only up to the product Π p_f^weight along it (weights in log scale, the
    largest 1; those below 0.1 left out)."""
    norms = np.linalg.norm(J, axis=0)
    Jn = J / np.where(norms > 0, norms, 1.0)
    eigenvalues, vectors = np.linalg.eigh(Jn.T @ Jn)
    directions = []
    for lam, v in zip(eigenvalues, vectors.T, strict=True):  # ascending λ: largest γ first
        v = v / np.where(norms > 0, norms, 1.0)  # back to log-scale weights
        v = v / v[np.argmax(np.abs(v))]
        weights = {f: float(w) for f, w in zip(fields, v, strict=True) if abs(w) >= 0.1}
        directions.append((float(1.0 / math.sqrt(lam)) if lam > 0 else math.inf, weights))
    return directions


# ---------------------------------------------------------------------------------------------
def design_experiment(
    seconds: float = 150.0,
    dt: float = 0.01,
    seed: int = 0,
    params: SMAArmParams | None = None,
    margin: float = 15.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(time s, voltage V): an open-loop excitation of ``seconds`` at ``dt`` drawn from ``seed``.

    Heating pulses at drawn levels alternate with cool-downs at 0 V. The first pulse and every
    other one after it heats the wire through the whole heating branch and then cools it through
    the whole cooling branch (until the wire is martensite again, ξ > 0.99, 3 to 45 s); the ones
    between heat for a drawn 2–10 s (0.25–0.45 V_max) and cool for a drawn 8–25 s: minor loops.
    Each pulse ends early where the plant ``params`` (default the defaults) would pass
    T_max − ``margin`` (°C); the profile is checked
    by simulating it (``ValueError`` if it still passed). The same seed gives the same profile,
    bit for bit.
    """
    p = SMAArmParams() if params is None else params
    if not (is_real(seconds) and MIN_SECONDS <= seconds < math.inf):
        raise ValueError(f"seconds must be a finite length >= {MIN_SECONDS:g} s, got {seconds!r}")
    n_sub, h = substeps(dt)
    rng = np.random.default_rng(seed)
    n_total = round(seconds / dt)
    core = p.plant_vector()
    x = p.cold_state()
    memories = physics.initial_memories(x, core)
    cap = p.T_max - margin
    voltage = np.zeros(n_total)
    k, pulse = 0, 0
    while k < n_total:
        full = pulse % 2 == 0  # a full stroke and a full cool-down, then a minor loop
        level = float(rng.uniform(0.35, 0.5) if full else rng.uniform(0.25, 0.45)) * p.V_max
        heat = round((25.0 if full else float(rng.uniform(2.0, 10.0))) / dt)
        rest = round((45.0 if full else float(rng.uniform(8.0, 25.0))) / dt)
        start = k
        while k < n_total and k - start < heat and x[STATE.TEMPERATURE] < cap:
            voltage[k] = level
            physics.advance(x, memories, level, n_sub, h, core)
            k += 1
        start, settled = k, round(3.0 / dt)  # at least 3 s at 0 V
        while (
            k < n_total
            and k - start < rest
            and not (full and k - start > settled and x[STATE.MARTENSITE] > 0.99)
        ):
            physics.advance(x, memories, 0.0, n_sub, h, core)
            k += 1
        pulse += 1
    time = dt * np.arange(1, n_total + 1)
    peak = float(simulate(p, voltage, dt)[:, STATE.TEMPERATURE].max())
    if peak >= p.T_max:
        raise ValueError(f"the designed profile reaches {peak:.1f} °C >= T_max = {p.T_max:g} °C")
    return time, voltage


def draw_plant(
    fields: Sequence[str], spread: float, seed: int, base: SMAArmParams | None = None
) -> SMAArmParams:
    """A plant the model has not seen: each of ``fields`` drawn uniformly within ±``spread``
    (relative) of its value in ``base`` (default the defaults), from ``seed``, by the env's
    rejection sampling (`sma_gym.randomization.draw_params`: a valid plant RK4 can run)."""
    from sma_gym.env import REFERENCE_MARGIN_RAD
    from sma_gym.randomization import draw_params

    base = SMAArmParams() if base is None else base
    if not 0 < spread < 1:
        raise ValueError(f"spread must be in (0, 1), got {spread!r}")
    box = {
        f: tuple(sorted((getattr(base, f) * (1 - spread), getattr(base, f) * (1 + spread)))) for f in fields
    }
    rng = np.random.default_rng(seed)
    return draw_params(base, dict(sorted(box.items())), MAX_SIM_DT, REFERENCE_MARGIN_RAD, rng)[0]


def prediction_errors(params: SMAArmParams, log: ExperimentLog, observer: str = "ekf_ui") -> dict[str, float]:
    """How well ``params`` predict ``log`` open loop: ``angle_rmse_deg`` (simulated − measured
    angle, °), and where the log holds the true temperature ``T_C``: ``T_rmse_C`` (simulated −
    true T, °C) and ``observer_T_rmse_C``, the T RMSE (°C) of the estimator ``observer`` built on
    ``params`` (`observers.make_estimator`) run on the log's voltages and measured angles."""
    states = simulate(params, log.voltage, log.dt)
    out = {"angle_rmse_deg": _rmse_deg(params, log, states)}
    if "T_C" in log.truth:
        from observers import make_estimator

        true_T = log.truth["T_C"]
        out["T_rmse_C"] = float(np.sqrt(np.mean((states[:, STATE.TEMPERATURE] - true_T) ** 2)))
        estimate = make_estimator(observer, params, log.dt).run(log.voltage, log.theta)["estimate"]
        out["observer_T_rmse_C"] = float(np.sqrt(np.mean((estimate[:, 2] - true_T) ** 2)))
    return out
