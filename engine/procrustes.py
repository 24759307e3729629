"""Similarity transforms and generalised Procrustes alignment of landmark shapes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.errors import ShapeError
from engine.validation import check_shape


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
        """Least-squares similarity mapping ``src`` onto ``dst`` (Umeyama), optionally weighted per point."""
        src = check_shape(src, what="source points")
        dst = check_shape(dst, len(src), what="target points")
        w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(src),) or (w < 0).any() or w.sum() <= 0:
            raise ShapeError("weights must be non-negative, one per point, not all zero")
        w = w / w.sum()
        mu_s, mu_d = w @ src, w @ dst
        a, b = src - mu_s, dst - mu_d
        var_s = float(w @ (a ** 2).sum(axis=1))
        if var_s < 1e-18:
            raise ShapeError("cannot estimate a similarity from coincident points")
        # Complex-number form: b ≈ z·a with z = s·e^{iθ}.
        za = a[:, 0] + 1j * a[:, 1]
        zb = b[:, 0] + 1j * b[:, 1]
        z = (w * np.conj(za) * zb).sum() / var_s
        scale, rotation = float(abs(z)), float(np.angle(z))
        if scale < 1e-12:
            raise ShapeError("degenerate similarity (scale 0)")
        t = mu_d - scale * _rot(rotation) @ mu_s
        return cls(scale, rotation, (float(t[0]), float(t[1])))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Apply the transform to ``(n, 2)`` points."""
        pts = np.asarray(points, dtype=float)
        return self.scale * pts @ _rot(self.rotation).T + np.asarray(self.translation)

    def inverse(self) -> "SimilarityTransform":
        """The inverse transform."""
        s = 1.0 / self.scale
        t = -s * _rot(-self.rotation) @ np.asarray(self.translation)
        return SimilarityTransform(s, -self.rotation, (float(t[0]), float(t[1])))

    def compose(self, other: "SimilarityTransform") -> "SimilarityTransform":
        """``self ∘ other`` (apply ``other`` first)."""
        t = self(np.asarray([other.translation]))[0]
        return SimilarityTransform(self.scale * other.scale, self.rotation + other.rotation, (float(t[0]), float(t[1])))


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def normalise_shape(shape: np.ndarray) -> np.ndarray:
    """Centre a shape at the origin and scale it to unit Frobenius norm."""
    centred = shape - shape.mean(axis=0)
    norm = np.linalg.norm(centred)
    if norm < 1e-12:
        raise ShapeError("cannot normalise a shape whose points coincide")
    return centred / norm


def align(shape: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``shape`` moved onto ``reference`` by the best similarity transform."""
    return SimilarityTransform.estimate(shape, reference, weights)(shape)


@dataclass(frozen=True)
class ProcrustesResult:
    """Outcome of generalised Procrustes analysis: aligned shapes, mean shape and per-shape transforms."""

    aligned: np.ndarray  # (n_shapes, n_points, 2) in the mean's frame
    mean: np.ndarray  # (n_points, 2), centred, unit norm
    transforms: tuple[SimilarityTransform, ...]  # original → aligned
    n_iterations: int


def _align_all(shapes: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Every shape of ``(k, n, 2)`` moved onto ``target`` by its least-squares similarity (vectorised Umeyama)."""
    c = np.array([1.0, 1j])
    za = (shapes - shapes.mean(axis=1, keepdims=True)) @ c
    zt = (target - target.mean(axis=0)) @ c
    var = (np.abs(za) ** 2).sum(axis=1)
    if (var < 1e-18).any():
        raise ShapeError("cannot estimate a similarity from coincident points")
    moved = ((np.conj(za) @ zt) / var)[:, None] * za
    return np.stack([moved.real, moved.imag], axis=-1) + target.mean(axis=0)


def generalised_procrustes(shapes: np.ndarray, *, tol: float = 1e-10, max_iter: int = 100) -> ProcrustesResult:
    """Align shapes to their iteratively re-estimated mean (centred, unit norm; rotation fixed by the first shape)."""
    shapes = np.asarray(shapes, dtype=float)
    if shapes.ndim != 3 or shapes.shape[2] != 2 or len(shapes) < 1:
        raise ShapeError(f"expected (n_shapes, n_points, 2) shapes, got {shapes.shape}")
    if not np.isfinite(shapes).all():
        raise ShapeError("shapes for Procrustes alignment contain NaN or inf")
    mean = normalise_shape(shapes[0])
    aligned = shapes.copy()
    it = 0
    for it in range(1, max_iter + 1):
        aligned = _align_all(shapes, mean)
        new_mean = aligned.mean(axis=0)
        # Re-anchor the new mean to the old: fixes rotation drift, then unit norm.
        new_mean = normalise_shape(align(new_mean, mean))
        change = np.linalg.norm(new_mean - mean)
        mean = new_mean
        if change < tol:
            break
    transforms = [SimilarityTransform.estimate(s, mean) for s in shapes]
    aligned = np.stack([t(s) for t, s in zip(transforms, shapes)])
    return ProcrustesResult(aligned, mean, tuple(transforms), it)
