"""The face-aware warp's fold check (:mod:`engine.warping.face_warp`): where its map may fold over, outside the
openings (inside them the map jumps; they are composed, not warped).

The map's grid cells are checked (but the cells touching a *seam box*, where the side weights jump and the map is
composed per pixel), and the analytic Jacobian of the composite map at rings of points around every target point whose
neighbourhood the target strains (the same points whatever the grid, so that a preview decides as its export would),
refined around the worst. A fold is where the Jacobian's determinant falls below
:data:`engine.warping.folds.JACOBIAN_FLOOR`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from engine.warping.folds import JACOBIAN_FLOOR, check_lattice, refine_minimum

#: Rings of check points go only around points whose neighbourhood the target strains by at least this (relative
#: change of the offset to a neighbour): a fold needs strains near 1.
STRAIN_CHECK = 0.15
#: The check points are refined around their worst only where the Jacobian there is below this (a smooth map's
#: determinant cannot drop from here to the floor within half a ring step).
REFINE_BELOW = 0.3
#: The fold check leaves out the openings grown by this many px (the map jumps inside them; they are composed).
OPENING_GROW = 1.5


class FoldCheck:
    """The fold check of one warper (its source shape, control points, triangulation edges, face size and image size),
    over the maps of any target (:class:`engine.warping.face_warp._Maps`: ``target``, ``variants``, ``support``,
    ``seams``, ``box``, ``grid``, ``coarse``; :meth:`check` sets their diagnosis)."""

    def __init__(self, source_shape: np.ndarray, controls: np.ndarray, edges: np.ndarray, size: float, width: int,
                 height: int) -> None:
        self.source_shape = source_shape
        self.controls = controls
        self._edges = edges
        self.size = size
        self.width = width
        self.height = height

    def _seam_boxes(self, maps: Any) -> list[tuple[int, int, int, int]]:
        """Image boxes around each seam (its opening and a band beyond the corners) where the map is composed per
        pixel; clipped to the warp's box."""
        out = []
        bx0, by0, bx1, by1 = maps.box
        s = maps.grid.spacing
        for k, seam in enumerate(maps.seams):
            if seam is None:
                continue
            poly = seam.polygon
            pad = max(2 * s + 2, 0.35 * seam.length)
            lo = np.floor(poly.min(axis=0) - pad)
            hi = np.ceil(poly.max(axis=0) + pad) + 1
            x0, y0 = int(max(lo[0], bx0)), int(max(lo[1], by0))
            x1, y1 = int(min(hi[0], bx1)), int(min(hi[1], by1))
            if x1 > x0 and y1 > y0:
                out.append(((x0, y0, x1, y1), k))
        return out

    def check(self, maps: Any, points: tuple | None = None) -> None:
        """Fold check outside the openings: grid cells (but the seam boxes) and the analytic Jacobian at rings around
        the target points (the same points whatever the grid, so that the fast path decides as the exact one
        would); sets ``maps``' ``boxes`` and ``boxed`` (the seam boxes, where the map is composed per pixel),
        ``point_check``, ``min_jacobian``, ``fold_fraction`` and ``folds`` (where the Jacobian is below
        JACOBIAN_FLOOR).

        Parameters
        ----------
        maps : _Maps
            One evaluation of the warp (:meth:`engine.warping.face_warp.FaceWarper._evaluate`); updated in place.
        points : tuple, optional
            The analytic check points' ``(min, folds)`` if already known (they do not depend on the grid).
        """
        grid, coarse = maps.grid, maps.coarse
        gx0, gy0 = maps.box[:2]
        s = grid.spacing
        boxed = self._seam_boxes(maps)
        boxes = [b for b, _ in boxed]
        maps.boxes = boxes
        folds, bad_px, mins = [], 0.0, [np.inf]
        if grid.nx >= 2 and grid.ny >= 2:
            m = coarse.astype(np.float64)
            dx = np.diff(m, axis=1) / s
            dy = np.diff(m, axis=0) / s
            dx = 0.5 * (dx[1:] + dx[:-1])
            dy = 0.5 * (dy[:, 1:] + dy[:, :-1])
            det = dx[..., 0] * dy[..., 1] - dy[..., 0] * dx[..., 1]
            cx = grid.xs[:-1] + s / 2 + gx0
            cy = grid.ys[:-1] + s / 2 + gy0
            skip = np.zeros(det.shape, bool)
            for x0, y0, x1, y1 in boxes:  # cells touching a seam box: checked per pixel below
                skip[np.ix_((cy + s / 2 >= y0) & (cy - s / 2 < y1), (cx + s / 2 >= x0) & (cx - s / 2 < x1))] = True
            checked = np.where(skip, np.inf, det)
            mins.append(float(checked.min()))
            iy, ix = np.nonzero(checked < JACOBIAN_FLOOR)
            folds.append(np.column_stack([cx[ix], cy[iy]]))
            bad_px += float((checked <= 0).sum()) * s * s
        maps.boxed = boxed
        pts_min, pts_folds = self._point_check(maps) if points is None else points
        maps.point_check = (pts_min, pts_folds)
        mins.append(pts_min)
        folds.append(pts_folds)
        maps.min_jacobian = float(min(mins))
        maps.fold_fraction = bad_px / float(self.height * self.width)
        maps.folds = np.vstack(folds) if folds else np.empty((0, 2))

    def ring_points(self, target: np.ndarray) -> tuple[np.ndarray, float]:
        """The check lattice around ``target`` (:func:`engine.warping.folds.check_lattice`), inside the image.

        Parameters
        ----------
        target : ndarray, shape (m, 2)
            Target control points, pixels.

        Returns
        -------
        points : ndarray, shape (k, 2)
            The points and their rings' lattice points within the image.
        step : float
            The lattice step, pixels.
        """
        pts, step = check_lattice(target, self.size)
        return self._inside(pts), step

    def _inside(self, pts: np.ndarray) -> np.ndarray:
        return pts[(pts[:, 0] >= 0) & (pts[:, 0] <= self.width - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= self.height - 1)]

    def _strained(self, target: np.ndarray) -> np.ndarray:
        """The control points whose neighbourhood the target strains: for some neighbour (an edge of the source's
        triangulation, seams and pupils included) the change of their offset is at least STRAIN_CHECK of its
        length. Elsewhere the map is within that of a rigid motion and cannot fold; the grid still checks it."""
        a, b = self._edges[:, 0], self._edges[:, 1]
        src = self.source_shape[b] - self.source_shape[a]
        change = (target[b] - target[a]) - src
        strain = np.hypot(change[:, 0], change[:, 1]) / np.maximum(np.hypot(src[:, 0], src[:, 1]), 1e-6)
        hot = np.zeros(len(target), bool)
        hot[a[strain >= STRAIN_CHECK]] = True
        hot[b[strain >= STRAIN_CHECK]] = True
        return self.controls[hot[self.controls]]

    def _composite_det(self, maps: Any, pts: np.ndarray) -> np.ndarray:
        """(m,) Jacobian determinant of the composite map ``p + w(p) Σ_v c_v(p) d_v(p)`` at ``pts``, all analytic:
        ``J = I + w Σ_v (c_v J_v + d_v ⊗ ∇c_v) + d ⊗ ∇w`` with the variants' weights ``c_0 = 1 − Σ_k (1 − s_k)``,
        ``c_k = 1 − s_k``."""
        disp, jac = maps.variants.jacobians(pts)
        m = len(pts)
        # Per variant its weight and the weight's gradient as planes of their own (a missing seam's: 1 and 0), the
        # sums term by term in the order of numpy's reduce and einsum over these few terms (the same values): no
        # (m, V) stacks filled column by column, reduced, then contracted over strided views.
        coef, grad = [None], [None]
        for seam in maps.seams:
            side, g = seam.side_gradient(pts) if seam is not None else (np.zeros(m), np.zeros((m, 2)))
            coef.append((1.0 - side)[:, None])
            grad.append(-g)
        total = coef[1] if len(coef) > 1 else np.zeros((m, 1))
        g_total = grad[1] if len(grad) > 1 else np.zeros((m, 2))
        for c, g in zip(coef[2:], grad[2:]):
            total = total + c
            g_total = g_total + g
        coef[0], grad[0] = 1.0 - total, -g_total
        win, grad_w = maps.support.window_gradient(pts)
        d = coef[0] * disp[:, 0]
        j = coef[0][:, :, None] * jac[:, 0]
        outer = disp[:, 0, :, None] * grad[0][:, None, :]  # Σ_v d_v ⊗ ∇c_v
        for v in range(1, disp.shape[1]):
            d += coef[v] * disp[:, v]
            j += coef[v][:, :, None] * jac[:, v]
            outer += disp[:, v, :, None] * grad[v][:, None, :]
        j += outer
        j00 = 1.0 + win * j[:, 0, 0] + d[:, 0] * grad_w[:, 0]
        j01 = win * j[:, 0, 1] + d[:, 0] * grad_w[:, 1]
        j10 = win * j[:, 1, 0] + d[:, 1] * grad_w[:, 0]
        j11 = 1.0 + win * j[:, 1, 1] + d[:, 1] * grad_w[:, 1]
        return j00 * j11 - j01 * j10

    def _point_check(self, maps: Any) -> tuple[float, np.ndarray]:
        """Min analytic Jacobian of the composite map at the rings around the target points (seam boxes included:
        the side weights' gradients are analytic too), outside the openings, refined around the worst."""
        hot = self._strained(maps.target)
        if not len(hot):
            return float("inf"), np.empty((0, 2))
        pts, step = self.ring_points(maps.target[hot])
        keep = np.ones(len(pts), bool)
        for seam in maps.seams:
            if seam is not None:
                keep &= ~seam.contains(pts, OPENING_GROW)
        pts = pts[keep]
        if not len(pts):
            return float("inf"), np.empty((0, 2))

        def outside(p):
            ok = np.ones(len(p), bool)
            for seam in maps.seams:
                if seam is not None:
                    ok &= ~seam.contains(p, OPENING_GROW)
            return self._inside(p[ok])

        p, d = refine_minimum(pts, lambda q: self._composite_det(maps, q), step, outside, REFINE_BELOW)
        return float(d.min()), p[d < JACOBIAN_FLOOR]
