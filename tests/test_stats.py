"""training.stats against values computed by hand."""

import math

import numpy as np
import pytest

from training.stats import (
    iqm,
    performance_profile,
    probability_of_improvement,
    stratified_bootstrap_ci,
    trimmed_mean,
)


def test_iqm_cuts_a_quarter_from_each_end():
    assert iqm(np.arange(1.0, 9.0)) == 4.5  # 1..8: keep 3, 4, 5, 6
    assert iqm([[1.0, 2.0, 3.0, 100.0]]) == 2.5  # one stratum of 4: keep 2, 3
    assert iqm([1.0, 2.0, 7.0]) == pytest.approx(10.0 / 3.0)  # fewer than 4: the mean


def test_iqm_pools_the_strata():
    runs_by_task = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])  # 4 runs × 2 tasks
    assert iqm(runs_by_task) == 9.25  # 1 2 3 4 10 20 30 40: keep 3, 4, 10, 20
    assert iqm([[1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, 40.0]]) == 9.25


def test_trimmed_mean_rejects_a_bad_proportion():
    with pytest.raises(ValueError, match=r"proportion must be in \[0, 0.5\), got 0.5"):
        trimmed_mean([1.0, 2.0], 0.5)


def test_bootstrap_resamples_within_each_stratum():
    # pooled resampling could draw only zeros or only tens; within strata the mean is always 5
    assert stratified_bootstrap_ci([[0.0, 0.0, 0.0], [10.0, 10.0, 10.0]], np_mean, 500) == (5.0, 5.0)


def np_mean(strata):
    return float(np.concatenate(strata).mean())


def test_bootstrap_interval_of_two_runs():
    # resample means of [0, 1]: 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    assert stratified_bootstrap_ci([0.0, 1.0], np_mean, 2000, 0.95, seed=3) == (0.0, 1.0)
    assert stratified_bootstrap_ci([0.0, 1.0], np_mean, 2000, 0.40, seed=3) == (0.5, 0.5)
    assert stratified_bootstrap_ci([0.0, 1.0], np_mean, 2000, 0.60, seed=3) == (0.0, 1.0)  # 20th, 80th


def test_bootstrap_is_seeded():
    scores = np.random.default_rng(0).normal(size=(6, 3))
    a = stratified_bootstrap_ci(scores, np_mean, 300, seed=7)
    assert a == stratified_bootstrap_ci(scores, np_mean, 300, seed=7)
    assert a != stratified_bootstrap_ci(scores, np_mean, 300, seed=8)
    assert a[0] < scores.mean() < a[1]


def test_probability_of_improvement():
    assert probability_of_improvement([[3.0, 4.0]], [[1.0, 2.0]]) == 1.0
    assert probability_of_improvement([[1.0, 3.0]], [[2.0, 2.0]]) == 0.5
    assert probability_of_improvement([[1.0, 2.0, 3.0]], [[2.0]]) == 0.5  # 1/3 above + 1/2 · 1/3 tied
    assert probability_of_improvement([[5.0, 1.0, 1.0]], [[2.0, 0.0]]) == pytest.approx(4.0 / 6.0)
    assert probability_of_improvement([[3.0, 4.0], [0.0]], [[1.0, 2.0], [1.0]]) == 0.5  # mean of 1 and 0


def test_probability_of_improvement_needs_the_same_tasks():
    with pytest.raises(ValueError, match="x_scores has 2 tasks and y_scores 1"):
        probability_of_improvement([[1.0], [2.0]], [[1.0]])
    with pytest.raises(ValueError, match="at least one stratum"):
        probability_of_improvement([[]], [[1.0]])


def test_performance_profile_weights_every_task_alike():
    # task A: 4 runs, task B: 2 runs; above 0.5: A 2/4, B 1/2; above 1.5: A 1/4, B 0
    profile = performance_profile([[0.0, 1.0, 0.2, 2.0], [1.0, 0.1]], [0.5, 1.5, 3.0])
    np.testing.assert_allclose(profile, [0.5, 0.125, 0.0])
    with pytest.raises(ValueError, match="thresholds"):
        performance_profile([[1.0]], [math.nan])
