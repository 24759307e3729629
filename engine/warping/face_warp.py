"""The face-aware warp: skin that is cut at the mouth and the eyes, confined to this face, checked for folds.

A face is not one elastic sheet. Opening a closed mouth cannot be done by stretching the thin strip of lip pixels
between the inner lip contours; closing an open one must not drag the teeth into the lips. So the backward map
(output pixel → source pixel) is cut along each *seam* (:class:`engine.warping.face_parts.Seam`: the inner lips, each
eye's lids):

* one thin-plate spline per side: the *upper* variant ``V0`` leaves out the lower chains of all seams, the variant
  ``V_k`` of seam k leaves out its upper chain (and the other seams' lower chains). Each side of a seam is thus
  moved by a smooth map that never sees the other side's points, and the two sides can part (or close) freely;
* per output pixel a side weight ``s_k`` picks the variant: between the seam's corners ``s_k`` is 1 above the
  middle of the target opening and 0 below (the jump lies inside the opening, which is composed, not warped); beyond
  the corners it blends smoothly over a cone widening with the distance from the corner (:data:`CONE`). The
  displacement is ``d = d0 + Σ_k (1 − s_k) (d_k − d0)``;
* all variants share their kernel centres (the target points and fixed anchors), so one kernel block serves them
  all (:class:`_Variants`).

The map moves only this face: a window ``w`` is 1 inside the *core* — the convex hull of the source and target
points and a forehead above the brows (:data:`FOREHEAD`), grown by :data:`CORE_FACE` — and falls smoothly to 0 over
:data:`MARGIN_FACE` × face size, where fixed anchors hold the spline at zero displacement; beyond it the output is
the input, bit for bit (:meth:`FaceWarper.support`).

Fold-over is checked everywhere except inside the openings: on the map's grid cells, per pixel around each seam
(:meth:`_Render.seam_boxes`) and analytically at rings of points around every target point (the same check in
every path, so that a preview and its export agree). Folds that remain are resolved where they arise: the target
points near the fold are moved back towards the source, step by step (:data:`DAMP_STEP`, within
:data:`DAMP_RADIUS` × face size); a global damping factor is the last resort, and is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike

from engine.warping.consistency import ShapeRules, inside_polygon
from engine.errors import MienError
from engine.warping.face_parts import FaceParts, Seam, face_frame
from engine.warping.rbf import (DEFAULT_KERNEL, DEFAULT_REGULARISATION, get_kernel, solve_interpolant,
                                squared_distances)
from engine.shapes.validation import check_shape
from engine.warping.warp import (EXACT_DTYPE, BoxMap, EXACT_FACE_PX_PER_SPACING, EXACT_MAX_SPACING, FAST_SPACING,
                                 JACOBIAN_FLOOR, KERNEL_SCALE, _check_image, _Grid, _remap, _remap_layout,
                                 check_lattice, face_size, patch_pixels, refine_minimum, smoothstep)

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
#: Beyond a seam's corner the side weight blends over a band of half-width CONE × distance from the corner (+ CONE_PX).
CONE = 1.0
CONE_PX = 0.5
#: Samples per chain of a seam's smoothed outline.
SEAM_SAMPLES = 33
#: Rings of check points go only around points whose neighbourhood the target strains by at least this (relative
#: change of the offset to a neighbour): a fold needs strains near 1.
STRAIN_CHECK = 0.15
#: The check points are refined around their worst only where the Jacobian there is below this (a smooth map's
#: determinant cannot drop from here to the floor within half a ring step).
REFINE_BELOW = 0.3
#: The fold check leaves out the openings grown by this many px (the map jumps inside them; they are composed).
OPENING_GROW = 1.5
#: Local damping: target points within DAMP_RADIUS × face size of a fold move back towards the source by
#: DAMP_STEP of their displacement per round (weighted by closeness), at most DAMP_ROUNDS rounds.
DAMP_RADIUS = 0.15
DAMP_STEP = 0.25
DAMP_ROUNDS = 4
#: Last resort: bisection steps of the global damping factor.
GLOBAL_STEPS = 7
#: Fast path: pixels within this radius of a target point get the grid map's error at that point taken off.
FAST_PATCH_RADIUS = 4
#: Exact path: the composite map evaluated exactly within this many node spacings of a target point.
EXACT_PATCH_CELLS = 4
#: Control points closer than this (px) merge.
MERGE_PX = 0.25
#: Points per chunk of exact evaluations.
EVAL_CHUNK = 2048


# -- seams in the target --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SeamShape:
    """A seam as the target shows it: its frame (x from one corner to the other, y down the face), the smoothed
    upper and lower outlines sampled at common x, and the side weight it imposes on the map."""

    name: str
    origin: np.ndarray  # the first corner
    axes: np.ndarray  # (2, 2) columns: x axis, y axis (down the face)
    length: float
    xs: np.ndarray  # (q,) sample x in the seam frame, 0 … length
    yu: np.ndarray  # (q,) upper outline y
    yl: np.ndarray  # (q,) lower outline y (≥ yu)

    @classmethod
    def from_points(cls, name: str, upper: np.ndarray, lower: np.ndarray, down: np.ndarray) -> "SeamShape | None":
        """The seam through chains ``upper`` and ``lower`` (k, 2) running between shared corners; ``down`` is the
        face's downward direction. None if its corners coincide.

        Parameters
        ----------
        name : str
            The seam's name (``"mouth"``, ``"right_eye"`` …).
        upper : ndarray, shape (k, 2)
            The upper chain, corner to corner, pixels.
        lower : ndarray, shape (k', 2)
            The lower chain between the same corners, in the same order.
        down : ndarray, shape (2,)
            The face's downward direction (orients the frame's y axis).

        Returns
        -------
        SeamShape or None
            Both outlines smoothed (monotone cubics) at :data:`SEAM_SAMPLES` common x, the lower never above the
            upper; None when the corners are under 1e-6 px apart.
        """
        return cls.many([(name, upper, lower)], down)[0]

    @classmethod
    def many(cls, seams: list[tuple[str, np.ndarray, np.ndarray]], down: np.ndarray) -> "list[SeamShape | None]":
        """:meth:`from_points` of every ``(name, upper, lower)`` in ``seams``, their outlines smoothed in one batch
        (the same values, a few array steps for all chains instead of a score each).

        Parameters
        ----------
        seams : list of (str, ndarray, ndarray)
            Each seam's name, upper and lower chain (as :meth:`from_points`).
        down : ndarray, shape (2,)
            The face's downward direction.

        Returns
        -------
        list of SeamShape or None
            One per seam, in order.
        """
        frames, chains = [], []
        for name, upper, lower in seams:
            c0, c1 = upper[0], upper[-1]
            chord = c1 - c0
            length = float(np.hypot(*chord))
            if length < 1e-6:
                frames.append(None)
                continue
            ax = chord / length
            ay = np.array([-ax[1], ax[0]])
            if ay @ down < 0:
                ay = -ay
            axes = np.column_stack([ax, ay])
            xs = np.linspace(0.0, length, SEAM_SAMPLES)
            frames.append((name, c0, axes, length, xs))
            chains += [((upper - c0) @ axes, xs), ((lower - c0) @ axes, xs)]
        ys = _smooth_chains(chains)
        out, j = [], 0
        for frame in frames:
            if frame is None:
                out.append(None)
                continue
            name, c0, axes, length, xs = frame
            yu, yl = ys[j], np.maximum(ys[j + 1], ys[j])
            j += 2
            out.append(cls(name, c0.copy(), axes, length, xs, yu, yl))
        return out

    @cached_property
    def polygon(self) -> np.ndarray:
        """(2q − 2, 2) the opening's outline in image px: the upper outline, then the lower one back (computed once:
        a frame asks for it about ten times)."""
        up = np.column_stack([self.xs, self.yu])
        lo = np.column_stack([self.xs, self.yl])[-2:0:-1]
        poly = np.vstack([up, lo]) @ self.axes.T + self.origin
        poly.flags.writeable = False  # shared by every caller
        return poly

    @cached_property
    def area(self) -> float:
        """Area of the opening (px²)."""
        return float(np.trapezoid(self.yl - self.yu, self.xs)) if hasattr(np, "trapezoid") else float(
            np.trapz(self.yl - self.yu, self.xs))

    def box(self, image_shape: tuple[int, ...], pad: int, origin=(0, 0)) -> tuple[int, int, int, int] | None:
        """The opening's bounding box grown by ``pad`` px, clipped to an image of ``image_shape`` placed at
        ``origin`` (a crop of the photo); None if empty.

        Parameters
        ----------
        image_shape : tuple of int
            The image's (or crop's) shape, ``(h, w, …)``.
        pad : int
            Growth on every side in pixels.
        origin : (int, int), default (0, 0)
            Top-left (x, y) of the image in photo pixels.

        Returns
        -------
        (int, int, int, int) or None
            ``(x0, y0, x1, y1)`` in photo pixels, or None when nothing of it lies in the image.
        """
        h, w = image_shape[:2]
        ox, oy = origin
        poly = self.polygon
        lo = np.clip(np.floor(poly.min(axis=0)) - pad, [ox, oy], [ox + w, oy + h]).astype(int)
        hi = np.clip(np.ceil(poly.max(axis=0)) + pad + 1, [ox, oy], [ox + w, oy + h]).astype(int)
        if (hi <= lo).any():
            return None
        return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])

    def local(self, points: np.ndarray) -> np.ndarray:
        """Points in the seam frame.

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).

        Returns
        -------
        ndarray, shape (m, 2)
            (x along the corners, y down the face) from the first corner.
        """
        return (points - self.origin) @ self.axes

    def contains(self, points: np.ndarray, grow: float = 0.0) -> np.ndarray:
        """(m,) bool: which image ``points`` lie in the opening grown by ``grow`` px (in its frame's y, and beyond
        its corners along x).

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).
        grow : float, default 0.0
            Growth in pixels.

        Returns
        -------
        ndarray of bool, shape (m,)
            True inside; never where the opening is closed (under 1e-3 px high).
        """
        q = (points - self.origin) @ self.axes
        x, y = q[:, 0], q[:, 1]
        yu = np.interp(x, self.xs, self.yu)
        yl = np.interp(x, self.xs, self.yl)
        return (x >= -grow) & (x <= self.length + grow) & (y >= yu - grow) & (y <= yl + grow) & (yl - yu > 1e-3)

    def side(self, points: np.ndarray) -> np.ndarray:
        """(m,) the upper side's weight at image ``points``: 1 above the opening's middle, 0 below, between the
        corners; a smooth blend over a widening cone beyond them.

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).

        Returns
        -------
        ndarray, shape (m,)
            The weight, 0 … 1.
        """
        return self.side_gradient(points, gradient=False)[0]

    def side_gradient(self, points: np.ndarray, gradient: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """((m,) side weight, (m, 2) its gradient in image coordinates or None). Between the corners the weight is
        a step (gradient 0 off the jump, which lies inside the opening).

        Parameters
        ----------
        points : ndarray, shape (m, 2)
            Image points, pixels (x, y).
        gradient : bool, default True
            Also compute the gradient.

        Returns
        -------
        weight : ndarray, shape (m,)
            The side weight (:meth:`side`).
        gradient : ndarray, shape (m, 2), or None
            Its gradient in image coordinates; None without ``gradient``.
        """
        q = (points - self.origin) @ self.axes
        x, y = q[:, 0], q[:, 1]
        mid = np.interp(x, self.xs, 0.5 * (self.yu + self.yl))
        s = (y < mid).astype(np.float64)
        grad = np.zeros((len(points), 2)) if gradient else None
        beyond = np.flatnonzero((x < 0) | (x > self.length))
        if len(beyond):
            xb, yb = x[beyond], y[beyond]
            left = xb < 0
            a = np.where(left, -xb, xb - self.length)
            h = CONE * a + CONE_PX
            t = 0.5 - yb / (2 * h)
            inside = (t > 0) & (t < 1)
            tc = np.clip(t, 0.0, 1.0)
            s[beyond] = smoothstep(tc)
            if gradient:
                ds = np.where(inside, 6 * tc * (1 - tc), 0.0)  # smoothstep'(t)
                dt_dy = -1.0 / (2 * h)
                dt_da = yb * CONE / (2 * h * h)
                da_dx = np.where(left, -1.0, 1.0)
                local = np.column_stack([ds * dt_da * da_dx, ds * dt_dy])
                grad[beyond] = local @ self.axes.T
        return s, grad

    def opening_mask(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """(h, w) float32 coverage of the opening (anti-aliased) over ``box`` (x0, y0, x1, y1).

        Parameters
        ----------
        box : (int, int, int, int)
            ``(x0, y0, x1, y1)`` in photo pixels.

        Returns
        -------
        ndarray of float32, shape (y1 − y0, x1 − x0)
            0 … 1 per pixel; all 0 for a closed opening.
        """
        x0, y0, x1, y1 = box
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        if self.area > 1e-3:
            poly = np.rint((self.polygon - [x0, y0]) * 16).astype(np.int32)
            cv2.fillPoly(mask, [poly], 255, cv2.LINE_AA, 4)
        return mask.astype(np.float32) / 255.0


def _smooth_chains(chains: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """Each chain's y at its ``xs`` (seam frame), for every ``(local (k, 2), xs)`` in ``chains``: the monotone cubic
    (:func:`monotone_cubic`, Fritsch–Carlson) through its points sorted by x (nearly equal x merged), evaluated at
    ``xs`` clipped to their range — smooth, never beyond its points' range (no overshoot across the opening); a
    single point gives its y. All chains' cubics are evaluated as one padded batch: every step is elementwise, so
    each row is bit for bit :func:`monotone_cubic` of its own chain."""
    out: list = [None] * len(chains)
    knots = []
    for c, (local, xs) in enumerate(chains):
        order = np.argsort(local[:, 0], kind="stable")
        x, y = local[order, 0], local[order, 1]
        keep = np.concatenate([[True], np.diff(x) > 1e-6])
        x, y = x[keep], y[keep]
        if len(x) < 2:
            out[c] = np.full_like(xs, y.mean() if len(y) else 0.0)
        else:
            knots.append((c, x, y, xs))
    if not knots:
        return out
    n = np.array([len(x) for _, x, _, _ in knots])
    rows, width = np.arange(len(knots)), int(n.max())
    # Padded beyond each chain's last knot by unit steps at its last value: never reached (the evaluation points
    # are clipped to the chain's own range and the interval index to its own intervals), harmless (slope 0).
    x = np.vstack([np.concatenate([kx, kx[-1] + np.arange(1, width - len(kx) + 1)]) for _, kx, _, _ in knots])
    y = np.vstack([np.concatenate([ky, np.full(width - len(ky), ky[-1])]) for _, _, ky, _ in knots])
    at = np.vstack([xs for _, _, _, xs in knots])
    at = np.clip(at, x[:, :1], x[rows, n - 1][:, None])
    h = np.diff(x, axis=1)
    delta = np.diff(y, axis=1) / h
    m = np.zeros_like(y)
    if width > 2:
        w1, w2 = 2 * h[:, 1:] + h[:, :-1], h[:, 1:] + 2 * h[:, :-1]
        same = delta[:, :-1] * delta[:, 1:] > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            harmonic = (w1 + w2) / (w1 / delta[:, :-1] + w2 / delta[:, 1:])
        m[:, 1:-1] = np.where(same, harmonic, 0.0)
    two = n == 2
    last, prev = n - 2, np.maximum(n - 3, 0)
    m[rows, 0] = np.where(two, delta[:, 0], _end_slopes(h[:, 0], h[rows, np.minimum(1, width - 2)], delta[:, 0],
                                                        delta[rows, np.minimum(1, width - 2)]))
    m[rows, n - 1] = np.where(two, delta[rows, last], _end_slopes(h[rows, last], h[rows, prev], delta[rows, last],
                                                                  delta[rows, prev]))
    k = np.clip((at[:, :, None] >= x[:, None, :]).sum(axis=2) - 1, 0, (n - 2)[:, None])  # searchsorted, right
    r = rows[:, None]
    xk, hk, yk, yk1, mk, mk1 = x[r, k], h[r, k], y[r, k], y[r, k + 1], m[r, k], m[r, k + 1]
    t = (at - xk) / hk
    t2, t3 = t * t, t * t * t
    vals = ((2 * t3 - 3 * t2 + 1) * yk + (t3 - 2 * t2 + t) * hk * mk + (-2 * t3 + 3 * t2) * yk1
            + (t3 - t2) * hk * mk1)
    for i, (c, _, _, _) in enumerate(knots):
        out[c] = vals[i]
    return out


def _end_slopes(h0: np.ndarray, h1: np.ndarray, d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """:func:`_end_slope` elementwise (where ``h1`` and ``d1`` are meaningless, e.g. two-knot chains, the result
    is not used)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        m = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
    clamp = (np.sign(d0) != np.sign(d1)) & (np.abs(m) > np.abs(3 * d0))
    return np.where(np.sign(m) != np.sign(d0), 0.0, np.where(clamp, 3 * d0, m))


