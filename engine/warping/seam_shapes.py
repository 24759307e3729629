"""A seam as the target shows it: the inner lips or one eye's lids, in the seam's own frame, with the side weight it
imposes on the face-aware warp (:mod:`engine.warping.face_warp`) and the opening it leaves to be composed.

The outlines are smoothed by monotone cubics (Fritsch–Carlson, :func:`monotone_cubic`): they pass through the
landmarks and never overshoot them, so a lip never bulges past its own points.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from engine.warping.warp import smoothstep


#: Beyond a seam's corner the side weight blends over a band of half-width CONE × distance from the corner (+ CONE_PX).
CONE = 1.0
CONE_PX = 0.5
#: Samples per chain of a seam's smoothed outline.
SEAM_SAMPLES = 33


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
