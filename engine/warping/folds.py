"""Where a backward map folds over (Jacobian determinant ≤ 0: content mirrored and duplicated): the analytic
Jacobian of an RBF map at check points, the lattice of check points around its control points (where folds that a
grid misses start), refined around the lowest values, and the finite-difference Jacobian of a map sampled on a grid."""

from __future__ import annotations

import numpy as np

from engine.warping.rbf import RBFTransform, get_kernel, squared_distances

#: After damping, the map's Jacobian determinant stays at least this (1 = area-preserving, ≤ 0 = fold-over).
JACOBIAN_FLOOR = 0.1
#: Fold-over check points, shared by every path so that preview and export damp alike: around each target point,
#: CHECK_DIRECTIONS points on rings at these fractions of the face size (at least CHECK_MIN_PX px apart; snapped to
#: a lattice of that step, so that neighbouring points' rings share their check points), then
#: CHECK_REFINE rounds around the CHECK_WORST lowest Jacobians, each at half the previous step. Folds that the grids
#: miss start there: the kernels are least smooth at their centres, and damped folds sit a few px from them.
CHECK_RINGS = (0.02, 0.04, 0.06, 0.08, 0.1)
CHECK_DIRECTIONS = 6
CHECK_MIN_PX = 1.0
CHECK_WORST = 12
CHECK_REFINE = 3
#: The check's kernel block in float32: about twice as fast, within ~3e-4 of float64 (far below JACOBIAN_FLOOR).
CHECK_DTYPE = np.float32


def jacobian_determinants(tform: RBFTransform, points: np.ndarray) -> np.ndarray:
    """(m,) analytic Jacobian determinants of ``tform`` at ``points`` (m, 2): ``Σ g_i (u − c_i) w_iᵀ`` as one
    product ``g @ [w, c_x w, c_y w]`` (no (m, n) difference arrays), then the affine part and the identity.

    Parameters
    ----------
    tform : RBFTransform
        The map ``x ↦ x + d(x)``.
    points : ndarray, shape (m, 2)
        Where to evaluate it (pixels, (x, y)).

    Returns
    -------
    ndarray of float64, shape (m,)
        ``det ∂(map)/∂x`` at each point (kernel block in :data:`CHECK_DTYPE`); ≤ 0 where the map folds over.
    """
    c = tform.normalised(tform.centres)
    u = tform.normalised(points)
    g = get_kernel(tform.kernel).dphi(squared_distances(u, c, CHECK_DTYPE), tform.scale / tform.norm)  # (m, n)
    w = tform.weights
    prod = (g @ np.hstack([w, c[:, :1] * w, c[:, 1:] * w]).astype(CHECK_DTYPE)).astype(np.float64)  # (m, 6)
    a = tform.affine
    j00 = u[:, 0] * prod[:, 0] - prod[:, 2] + a[0, 0] + 1.0  # ∂x'/∂x
    j01 = u[:, 1] * prod[:, 0] - prod[:, 4] + a[1, 0]  # ∂x'/∂y
    j10 = u[:, 0] * prod[:, 1] - prod[:, 3] + a[0, 1]  # ∂y'/∂x
    j11 = u[:, 1] * prod[:, 1] - prod[:, 5] + a[1, 1] + 1.0
    return j00 * j11 - j01 * j10


def jacobian_stats(coarse: np.ndarray, spacing: float) -> tuple[float, float]:
    """(min Jacobian determinant, fraction of cells ≤ 0) of a map sampled on a grid (ny, nx, 2), per cell.

    Parameters
    ----------
    coarse : ndarray, shape (ny, nx, 2)
        Map values (absolute (x, y)) at grid nodes.
    spacing : float
        Distance between neighbouring nodes in pixels.

    Returns
    -------
    min_jacobian : float
        Smallest finite-difference Jacobian determinant over the grid's cells; 1.0 for a grid under 2 × 2 nodes.
    foldover_fraction : float
        Fraction of the cells whose determinant is ≤ 0 (0.0 for a grid under 2 × 2 nodes).
    """
    if coarse.shape[0] < 2 or coarse.shape[1] < 2:
        return 1.0, 0.0
    m = coarse.astype(np.float64)
    dx = np.diff(m, axis=1) / spacing  # (ny, nx-1, 2)
    dy = np.diff(m, axis=0) / spacing  # (ny-1, nx, 2)
    dx = 0.5 * (dx[1:] + dx[:-1])  # per cell
    dy = 0.5 * (dy[:, 1:] + dy[:, :-1])
    det = dx[..., 0] * dy[..., 1] - dy[..., 0] * dx[..., 1]
    return float(det.min()), float((det <= 0).mean())


