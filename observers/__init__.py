"""Observers of the SMA arm: the paper's EKF-UI, comparison estimators and the estimated-state env.

See ``docs/observers.md``. Public names: :class:`EKFUI`, :class:`EKF`, :class:`AugmentedEKF`,
:func:`make_estimator`, :class:`EstimatedStateWrapper`, :func:`make_estimated_env`.
"""

from observers.estimators import (
    EKF,
    EKFUI,
    EKFUI_CLOSED_LOOP,
    ESTIMATORS,
    AugmentedEKF,
    AugmentedTuning,
    Estimator,
    KalmanTuning,
    SlidingModeTuning,
    make_estimator,
)

__all__ = [
    "EKF",
    "EKFUI",
    "EKFUI_CLOSED_LOOP",
    "ESTIMATORS",
    "AugmentedEKF",
    "AugmentedTuning",
    "EstimatedStateWrapper",
    "Estimator",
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
