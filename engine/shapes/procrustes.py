"""Similarity transforms and generalised Procrustes alignment of landmark shapes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from engine.errors import ShapeError
from engine.shapes.validation import check_shape


@dataclass(frozen=True)
class SimilarityTransform:
    """``x ↦ s·R(θ)·x + t`` on ``(n, 2)`` point arrays, estimated from point pairs (skimage-style)."""

    scale: float = 1.0
    rotation: float = 0.0  # radians, counter-clockwise in (x, y) with y down = clockwise on screen
    translation: tuple[float, float] = (0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        """3×3 homogeneous matrix."""
        c, s = self.scale * np.cos(self.rotation), self.scale * np.sin(self.rotation)
        return np.array([[c, -s, self.translation[0]], [s, c, self.translation[1]], [0.0, 0.0, 1.0]])

    @classmethod
    def estimate(cls, src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> "SimilarityTransform":
        """Least-squares similarity mapping ``src`` onto ``dst`` (Umeyama), optionally weighted per point.

        Parameters
        ----------
        src : ndarray, shape (n_points, 2)
            Source points, pixel (x, y).
        dst : ndarray, shape (n_points, 2)
            Target points, one per source point.
        weights : ndarray, shape (n_points,), optional
            Non-negative per-point weights (normalised to sum 1); None weighs all points equally.

        Returns
        -------
        SimilarityTransform
            The transform taking ``src`` closest to ``dst``.

        Raises
        ------
        ShapeError
            Non-finite or mismatched points, bad weights, coincident source points or a zero scale.
        """
        src = check_shape(src, what="source points")
        dst = check_shape(dst, len(src), what="target points")
        z, c_src, c_dst = similarity_params(src, dst, weights=_check_weights(weights, len(src)))
        scale, rotation = float(abs(z)), float(np.angle(z))
        if scale < 1e-12:
            raise ShapeError("degenerate similarity (scale 0)")
        t = c_dst[0] - scale * _rot(rotation) @ c_src[0]
        return cls(scale, rotation, (float(t[0]), float(t[1])))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Apply the transform to ``(n, 2)`` points."""
        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError("points to transform are not a numeric array") from None
        if pts.ndim == 0 or pts.shape[-1] != 2:
            raise ShapeError(f"points to transform must be (n, 2) arrays of (x, y), got shape {pts.shape}")
        return self.scale * pts @ _rot(self.rotation).T + np.asarray(self.translation)

    def inverse(self) -> "SimilarityTransform":
        """The inverse transform."""
        s = 1.0 / self.scale
        t = -s * _rot(-self.rotation) @ np.asarray(self.translation)
        return SimilarityTransform(s, -self.rotation, (float(t[0]), float(t[1])))

    def compose(self, other: "SimilarityTransform") -> "SimilarityTransform":
        """``self ∘ other`` (apply ``other`` first).

        Parameters
        ----------
        other : SimilarityTransform
            The transform applied first.

        Returns
        -------
        SimilarityTransform
            ``x ↦ self(other(x))``.
        """
        t = self(np.asarray([other.translation]))[0]
        return SimilarityTransform(self.scale * other.scale, self.rotation + other.rotation, (float(t[0]), float(t[1])))


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _check_weights(weights, n: int) -> np.ndarray | None:
    """Per-point weights normalised to sum 1 (None stays None), or :class:`ShapeError`."""
    if weights is None:
        return None
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise ShapeError("weights must be numbers") from None
    if w.shape != (n,) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ShapeError("weights must be finite, non-negative, one per point, not all zero")
    return w / w.sum()


_COMPLEX = np.array([1.0, 1j])


