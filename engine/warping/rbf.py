"""Radial-basis-function transforms of the plane (thin-plate spline, Gaussian, Wendland), estimator-style.

A transform is estimated from point pairs and called on ``(n, 2)`` point arrays, like skimage's transforms::

    >>> import numpy as np
    >>> src = np.array([[0.0, 0.0], [10, 0], [0, 10], [10, 10], [5, 5]])
    >>> dst = src + [[0, 0], [0, 0], [0, 0], [0, 0], [1, 2]]
    >>> tform = RBFTransform.estimate(src, dst, kernel="tps")
    >>> bool(np.allclose(tform(src), dst))
    True

The map is ``x ↦ x + A·[x, 1] + Σ_i w_i φ(|x − c_i|)`` with an affine part ``A`` and the side conditions
``Σ w_i = 0, Σ w_i c_i = 0`` (Bookstein 1989). It is fitted to the displacements ``dst − src`` in a normalised frame
(points centred and scaled to unit RMS radius), which keeps the linear system well conditioned and the weights small,
so float32 evaluation of the displacement is accurate to ~1e-3 px. Duplicated control points are merged (their
targets averaged) and a small ridge ``λ·I`` on the kernel matrix keeps near-duplicates from making it singular.

References: F. L. Bookstein, "Principal warps: thin-plate splines and the decomposition of deformations", IEEE PAMI
11(6), 1989; H. Wendland, "Piecewise polynomial, positive definite and compactly supported radial functions of
minimal degree", Adv. Comput. Math. 4, 1995.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from engine.errors import MienError, ShapeError
from engine.shapes.validation import check_shape

#: Ridge added to the kernel matrix's diagonal (normalised units) unless the caller asks otherwise.
DEFAULT_REGULARISATION = 1e-9
#: Control points closer than this (as a fraction of the points' RMS radius: ~0.1-0.5 px for a face) are merged.
DEFAULT_MERGE_TOLERANCE = 1e-3
#: Points evaluated per chunk in :meth:`RBFTransform.displacement` (bounds the temporary kernel matrix).
CHUNK_POINTS = 1 << 16
_TINY = 1e-30


@dataclass(frozen=True)
class Kernel:
    """A radial basis function given as functions of ``r²`` (and a scale ``h`` in the normalised frame).

    ``phi(r2, h)`` is φ(r); ``dphi(r2, h)`` is φ'(r)/r, which gives the Jacobian ``Σ w_i φ'(r)/r (x − c_i)ᵀ``.
    Both may work in place on ``r2`` (they own it).
    """

    name: str
    phi: Callable[[np.ndarray, float], np.ndarray]
    dphi: Callable[[np.ndarray, float], np.ndarray]
    uses_scale: bool
    description: str


def _tps_phi(r2: np.ndarray, h: float) -> np.ndarray:
    # r² log r = ½ r² log r²; r2 clamped so that φ(0) = 0 without NaN.
    np.maximum(r2, _TINY, out=r2)
    out = np.log(r2)
    out *= r2
    out *= 0.5
    return out


def _tps_dphi(r2: np.ndarray, h: float) -> np.ndarray:
    np.maximum(r2, _TINY, out=r2)
    out = np.log(r2)
    out += 1.0
    return out


def _gaussian_phi(r2: np.ndarray, h: float) -> np.ndarray:
    r2 *= -0.5 / (h * h)
    return np.exp(r2, out=r2)


def _gaussian_dphi(r2: np.ndarray, h: float) -> np.ndarray:
    return _gaussian_phi(r2, h) * (-1.0 / (h * h))


def _wendland_q(r2: np.ndarray, h: float) -> np.ndarray:
    """``q = min(r / h, 1)`` for the Wendland kernel, in place on ``r2``."""
    np.maximum(r2, 0.0, out=r2)
    q = np.sqrt(r2, out=r2)
    q *= 1.0 / h
    return np.minimum(q, 1.0, out=q)


def _wendland_phi(r2: np.ndarray, h: float) -> np.ndarray:
    # Wendland C² function ψ_{3,1}: (1 − q)⁴₊ (4q + 1), q = r / h; positive definite in ℝ² (and ℝ³).
    q = _wendland_q(r2, h)
    t = 1.0 - q
    t *= t
    t *= t
    q *= 4.0
    q += 1.0
    q *= t
    return q


def _wendland_dphi(r2: np.ndarray, h: float) -> np.ndarray:
    # d/dr (1 − q)⁴(4q + 1) = −20 q (1 − q)³ / h, so φ'(r)/r = −20 (1 − q)³ / h².
    t = 1.0 - _wendland_q(r2, h)
    out = t * t
    out *= t
    out *= -20.0 / (h * h)
    return out


#: The kernels by name. Gaussian σ and Wendland support radius are the transform's ``scale`` (pixels).
KERNELS: dict[str, Kernel] = {
    "tps": Kernel("tps", _tps_phi, _tps_dphi, False, "thin-plate spline r² log r (minimal bending energy)"),
    "gaussian": Kernel("gaussian", _gaussian_phi, _gaussian_dphi, True, "Gaussian exp(−r²/2σ²), σ = scale"),
    "wendland": Kernel("wendland", _wendland_phi, _wendland_dphi, True,
                       "Wendland C² (1−r/h)⁴₊(4r/h+1), compact support h = scale"),
}
DEFAULT_KERNEL = "tps"


def get_kernel(name: str) -> Kernel:
    """The kernel called ``name`` or a :class:`MienError` listing the known ones.

    Parameters
    ----------
    name : str
        A key of :data:`KERNELS`: ``"tps"``, ``"gaussian"`` or ``"wendland"``.

    Returns
    -------
    Kernel
        The kernel's functions of ``r²`` and whether it uses a scale.

    Raises
    ------
    MienError
        ``name`` is not a known kernel (or not a string).
    """
    try:
        return KERNELS[name]
    except (KeyError, TypeError):
        raise MienError(f"unknown RBF kernel {name!r}; expected one of: {', '.join(KERNELS)}") from None


def distance_factors(points: np.ndarray, centres: np.ndarray, dtype: DTypeLike = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """``(left (m, 4), right (4, n))`` with ``left @ right`` = the squared distances ``|p|² − 2 p·c + |c|²``
    (callers that meet the same points many times keep ``left``).

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Points ``p``.
    centres : ndarray, shape (n, 2)
        Points ``c``.
    dtype : data-type, default float64
        Type of the two factors (computed in float64, then cast).

    Returns
    -------
    left : ndarray, shape (m, 4)
        Rows ``[x, y, |p|², 1]``.
    right : ndarray, shape (4, n)
        Columns ``[−2 cx, −2 cy, 1, |c|²]``.
    """
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(centres, dtype=np.float64)
    left = np.empty((len(p), 4), dtype=dtype)
    left[:, :2] = p
    left[:, 2] = (p * p).sum(axis=1)
    left[:, 3] = 1.0
    right = np.empty((4, len(c)), dtype=dtype)
    right[:2] = -2.0 * c.T
    right[2] = 1.0
    right[3] = (c * c).sum(axis=1)
    return left, right


def squared_distances(points: np.ndarray, centres: np.ndarray, dtype: DTypeLike = np.float64) -> np.ndarray:
    """``(m, n)`` matrix of squared distances, by one matrix product (``|p|² − 2 p·c + |c|²``), clipped at 0.

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Points, one per row of the result.
    centres : ndarray, shape (n, 2)
        Points, one per column of the result.
    dtype : data-type, default float64
        Type of the product (float32 is faster and less exact).

    Returns
    -------
    ndarray, shape (m, n)
        ``|points_i − centres_j|²``, never negative.
    """
    left, right = distance_factors(points, centres, dtype)
    r2 = left @ right
    np.maximum(r2, 0.0, out=r2)
    return r2


def _merge_groups(points: np.ndarray, tol: float) -> np.ndarray:
    """Group label per point, points closer than ``tol`` (transitively) sharing the label of the first of them."""
    n = len(points)
    if n < 2 or tol <= 0:
        return np.arange(n)
    close = squared_distances(points, points) <= tol * tol
    np.fill_diagonal(close, False)
    if not close.any():
        return np.arange(n)
    from scipy.sparse.csgraph import connected_components

    _, labels = connected_components(close, directed=False)
    first = np.full(labels.max() + 1, n)
    np.minimum.at(first, labels, np.arange(n))
    return first[labels]


@dataclass(frozen=True, eq=False)
class RBFTransform:
    """``x ↦ x + d(x)`` with ``d`` an RBF interpolant plus affine part, estimated from point pairs.

    Attributes
    ----------
    kernel : str
        Name in :data:`KERNELS`.
    centres : (n, 2) ndarray
        Control points (pixels) after merging duplicates; the kernels' centres.
    weights : (n, 2) ndarray
        Kernel weights in the normalised frame.
    affine : (3, 2) ndarray
        Affine part of the displacement in the normalised frame, rows for u, v and 1.
    offset, norm : (2,) ndarray, float
        The normalised frame: ``u = (x − offset) / norm``.
    scale : float
        Gaussian σ / Wendland support radius in pixels (ignored by TPS).
    regularisation : float
        Ridge λ used (normalised units).
    source_index : (n,) ndarray of int
        For each centre, the index of the input point it came from (the first of a merged group).
    """

    kernel: str
    centres: np.ndarray
    weights: np.ndarray
    affine: np.ndarray
    offset: np.ndarray
    norm: float
    scale: float
    regularisation: float
    source_index: np.ndarray

    @classmethod
    def estimate(cls, src: ArrayLike, dst: ArrayLike, kernel: str = DEFAULT_KERNEL, regularisation: float = DEFAULT_REGULARISATION, *,
                 scale: float | None = None, merge_tolerance: float = DEFAULT_MERGE_TOLERANCE,
                 frame: tuple[np.ndarray, float] | None = None) -> "RBFTransform":
        """Fit the transform mapping ``src`` (n, 2) onto ``dst`` (n, 2).

        Parameters
        ----------
        src : array_like, shape (n, 2)
            Control points (pixels, (x, y)); at least one.
        dst : array_like, shape (n, 2)
            Where each control point goes.
        kernel : str, default DEFAULT_KERNEL ("tps")
            One of :data:`KERNELS`.
        regularisation : float, default DEFAULT_REGULARISATION (1e-9)
            Ridge λ ≥ 0 on the kernel matrix (normalised units); 0 interpolates exactly.
        scale : float, optional
            Gaussian σ / Wendland support radius in pixels; default: Gaussian σ = the median distance from a
            point to its nearest neighbour (larger σ makes the Gaussian system ill-conditioned), Wendland support =
            the points' RMS radius.
        merge_tolerance : float, default DEFAULT_MERGE_TOLERANCE (1e-3)
            Points closer than this fraction of the RMS radius merge (targets averaged).
        frame : (offset, norm), optional
            ``(offset, norm)`` of the normalised frame; default: centroid and RMS radius of ``src``. Callers
            that evaluate many transforms on the same grid pass a fixed frame to reuse kernel columns.

        Returns
        -------
        RBFTransform
            The fitted transform; ``source_index`` says which input point each centre came from.

        Raises
        ------
        MienError
            An unknown kernel; a regularisation or scale that is not a number, a negative or non-finite
            regularisation, a kernel that uses a scale given one that is not positive, or a malformed ``frame``.
        ShapeError
            ``src`` or ``dst`` not ``(n, 2)`` finite points, different point counts, or no points.
        """
        k = get_kernel(kernel)
        src = check_shape(src, what="source points")
        dst = check_shape(dst, len(src), what="target points")
        if len(src) == 0:
            raise ShapeError("an RBF transform needs at least one control point")
        regularisation = _number(regularisation, "regularisation")
        if not np.isfinite(regularisation) or regularisation < 0:
            raise MienError(f"regularisation must be a finite number ≥ 0, got {regularisation!r}")
        if frame is None:
            offset = src.mean(axis=0)
            norm = float(np.sqrt(((src - offset) ** 2).sum(axis=1).mean()))
        else:
            try:
                offset, norm = np.asarray(frame[0], dtype=float).reshape(2), float(frame[1])
            except (TypeError, ValueError, IndexError):
                raise MienError(f"frame must be (offset (x, y), norm), got {frame!r}") from None
        if not np.isfinite(norm) or norm <= 1e-12:
            norm = 1.0
        if scale is None:
            scale = _default_scale(k, src, norm)
        scale = _number(scale, "scale")
        if k.uses_scale and (not np.isfinite(scale) or scale <= 0):
            raise MienError(f"the {kernel} kernel needs a positive scale, got {scale!r}")

        u = (src - offset) / norm
        disp = (dst - src) / norm
        labels = _merge_groups(u, merge_tolerance)
        keep = np.flatnonzero(labels == np.arange(len(u)))
        if len(keep) < len(u):
            # Average the displacements of each merged group onto its first point.
            _, inverse = np.unique(labels, return_inverse=True)
            sums = np.zeros((len(keep), 2))
            np.add.at(sums, inverse, disp)
            disp = sums / np.bincount(inverse)[:, None]
        u = u[keep]
        weights, affine = _solve(k, u, disp, scale / norm, regularisation)
        return cls(kernel, src[keep], weights, affine, offset, norm, scale, regularisation, keep)

    @property
    def n_centres(self) -> int:
        """Number of kernel centres (control points after merging duplicates)."""
        return len(self.centres)

    def normalised(self, points: ArrayLike) -> np.ndarray:
        """Points in the transform's normalised frame.

        Parameters
        ----------
        points : array_like, shape (m, 2)
            Points in pixels.

        Returns
        -------
        ndarray of float64, shape (m, 2)
            ``(points − offset) / norm``.
        """
        return (np.asarray(points, dtype=np.float64) - self.offset) / self.norm

    def displacement(self, points: ArrayLike, *, dtype: DTypeLike = np.float64, chunk: int = CHUNK_POINTS) -> np.ndarray:
        """``d(points)`` in pixels, (m, 2), evaluated in chunks; ``dtype=np.float32`` halves time and memory.

        Parameters
        ----------
        points : array_like, shape (..., 2)
            Points in pixels, (x, y); leading axes are flattened.
        dtype : data-type, default float64
            Type of the kernel evaluation and of the result.
        chunk : int, default CHUNK_POINTS (65536)
            Points evaluated at once (bounds the temporary kernel matrix).

        Returns
        -------
        ndarray, shape (m, 2)
            The displacement of each point in pixels (the map is ``points + d``).

        Raises
        ------
        ShapeError
            ``points`` not numeric, or its last axis not (x, y).
        """
        pts = _points(points)
        out = np.empty((len(pts), 2), dtype=dtype)
        k = get_kernel(self.kernel)
        c = self.normalised(self.centres)
        h = self.scale / self.norm
        w = self.weights.astype(dtype)
        a = self.affine.astype(dtype)
        for start in range(0, len(pts), chunk):
            u = self.normalised(pts[start:start + chunk])
            phi = k.phi(squared_distances(u, c, dtype), h)
            block = phi @ w
            block += u.astype(dtype) @ a[:2]
            block += a[2]
            out[start:start + chunk] = block
        out *= self.norm
        return out

    def __call__(self, points: ArrayLike) -> np.ndarray:
        """Map ``(m, 2)`` points (float64)."""
        pts = _points(points)
        return pts + self.displacement(pts)

    def jacobian(self, points: ArrayLike) -> np.ndarray:
        """``(m, 2, 2)`` Jacobians ``∂(map)_i/∂x_j`` at ``points`` (analytic; the identity adds 1 on the diagonal).

        Parameters
        ----------
        points : array_like, shape (..., 2)
            Points in pixels, (x, y); leading axes are flattened.

        Returns
        -------
        ndarray, shape (m, 2, 2)
            The Jacobian of ``x ↦ x + d(x)`` at each point, ``[i, j]`` = ``∂(map)_i/∂x_j``.

        Raises
        ------
        ShapeError
            ``points`` not numeric, or its last axis not (x, y).
        """
        pts = _points(points)
        k = get_kernel(self.kernel)
        c = self.normalised(self.centres)
        u = self.normalised(pts)
        g = k.dphi(squared_distances(u, c), self.scale / self.norm)  # (m, n)
        jac = np.empty((len(pts), 2, 2))
        for j in range(2):
            diff = u[:, j:j + 1] - c[None, :, j]  # (m, n)
            jac[:, :, j] = (g * diff) @ self.weights + self.affine[j]
        jac[:, 0, 0] += 1.0
        jac[:, 1, 1] += 1.0
        return jac


def _number(value, what: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise MienError(f"{what} must be a number, got {value!r}") from None


def _points(points) -> np.ndarray:
    """Points as a float64 ``(m, 2)`` array (any leading shape flattened), or :class:`ShapeError` if the last axis
    is not (x, y): a (3, 4) array would otherwise be read as six points."""
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError("points are not a numeric array") from None
    if pts.ndim == 0 or pts.shape[-1] != 2:
        raise ShapeError(f"points must be (m, 2) arrays of (x, y), got shape {pts.shape}")
    return pts.reshape(-1, 2)


def _default_scale(k: Kernel, src: np.ndarray, norm: float) -> float:
    if k.name != "gaussian" or len(src) < 2:
        return norm
    d2 = squared_distances(src, src)
    np.fill_diagonal(d2, np.inf)
    nearest = np.sqrt(d2.min(axis=1))
    nearest = nearest[nearest > DEFAULT_MERGE_TOLERANCE * norm]
    return float(np.median(nearest)) if len(nearest) else norm


def _solve(k: Kernel, u: np.ndarray, disp: np.ndarray, h: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights (n, 2) and affine part (3, 2) of the interpolant of ``disp`` at normalised centres ``u``."""
    return solve_interpolant(k.phi(squared_distances(u, u), h), u, disp, lam)


