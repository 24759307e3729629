"""The face-aware warp's window (:mod:`engine.warping.face_warp`): where it may move pixels — 1 inside the core (the
hull of the source and target points and a forehead above the brows, grown a little), falling smoothly to 0 over a
margin where fixed anchors hold the spline, 0 beyond (the output is the input there, bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from engine.warping.face_parts import FaceParts, face_frame
from engine.warping.warp import smoothstep


#: The core (window 1) is the hull of source, target and forehead grown by this × face size; the window then falls
#: to 0 over MARGIN_FACE × face size (at least MARGIN_PX), where the anchors sit.
CORE_FACE = 0.06
MARGIN_FACE = 0.15
MARGIN_PX = 12.0
#: Forehead points: the brows raised by this × the brow-to-chin height (the schemes stop at the brows).
FOREHEAD = 0.35
#: The window's distance to the hull is a smooth maximum of the edges' distances at this × margin temperature.
SOFT_EDGE = 0.1
#: Anchors (zero displacement) on the outer edge of the window.
ANCHOR_POINTS = 40


@dataclass(frozen=True)
class Support:
    """Where the warp may move pixels: 1 inside the core (a convex polygon grown by ``core`` px), falling smoothly to
    0 at ``core + margin`` px from it, 0 beyond (the output is the input there)."""

    hull: np.ndarray  # (k, 2) convex polygon, counter-clockwise in image coordinates
    core: float
    margin: float

    @cached_property
    def _planes(self) -> tuple[np.ndarray, np.ndarray]:
        """(k, 2) outward unit normals and (k,) offsets of the hull's edges: ``n · p − c`` is the signed distance to
        each edge's line."""
        a = self.hull
        e = np.roll(a, -1, axis=0) - a
        n = np.column_stack([e[:, 1], -e[:, 0]])
        length = np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)
        n = n / length[:, None]
        if (n @ self.hull.mean(axis=0) - (n * a).sum(1)).mean() > 0:  # normals must point away from the centre
            n = -n
        return n, (n * a).sum(1)

    def _smooth_distance(self, points: np.ndarray, gradient: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """((m,) distance, (m, 2) its gradient): a smooth maximum (log-sum-exp, temperature SOFT_EDGE × margin) of
        the signed distances to the hull's edge lines — at least their maximum, and smooth across the lines
        bisecting the hull's corners (a plain maximum kinks there, which no grid interpolates). Computed only where
        it matters: well inside the core it cannot reach the window's edge, far outside it is past it (the gradient
        only with ``gradient``, else None)."""
        n, c = self._planes
        signed = np.asarray(points, dtype=np.float64) @ n.T - c  # (m, k)
        tau = SOFT_EDGE * self.margin
        top = signed.max(axis=1)
        d = top.copy()
        grad = None
        if gradient:
            grad = n[signed.argmax(axis=1)] if len(signed) else np.zeros((0, 2))
        spread = tau * np.log(max(len(c), 1))  # the smooth maximum exceeds the plain one by at most this
        band = np.flatnonzero((top > self.core - spread - 1.0) & (top < self.core + self.margin + 1.0))
        if len(band):
            sb = signed[band]
            e = np.exp((sb - top[band, None]) / tau)
            total = e.sum(axis=1)
            d[band] = top[band] + tau * np.log(total)
            if gradient:
                grad = grad.copy()
                grad[band] = (e / total[:, None]) @ n
        return d, grad

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(m,) how far ``points`` lie beyond the hull (0 well inside): the smooth maximum of their signed
        distances to its edges' lines (within ~SOFT_EDGE × margin × log(edges) of the Euclidean distance, never
        below the largest edge distance).

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).

        Returns
        -------
        ndarray, shape (m,)
            The distance in pixels, ≥ 0.
        """
        return np.maximum(self._smooth_distance(points, gradient=False)[0], 0.0)

    def window(self, points: np.ndarray) -> np.ndarray:
        """(m,) the window at ``points``.

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).

        Returns
        -------
        ndarray, shape (m,)
            1 within ``core`` of the hull, smoothstep down to 0 at ``core + margin``, 0 beyond.
        """
        t = np.clip((self.distance(points) - self.core) / self.margin, 0.0, 1.0)
        return 1.0 - smoothstep(t)

    def window_gradient(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((m,) window, (m, 2) its gradient) at ``points``.

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).

        Returns
        -------
        window : ndarray, shape (m,)
            As :meth:`window`.
        gradient : ndarray, shape (m, 2)
            Its gradient in image coordinates (0 where the window is flat).
        """
        d, grad = self._smooth_distance(points)
        t = np.clip((d - self.core) / self.margin, 0.0, 1.0)
        slope = np.where((t > 0) & (t < 1), 6 * t * (1 - t) / self.margin, 0.0)
        return 1.0 - smoothstep(t), -slope[:, None] * grad

    def ring(self, n: int = ANCHOR_POINTS) -> np.ndarray:
        """(n, 2) points on the window's outer edge (the hull grown by core + margin).

        Parameters
        ----------
        n : int, default ANCHOR_POINTS
            Points, evenly spaced in direction.

        Returns
        -------
        ndarray, shape (n, 2)
            For each direction, the hull's support point moved 1.05 × (core + margin) that way.
        """
        t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        dirs = np.column_stack([np.cos(t), np.sin(t)])
        far = self.hull[np.argmax(self.hull @ dirs.T, axis=0)]  # support point of the hull in each direction
        # 5 % beyond the window's edge: the edge-line distance is a little less than the true one near a vertex.
        return far + 1.05 * (self.core + self.margin) * dirs

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the region that may move."""
        r = self.core + self.margin
        return self.hull.min(axis=0) - r, self.hull.max(axis=0) + r


def forehead_points(shape: np.ndarray, parts: FaceParts) -> np.ndarray:
    """The brows raised by FOREHEAD × their height above the chin (empty if the scheme has no brows or jaw).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Landmarks, pixels.
    parts : FaceParts
        The scheme's parts (brows, jaw, normalisation points).

    Returns
    -------
    ndarray, shape (len(brows), 2) or (0, 2)
        The raised brow points.
    """
    if not parts.brows or not parts.jaw:
        return np.empty((0, 2))
    _, rot = face_frame(shape, parts)
    down = rot[:, 1]
    brows = shape[list(parts.brows)]
    height = float((shape[list(parts.jaw)] @ down).max() - (brows @ down).min())
    return brows - FOREHEAD * max(height, 1.0) * down