def check_lattice(points: np.ndarray, size: float) -> tuple[np.ndarray, float]:
    """(m, 2) fold-over check points for a map whose control points are ``points``, and their step (px): the points
    and rings around each (:data:`CHECK_RINGS` × ``size``, :data:`CHECK_DIRECTIONS` each), snapped to a lattice of
    the rings' step (neighbouring points' rings overlap; each lattice point is kept once). Folds that grids miss
    start there: the kernels are least smooth at their centres, and damped folds sit a few px from them.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Control points of the map (pixels, (x, y)).
    size : float
        Face size in pixels (:func:`engine.warping.anchors.face_size`); the rings' radii are fractions of it.

    Returns
    -------
    points : ndarray of float64, shape (m, 2)
        ``points`` themselves, then the lattice points of their rings (not clipped to any image).
    step : float
        The lattice step in pixels: ``max(CHECK_MIN_PX, CHECK_RINGS[0] · size)``.
    """
    step = max(CHECK_MIN_PX, CHECK_RINGS[0] * size)
    radii = np.maximum(np.asarray(CHECK_RINGS) * size, step * np.arange(1, len(CHECK_RINGS) + 1))
    t = np.linspace(0.0, 2 * np.pi, CHECK_DIRECTIONS, endpoint=False)
    ring = np.column_stack([np.cos(t), np.sin(t)])
    offsets = np.vstack([r * ring for r in radii])
    rings = (points[:, None, :] + offsets[None]).reshape(-1, 2)
    cells = np.rint(rings / step).astype(np.int64)
    lo = cells.min(axis=0)
    span = int(cells[:, 0].max() - lo[0]) + 1
    flat = (cells[:, 1] - lo[1]) * span + (cells[:, 0] - lo[0])
    rows = int(cells[:, 1].max() - lo[1]) + 1
    if span * rows <= 64 * len(flat) + 65536:  # the lattice's cells as a mask: its set cells in order, no sort
        mask = np.zeros(span * rows, bool)
        mask[flat] = True
        keys = np.flatnonzero(mask)
    else:
        keys = np.unique(flat)  # one sort of integers
    lattice = (np.column_stack([keys % span, keys // span]) + lo) * step
    return np.vstack([points, lattice]).astype(np.float64), step


def refine_minimum(pts: np.ndarray, evaluate, step: float, keep=None,
                   below: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """(every point evaluated, its value): ``evaluate(pts)``, then — if the lowest value is under ``below`` —
    CHECK_REFINE rounds, each around the CHECK_WORST lowest values so far on a ring of half the previous step
    (``keep`` filters new points, e.g. to the image).

    Parameters
    ----------
    pts : ndarray, shape (m, 2)
        Points to evaluate first.
    evaluate : callable
        ``evaluate(points (k, 2)) -> (k,)`` values, e.g. Jacobian determinants.
    step : float
        Spacing of ``pts`` in pixels; the first refining ring has radius ``step / 2``.
    keep : callable, optional
        ``keep(points (k, 2)) -> (k', 2)``: the new points worth evaluating; default all.
    below : float, default inf
        Refine only if the lowest first value is under this.

    Returns
    -------
    points : ndarray, shape (M, 2)
        Every point evaluated, ``pts`` first.
    values : ndarray, shape (M,)
        Its value.
    """
    det = evaluate(pts)
    if not len(det) or det.min() >= below:
        return pts, det
    t = np.linspace(0.0, 2 * np.pi, CHECK_DIRECTIONS, endpoint=False) + np.pi / CHECK_DIRECTIONS
    ring = np.column_stack([np.cos(t), np.sin(t)])
    seen_pts, seen_det = [pts], [det]
    for _ in range(CHECK_REFINE):
        step /= 2
        worst = np.argpartition(det, CHECK_WORST)[:CHECK_WORST] if len(det) > CHECK_WORST else slice(None)
        around = (pts[worst][:, None, :] + step * ring[None]).reshape(-1, 2)
        if keep is not None:
            around = keep(around)
        if not len(around):
            break
        new = evaluate(around)
        pts, det = np.vstack([pts[worst], around]), np.concatenate([det[worst], new])
        seen_pts.append(around)
        seen_det.append(new)
    return np.vstack(seen_pts), np.concatenate(seen_det)