def solve_interpolant(kmat: np.ndarray, u: np.ndarray, values: np.ndarray, lam: float = DEFAULT_REGULARISATION,
                      *, check_rank: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Weights (n, 2) and affine part (3, 2) of the RBF interpolant with kernel matrix ``kmat`` (n, n) at
    normalised centres ``u`` (n, 2) of ``values`` (n, 2): ``[[K + λI, P], [Pᵀ, 0]] [w; a] = [values; 0]``.

    Parameters
    ----------
    kmat : (n, n) ndarray
        Kernel values between the centres.
    u : (n, 2) ndarray
        The centres (normalised frame).
    values : (n, 2) ndarray
        Displacements to interpolate there.
    lam : float
        Ridge on the kernel matrix's diagonal.
    check_rank : bool
        Test first whether the centres span the plane (an SVD); callers that know they do skip it — a singular
        system still falls back to least squares.

    Returns
    -------
    weights : (n, 2) ndarray
        Kernel weights, one row per centre.
    affine : (3, 2) ndarray
        Affine part, rows for u, v and 1.
    """
    n = len(u)
    system = np.zeros((n + 3, n + 3))
    system[:n, :n] = kmat
    system[:n, :n][np.diag_indices(n)] += lam
    system[:n, n:n + 2] = u
    system[:n, n + 2] = 1.0
    system[n:, :n] = system[:n, n:].T
    rhs = np.zeros((n + 3, 2))
    rhs[:n] = values
    if n >= 3 and (not check_rank or np.linalg.matrix_rank(system[:n, n:], tol=1e-9) == 3):
        try:
            sol = np.linalg.solve(system, rhs)
            if np.isfinite(sol).all():
                return sol[:n], sol[n:]
        except np.linalg.LinAlgError:
            pass
    # Fewer than three independent points (collinear, or too few): minimum-norm least squares still interpolates
    # where it can and keeps the affine part as small as the data allow.
    sol = np.linalg.lstsq(system, rhs, rcond=1e-12)[0]
    return sol[:n], sol[n:]
