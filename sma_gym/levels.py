"""Named difficulty levels of the estimated arm, registered as Gymnasium ids, for one score per level.

Each level is `SMAArmEstimated-v0` (EKF-UI on the nominal model, as every controller is) with
the plant, noise and disturbances below, on the env's ``steps`` task, 5000 steps (50 s):

- ``easy``, `SMAArmEasy-v0`: the nominal plant, 1 mrad of measurement noise;
- ``medium``, `SMAArmMedium-v0`: the eight ``LEVEL_FIELDS`` drawn within ±20 % at every reset,
  2 mrad, white torque noise of 0.5 mN m;
- ``hard``, `SMAArmHard-v0`: the eight within ±30 % and the room within 20–35 °C, 3 mrad,
  torque noise of 1 mN m, and the room 5 °C warmer over 10–35 s.

The ±30 % box and the +5 °C rise stay inside the default box of `controllers.guard.UncertaintyBox`
(thermal fields ±30 %, the room up to 15 °C warmer than the model's 25 °C), so the guard holds on
every level.
"""

from __future__ import annotations

from typing import Any

from sma_gym.params import SMAArmParams

__all__ = ["LEVELS", "LEVEL_FIELDS", "LEVEL_IDS", "spread_box"]

# heat loss (two terms), resistance, heat capacity, inertia, damping, load, spring
LEVEL_FIELDS = ("h0", "h2", "r_e", "c_p", "J", "b", "m_load", "k_s")


def spread_box(params: SMAArmParams, fields, spread: float) -> dict[str, tuple[float, float]]:
    """{field: ((1 − spread) v, (1 + spread) v), sorted} around the values v of ``params``."""
    if not (isinstance(spread, (int, float)) and 0 <= spread < 1):
        raise ValueError(f"spread must be a fraction in [0, 1), got {spread!r}")
    return {name: tuple(sorted((getattr(params, name) * (1 - spread), getattr(params, name) * (1 + spread))))
            for name in fields}  # fmt: skip


def _box(spread: float) -> dict[str, list[float]]:
    """`spread_box` of the nominal plant on ``LEVEL_FIELDS`` with [low, high] lists: the spec's
    kwargs then survive its JSON round trip (``EnvSpec.to_json``) unchanged."""
    return {name: list(pair) for name, pair in spread_box(SMAArmParams(), LEVEL_FIELDS, spread).items()}


def _levels() -> dict[str, dict[str, Any]]:
    hard_box = {**_box(0.3), "T_amb": [20.0, 35.0]}
    return {
        "easy": {"task": "steps"},
        "medium": {
            "task": "steps", "randomize": _box(0.2), "measurement_noise_std": 2e-3,
            "disturbances": [{"kind": "torque_noise", "std": 5e-4}],
        },
        "hard": {
            "task": "steps", "randomize": hard_box, "measurement_noise_std": 3e-3,
            "disturbances": [
                {"kind": "torque_noise", "std": 1e-3},
                {"kind": "ambient_drift", "rate": 0.2, "start": 10.0, "end": 35.0},
            ],
        },
    }  # fmt: skip


LEVELS = _levels()  # level -> the keywords of SMAArmEstimated-v0
LEVEL_IDS = {name: f"SMAArm{name.capitalize()}-v0" for name in LEVELS}
