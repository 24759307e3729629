"""Point distribution model (Cootes 1995): PCA of Procrustes-aligned shapes, ``x = x̄ + P b``, ``|b_j| ≤ 3√λ_j``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.constants import PDM_CLAMP_SIGMAS, PDM_VARIANCE_KEPT
from engine.errors import ModelError, ShapeError
from engine.files.model_io import load_model, require, require_spread, save_model
from engine.shapes.procrustes import (SimilarityTransform, _check_weights, apply_similarity, generalised_procrustes,
                               similarity_params)
from engine.shapes.validation import check_shape

KIND = "pdm"


@dataclass(frozen=True, eq=False)
class PDMFit:
    """A shape (or batch) projected onto a PDM: parameters, the constrained shape in the input frame and the pose
    ``p ↦ z·(p − c_model) + c_shape`` (complex ``z``: scale and rotation) from the model frame to the input frame."""

    b: np.ndarray  # (n_modes,) or (N, n_modes)
    shape: np.ndarray  # (n_points, 2) or (N, n_points, 2)
    z: complex | np.ndarray
    c_model: complex | np.ndarray
    c_shape: complex | np.ndarray

    @property
    def pose(self) -> SimilarityTransform:
        """Model → input frame of a single fit, as a :class:`SimilarityTransform`."""
        if np.ndim(self.z):
            raise ShapeError("a batch fit has one pose per shape; use z, c_model and c_shape")
        z, cm, cs = complex(self.z), complex(self.c_model), complex(self.c_shape)
        t = cs - z * cm
        return SimilarityTransform(abs(z), float(np.angle(z)), (t.real, t.imag))


def check_shapes(shapes, n_points: int) -> np.ndarray:
    """One ``(n, 2)`` shape or a batch ``(N, n, 2)`` as float64, finite, ``n_points`` each, or :class:`ShapeError`.

    Parameters
    ----------
    shapes : array_like, shape (n_points, 2) or (N, n_points, 2)
        One shape or a batch, (x, y).
    n_points : int
        Landmarks each shape must have.

    Returns
    -------
    ndarray of float64
        ``shapes`` as an array of the same shape.

    Raises
    ------
    ShapeError
        Not numeric, the wrong shape or point count, or NaN/inf.
    """
    try:
        arr = np.asarray(shapes, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError("shape is not a numeric array") from None
    if arr.ndim == 2:
        return check_shape(arr, n_points)
    if arr.ndim != 3 or arr.shape[1:] != (n_points, 2):
        raise ShapeError(f"expected a ({n_points}, 2) shape or a batch of them, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ShapeError("shapes contain NaN or infinite coordinates")
    return arr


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
        """Train on ``(n_shapes, n_points, 2)`` shapes: GPA, then PCA keeping ``variance_kept`` of the variance.

        Parameters
        ----------
        shapes : ndarray, shape (n_shapes, n_points, 2)
            Training shapes in any pose, (x, y); at least two.
        variance_kept : float, default PDM_VARIANCE_KEPT (0.98)
            Fraction of the variance to keep: the fewest modes that explain at least this much.
        scheme : str, default ""
            Name of the landmark scheme, stored with the model.
        max_modes : int, optional
            Most modes to keep; None: as many as ``variance_kept`` needs.

        Returns
        -------
        PointDistributionModel
            The trained model.

        Raises
        ------
        ShapeError
            Fewer than two shapes, not ``(n_shapes, n_points, 2)``, non-finite or degenerate shapes.
        """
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
        """Shape in the model frame for parameters ``b``: ``x̄ + P b``.

        Parameters
        ----------
        b : ndarray, shape (n_modes,), optional
            Shape parameters; None gives the mean shape.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The shape in the model frame (centred, about unit norm).

        Raises
        ------
        ShapeError
            ``b`` is not ``n_modes`` numbers.
        """
        x = self.mean.reshape(-1)
        if b is not None:
            x = x + self.components @ self._check_params(b)
        return x.reshape(-1, 2)

    def params_at(self, sigmas: np.ndarray) -> np.ndarray:
        """Parameters ``b_j = s_j·√λ_j`` of the shape ``s_j`` standard deviations along each of the first
        ``len(sigmas)`` modes (the other modes at 0).

        Parameters
        ----------
        sigmas : array_like of float
            Position along each leading mode, in standard deviations; at most ``n_modes`` values.

        Returns
        -------
        ndarray, shape (n_modes,)
            Parameters ``b``.

        Raises
        ------
        ShapeError
            More positions than the model has modes.
        """
        s = np.asarray(sigmas, dtype=float).reshape(-1)
        if len(s) > self.n_modes:
            raise ShapeError(f"{len(s)} mode positions given, the model has {self.n_modes} modes")
        b = np.zeros(self.n_modes)
        b[:len(s)] = s * np.sqrt(self.eigenvalues[:len(s)])
        return b

    def _check_params(self, b, *, batch: bool = False) -> np.ndarray:
        """``b`` as a float array of ``n_modes`` parameters (rows of them with ``batch``), or :class:`ShapeError`."""
        try:
            b = np.asarray(b, dtype=float)
        except (TypeError, ValueError):
            raise ShapeError("shape parameters must be numbers") from None
        if b.shape[-1:] != (self.n_modes,) or b.ndim > (2 if batch else 1):
            raise ShapeError(f"expected {self.n_modes} shape parameters, got {b.shape}")
        return b

    def project(self, shape_in_model_frame: np.ndarray) -> np.ndarray:
        """Parameters ``b = Pᵀ (x − x̄)`` of a shape already in the model frame.

        Parameters
        ----------
        shape_in_model_frame : ndarray, shape (n_points, 2)
            A shape already aligned into the model frame.

        Returns
        -------
        ndarray, shape (n_modes,)
            Parameters ``b``, unclamped.

        Raises
        ------
        ShapeError
            Wrong point count or non-finite coordinates.
        """
        x = check_shape(shape_in_model_frame, self.n_points).reshape(-1)
        return self.components.T @ (x - self.mean.reshape(-1))

    # -- the one projection onto the model: tangent-space parameters, limits, clamps, weighted fits -----------------

    def limits(self, sigmas: float = PDM_CLAMP_SIGMAS, *, at_least: np.ndarray | None = None) -> np.ndarray:
        """Per-mode limits ``sigmas·√λ_j``, each widened to ``at_least[j]`` where that is larger.

        Parameters
        ----------
        sigmas : float
            Limit in standard deviations of each mode (``inf``: no limit).
        at_least : array of shape (n_modes,) or (N, n_modes), optional
            Smallest acceptable limit per mode, e.g. a face's own ``|b_j|`` so it is never clamped below itself
            (one row per shape of a batch).

        Returns
        -------
        numpy.ndarray
            ``(n_modes,)`` (or ``(N, n_modes)``) non-negative limits.
        """
        lim = sigmas * np.sqrt(self.eigenvalues)
        return lim if at_least is None else np.maximum(lim, np.abs(self._check_params(at_least, batch=True)))

    def clamp(self, b: np.ndarray, sigmas: float = PDM_CLAMP_SIGMAS, *, limits: np.ndarray | None = None) -> np.ndarray:
        """Clamp each ``b_j`` to ``±limits_j`` (default ``±sigmas·√λ_j``).

        Parameters
        ----------
        b : ndarray, shape (n_modes,)
            Shape parameters.
        sigmas : float, default PDM_CLAMP_SIGMAS (3)
            Limit in standard deviations, used when ``limits`` is None.
        limits : ndarray, shape (n_modes,), optional
            Per-mode limits (:meth:`limits`).

        Returns
        -------
        ndarray, shape (n_modes,)
            The clamped parameters.

        Raises
        ------
        ShapeError
            ``b`` is not ``n_modes`` numbers.
        """
        lim = self.limits(sigmas) if limits is None else limits
        return np.clip(self._check_params(b), -lim, lim)

    def tangent_params(self, shapes: np.ndarray) -> np.ndarray:
        """Parameters of shapes ``(n, 2)`` or ``(N, n, 2)`` in any pose: Cootes' tangent-space projection
        ``b = Pᵀ (y / (y·x̄) − x̄)`` of each shape ``y`` aligned onto the mean by one similarity (all points).

        Parameters
        ----------
        shapes : array of shape (n_points, 2) or (N, n_points, 2)
            Shapes in any frame (image pixels or model frame).

        Returns
        -------
        numpy.ndarray
            ``(n_modes,)`` or ``(N, n_modes)`` parameters. The components are orthogonal to ``x̄``, its rotation
            and translations, so a change of ``b`` made here survives re-alignment.
        """
        return self._tangent(self._aligned(shapes)[0])

    def clamp_shape(self, shapes: np.ndarray, *, limits: np.ndarray | None = None,
                    sigmas: float = PDM_CLAMP_SIGMAS) -> np.ndarray:
        """Move only the parameters beyond ``±limits`` back to the limit, keeping the rest of each shape (its
        residual detail outside the model included); a shape within the limits comes back unchanged (the same
        array).

        Parameters
        ----------
        shapes : array of shape (n_points, 2) or (N, n_points, 2)
            Shapes in any frame.
        limits : array of shape (n_modes,) or (N, n_modes), optional
            Per-mode limits (:meth:`limits`; one row per shape of a batch); default ``sigmas·√λ_j``.
        sigmas : float
            Used when ``limits`` is not given.

        Returns
        -------
        numpy.ndarray
            The clamped shapes, in the input frame; in a batch, each shape within its limits stays exactly as given.
        """
        yp, params = self._aligned(shapes)
        k = np.einsum("...i,i->...", yp, self.mean.reshape(-1))  # b is measured on yp / k, as the PDM was trained
        b = self._tangent(yp)
        lim = self.limits(sigmas) if limits is None else limits
        bc = np.clip(b, -lim, lim)
        changed = (b != bc).any(axis=-1)
        if not changed.any():
            return shapes
        yp = (yp + k[..., None] * ((bc - b) @ self.components.T)).reshape(np.shape(shapes))
        z, ca, cb = params
        return np.where(changed[..., None, None], apply_similarity(yp, 1.0 / z, cb, ca), shapes)

    def fit(self, shapes: np.ndarray, weights: np.ndarray | None = None, *,
            pins: tuple[np.ndarray, np.ndarray] | None = None, pin_weight: float = 1.0, n_iter: int = 5,
            sigmas: float = PDM_CLAMP_SIGMAS, limits: np.ndarray | None = None, prior: float = 1e-6) -> "PDMFit":
        """The plausible shape nearest each of ``shapes``: alternately the pose (model → shape, weighted
        similarity) and clamped tangent-space parameters ``b``, ``n_iter`` times.

        Parameters
        ----------
        shapes : array of shape (n_points, 2) or (N, n_points, 2)
            Shapes in any frame (image pixels, face frame).
        weights : array of shape (n_points,), optional
            Per-point weights (0 ignores a point); a weighted fit solves ``b`` by weighted least squares with a
            Gaussian prior ``prior·Σ b_j²/λ_j`` (weights scaled to mean 1), an unweighted one projects.
        pins : (indices, points), optional
            Points held in place: set to ``points`` (in the shapes' frame), weighted ``pin_weight`` in the fit and
            reset exactly in the returned shape.
        pin_weight : float
            Weight of a pinned point relative to weight 1.
        n_iter : int
            Pose / parameter alternations.
        sigmas, limits
            Clamp of ``b``: ``±limits`` per mode (:meth:`limits`), default ``±sigmas·√λ_j``.
        prior : float
            Weight of the prior on ``b`` in weighted fits, in model-frame units.

        Returns
        -------
        PDMFit
            Parameters, the constrained shape(s) in the input frame and the model → input pose.
        """
        X = check_shapes(shapes, self.n_points)
        single = X.ndim == 2
        if single:
            X = X[None]
        n_shapes, n = X.shape[:2]
        if pins is not None:
            idx, xy = np.asarray(pins[0], dtype=int), np.asarray(pins[1], dtype=float)
            X = X.copy()
            X[:, idx] = xy
            w = np.ones(n) if weights is None else np.array(weights, dtype=float)
            w[idx] = pin_weight
        else:
            w = None if weights is None else np.asarray(weights, dtype=float)
        weighted = w is not None
        w = np.full(n, 1.0 / n) if w is None else _check_weights(w, n)
        P, mean = self.components, self.mean.reshape(-1)
        lim = self.limits(sigmas) if limits is None else limits
        zx = X[..., 0] + 1j * X[..., 1]
        mux = zx @ w
        b = np.zeros((n_shapes, self.n_modes))
        if weighted:
            w2 = np.repeat(w * n, 2)
            gram = P.T @ (w2[:, None] * P) + prior * np.diag(1.0 / np.maximum(self.eigenvalues, 1e-12))
        for it in range(n_iter + 1):
            m = (mean + b @ P.T).reshape(n_shapes, n, 2)
            zm = m[..., 0] + 1j * m[..., 1]
            mum = zm @ w
            dm = zm - mum[:, None]
            a = ((w * np.conj(dm)) * (zx - mux[:, None])).sum(axis=1) / (w * np.abs(dm) ** 2).sum(axis=1)
            if it == 0 and np.any(np.abs(a) < 1e-12):
                raise ShapeError("cannot fit the shape model to a degenerate shape (its points coincide)")
            if it == n_iter:
                break
            y = (zx - mux[:, None]) / a[:, None] + mum[:, None]  # the shapes in the model frame
            yf = np.stack([y.real, y.imag], axis=-1).reshape(n_shapes, -1)
            r = yf / (yf @ mean)[:, None] - mean  # tangent-space projection
            b = r @ P if not weighted else np.linalg.solve(gram, P.T @ (w2[:, None] * r.T)).T
            b = np.clip(b, -lim, lim)
        out = a[:, None] * (zm - mum[:, None]) + mux[:, None]
        res = np.stack([out.real, out.imag], axis=-1)
        if pins is not None:
            res[:, idx] = xy
        if single:
            return PDMFit(b[0], res[0], a[0], mum[0], mux[0])
        return PDMFit(b, res, a, mum, mux)

    def constrain(self, shapes: np.ndarray, weights: np.ndarray | None = None, **options) -> np.ndarray:
        """The nearest plausible shape(s): :meth:`fit`'s shape (options as there).

        Parameters
        ----------
        shapes : ndarray, shape (n_points, 2) or (N, n_points, 2)
            Shapes in any frame.
        weights : ndarray, shape (n_points,), optional
            Per-point weights; None: unweighted projection.
        **options
            Keyword options of :meth:`fit` (``pins``, ``pin_weight``, ``n_iter``, ``sigmas``, ``limits``, ``prior``).

        Returns
        -------
        ndarray, shape like ``shapes``
            The constrained shape(s) in the input frame.

        Raises
        ------
        ShapeError
            Malformed or degenerate shapes, or bad weights.
        """
        return self.fit(shapes, weights, **options).shape

    def _aligned(self, shapes):
        """Shapes aligned onto the mean (flattened ``(…, 2n)``) and the similarity parameters used."""
        X = check_shapes(shapes, self.n_points)
        params = similarity_params(X, self.mean)
        return apply_similarity(X, *params).reshape(*X.shape[:-2], -1), params

    def _tangent(self, aligned: np.ndarray) -> np.ndarray:
        mean = self.mean.reshape(-1)
        k = np.einsum("...i,i->...", aligned, mean)
        return (aligned / k[..., None] - mean) @ self.components

    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model.

        Parameters
        ----------
        path : str or Path
            File to write (atomically).
        """
        save_model(path, KIND, {"scheme": self.scheme, "n_points": self.n_points, "n_modes": self.n_modes},
                   {"mean": self.mean, "components": self.components, "eigenvalues": self.eigenvalues})

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "PointDistributionModel":
        """Load a model saved by :meth:`save`.

        Parameters
        ----------
        path : str or Path
            A file written by :meth:`save`.
        scheme : str, optional
            Scheme name the model must be for; None accepts any.

        Returns
        -------
        PointDistributionModel
            The model.

        Raises
        ------
        ModelError
            Missing, foreign, corrupt or tampered file, wrong format version, kind or scheme.
        """
        meta, arrays = load_model(path, KIND, scheme=scheme, members=("mean", "components", "eigenvalues"))
        return cls.from_arrays(arrays, meta, path)

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict, path="<model>", prefix: str = "") -> "PointDistributionModel":
        """Rebuild from arrays (``prefix`` lets other models embed a PDM).

        Parameters
        ----------
        arrays : dict of str to ndarray
            Arrays of a loaded model file.
        meta : dict
            Its metadata record (``scheme`` is read).
        path : str or Path, default "<model>"
            Name used in error messages.
        prefix : str, default ""
            Prefix of the PDM's array names inside ``arrays``.

        Returns
        -------
        PointDistributionModel
            The model.

        Raises
        ------
        ModelError
            Missing, misshapen or non-finite arrays, negative eigenvalues, or a mean shape whose points coincide.
        """
        mean = require(arrays, path, prefix + "mean", (None, 2))
        n = mean.shape[0]
        comps = require(arrays, path, prefix + "components", (2 * n, None))
        lam = require(arrays, path, prefix + "eigenvalues", (comps.shape[1],))
        if (lam < 0).any():
            raise ModelError(f"{path}: negative eigenvalues (tampered or corrupt)")
        require_spread(mean, path, f"{prefix}mean shape points")
        return cls(mean, comps, lam, str(meta.get("scheme", "")))

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for embedding in another model file.

        Parameters
        ----------
        prefix : str, default ""
            Prefix for the array names (read back by :meth:`from_arrays` with the same prefix).

        Returns
        -------
        dict of str to ndarray
            ``mean``, ``components`` and ``eigenvalues`` under their prefixed names.
        """
        return {prefix + "mean": self.mean, prefix + "components": self.components, prefix + "eigenvalues": self.eigenvalues}