def monotone_cubic(x: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Piecewise cubic Hermite interpolation of (x, y) (x increasing) at ``at``, with Fritsch–Carlson slopes: it
    keeps every interval's values between its end values (the PCHIP of Fritsch & Carlson, SIAM J. Numer. Anal. 1980).

    Parameters
    ----------
    x : ndarray, shape (k,)
        Knots, strictly increasing; at least two.
    y : ndarray, shape (k,)
        Values at the knots.
    at : ndarray
        Where to evaluate (beyond the knots the end cubics extrapolate).

    Returns
    -------
    ndarray
        The interpolant at ``at``, of its shape.
    """
    h = np.diff(x)
    delta = np.diff(y) / h
    m = np.zeros_like(y)
    if len(x) == 2:
        m[:] = delta[0]
    else:
        w1, w2 = 2 * h[1:] + h[:-1], h[1:] + 2 * h[:-1]
        same = delta[:-1] * delta[1:] > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            harmonic = (w1 + w2) / (w1 / delta[:-1] + w2 / delta[1:])
        m[1:-1] = np.where(same, harmonic, 0.0)
        m[0], m[-1] = _end_slope(h[0], h[1], delta[0], delta[1]), _end_slope(h[-1], h[-2], delta[-1], delta[-2])
    k = np.clip(np.searchsorted(x, at, side="right") - 1, 0, len(x) - 2)
    t = (at - x[k]) / h[k]
    t2, t3 = t * t, t * t * t
    return ((2 * t3 - 3 * t2 + 1) * y[k] + (t3 - 2 * t2 + t) * h[k] * m[k] + (-2 * t3 + 3 * t2) * y[k + 1]
            + (t3 - t2) * h[k] * m[k + 1])


def _end_slope(h0: float, h1: float, d0: float, d1: float) -> float:
    """The shape-preserving three-point end slope (as scipy's PCHIP)."""
    m = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
    if np.sign(m) != np.sign(d0):
        return 0.0
    if np.sign(d0) != np.sign(d1) and abs(m) > abs(3 * d0):
        return 3 * d0
    return m


# -- the spline variants ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Variants:
    """The side variants of the backward spline for one target, on one shared set of kernel centres.

    ``weights`` (n, 2V) and ``affine`` (3, 2V) hold variant v in columns 2v, 2v+1; a centre a variant leaves out
    has zero weight there. Displacements are in px; the kernels are evaluated in the normalised frame
    ``u = (p − offset) / norm``."""

    kernel: str
    centres: np.ndarray  # (n, 2) px: anchors, then the landmarks used by any variant
    weights: np.ndarray
    affine: np.ndarray
    offset: np.ndarray
    norm: float
    scale: float  # kernel scale in px (Gaussian σ / Wendland support)

    @property
    def n_variants(self) -> int:
        """Number of variants (1 + number of seams)."""
        return self.weights.shape[1] // 2

    def displacements(self, points: np.ndarray, dtype=np.float64, chunk: int = EVAL_CHUNK) -> np.ndarray:
        """(m, V, 2) every variant's displacement at ``points`` (m, 2)."""
        k = get_kernel(self.kernel)
        c = (self.centres - self.offset) / self.norm
        h = self.scale / self.norm
        w = self.weights.astype(dtype)
        a = self.affine.astype(dtype)
        out = np.empty((len(points), w.shape[1]), dtype=dtype)
        for start in range(0, len(points), chunk):
            u = (np.asarray(points[start:start + chunk], dtype=np.float64) - self.offset) / self.norm
            block = k.phi(squared_distances(u, c, dtype), h) @ w
            block += u.astype(dtype) @ a[:2]
            block += a[2]
            out[start:start + chunk] = block
        out *= self.norm
        return out.reshape(len(points), -1, 2)

    def jacobians(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((m, V, 2) displacements, (m, V, 2, 2) their Jacobians ∂d_a/∂p_j) at ``points``, analytic."""
        k = get_kernel(self.kernel)
        c = (self.centres - self.offset) / self.norm
        u = (np.asarray(points, dtype=np.float64) - self.offset) / self.norm
        h = self.scale / self.norm
        r2 = squared_distances(u, c, np.float32)
        if self.kernel == "tps":  # φ = ½ r² log r², φ'/r = log r² + 1: one logarithm for both
            np.maximum(r2, 1e-30, out=r2)
            lg = np.log(r2)
            phi, g = 0.5 * r2 * lg, lg + 1.0
        else:
            phi, g = k.phi(r2.copy(), h), k.dphi(r2, h)
        w = self.weights.astype(np.float32)
        disp = (phi @ w).astype(np.float64) + u @ self.affine[:2] + self.affine[2]
        prod = (g @ np.hstack([w, c[:, :1] * w, c[:, 1:] * w]).astype(np.float32)).astype(np.float64)
        nv2 = w.shape[1]
        gw, gxw, gyw = prod[:, :nv2], prod[:, nv2:2 * nv2], prod[:, 2 * nv2:]
        jx = u[:, :1] * gw - gxw + self.affine[0]  # ∂d/∂x for every column
        jy = u[:, 1:] * gw - gyw + self.affine[1]
        m = len(u)
        jac = np.stack([jx.reshape(m, -1, 2), jy.reshape(m, -1, 2)], axis=-1)  # (m, V, 2 comps, 2 dirs)
        return (disp * self.norm).reshape(m, -1, 2), jac


# -- the window (this face only) ------------------------------------------------------------------------------------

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

    def _smooth_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((m,) distance, (m, 2) its gradient): a smooth maximum (log-sum-exp, temperature SOFT_EDGE × margin) of
        the signed distances to the hull's edge lines — at least their maximum, and smooth across the lines
        bisecting the hull's corners (a plain maximum kinks there, which no grid interpolates). Computed only where
        it matters: well inside the core it cannot reach the window's edge, far outside it is past it."""
        n, c = self._planes
        signed = np.asarray(points, dtype=np.float64) @ n.T - c  # (m, k)
        tau = SOFT_EDGE * self.margin
        top = signed.max(axis=1)
        d = top.copy()
        grad = n[signed.argmax(axis=1)] if len(signed) else np.zeros((0, 2))
        spread = tau * np.log(max(len(c), 1))  # the smooth maximum exceeds the plain one by at most this
        band = np.flatnonzero((top > self.core - spread - 1.0) & (top < self.core + self.margin + 1.0))
        if len(band):
            sb = signed[band]
            e = np.exp((sb - top[band, None]) / tau)
            total = e.sum(axis=1)
            d[band] = top[band] + tau * np.log(total)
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
        return np.maximum(self._smooth_distance(points)[0], 0.0)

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


# -- results -------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FaceWarpResult(BoxMap):
    """A warped skin image and everything the warp did to get it.

    ``target_shape`` is the applied target (consistent, locally and, as a last resort, globally damped);
    ``requested_shape`` what was asked. ``foldover`` / ``min_jacobian`` / ``foldover_fraction`` describe the map
    for the consistent target before any damping; ``final_min_jacobian`` the map applied. ``keep`` (n,) is each
    point's local damping factor (1 = as asked), ``damping`` the global factor (1 unless the last resort was
    needed). The map is the identity outside ``box``; ``box_map`` holds it inside."""

    image: np.ndarray
    target_shape: np.ndarray
    requested_shape: np.ndarray
    consistent_shape: np.ndarray
    seams: tuple[SeamShape, ...]
    foldover: bool
    min_jacobian: float
    foldover_fraction: float
    final_min_jacobian: float
    final_foldover: bool
    damping: float
    keep: np.ndarray
    corrected: dict = field(default_factory=dict)
    box: tuple[int, int, int, int] = (0, 0, 0, 0)
    box_map: np.ndarray | None = field(default=None, repr=False)
    support: Support | None = field(default=None, repr=False)
    variants: _Variants | None = field(default=None, repr=False)
    origin: tuple[int, int] = (0, 0)  # where ``image`` sits in the photo (a region render is a crop)


@dataclass(frozen=True)
class Decision:
    """What a warp applies for a request, decided once (fast grid and analytic check points): the consistent
    target, each point's local damping ``keep``, the global ``damping``, and the fold diagnosis of the consistent
    target (``foldover``, ``min_jacobian``, ``foldover_fraction``) and of the applied one (``final_min_jacobian``).
    ``maps`` are the fast maps it was decided on (None for a decision carried over from another resolution)."""

    requested: np.ndarray
    consistent: np.ndarray
    corrected: dict
    applied: np.ndarray
    keep: np.ndarray
    damping: float
    foldover: bool
    min_jacobian: float
    foldover_fraction: float
    final_min_jacobian: float
    point_check: tuple | None = None
    maps: "_Maps | None" = None

    def scaled(self, scale: np.ndarray) -> "Decision":
        """The decision at another resolution: shapes mapped by ``p ↦ (p + ½) scale − ½`` (pixel centres), no maps.

        Parameters
        ----------
        scale : ndarray, shape (2,)
            The other resolution's size over this one's, per axis (x, y).

        Returns
        -------
        Decision
            The same damping and diagnosis with the shapes scaled, no maps and no point check.
        """
        def f(p):
            return (np.asarray(p) + 0.5) * scale - 0.5

        return Decision(f(self.requested), f(self.consistent), self.corrected, f(self.applied), self.keep,
                        self.damping, self.foldover, self.min_jacobian, self.foldover_fraction,
                        self.final_min_jacobian, None, None)


def _clip_box(box, width: int, height: int) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = (int(v) for v in box)
    x0, x1 = min(max(x0, 0), width), min(max(x1, 0), width)
    y0, y1 = min(max(y0, 0), height), min(max(y1, 0), height)
    if x1 <= x0 or y1 <= y0:
        raise MienError(f"region {tuple(box)} lies outside the {width}×{height} image")
    return x0, y0, x1, y1


def _intersect(a, b) -> tuple[int, int, int, int]:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = max(min(a[2], b[2]), x0), max(min(a[3], b[3]), y0)
    return x0, y0, x1, y1


# -- the warper ------------------------------------------------------------------------------------------------------

@dataclass
class _Maps:
    """One evaluation: the variants, support, seams, grid, per-pixel box map and the fold diagnosis."""

    target: np.ndarray
    variants: _Variants
    support: Support
    seams: list
    box: tuple[int, int, int, int]
    grid: _Grid
    coarse: np.ndarray  # (ny, nx, 2) composite at the nodes (absolute, image px)
    coarse_var: np.ndarray  # (ny, nx, V, 2) variant displacements at the nodes
    window: np.ndarray  # (ny, nx) window at the nodes
    sides: np.ndarray  # (ny, nx, K) side weights at the nodes
    min_jacobian: float = 1.0
    fold_fraction: float = 0.0
    folds: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    boxes: list = field(default_factory=list)
    boxed: list = field(default_factory=list)
    point_check: tuple = (float("inf"), None)

    @cached_property
    def node_stack(self) -> np.ndarray:
        """(ny, nx, 2V + 1 + K) float32 C-contiguous: variants, window and side weights at the nodes (every seam
        box upsamples from it: stacked once a frame)."""
        ny, nx = self.grid.ny, self.grid.nx
        stack = np.concatenate([self.coarse_var.reshape(ny, nx, -1), self.window[..., None], self.sides], axis=2)
        return np.ascontiguousarray(stack, dtype=np.float32)


class FaceWarper:
    """The face-aware warp of one image from one source shape to many targets (live previews cache it).

    >>> warper = FaceWarper(image, source_shape, parts)   # doctest: +SKIP
    >>> result = warper.warp(target_shape)                # doctest: +SKIP
    """

    def __init__(self, image: np.ndarray, source_shape: ArrayLike, parts: FaceParts, *,
                 kernel: str = DEFAULT_KERNEL) -> None:
        self._kernel = get_kernel(kernel)
        self.kernel = kernel
        self.image = _check_image(image)
        self.height, self.width = self.image.shape[:2]
        self.source_shape = check_shape(source_shape, parts.n_points, what="source shape")
        self.parts = parts
        self.size = face_size(self.source_shape)
        self.scale = KERNEL_SCALE.get(kernel, 1.0) * self.size
        self.seams: list[tuple[str, Seam]] = []
        if parts.mouth is not None:
            self.seams.append(("mouth", parts.mouth))
        self.seams += [(f"{e.name}_eye", e.lids) for e in parts.eyes]
        _, self.rot = face_frame(self.source_shape, parts)
        # Pupils are no control points of the skin: the eye layer carries them (their gaze is not the lids' motion).
        self.controls = np.setdiff1d(np.arange(parts.n_points), parts.pupils if self.seams else ())
        offset = self.source_shape.mean(axis=0)
        self.frame = (offset, float(np.sqrt(((self.source_shape - offset) ** 2).sum(axis=1).mean())) or 1.0)
        self.margin = max(MARGIN_PX, MARGIN_FACE * self.size)
        self.core = CORE_FACE * self.size
        self._forehead = forehead_points(self.source_shape, parts)
        self._layouts: dict = {}
        self.rules = ShapeRules(self.source_shape, parts)
        from engine.warping.consistency import delaunay

        tri = delaunay(self.source_shape)
        edges = np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1)
        self._edges = np.unique(edges, axis=0) if len(edges) else np.empty((0, 2), int)
        self._active_sets = self._actives()
        self._memo = None

    # -- building blocks ------------------------------------------------------------------------------------------
    def support(self, target: np.ndarray) -> Support:
        """Where the warp to ``target`` may move pixels (hull of source, target and both foreheads + margins).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            A target shape, pixels.

        Returns
        -------
        Support
            The convex hull with the warper's core and margin.
        """
        pts = np.vstack([self.source_shape, target, self._forehead, forehead_points(target, self.parts)])
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        return Support(hull, self.core, self.margin)

    def seam_shapes(self, target: np.ndarray) -> list[SeamShape | None]:
        """Each seam as the target shows it (None where its corners coincide).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            A target shape, pixels.

        Returns
        -------
        list of SeamShape or None
            The mouth first (when the scheme has one), then each eye.
        """
        return SeamShape.many([(name, target[list(seam.upper)], target[list(seam.lower)]) for name, seam in self.seams],
                              self.rot[:, 1])

    def _actives(self) -> list[np.ndarray]:
        """Per variant, the landmarks it interpolates: V0 all controls but every seam's lower chain; V_k all but
        seam k's upper chain and the other seams' lower chains."""
        uppers = [set(seam.upper_only) for _, seam in self.seams]
        lowers = [set(seam.lower_only) for _, seam in self.seams]
        every_lower = set().union(*lowers) if lowers else set()
        actives = [[i for i in self.controls if i not in every_lower]]
        for k in range(len(self.seams)):
            leave = uppers[k] | (every_lower - lowers[k])
            actives.append([i for i in self.controls if i not in leave])
        return [np.asarray(a, dtype=int) for a in actives]

    def variants(self, target: np.ndarray, anchors: np.ndarray) -> _Variants:
        """The side variants of the backward spline (target → source) with ``anchors`` fixed: one kernel matrix
        over all centres, one bordered solve per variant over its rows (control points closer than MERGE_PX
        merge, their displacements averaged, as :meth:`engine.warping.rbf.RBFTransform.estimate` does).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            The target shape, pixels (the splines' centres with the anchors).
        anchors : ndarray, shape (k, 2)
            Points held fixed (e.g. :meth:`Support.ring`).

        Returns
        -------
        _Variants
            Weights and affine parts of every variant over the shared centres (anchors first).
        """
        n_a = len(anchors)
        centres = np.vstack([anchors, target])
        offset, norm = np.asarray(self.frame[0]), self.frame[1]
        u = (centres - offset) / norm
        disp = np.zeros((len(centres), 2))
        disp[n_a:] = (self.source_shape - target) / norm
        r2 = squared_distances(u, u)
        kmat = self._kernel.phi(r2.copy(), self.scale / norm)
        tol2 = (MERGE_PX / norm) ** 2
        n_var, n = len(self._active_sets), len(centres)
        close_all = np.triu(r2 <= tol2, 1)
        # All variants in one stacked solve: each variant's bordered system over all centres, the rows it leaves
        # out (and their columns) replaced by the identity with a zero right-hand side, so their weights are 0 and
        # the others solve exactly the variant's own system (the same equations, one LAPACK batch).
        system = np.zeros((n_var, n + 3, n + 3))
        system[:, :n, :n] = kmat
        system[:, np.arange(n), np.arange(n)] += DEFAULT_REGULARISATION
        system[:, :n, n:n + 2] = u
        system[:, :n, n + 2] = 1.0
        system[:, n:, :n] = np.swapaxes(system[:, :n, n:], 1, 2)
        rhs = np.zeros((n_var, n + 3, 2))
        for v, active in enumerate(self._active_sets):
            rows = np.concatenate([np.arange(n_a), n_a + active])
            vals = disp[rows]
            close = np.argwhere(close_all[np.ix_(rows, rows)])
            if len(close):  # merge near-duplicates onto the first of each pair (their displacements averaged)
                drop = np.zeros(len(rows), bool)
                for i, j in close:
                    if not drop[i] and not drop[j]:
                        vals[i] = 0.5 * (vals[i] + vals[j])
                        drop[j] = True
                rows, vals = rows[~drop], vals[~drop]
            out = np.ones(n, bool)
            out[rows] = False
            left = np.flatnonzero(out)
            system[v, left, :] = 0.0
            system[v, :, left] = 0.0
            system[v, left, left] = 1.0
            rhs[v, rows] = vals
        sol = None
        try:
            sol = np.linalg.solve(system, rhs)
        except np.linalg.LinAlgError:
            pass
        if sol is None or not np.isfinite(sol).all():  # a singular variant: each on its own (least squares)
            sol = np.zeros((n_var, n + 3, 2))
            for v in range(n_var):
                rows = np.flatnonzero(system[v, :n, n + 2])  # the variant's own rows (the others' border is 0)
                sol[v, rows], sol[v, n:] = solve_interpolant(kmat[np.ix_(rows, rows)], u[rows], rhs[v, rows],
                                                             check_rank=False)
        weights = np.ascontiguousarray(np.moveaxis(sol[:, :n], 0, 1).reshape(n, 2 * n_var))
        affine = np.ascontiguousarray(np.moveaxis(sol[:, n:], 0, 1).reshape(3, 2 * n_var))
        return _Variants(self.kernel, centres, weights, affine, offset, norm, self.scale)

    @staticmethod
    def _sides(seams: list, points: np.ndarray) -> np.ndarray:
        """(m, K) each seam's upper-side weight at ``points`` (1 where a seam is missing: it then uses V0)."""
        out = np.ones((len(points), max(len(seams), 1)))
        for k, seam in enumerate(seams):
            if seam is not None:
                out[:, k] = seam.side(points)
        return out[:, :len(seams)]

    @staticmethod
    def _combine(disp: np.ndarray, sides: np.ndarray) -> np.ndarray:
        """(m, 2) composite displacement ``d0 + Σ_k (1 − s_k)(d_k − d0)`` from (m, V, 2) variants and (m, K) sides."""
        coef = np.empty((len(disp), disp.shape[1]), dtype=disp.dtype)
        coef[:, 1:] = 1.0 - sides
        coef[:, 0] = 1.0 - coef[:, 1:].sum(axis=1)
        # Σ_v coef_v d_v term by term, in einsum's order (bit-identical to ``einsum("mv,mva->ma")``), but a few
        # whole-array steps: einsum over the strided views the seam boxes pass is ten times slower.
        out = coef[:, 0, None] * disp[:, 0]
        for v in range(1, disp.shape[1]):
            out += coef[:, v, None] * disp[:, v]
        return out

    def _region(self, support: Support, spacing: int) -> tuple[int, int, int, int]:
        lo, hi = support.bounds()
        x0, y0 = (int(v) for v in np.clip(np.floor(lo) - spacing, 0, [self.width, self.height]))
        x1, y1 = (int(v) for v in np.clip(np.ceil(hi) + spacing + 1, 0, [self.width, self.height]))
        if x1 <= x0 or y1 <= y0:
            return (0, 0, 0, 0)
        return x0, y0, x1, y1

    # -- evaluation ------------------------------------------------------------------------------------------------
    def backward_map(self, target_shape: ArrayLike, points: ArrayLike) -> np.ndarray:
        """The exact composite backward map for the (applied) ``target_shape`` at image ``points`` (m, 2), float64.

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        points : array_like, shape (m, 2)
            Output image points, pixels.

        Returns
        -------
        ndarray of float64, shape (m, 2)
            The source point each output point samples (no consistency rules or damping applied).

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        target = check_shape(target_shape, self.parts.n_points, what="target shape")
        support = self.support(target)
        variants = self.variants(target, support.ring())
        return self._exact(target, variants, support, self.seam_shapes(target), np.asarray(points, float).reshape(-1, 2))

    def _exact(self, target, variants: _Variants, support: Support, seams: list, pts: np.ndarray) -> np.ndarray:
        if not len(pts):
            return pts.copy()
        d = self._combine(variants.displacements(pts), self._sides(seams, pts))
        return pts + d * support.window(pts)[:, None]

    def _evaluate(self, target: np.ndarray, spacing: int, dtype=np.float32, points: tuple | None = None,
                  region: tuple[int, int, int, int] | None = None) -> _Maps:
        """Variants, support, the grid of composite node values over the support's box, and the fold check
        (``points``: the analytic check points' (min, folds) if already known — they do not depend on the grid)."""
        key = target.tobytes()
        if self._memo is not None and self._memo[0] == key:  # the same target again (the exact pass after the fast)
            support, variants, seams = self._memo[1:]
        else:
            support = self.support(target)
            variants = self.variants(target, support.ring())
            seams = self.seam_shapes(target)
            self._memo = (key, support, variants, seams)
        box = self._region(support, spacing)
        if region is not None:  # only the part shown, its nodes on the whole box's lattice (the same map values)
            part = _intersect(box, region)
            snap = lambda v, o: o + ((v - o) // spacing) * spacing  # noqa: E731
            box = _intersect(box, (snap(part[0], box[0]), snap(part[1], box[1]), part[2], part[3]))
        x0, y0, x1, y1 = box
        grid = _Grid(max(y1 - y0, 1), max(x1 - x0, 1), spacing)
        nodes = grid.nodes() + [x0, y0]
        disp = variants.displacements(nodes, dtype=dtype)
        window = support.window(nodes)
        sides = self._sides(seams, nodes)
        d = self._combine(disp.astype(np.float64), sides) * window[:, None]
        coarse = (nodes + d).astype(np.float32).reshape(grid.ny, grid.nx, 2)
        maps = _Maps(target, variants, support, seams, box, grid, coarse,
                     disp.astype(np.float32).reshape(grid.ny, grid.nx, -1, 2), window.reshape(grid.ny, grid.nx),
                     sides.astype(np.float32).reshape(grid.ny, grid.nx, -1))
        self._check(maps, points)
        return maps

    # -- seam boxes: the composite per pixel where the side weights jump ----------------------------------------------
    def _seam_boxes(self, maps: _Maps) -> list[tuple[int, int, int, int]]:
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

    def _box_pixels(self, maps: _Maps, box: tuple[int, int, int, int], own: int) -> np.ndarray:
        """(h, w, 2) float32 composite map over ``box`` around seam ``own``: the variants, window and the other
        seams' side weights upsampled bilinearly from the nodes (smooth there), this seam's side weight per pixel."""
        x0, y0, x1, y1 = box
        gx0, gy0 = maps.box[:2]
        up = _upsample_part(maps.node_stack, maps.grid, (x0 - gx0, y0 - gy0, x1 - gx0, y1 - gy0))
        h, w = y1 - y0, x1 - x0
        nv2 = maps.coarse_var.shape[2] * 2
        flat = up.reshape(h * w, -1).astype(np.float64)
        disp = flat[:, :nv2].reshape(h * w, -1, 2)
        win = flat[:, nv2]
        sides = flat[:, nv2 + 1:]
        ys, xs = np.mgrid[y0:y1, x0:x1]
        pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64)
        sides[:, own] = maps.seams[own].side(pts)
        d = self._combine(disp, sides) * win[:, None]
        return (pts + d).astype(np.float32).reshape(h, w, 2)

    # -- fold check -------------------------------------------------------------------------------------------------
    def _openings_mask(self, maps: _Maps, box, grow: float) -> np.ndarray:
        """(h, w) bool: pixels of ``box`` inside an opening grown by ``grow`` px (excluded from the fold check)."""
        x0, y0, x1, y1 = box
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        for seam in maps.seams:
            if seam is not None and seam.area > 1e-3:
                cv2.fillPoly(mask, [np.rint((seam.polygon - [x0, y0]) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        if grow > 0:
            k = 2 * int(np.ceil(grow)) + 1
            mask = cv2.dilate(mask, np.ones((k, k), np.uint8))
        return mask.astype(bool)

    def _check(self, maps: _Maps, points: tuple | None = None) -> None:
        """Fold check outside the openings: grid cells (but the seam boxes) and the analytic Jacobian at rings around
        the target points (the same points whatever the grid, so that the fast path decides as the exact one
        would); sets ``min_jacobian``, ``fold_fraction`` and ``folds`` (where the Jacobian is below
        JACOBIAN_FLOOR)."""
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
        pts_min, pts_folds = self._check_points(maps) if points is None else points
        maps.point_check = (pts_min, pts_folds)
        mins.append(pts_min)
        folds.append(pts_folds)
        maps.min_jacobian = float(min(mins))
        maps.fold_fraction = bad_px / float(self.height * self.width)
        maps.folds = np.vstack(folds) if folds else np.empty((0, 2))

    def check_points(self, target_shape: ArrayLike) -> np.ndarray:
        """(m, 2) the points around the target points where every path checks the analytic Jacobian.

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.

        Returns
        -------
        ndarray, shape (m, 2)
            The target's control points and their ring lattice (:func:`engine.warping.warp.check_lattice`), inside the
            image.

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        target = check_shape(target_shape, self.parts.n_points, what="target shape")
        return self._ring_points(target[self.controls])[0]

    def _ring_points(self, target: np.ndarray) -> tuple[np.ndarray, float]:
        """The check lattice around ``target`` (:func:`engine.warping.warp.check_lattice`), inside the image."""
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

    def _composite_det(self, maps: _Maps, pts: np.ndarray) -> np.ndarray:
        """(m,) Jacobian determinant of the composite map ``p + w(p) Σ_v c_v(p) d_v(p)`` at ``pts``, all analytic:
        ``J = I + w Σ_v (c_v J_v + d_v ⊗ ∇c_v) + d ⊗ ∇w`` with the variants' weights ``c_0 = 1 − Σ_k (1 − s_k)``,
        ``c_k = 1 − s_k``."""
        disp, jac = maps.variants.jacobians(pts)
        m = len(pts)
        coef = np.ones((m, disp.shape[1]))
        grad = np.zeros((m, disp.shape[1], 2))
        for k, seam in enumerate(maps.seams):
            if seam is not None:
                side, g = seam.side_gradient(pts)
                coef[:, k + 1] = 1.0 - side
                grad[:, k + 1] = -g
        coef[:, 0] = 1.0 - coef[:, 1:].sum(axis=1)
        grad[:, 0] = -grad[:, 1:].sum(axis=1)
        win, grad_w = maps.support.window_gradient(pts)
        d = np.einsum("mv,mva->ma", coef, disp)
        outer = disp[:, 0, :, None] * grad[:, 0, None, :]  # Σ_v d_v ⊗ ∇c_v (einsum "mva,mvb->mab" is slow here)
        for v in range(1, disp.shape[1]):
            outer += disp[:, v, :, None] * grad[:, v, None, :]
        j = np.einsum("mv,mvab->mab", coef, jac) + outer
        j00 = 1.0 + win * j[:, 0, 0] + d[:, 0] * grad_w[:, 0]
        j01 = win * j[:, 0, 1] + d[:, 0] * grad_w[:, 1]
        j10 = win * j[:, 1, 0] + d[:, 1] * grad_w[:, 0]
        j11 = 1.0 + win * j[:, 1, 1] + d[:, 1] * grad_w[:, 1]
        return j00 * j11 - j01 * j10

    def _check_points(self, maps: _Maps) -> tuple[float, np.ndarray]:
        """Min analytic Jacobian of the composite map at the rings around the target points (seam boxes included:
        the side weights' gradients are analytic too), outside the openings, refined around the worst."""
        hot = self._strained(maps.target)
        if not len(hot):
            return float("inf"), np.empty((0, 2))
        pts, step = self._ring_points(maps.target[hot])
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

    # -- damping ----------------------------------------------------------------------------------------------------
    def _targets(self, consistent: np.ndarray, keep: np.ndarray, alpha: float = 1.0) -> np.ndarray:
        """The consistent target with each point's displacement kept by ``keep`` (and ``alpha``), made consistent
        again (scaling two partners differently could cross them)."""
        moved = self.source_shape + (alpha * keep)[:, None] * (consistent - self.source_shape)
        return self.rules.apply(moved).shape

    def _resolve(self, consistent: np.ndarray, spacing: int, dtype, *, avoid_foldover: bool, start=None):
        """(maps of the applied target, keep, global factor, first maps): damp locally near folds, then globally."""
        keep = np.ones(self.parts.n_points) if start is None else start[0].copy()
        alpha = 1.0 if start is None else start[1]
        target = self._targets(consistent, keep, alpha) if start is not None else consistent
        maps = first = self._evaluate(target, spacing, dtype)
        if not avoid_foldover:
            return maps, keep, alpha, first
        radius = DAMP_RADIUS * self.size
        for _ in range(DAMP_ROUNDS):
            if maps.min_jacobian >= JACOBIAN_FLOOR or not len(maps.folds):
                return maps, keep, alpha, first
            folds = maps.folds[:: max(1, len(maps.folds) // 256)]
            dist = np.sqrt(squared_distances(maps.target, folds)).min(axis=1)
            weight = smoothstep(np.clip(1.0 - dist / radius, 0.0, 1.0))
            if not (weight > 0).any():  # a fold far from every point: the nearest ones take it
                weight = (dist <= dist.min() + 1e-9).astype(float)
            keep = np.clip(keep - DAMP_STEP * weight, 0.0, 1.0)
            maps = self._evaluate(self._targets(consistent, keep, alpha), spacing, dtype)
        if maps.min_jacobian >= JACOBIAN_FLOOR:
            return maps, keep, alpha, first
        lo, hi, best = 0.0, alpha, None
        for _ in range(GLOBAL_STEPS):  # the last resort: one factor for the whole remaining displacement
            mid = 0.5 * (lo + hi)
            trial = self._evaluate(self._targets(consistent, keep, mid), spacing, dtype)
            if trial.min_jacobian >= JACOBIAN_FLOOR:
                lo, best = mid, trial
            else:
                hi = mid
        if best is None:
            return self._evaluate(self._targets(consistent, keep, 0.0), spacing, dtype), keep, 0.0, first
        return best, keep, lo, first

    # -- public -----------------------------------------------------------------------------------------------------
    def exact_spacing(self) -> int:
        """Node spacing of the exact path (1 px below 140 px faces, up to 4 px)."""
        return int(np.clip(self.size // EXACT_FACE_PX_PER_SPACING, 1, EXACT_MAX_SPACING))

    def warp(self, target_shape: ArrayLike, exact: bool = False, *, avoid_foldover: bool = True,
             image: np.ndarray | None = None, region: tuple[int, int, int, int] | None = None) -> FaceWarpResult:
        """Warp ``image`` (default: the warper's) so the source shape's content lands on ``target_shape``.

        The target is first made consistent (:func:`engine.warping.consistency.consistent_shape`), folds are then
        resolved locally (and globally as a last resort); ``exact`` renders with dense nodes, exact values near the
        points and bicubic resampling, else the fast path (8 px nodes, bilinear) — both decide the damping alike.
        ``region`` (x0, y0, x1, y1): render only that part of the image (the result's ``image`` is that crop).

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        exact : bool, default False
            The exact path (final renders); False: the fast path (previews).
        avoid_foldover : bool, default True
            Resolve folds by damping (locally, then globally).
        image : ndarray, optional
            An image of the warper's size to warp instead of its own.
        region : (int, int, int, int), optional
            The part to render.

        Returns
        -------
        FaceWarpResult
            The warped image and what the warp did (:meth:`decide`, :meth:`render`).

        Raises
        ------
        ShapeError
            A malformed target.
        MienError
            ``exact`` neither False nor True, or an image of another size (``ImageError`` for a bad one).
        """
        return self.render(self.decide(target_shape, avoid_foldover=avoid_foldover), exact, image=image,
                           region=region)

    def decide(self, target_shape: ArrayLike, *, avoid_foldover: bool = True) -> "Decision":
        """What the warp will apply for ``target_shape``: consistent, folds resolved (on the fast grid and the
        analytic check points, whatever the render's path, view or resolution).

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        avoid_foldover : bool, default True
            Resolve folds by damping (locally, then globally).

        Returns
        -------
        Decision
            The requested, consistent and applied targets, the rules' corrections, the damping and the fast maps.

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        requested = check_shape(target_shape, self.parts.n_points, what="target shape")
        fix = self.rules.apply(requested)
        maps, keep, alpha, first = self._resolve(fix.shape, FAST_SPACING, np.float32, avoid_foldover=avoid_foldover)
        return Decision(requested, fix.shape, fix.moved, maps.target, keep, alpha, bool(first.min_jacobian <= 0),
                        first.min_jacobian, first.fold_fraction, maps.min_jacobian, maps.point_check, maps)

    def render(self, decision: "Decision", exact: bool = False, *, image: np.ndarray | None = None,
               region: tuple[int, int, int, int] | None = None) -> FaceWarpResult:
        """Render a :meth:`decide`-d target (this warper's own decision, or one scaled from another resolution's:
        a :class:`Decision` with only ``applied`` known renders as it is, unchecked).

        Parameters
        ----------
        decision : Decision
            What to apply (:meth:`decide`, or :meth:`Decision.scaled`).
        exact : bool, default False
            The exact path (dense nodes, bicubic); False: the fast path (its decided maps reused).
        image : ndarray, optional
            An image of the warper's size to warp instead of its own.
        region : (int, int, int, int), optional
            ``(x0, y0, x1, y1)``: render only that part (clipped to the image).

        Returns
        -------
        FaceWarpResult
            The warped image (the region's crop with ``region``) and the decision's diagnosis with the map applied.

        Raises
        ------
        MienError
            ``exact`` neither False nor True, or an image of another size (``ImageError`` for a bad one).
        """
        if exact not in (False, True):
            raise MienError(f"exact must be False or True, got {exact!r}")
        img = self.image if image is None else _check_image(image)
        if img.shape[:2] != self.image.shape[:2]:
            raise MienError("the image to warp must have the warper's size")
        if region is not None:
            region = _clip_box(region, self.width, self.height)
        maps = decision.maps
        points = decision.point_check if decision.point_check is not None else (float("inf"), np.empty((0, 2)))
        if exact or maps is None:  # the decided target, rendered on its own grid (a view: over its region only)
            spacing = self.exact_spacing() if exact else FAST_SPACING
            maps = self._evaluate(decision.applied, spacing, EXACT_DTYPE if exact else np.float32, points, region)
        interpolation = cv2.INTER_CUBIC if exact else cv2.INTER_LINEAR
        box = maps.box if region is None else _intersect(maps.box, region)  # the decision's maps cover the whole box
        box_map = still = None
        if box[2] > box[0] and box[3] > box[1]:
            # Assembled over the view's part only (grown so that the patches' residuals at the points just outside
            # it are sampled as in the whole box): the same pixels as the whole box's map cropped.
            g = FAST_PATCH_RADIUS + 2
            grown = box if region is None else _intersect(maps.box, (box[0] - g, box[1] - g, box[2] + g, box[3] + g))
            box_map = self._assemble(maps, exact, grown)
            if grown != box:
                sl = np.s_[box[1] - grown[1]:box[3] - grown[1], box[0] - grown[0]:box[2] - grown[0]]
                box_map = np.ascontiguousarray(box_map[sl])
            gx0, gy0 = maps.box[:2]
            still = _upsample_part(np.ascontiguousarray(maps.window[..., None], dtype=np.float32), maps.grid,
                                   (box[0] - gx0, box[1] - gy0, box[2] - gx0, box[3] - gy0))[..., 0] <= 0
        out = self._render(img, box, box_map, still, interpolation, region)
        low = min(maps.min_jacobian, decision.final_min_jacobian)
        return FaceWarpResult(out, maps.target, decision.requested, decision.consistent,
                              tuple(s for s in maps.seams if s is not None), decision.foldover, decision.min_jacobian,
                              decision.foldover_fraction, low, bool(low <= 0), decision.damping, decision.keep,
                              decision.corrected, box, box_map, maps.support, maps.variants,
                              (0, 0) if region is None else region[:2])

    def _assemble(self, maps: _Maps, exact: bool, part: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """(h, w, 2) float32 per-pixel map over ``part`` of the maps' box (default: all of it): the upsampled nodes,
        the seam boxes per pixel, and the patches around the target points (the grid's known error off, fast; the
        exact map, exact)."""
        x0, y0, x1, y1 = maps.box if part is None else part
        gx0, gy0 = maps.box[:2]
        box_map = _upsample_part(maps.coarse, maps.grid, (x0 - gx0, y0 - gy0, x1 - gx0, y1 - gy0)).copy()
        for seam_box, k in maps.boxed:
            bx0, by0, bx1, by1 = _intersect(seam_box, (x0, y0, x1, y1))
            if bx1 > bx0 and by1 > by0:
                box_map[by0 - y0:by1 - y0, bx0 - x0:bx1 - x0] = self._box_pixels(maps, (bx0, by0, bx1, by1), k)
        pts = maps.target[self.controls]
        if exact:
            radius = EXACT_PATCH_CELLS * maps.grid.spacing
            if maps.grid.spacing > 1:
                ys, xs, weight = patch_pixels(pts, radius, self.height, self.width)
                inside = (ys >= y0) & (ys < y1) & (xs >= x0) & (xs < x1)
                ys, xs, weight = ys[inside], xs[inside], weight[inside]
                values = self._exact(maps.target, maps.variants, maps.support, maps.seams,
                                     np.column_stack([xs, ys]).astype(np.float64)).astype(np.float32)
                cur = box_map[ys - y0, xs - x0]
                box_map[ys - y0, xs - x0] = cur + weight[:, None] * (values - cur)
        else:
            ys, xs, weight, nearest = patch_pixels(pts, FAST_PATCH_RADIUS, self.height, self.width, nearest=True)
            inside = (ys >= y0) & (ys < y1) & (xs >= x0) & (xs < x1)
            ys, xs, weight, nearest = ys[inside], xs[inside], weight[inside], nearest[inside]
            grid_at = bilinear(box_map, pts - [x0, y0])
            residual = (self.source_shape[self.controls] - grid_at).astype(np.float32)
            residual[~np.isfinite(residual).all(axis=1)] = 0
            # Seam chain points sit on an opening's edge: their correction would reach across it.
            residual[self._chain_controls] = 0
            box_map[ys - y0, xs - x0] += weight[:, None] * residual[nearest]
        return box_map

    @cached_property
    def _chain_controls(self) -> np.ndarray:
        """(n_controls,) bool: the controls on a seam's upper or lower chain."""
        return np.isin(self.controls, [i for _, s in self.seams for i in s.upper_only + s.lower_only])

    def _render(self, image: np.ndarray, box, box_map: np.ndarray | None, still: np.ndarray | None,
                interpolation: int, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Remap ``box`` through ``box_map``; where ``still`` (beyond the window) the input pixels as they are; only
        ``region``'s crop of the image, if given."""
        rx0, ry0, rx1, ry1 = region if region is not None else (0, 0, self.width, self.height)
        out = image[ry0:ry1, rx0:rx1].copy()
        if box_map is None:
            return out
        x0, y0, x1, y1 = box
        key = (id(image), interpolation)
        if key not in self._layouts:
            if len(self._layouts) > 4:
                self._layouts.clear()
            self._layouts[key] = (image, _remap_layout(image, interpolation))
        src, restore = self._layouts[key][1]
        moved = restore(_remap(src, box_map, interpolation))
        still = still.reshape(moved.shape[:2])
        ix0, iy0, ix1, iy1 = max(x0, rx0), max(y0, ry0), min(x1, rx1), min(y1, ry1)  # the box may start before
        if ix1 > ix0 and iy1 > iy0:
            part = out[iy0 - ry0:iy1 - ry0, ix0 - rx0:ix1 - rx0]
            keep = ~still[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0]
            np.copyto(part, moved[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0], where=keep if part.ndim == 2 else keep[..., None])
        return out


def _upsample_part(coarse: np.ndarray, grid: _Grid, box: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w, c) the grid's bilinear upsampling (as :meth:`_Grid.upsample`) over ``box`` (x0, y0, x1, y1, relative to
    the grid's origin) only: resize the nodes that cover it."""
    s = grid.spacing
    x0, y0, x1, y1 = box
    if s == 1:
        return coarse[y0:y1, x0:x1]
    j0 = max(0, (x0 + grid.pad) // s - 1)
    i0 = max(0, (y0 + grid.pad) // s - 1)
    j1 = min(grid.nx, (x1 + grid.pad) // s + 2)
    i1 = min(grid.ny, (y1 + grid.pad) // s + 2)
    part = np.ascontiguousarray(coarse[i0:i1, j0:j1])
    full = cv2.resize(part, ((j1 - j0) * s, (i1 - i0) * s), interpolation=cv2.INTER_LINEAR)
    if full.ndim == 2:
        full = full[..., None]
    ox, oy = x0 - s * j0 + grid.pad, y0 - s * i0 + grid.pad
    return full[oy:oy + (y1 - y0), ox:ox + (x1 - x0)]


def bilinear(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(k, c) bilinear samples of an (h, w, c) array at (k, 2) points (clamped to the array).

    Parameters
    ----------
    m : ndarray, shape (h, w, c)
        The array (any dtype; sampled in float64).
    pts : ndarray, shape (k, 2)
        (x, y) positions.

    Returns
    -------
    ndarray of float64, shape (k, c)
        The samples.
    """
    h, w = m.shape[:2]
    x = np.clip(pts[:, 0], 0, w - 1.000001)
    y = np.clip(pts[:, 1], 0, h - 1.000001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def at(yy, xx):  # gathered, then widened: the field itself may be large
        return m[yy, xx].astype(np.float64)

    return ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1)) + fy * ((1 - fx) * at(y0 + 1, x0)
                                                                             + fx * at(y0 + 1, x0 + 1)))
