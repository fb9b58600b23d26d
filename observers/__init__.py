"""Observers of the SMA arm: the paper's EKF-UI, comparison estimators and the estimated-state env.

See ``docs/observers.md``. Public names: :class:`EKFUI`, :class:`EKF`, :class:`AugmentedEKF`,
:class:`HybridEKF`, :func:`make_estimator`, :class:`EstimatedStateWrapper`,
:func:`make_estimated_env`; to add an estimator: :class:`Estimator`, :class:`FilterKernel` and
the registry ``ESTIMATORS``.
"""

from observers.estimators import (
    EKF,
    EKFUI,
    EKFUI_CLOSED_LOOP,
    ESTIMATORS,
    AugmentedEKF,
    AugmentedTuning,
    Estimator,
    KalmanEstimator,
    KalmanTuning,
    SlidingModeTuning,
    make_estimator,
)
from observers.hybrid_ekf import HybridEKF, HybridTuning
from observers.kernel import FilterKernel, FilterState

ESTIMATORS["hybrid_ekf"] = HybridEKF  # beyond the paper: the full hybrid model (observers.hybrid)

__all__ = [
    "EKF",
    "EKFUI",
    "EKFUI_CLOSED_LOOP",
    "ESTIMATORS",
    "AugmentedEKF",
    "AugmentedTuning",
    "EstimatedStateWrapper",
    "Estimator",
    "FilterKernel",
    "FilterState",
    "HybridEKF",
    "HybridTuning",
    "KalmanEstimator",
    "KalmanTuning",
    "SlidingModeTuning",
    "make_estimated_env",
    "make_estimator",
]


def __getattr__(name: str):
    if name in ("EstimatedStateWrapper", "make_estimated_env"):
        from observers import wrapper

        return getattr(wrapper, name)
    raise AttributeError(f"module 'observers' has no attribute {name!r}")
