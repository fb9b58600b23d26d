"""A numpy-only picture of the arm: link, reference, and the wire coloured by temperature.

Each shape is a thick anti-aliased segment blended onto a precomputed background, evaluated
only inside its bounding box (a few thousand pixels instead of the whole canvas), so a frame
costs about a millisecond: ``python speed/bench_env.py`` prints ms/frame.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from sma_gym._coerce import is_integer
from sma_gym.params import SMAArmParams

__all__ = ["SIZE", "render_arm", "temperature_colour"]

SIZE = 400  # default canvas edge (pixels)
_BG = np.array([250, 250, 247], dtype=np.uint8)
_LINK = (60, 60, 70)
_REFERENCE = (150, 150, 150)
_PIVOT = (30, 30, 30)


@lru_cache(maxsize=8)
def _background(size: int) -> np.ndarray:
    """The empty (size, size, 3) uint8 canvas (read-only: copy before painting)."""
    canvas = np.broadcast_to(_BG, (size, size, 3)).copy()
    canvas.flags.writeable = False
    return canvas


def _segment_mask(yy, xx, p0, p1, width):
    """Anti-aliased coverage (0..1, float32) of a thick segment p0–p1 (pixel coordinates (x, y))
    at the pixels (yy, xx) (float32, broadcastable): 1 up to width/2 − ½ px from the segment, 0
    from width/2 + ½ px on, linear in between."""
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    inv = 1.0 / max(dx * dx + dy * dy, 1e-9)
    ux, uy = xx - np.float32(p0[0]), yy - np.float32(p0[1])
    t = np.clip(ux * np.float32(dx * inv) + uy * np.float32(dy * inv), 0.0, 1.0)
    ex, ey = ux - t * np.float32(dx), uy - t * np.float32(dy)
    return np.clip(np.float32(0.5 * width + 0.5) - np.sqrt(ex * ex + ey * ey), 0.0, 1.0)


def _blend(canvas: np.ndarray, rows, cols, coverage, colour) -> None:
    """canvas[rows, cols] += coverage (colour − canvas), rounded to uint8."""
    pixels = canvas[rows, cols].astype(np.float32)
    pixels += coverage[:, None] * (np.asarray(colour, dtype=np.float32) - pixels)
    canvas[rows, cols] = np.rint(pixels).astype(np.uint8)


def _paint(canvas: np.ndarray, p0, p1, width: float, colour) -> None:
    """Blend the segment p0–p1 into ``canvas``, evaluating its coverage only inside its
    bounding box and blending only the covered pixels (coverage is exactly 0 elsewhere)."""
    size = canvas.shape[0]
    reach = 0.5 * width + 1.5
    x0 = max(math.floor(min(p0[0], p1[0]) - reach), 0)
    x1 = min(math.ceil(max(p0[0], p1[0]) + reach) + 1, size)
    y0 = max(math.floor(min(p0[1], p1[1]) - reach), 0)
    y1 = min(math.ceil(max(p0[1], p1[1]) + reach) + 1, size)
    if x0 >= x1 or y0 >= y1:
        return
    yy = np.arange(y0, y1, dtype=np.float32)[:, None]
    xx = np.arange(x0, x1, dtype=np.float32)[None, :]
    mask = _segment_mask(yy, xx, p0, p1, width)
    rows, cols = np.nonzero(mask)
    _blend(canvas, rows + y0, cols + x0, mask[rows, cols], colour)


def temperature_colour(temperature: float, params: SMAArmParams) -> np.ndarray:
    """RGB from blue (T_amb) through purple to red (T_max and above)."""
    f = min(max((temperature - params.T_amb) / (params.T_max - params.T_amb), 0.0), 1.0)
    return np.array([40 + 215 * f, 60 * (1 - f), 220 * (1 - f) + 20], dtype=np.float32)


def render_arm(
    theta: float, theta_ref: float, temperature: float, params: SMAArmParams, size: int = SIZE
) -> np.ndarray:
    """A (size, size, 3) uint8 image: θ = 0 points right, positive angles up; the reference is
    a thin grey line, the wire runs from its anchor (top left) to the arm's hook."""
    if not is_integer(size) or size < 16:
        raise ValueError(f"size must be an integer >= 16 (pixels), got {size!r}")
    size = int(size)
    canvas = _background(size).copy()
    pivot = (0.3 * size, 0.55 * size)
    length = 0.6 * size

    def tip(angle):
        return (pivot[0] + length * math.cos(angle), pivot[1] - length * math.sin(angle))

    anchor = (0.05 * size, 0.15 * size)
    hook = (
        pivot[0] + 0.12 * size * math.cos(theta + math.pi / 2),
        pivot[1] - 0.12 * size * math.sin(theta + math.pi / 2),
    )
    scale = size / SIZE  # line widths are those of the default canvas, scaled
    _paint(canvas, pivot, tip(theta_ref), 3 * scale, _REFERENCE)
    _paint(canvas, anchor, hook, 5 * scale, temperature_colour(temperature, params))
    _paint(canvas, pivot, tip(theta), 12 * scale, _LINK)
    _paint(canvas, pivot, hook, 6 * scale, _LINK)
    _paint(canvas, pivot, pivot, 22 * scale, _PIVOT)
    return canvas
