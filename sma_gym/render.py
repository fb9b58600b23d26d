"""A numpy-only picture of the arm: link, reference, and the wire coloured by temperature."""

from __future__ import annotations

import math

import numpy as np

from sma_gym.params import SMAArmParams

SIZE = 400
_BG = np.array([250, 250, 247], dtype=np.float32)


def _segment_mask(yy, xx, p0, p1, width):
    """Anti-aliased coverage (0..1) of a thick segment p0–p1 (pixel coordinates)."""
    d = np.subtract(p1, p0, dtype=np.float64)
    t = np.clip(((xx - p0[0]) * d[0] + (yy - p0[1]) * d[1]) / max(d @ d, 1e-9), 0.0, 1.0)
    dist = np.hypot(xx - (p0[0] + t * d[0]), yy - (p0[1] + t * d[1]))
    return np.clip(0.5 * width - dist + 0.5, 0.0, 1.0)[..., None]


def temperature_colour(temperature: float, params: SMAArmParams) -> np.ndarray:
    """RGB from blue (T_amb) through purple to red (T_max and above)."""
    f = min(max((temperature - params.T_amb) / (params.T_max - params.T_amb), 0.0), 1.0)
    return np.array([40 + 215 * f, 60 * (1 - f), 220 * (1 - f) + 20], dtype=np.float32)


def render_arm(theta: float, theta_ref: float, temperature: float, params: SMAArmParams) -> np.ndarray:
    """A (SIZE, SIZE, 3) uint8 image: θ = 0 points right, positive angles up."""
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    img = np.broadcast_to(_BG, (SIZE, SIZE, 3)).copy()
    pivot = (0.3 * SIZE, 0.55 * SIZE)
    length = 0.6 * SIZE

    def tip(angle):
        return (pivot[0] + length * math.cos(angle), pivot[1] - length * math.sin(angle))

    def paint(mask, colour):
        img[:] = img * (1 - mask) + mask * np.asarray(colour, dtype=np.float32)

    paint(_segment_mask(yy, xx, pivot, tip(theta_ref), 3), (150, 150, 150))
    anchor = (0.05 * SIZE, 0.15 * SIZE)
    hook = (
        pivot[0] + 0.12 * SIZE * math.cos(theta + math.pi / 2),
        pivot[1] - 0.12 * SIZE * math.sin(theta + math.pi / 2),
    )
    paint(_segment_mask(yy, xx, anchor, hook, 5), temperature_colour(temperature, params))
    paint(_segment_mask(yy, xx, pivot, tip(theta), 12), (60, 60, 70))
    paint(_segment_mask(yy, xx, pivot, hook, 6), (60, 60, 70))
    paint(_segment_mask(yy, xx, pivot, pivot, 22), (30, 30, 30))
    return img.astype(np.uint8)
