"""Pure hit-testing and drag helpers for the canvas: no Qt, scene coordinates in, indices and deltas out."""

from __future__ import annotations

import numpy as np

#: Pick radius around a marker, in screen pixels (independent of zoom).
PICK_RADIUS_PX = 9.0


def pick_point(points: np.ndarray, pos: tuple[float, float], *, scale: float,
               radius_px: float = PICK_RADIUS_PX) -> int | None:
    """Index of the positioned point nearest ``pos`` within ``radius_px`` screen pixels, or None.

    ``points`` is ``(n, 2)`` in scene (image) pixels, NaN where a point has no position; ``scale`` is screen pixels
    per scene pixel (the view's zoom), so the radius stays the same on screen at any zoom.
    """
    pts = np.asarray(points, dtype=float)
    if pts.size == 0 or scale <= 0:
        return None
    d2 = ((pts - np.asarray(pos, dtype=float)) ** 2).sum(axis=1) * scale * scale
    d2[~np.isfinite(d2)] = np.inf
    i = int(np.argmin(d2))
    return i if d2[i] <= radius_px * radius_px else None


def points_in_rect(points: np.ndarray, corner_a: tuple[float, float], corner_b: tuple[float, float]) -> list[int]:
    """Indices of positioned points inside the axis-aligned rectangle spanned by two corners (rubber band)."""
    pts = np.asarray(points, dtype=float)
    lo = np.minimum(corner_a, corner_b)
    hi = np.maximum(corner_a, corner_b)
    inside = np.isfinite(pts).all(axis=1)
    inside[inside] = ((pts[inside] >= lo) & (pts[inside] <= hi)).all(axis=1)
    return [int(i) for i in np.flatnonzero(inside)]


def drag_delta(start: tuple[float, float], now: tuple[float, float]) -> tuple[float, float]:
    """Scene displacement of a drag from its press position."""
    return float(now[0] - start[0]), float(now[1] - start[1])


#: Arrow-key nudges in image pixels: (dx, dy) per key name; Shift multiplies by :data:`NUDGE_FAST`.
NUDGE_STEP = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "up": (0.0, -1.0), "down": (0.0, 1.0)}
NUDGE_FAST = 10.0


def nudge_delta(direction: str, fast: bool = False) -> tuple[float, float]:
    """Displacement of one arrow-key nudge (1 px, or 10 px with Shift)."""
    dx, dy = NUDGE_STEP[direction]
    k = NUDGE_FAST if fast else 1.0
    return dx * k, dy * k
