"""Statistics of scores over seeds: interquartile mean, stratified bootstrap CIs, P(improvement),
performance profiles.

The aggregate measures of "Deep Reinforcement Learning at the Edge of the Statistical Precipice"
(Agarwal et al., 2021), written out with numpy. Scores come as *strata*: one 1-D array of runs
(seeds) per task (a scenario, an env, an evaluation setting), of any lengths. The interquartile
mean pools every run of every stratum; the bootstrap resamples runs with replacement *within*
each stratum, so each task keeps its number of runs in every resample. Everything random takes
a ``seed``: the same call gives the same interval bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "iqm",
    "performance_profile",
    "probability_of_improvement",
    "stratified_bootstrap_ci",
    "trimmed_mean",
]

Strata = Sequence[Sequence[float]] | np.ndarray


def _strata(scores: Strata, what: str = "scores") -> list[np.ndarray]:
    """``scores`` as a list of non-empty float arrays: a 1-D array is one stratum, a 2-D array
    (runs × tasks) one stratum per column, a list one stratum per item."""
    if isinstance(scores, np.ndarray):
        if scores.ndim == 1:
            strata = [scores]
        elif scores.ndim == 2:
            strata = [scores[:, j] for j in range(scores.shape[1])]
        else:
            raise ValueError(f"{what}: expected a 1-D or 2-D (runs × tasks) array, got shape {scores.shape}")
    elif all(np.ndim(s) == 0 for s in scores):  # a flat list of runs: one stratum
        strata = [scores]
    else:
        strata = list(scores)
    out = [np.asarray(s, dtype=np.float64).ravel() for s in strata]
    if not out or any(s.size == 0 for s in out):
        raise ValueError(f"{what}: expected at least one stratum and one run in each, got {scores!r}")
    return out


def trimmed_mean(values, proportion: float) -> float:
    """Mean of ``values`` after cutting ``floor(proportion · n)`` of the lowest and as many of
    the highest (scipy.stats.trim_mean's rule); ``proportion`` in [0, 0.5)."""
    if not 0.0 <= proportion < 0.5:
        raise ValueError(f"proportion must be in [0, 0.5), got {proportion!r}")
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if x.size == 0:
        raise ValueError("trimmed_mean of no values")
    cut = int(proportion * x.size)
    return float(x[cut : x.size - cut].mean())


def iqm(scores: Strata) -> float:
    """Interquartile mean: the 25 % trimmed mean of every run of every stratum pooled (with fewer
    than 4 runs, nothing is cut: the plain mean)."""
    return trimmed_mean(np.concatenate(_strata(scores)), 0.25)


def _resample_indices(rng: np.random.Generator, strata: list[np.ndarray], n_resamples: int):
    return [rng.integers(0, s.size, size=(n_resamples, s.size)) for s in strata]


def stratified_bootstrap_ci(
    scores: Strata,
    statistic: Callable[[list[np.ndarray]], float] = iqm,
    n_resamples: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval (low, high) of ``statistic`` (a function of the list of
    strata; default `iqm`): each of ``n_resamples`` resamples draws every stratum's runs with
    replacement within that stratum, from ``np.random.default_rng(seed)``."""
    strata = _strata(scores)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples!r}")
    rng = np.random.default_rng(seed)
    picks = _resample_indices(rng, strata, n_resamples)
    values = np.array(
        [statistic([s[p[b]] for s, p in zip(strata, picks, strict=True)]) for b in range(n_resamples)]
    )
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def _improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) + ½ P(X = Y) over every pair of one run of x and one of y (the Mann–Whitney U
    statistic divided by the number of pairs)."""
    greater = (x[:, None] > y[None, :]).mean()
    ties = (x[:, None] == y[None, :]).mean()
    return float(greater + 0.5 * ties)


def probability_of_improvement(x_scores: Strata, y_scores: Strata) -> float:
    """P(X > Y): the chance that a run of X scores above a run of Y on the same task (ties count
    half), averaged over the tasks; ``x_scores`` and ``y_scores`` have one stratum per task, the
    same tasks in the same order (their run counts may differ). Higher scores are better: pass
    negated scores for errors."""
    xs, ys = _strata(x_scores, "x_scores"), _strata(y_scores, "y_scores")
    if len(xs) != len(ys):
        raise ValueError(f"x_scores has {len(xs)} tasks and y_scores {len(ys)}: expected the same tasks")
    return float(np.mean([_improvement(x, y) for x, y in zip(xs, ys, strict=True)]))


def performance_profile(scores: Strata, thresholds: Sequence[float]) -> np.ndarray:
    """The run-score distribution: for each threshold τ, the share of runs scoring above τ, each
    task weighted alike (the mean over tasks of the share of that task's runs with score > τ),
    as Agarwal et al.'s performance profiles; (len(thresholds),), non-increasing in τ."""
    taus = np.asarray(thresholds, dtype=np.float64)
    if taus.ndim != 1 or not taus.size or not np.isfinite(taus).all():
        raise ValueError(f"thresholds must be a non-empty 1-D array of finite scores, got {thresholds!r}")
    strata = _strata(scores)
    return np.mean([(runs[:, None] > taus[None, :]).mean(axis=0) for runs in strata], axis=0)