def similarity_params(src: np.ndarray, dst: np.ndarray, idx: ArrayLike | None = None, *,
                      weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched least-squares similarity ``p ↦ z·(p − c_src) + c_dst`` (complex ``z``, Umeyama) mapping
    ``src[..., idx, :]`` onto ``dst[..., idx, :]`` (leading dimensions broadcast; ``weights`` sum to 1, per point).

    Parameters
    ----------
    src : ndarray, shape (..., n_points, 2)
        Source shapes.
    dst : ndarray, shape (..., n_points, 2)
        Target shapes (leading dimensions broadcast against ``src``).
    idx : array_like of int, optional
        Indices of the points to fit on; None uses all points.
    weights : ndarray, shape (len(idx),), optional
        Per-point weights summing to 1; None weighs points equally.

    Returns
    -------
    z : ndarray of complex, shape (...)
        Scale times rotation, ``s·e^{iθ}``.
    c_src : ndarray, shape (..., 1, 2)
        (Weighted) centroid of the fitted source points.
    c_dst : ndarray, shape (..., 1, 2)
        (Weighted) centroid of the fitted target points.

    Raises
    ------
    ShapeError
        The fitted source points coincide.
    """
    a = src if idx is None else src[..., idx, :]
    b = dst if idx is None else dst[..., idx, :]
    if weights is None:
        ca, cb = a.mean(axis=-2, keepdims=True), b.mean(axis=-2, keepdims=True)
    else:
        ca, cb = (weights @ a)[..., None, :], (weights @ b)[..., None, :]
    za = (a - ca) @ _COMPLEX
    zb = (b - cb) @ _COMPLEX
    w = 1.0 if weights is None else weights
    den = (w * (za.real ** 2 + za.imag ** 2)).sum(axis=-1)
    if np.any(den < 1e-18):
        raise ShapeError("cannot estimate a similarity from coincident points")
    return (w * np.conj(za) * zb).sum(axis=-1) / den, ca, cb


def apply_similarity(points: np.ndarray, z: np.ndarray, c_src: np.ndarray, c_dst: np.ndarray) -> np.ndarray:
    """Apply parameters from :func:`similarity_params` to ``points`` (same leading dimensions).

    Parameters
    ----------
    points : ndarray, shape (..., n, 2)
        Points to move.
    z : ndarray of complex, shape (...)
        Scale and rotation from :func:`similarity_params`.
    c_src : ndarray, shape (..., 1, 2)
        Source centroid from :func:`similarity_params`.
    c_dst : ndarray, shape (..., 1, 2)
        Target centroid from :func:`similarity_params`.

    Returns
    -------
    ndarray, shape (..., n, 2)
        ``z·(points − c_src) + c_dst``.
    """
    zp = np.asarray(z)[..., None] * ((points - c_src) @ _COMPLEX)
    return np.stack([zp.real, zp.imag], axis=-1) + c_dst


def align_batch(src: np.ndarray, dst: np.ndarray, idx: ArrayLike | None = None) -> np.ndarray:
    """``src`` shapes ``(..., n, 2)`` moved onto ``dst`` by the similarity estimated on points ``idx`` (all: None).

    Parameters
    ----------
    src : ndarray, shape (..., n_points, 2)
        Shapes to move.
    dst : ndarray, shape (..., n_points, 2)
        Target shapes (broadcast against ``src``).
    idx : array_like of int, optional
        Points the similarity is estimated on; None uses all.

    Returns
    -------
    ndarray, shape (..., n_points, 2)
        All points of ``src`` after the similarity.

    Raises
    ------
    ShapeError
        The fitted source points coincide.
    """
    return apply_similarity(src, *similarity_params(src, dst, idx))


def normalise_shape(shape: np.ndarray) -> np.ndarray:
    """Centre a shape at the origin and scale it to unit Frobenius norm.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Landmarks, (x, y).

    Returns
    -------
    ndarray, shape (n_points, 2)
        The shape centred at (0, 0) with Frobenius norm 1.

    Raises
    ------
    ShapeError
        The shape is not a finite ``(n, 2)`` array, or all its points coincide.
    """
    shape = check_shape(shape)
    centred = shape - shape.mean(axis=0)
    norm = np.linalg.norm(centred)
    if norm < 1e-12:
        raise ShapeError("cannot normalise a shape whose points coincide")
    return centred / norm


def align(shape: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``shape`` moved onto ``reference`` by the best similarity transform.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Shape to move.
    reference : ndarray, shape (n_points, 2)
        Shape to move onto.
    weights : ndarray, shape (n_points,), optional
        Non-negative per-point weights; None weighs all points equally.

    Returns
    -------
    ndarray, shape (n_points, 2)
        ``shape`` after the least-squares similarity onto ``reference``.

    Raises
    ------
    ShapeError
        As :meth:`SimilarityTransform.estimate`.
    """
    return SimilarityTransform.estimate(shape, reference, weights)(shape)


@dataclass(frozen=True)
class ProcrustesResult:
    """Outcome of generalised Procrustes analysis: aligned shapes, mean shape and per-shape transforms."""

    aligned: np.ndarray  # (n_shapes, n_points, 2) in the mean's frame
    mean: np.ndarray  # (n_points, 2), centred, unit norm
    transforms: tuple[SimilarityTransform, ...]  # original → aligned
    n_iterations: int


def generalised_procrustes(shapes: np.ndarray, *, tol: float = 1e-10, max_iter: int = 100) -> ProcrustesResult:
    """Align shapes to their iteratively re-estimated mean (centred, unit norm; rotation fixed by the first shape).

    Parameters
    ----------
    shapes : ndarray, shape (n_shapes, n_points, 2)
        Shapes to align, (x, y).
    tol : float, default 1e-10
        Stop when the mean moves less than this (Frobenius norm, unit-norm frame).
    max_iter : int, default 100
        Most mean re-estimations.

    Returns
    -------
    ProcrustesResult
        Aligned shapes, their mean (centred, unit norm), per-shape transforms and the iterations used.

    Raises
    ------
    ShapeError
        Not a finite ``(n_shapes, n_points, 2)`` array, or a shape whose points coincide.
    """
    try:
        shapes = np.asarray(shapes, dtype=float)
    except (TypeError, ValueError):
        raise ShapeError("shapes for Procrustes alignment are not a numeric array") from None
    if shapes.ndim != 3 or shapes.shape[2] != 2 or len(shapes) < 1:
        raise ShapeError(f"expected (n_shapes, n_points, 2) shapes, got {shapes.shape}")
    if not np.isfinite(shapes).all():
        raise ShapeError("shapes for Procrustes alignment contain NaN or inf")
    mean = normalise_shape(shapes[0])
    aligned = shapes.copy()
    it = 0
    for it in range(1, max_iter + 1):
        aligned = align_batch(shapes, mean)
        new_mean = aligned.mean(axis=0)
        # Re-anchor the new mean to the old: fixes rotation drift, then unit norm.
        new_mean = normalise_shape(align(new_mean, mean))
        change = np.linalg.norm(new_mean - mean)
        mean = new_mean
        if change < tol:
            break
    # The final transforms in one batched estimate (a per-shape loop cost seconds for 10⁴ shapes).
    z, ca, cb = similarity_params(shapes, np.broadcast_to(mean, shapes.shape))
    aligned = apply_similarity(shapes, z, ca, cb)
    t = (cb[:, 0] @ _COMPLEX) - z * (ca[:, 0] @ _COMPLEX)
    transforms = tuple(SimilarityTransform(float(abs(zk)), float(np.angle(zk)), (float(tk.real), float(tk.imag)))
                       for zk, tk in zip(z, t))
    return ProcrustesResult(aligned, mean, transforms, it)
