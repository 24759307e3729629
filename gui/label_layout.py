"""Where the point numbers of the labelling canvas go: beside their marker, never over another number or marker.

Around the eyes the points lie a few screen pixels apart at the zoom that shows the whole face, and numbers drawn
at one fixed offset piled up ("37", "70", "38", "68" over each other on Einstein). :func:`place_labels` tries a few
places around each marker, in order of priority, and keeps the first that overlaps no number placed before it and
no other marker; a number with no free place is hidden until the user zooms in. Plain geometry in screen pixels,
no Qt.
"""

from __future__ import annotations

import numpy as np

#: Where a number may go around its marker, in order: upper right (the old fixed place), upper left, lower right,
#: lower left, above, below.
PLACES = ("upper right", "upper left", "lower right", "lower left", "above", "below")


def _offset(place: str, w: float, h: float, r: float, gap: float) -> tuple[float, float]:
    """Top-left corner of a ``w`` × ``h`` label at ``place`` around a marker of radius ``r`` (at the origin)."""
    right, left, middle = r + gap, -(r + gap) - w, -w / 2
    return {"upper right": (right, -h), "upper left": (left, -h), "lower right": (right, 0.0),
            "lower left": (left, 0.0), "above": (middle, -h - r - gap), "below": (middle, r + gap)}[place]


def place_labels(centres: np.ndarray, sizes: np.ndarray, *, marker_radius: float, order=None,
                 gap: float = 2.0) -> list[tuple[float, float] | None]:
    """Top-left corners (screen pixels, relative to each marker) for the labels of markers at ``centres`` (n, 2)
    with label sizes ``sizes`` (n, 2: width, height), or None for a label with no free place.

    Labels are placed in ``order`` (default: index order; put the selected points first), each at the first of
    :data:`PLACES` whose rectangle overlaps neither a label placed before it nor any marker (a disc of
    ``marker_radius``, taken as its square) other than its own; NaN centres get None.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    sizes = np.asarray(sizes, dtype=float).reshape(-1, 2)
    n = len(centres)
    order = range(n) if order is None else order
    finite = np.isfinite(centres).all(axis=1)
    r = float(marker_radius)
    markers = np.hstack([centres - r, centres + r])  # x0, y0, x1, y1
    placed: list[np.ndarray] = []
    out: list[tuple[float, float] | None] = [None] * n
    for i in order:
        if not finite[i]:
            continue
        w, h = sizes[i]
        others = markers[finite & (np.arange(n) != i)]
        for place in PLACES:
            dx, dy = _offset(place, w, h, r, gap)
            x0, y0 = centres[i, 0] + dx, centres[i, 1] + dy
            rect = np.array([x0, y0, x0 + w, y0 + h])
            if _overlaps(rect, others) or (placed and _overlaps(rect, np.array(placed))):
                continue
            placed.append(rect)
            out[i] = (float(dx), float(dy))
            break
    return out


def _overlaps(rect: np.ndarray, rects: np.ndarray) -> bool:
    """Whether ``rect`` (x0, y0, x1, y1) overlaps any of ``rects`` (k, 4)."""
    if len(rects) == 0:
        return False
    return bool(((rects[:, 0] < rect[2]) & (rects[:, 2] > rect[0]) & (rects[:, 1] < rect[3])
                 & (rects[:, 3] > rect[1])).any())
