"""Point distribution model (Cootes 1995): PCA of Procrustes-aligned shapes, ``x = x̄ + P b``, ``|b_j| ≤ 3√λ_j``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.constants import PDM_CLAMP_SIGMAS, PDM_VARIANCE_KEPT
from engine.errors import ModelError, ShapeError
from engine.model_io import load_model, require, save_model
from engine.procrustes import SimilarityTransform, generalised_procrustes
from engine.validation import check_shape

KIND = "pdm"


@dataclass(frozen=True, eq=False)
class PointDistributionModel:
    """Mean shape (model frame: centred, unit norm), modes ``P`` (2n × k, orthonormal) and their variances λ."""

    mean: np.ndarray  # (n_points, 2)
    components: np.ndarray  # (2 n_points, n_modes), columns orthonormal; x = x̄ + P b with x flattened (x0,y0,x1,…)
    eigenvalues: np.ndarray  # (n_modes,)
    scheme: str = ""

    @property
    def n_points(self) -> int:
        """Number of landmarks."""
        return self.mean.shape[0]

    @property
    def n_modes(self) -> int:
        """Number of retained modes."""
        return self.components.shape[1]

    @classmethod
    def from_shapes(cls, shapes: np.ndarray, *, variance_kept: float = PDM_VARIANCE_KEPT, scheme: str = "",
                    max_modes: int | None = None) -> "PointDistributionModel":
        """Train on ``(n_shapes, n_points, 2)`` shapes: GPA, then PCA keeping ``variance_kept`` of the variance."""
        try:
            shapes = np.asarray(shapes, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError("training shapes are not a numeric array") from None
        if shapes.ndim != 3 or len(shapes) < 2:
            raise ShapeError("a point distribution model needs at least two shapes")
        gpa = generalised_procrustes(shapes)
        # Project into the tangent space of the mean (Cootes): scale each aligned shape so x·x̄ = 1.
        mean_flat = gpa.mean.reshape(-1)
        flat = gpa.aligned.reshape(len(shapes), -1)
        flat = flat / (flat @ mean_flat)[:, None]
        centred = flat - mean_flat
        _, s, vt = np.linalg.svd(centred, full_matrices=False)
        lam = s ** 2 / max(len(shapes) - 1, 1)
        total = lam.sum()
        if total <= 0:
            n_modes = 0
        else:
            n_modes = int(np.searchsorted(np.cumsum(lam) / total, variance_kept - 1e-12) + 1)
            n_modes = min(n_modes, int((lam > 1e-14 * total).sum()))
        if max_modes is not None:
            n_modes = min(n_modes, max_modes)
        return cls(gpa.mean.copy(), vt[:n_modes].T.copy(), lam[:n_modes].copy(), scheme)

    def instance(self, b: np.ndarray | None = None) -> np.ndarray:
        """Shape in the model frame for parameters ``b``: ``x̄ + P b``."""
        x = self.mean.reshape(-1)
        if b is not None:
            x = x + self.components @ self._check_params(b)
        return x.reshape(-1, 2)

    def _check_params(self, b) -> np.ndarray:
        """``b`` as a float array of ``n_modes`` parameters, or :class:`ShapeError`."""
        try:
            b = np.asarray(b, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError("shape parameters must be numbers") from None
        if b.shape != (self.n_modes,):
            raise ShapeError(f"expected {self.n_modes} shape parameters, got {b.shape}")
        return b

    def project(self, shape_in_model_frame: np.ndarray) -> np.ndarray:
        """Parameters ``b = Pᵀ (x − x̄)`` of a shape already in the model frame."""
        x = check_shape(shape_in_model_frame, self.n_points).reshape(-1)
        return self.components.T @ (x - self.mean.reshape(-1))

    def clamp(self, b: np.ndarray, sigmas: float = PDM_CLAMP_SIGMAS) -> np.ndarray:
        """Clamp each ``b_j`` to ``±sigmas·√λ_j``."""
        lim = sigmas * np.sqrt(self.eigenvalues)
        return np.clip(self._check_params(b), -lim, lim)

    def fit(self, shape: np.ndarray, weights: np.ndarray | None = None, *, n_iter: int = 5,
            sigmas: float = PDM_CLAMP_SIGMAS) -> tuple[np.ndarray, SimilarityTransform]:
        """Pose and clamped parameters best matching an image-frame shape: returns (b, model→image transform)."""
        shape = check_shape(shape, self.n_points)
        b = np.zeros(self.n_modes)
        pose = SimilarityTransform.estimate(self.instance(b), shape, weights)
        for _ in range(n_iter):
            pose = SimilarityTransform.estimate(self.instance(b), shape, weights)
            y = pose.inverse()(shape)
            y = y / float(y.reshape(-1) @ self.mean.reshape(-1))  # tangent-space projection
            if weights is None:
                b = self.project(y)
            else:
                b = self._weighted_project(y, np.asarray(weights, dtype=float))
            b = self.clamp(b, sigmas)
        pose = SimilarityTransform.estimate(self.instance(b), shape, weights)
        return b, pose

    def _weighted_project(self, y: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted least-squares parameters (points with weight 0 are ignored), mildly regularised."""
        w2 = np.repeat(weights, 2)
        P = self.components
        r = y.reshape(-1) - self.mean.reshape(-1)
        A = P.T @ (w2[:, None] * P) + 1e-6 * np.diag(1.0 / np.maximum(self.eigenvalues, 1e-12)) * w2.mean()
        return np.linalg.solve(A, P.T @ (w2 * r))

    def constrain(self, shape: np.ndarray, weights: np.ndarray | None = None,
                  sigmas: float = PDM_CLAMP_SIGMAS) -> np.ndarray:
        """The nearest plausible shape: fit pose and ``b``, clamp, rebuild in the image frame."""
        b, pose = self.fit(shape, weights, sigmas=sigmas)
        return pose(self.instance(b))

    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model."""
        save_model(path, KIND, {"scheme": self.scheme, "n_points": self.n_points, "n_modes": self.n_modes},
                   {"mean": self.mean, "components": self.components, "eigenvalues": self.eigenvalues})

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "PointDistributionModel":
        """Load a model saved by :meth:`save`."""
        meta, arrays = load_model(path, KIND, scheme=scheme)
        return cls.from_arrays(arrays, meta, path)

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict, path="<model>", prefix: str = "") -> "PointDistributionModel":
        """Rebuild from arrays (``prefix`` lets other models embed a PDM)."""
        mean = require(arrays, path, prefix + "mean", (None, 2))
        n = mean.shape[0]
        comps = require(arrays, path, prefix + "components", (2 * n, None))
        lam = require(arrays, path, prefix + "eigenvalues", (comps.shape[1],))
        if (lam < 0).any():
            raise ModelError(f"{path}: negative eigenvalues (tampered or corrupt)")
        return cls(mean, comps, lam, str(meta.get("scheme", "")))

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for embedding in another model file."""
        return {prefix + "mean": self.mean, prefix + "components": self.components, prefix + "eigenvalues": self.eigenvalues}
