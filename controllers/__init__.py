"""Controllers of the SMA arm behind one protocol: scheduled LQR and pole placement, PID, sliding
mode, adaptive sliding mode and a constrained MPC (classic, on the EKF-UI estimate) and
`PolicyController` (a trained SB3 policy)."""

from controllers.base import Controller
from controllers.policy import PolicyController

# the classic controllers pull in the physics core (numba, scipy): load them on first use
_LAZY = {
    "LQR": "controllers.state_feedback",
    "PolePlacement": "controllers.state_feedback",
    "PID": "controllers.pid",
    "SlidingMode": "controllers.sliding",
    "AdaptiveSlidingMode": "controllers.adaptive",
    "MPC": "controllers.mpc",
}
__all__ = [
    "LQR",
    "MPC",
    "PID",
    "AdaptiveSlidingMode",
    "Controller",
    "PolePlacement",
    "PolicyController",
    "SlidingMode",
]


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'controllers' has no attribute {name!r}")
