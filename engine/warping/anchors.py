"""The fixed control points of a warp that keep the background still: anchors on the image border and three rings
of points around the face, and the face size the warp's scales are fractions of."""

from __future__ import annotations

import numpy as np

#: Border anchors per image side, corners included.
BORDER_ANCHORS_PER_SIDE = 5
#: The rings of fixed points around the face: points per ring, default size relative to the face's extent, and the
#: sizes used — three rings, because one ring pinned at zero displacement lets the field bulge out between its points
#: (up to the face's own displacement), three keep it below ~0.1 px.
RING_POINTS = 24
RING_FACTOR = 1.6
RING_FACTORS = (1.5, 1.8, 2.2)


def border_anchors(height: int, width: int) -> np.ndarray:
    """Fixed points along the image border (corners included), (k, 2): BORDER_ANCHORS_PER_SIDE per side.

    Parameters
    ----------
    height, width : int
        Image size in pixels.

    Returns
    -------
    ndarray, shape (k, 2)
        Distinct (x, y) points evenly spaced on the border pixels' centres, sorted; k = 16 for 5 per side.
    """
    xs = np.linspace(0.0, width - 1.0, BORDER_ANCHORS_PER_SIDE)
    ys = np.linspace(0.0, height - 1.0, BORDER_ANCHORS_PER_SIDE)
    top = np.column_stack([xs, np.zeros_like(xs)])
    bottom = np.column_stack([xs, np.full_like(xs, height - 1.0)])
    left = np.column_stack([np.zeros_like(ys[1:-1]), ys[1:-1]])
    right = np.column_stack([np.full_like(ys[1:-1], width - 1.0), ys[1:-1]])
    return np.unique(np.vstack([top, bottom, left, right]), axis=0)


def face_ring(shape: np.ndarray, factor: float | None = None) -> np.ndarray:
    """Fixed points on an ellipse around the shape: ``factor`` × its bounding box's half-size, raised and taller
    by a fifth (the face78 shape stops at the brows; the forehead moves with them).

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks (pixels, (x, y)).
    factor : float, optional
        Ring size relative to the bounding box's half-size (each half-size at least 1 px); default
        :data:`RING_FACTOR`.

    Returns
    -------
    ndarray, shape (RING_POINTS, 2)
        Points evenly spaced in angle on the ellipse.
    """
    factor = RING_FACTOR if factor is None else factor
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    half = np.maximum((hi - lo) / 2, 1.0)
    centre = (lo + hi) / 2 - [0.0, 0.2 * half[1]]
    t = np.linspace(0.0, 2 * np.pi, RING_POINTS, endpoint=False)
    return np.column_stack([np.cos(t), np.sin(t)]) * (factor * half * [1.0, 1.2]) + centre


def anchor_points(height: int, width: int, source_shape: np.ndarray) -> np.ndarray:
    """The fixed control points of a warp of a ``height``×``width`` image: border anchors and the face rings.

    Parameters
    ----------
    height, width : int
        Image size in pixels.
    source_shape : ndarray, shape (n, 2)
        The face's landmarks (pixels, (x, y)), around which the rings go.

    Returns
    -------
    ndarray, shape (k, 2)
        :func:`border_anchors`, then one :func:`face_ring` per factor of :data:`RING_FACTORS`.
    """
    return np.vstack([border_anchors(height, width)] + [face_ring(source_shape, factor=f) for f in RING_FACTORS])


def face_size(shape: np.ndarray) -> float:
    """√ of the shape's bounding-box area (px), at least 1.

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks (pixels, (x, y)).

    Returns
    -------
    float
        ``√(width · height)`` of the bounding box, each side counted as at least 1 px.
    """
    extent = shape.max(axis=0) - shape.min(axis=0)
    return float(max(np.sqrt(max(extent[0], 1.0) * max(extent[1], 1.0)), 1.0))
