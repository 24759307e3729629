"""How sure a fit is of itself: a linear model of log NME on features of the finished fit, learnt on faces the
regression cascade never saw, and the probability that the fit failed (NME above the failure threshold) that follows
from it under a log-normal residual.

A model also states what it rests on (:class:`Support`): how many fits of how many faces, and, when its fits came
in groups (the fits of one face), how well it ranks the fits of faces left out of it (Spearman ρ of predicted
against true NME, fitted without each face's group, with a 95 % interval from the number of faces) — the residual
``sigma`` then is that out-of-group one too, so a model learnt on 20 faces says how unsure it is.

The features (:data:`FEATURES`) are computed by :mod:`engine.fitting.asm_fitting`; this module only holds the numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import erf, sqrt

import numpy as np

from engine.errors import ModelError
from engine.files.model_io import require

#: The fit's features, in the model's order (NaN-free: a feature that does not apply is 0 with its indicator 0).
FEATURES = (
    "log_quality",  # log mean profile distance of the final shape
    "log_residual",  # log mean move (frame px) the last cascade stage would still apply (sdm)
    "has_points",  # 1 when the detector gave five points
    "log_points_gap",  # log mean distance of the fit's eyes, nose tip, mouth corners from them / eye distance
    "log_plausibility",  # log mean b_j² / λ_j of the final shape
)
#: The NMEs the model learns from are capped here: a fit 200 % off is as failed as one 20 % off, and the linear
#: model should spend itself on the range where fits succeed or just fail (on the helen-train hold-out this kept
#: P(success) at 0.92 for fits that succeeded against 0.40 for those that failed; uncapped, 0.69 against 0.3).
CAP_NME = 0.2
#: Floor inside every log (the features' scale is eye distances and frame pixels).
LOG_FLOOR = 1e-3


def safe_log(v: float) -> float:
    """``log(max(v, LOG_FLOOR))``, 0 for NaN.

    Parameters
    ----------
    v : float
        A feature value.

    Returns
    -------
    float
        Its floored logarithm; 0.0 when ``v`` is NaN or infinite.
    """
    return float(np.log(max(float(v), LOG_FLOOR))) if np.isfinite(v) else 0.0


def _phi(z: float) -> float:
    return 0.5 * (1.0 + erf(z / sqrt(2.0)))


#: Folds over the groups (faces) when a model checks how it ranks the fits of faces it was not fitted on.
CHECK_FOLDS = 5


@dataclass(frozen=True)
class Support:
    """What a confidence model rests on: ``n_samples`` fits of ``n_faces`` faces, learnt from a hold-out
    (``n_folds`` 0) or ``n_folds``-fold cross-validated fits of the training faces; ``rank`` is the Spearman ρ
    between predicted and true NME on fits of faces the model was fitted without, ``rank_low``–``rank_high`` its
    95 % interval (Fisher z over the faces; NaN when unknown)."""

    n_samples: int
    n_faces: int
    n_folds: int = 0
    rank: float = float("nan")
    rank_low: float = float("nan")
    rank_high: float = float("nan")

    #: Below this many faces the words call the confidence a rough guide.
    FEW_FACES = 50

    def describe(self) -> str:
        """What it rests on, in words (no trailing full stop): the fits, held out or cross-validated, and how well it
        ranks fits of faces it was learnt without, e.g. "learnt from 240 5-fold cross-validated fits of 24 training
        faces, ranking fits of faces it never saw with ρ 0.69 (95 %: 0.39 to 0.86) — few faces: a rough guide"."""
        how = (f"{self.n_folds}-fold cross-validated fits of {self.n_faces} training faces" if self.n_folds
               else f"fits of {self.n_faces} held-out faces")
        text = f"learnt from {self.n_samples} {how}"
        if np.isfinite(self.rank):
            text += (f", ranking fits of faces it never saw with ρ {self.rank:.2f} (95 %: {self.rank_low:.2f} to "
                     f"{self.rank_high:.2f}){' — few faces: a rough guide' if self.n_faces < self.FEW_FACES else ''}")
        return text

    def to_array(self) -> np.ndarray:
        """``[n_samples, n_faces, n_folds, rank, rank_low, rank_high]`` as float64."""
        return np.array([self.n_samples, self.n_faces, self.n_folds, self.rank, self.rank_low, self.rank_high], float)

    @classmethod
    def from_array(cls, a: np.ndarray, path="<model>") -> "Support":
        """Rebuild from :meth:`to_array`, checking the counts and the ranks' range.

        Parameters
        ----------
        a : ndarray, shape (6,)
            As :meth:`to_array` wrote it.
        path : str or Path, default "<model>"
            The file, for error messages.

        Returns
        -------
        Support
            The counts and the ranking.

        Raises
        ------
        ModelError
            Counts that are not non-negative integers below 10⁹, or ranks outside [−1, 1] (NaN allowed).
        """
        n = a[:3]
        ranks = a[3:]
        if not np.isfinite(n).all() or (n < 0).any() or (n > 1e9).any() or (n != np.round(n)).any():
            raise ModelError(f"{path}: confidence support counts out of range")
        if (np.abs(ranks[np.isfinite(ranks)]) > 1).any() or np.isinf(ranks).any():
            raise ModelError(f"{path}: confidence ranking out of range")
        return cls(int(n[0]), int(n[1]), int(n[2]), float(ranks[0]), float(ranks[1]), float(ranks[2]))


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two equally long vectors (average ranks for ties; NaN if either is constant).

    Parameters
    ----------
    a, b : array_like, shape (N,)
        The paired values.

    Returns
    -------
    float
        The Pearson correlation of their ranks, in [−1, 1], or NaN.
    """
    from scipy.stats import rankdata

    ra, rb = rankdata(np.asarray(a, float)), rankdata(np.asarray(b, float))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = float(np.sqrt((ra ** 2).sum() * (rb ** 2).sum()))
    return float((ra * rb).sum() / den) if den > 0 else float("nan")


def _rank_interval(rho: float, n: int) -> tuple[float, float]:
    """The 95 % interval of a rank correlation over ``n`` independent units (Fisher z, SE 1.03/√(n−3))."""
    if not np.isfinite(rho) or n <= 3:
        return float("nan"), float("nan")
    z, half = float(np.arctanh(np.clip(rho, -0.999999, 0.999999))), 1.96 * 1.03 / sqrt(n - 3)
    return float(np.tanh(z - half)), float(np.tanh(z + half))


@dataclass(frozen=True, eq=False)
class ConfidenceModel:
    """``log NME ≈ w₀ + Σ w_k (f_k − μ_k) / s_k``; residual standard deviation ``sigma``."""

    weights: np.ndarray  # (1 + n_features,)
    mean: np.ndarray  # (n_features,)
    scale: np.ndarray  # (n_features,)
    sigma: float
    failure_nme: float = 0.10
    support: Support | None = None  # None: a model file from before supports were recorded

    @classmethod
    def fit(cls, features: np.ndarray, nme: np.ndarray, *, ridge: float = 1.0, failure_nme: float = 0.10,
            groups: np.ndarray | None = None, n_folds: int = 0) -> "ConfidenceModel":
        """Ridge least squares of ``log min(nme, CAP_NME)`` on standardised ``(N, n_features)`` features.

        With ``groups`` (one label per fit: the face it fitted), the model is also refitted without each of
        :data:`CHECK_FOLDS` folds of the groups and predicts the fits left out: their Spearman ρ against the true
        NMEs and its interval go into :attr:`support`, and ``sigma`` is the residual of those predictions (never
        smaller than the in-sample one).

        Parameters
        ----------
        features : array_like, shape (N, n_features)
            One row of :data:`FEATURES` per held-out fit; N at least twice the number of features.
        nme : array_like, shape (N,)
            Each fit's true NME (floored at :data:`LOG_FLOOR`, capped at :data:`CAP_NME`).
        ridge : float, default 1.0
            Ridge on the standardised weights (not on the intercept).
        failure_nme : float, default 0.10
            NME above which a fit counts as failed.
        groups : array_like, shape (N,), optional
            The face of each fit; None: every fit its own face, no ranking check.
        n_folds : int, default 0
            Recorded in :attr:`support`: the folds the training fits were cross-validated over (0: a hold-out).

        Returns
        -------
        ConfidenceModel
            Weights, the features' means and scales, the residual σ (at least 1e-3) and the support.

        Raises
        ------
        ValueError
            Features not ``(N, n_features)``, N not matching the NMEs, or too few fits.
        """
        X = np.asarray(features, float)
        y = np.log(np.clip(np.asarray(nme, float), LOG_FLOOR, CAP_NME))
        if X.ndim != 2 or X.shape[1] != len(FEATURES) or len(X) != len(y) or len(y) < 2 * len(FEATURES):
            raise ValueError(f"confidence needs (N ≥ {2 * len(FEATURES)}, {len(FEATURES)}) features and N NMEs")
        w, mean, scale = _ridge(X, y, ridge)
        sigma = float(np.sqrt(np.mean((_predict(X, w, mean, scale) - y) ** 2)))
        g = np.arange(len(y)) if groups is None else np.asarray(groups)
        if len(g) != len(y):
            raise ValueError("confidence groups: one per fit")
        faces = np.unique(g)
        support = Support(len(y), len(faces), int(n_folds))
        if groups is not None and len(faces) >= CHECK_FOLDS:
            fold = np.searchsorted(faces, g) % CHECK_FOLDS  # faces in their given order, dealt round the folds
            pred = np.empty_like(y)
            for k in range(CHECK_FOLDS):
                out = fold == k
                if out.all() or np.count_nonzero(~out) < 2 * len(FEATURES):
                    continue
                pred[out] = _predict(X[out], *_ridge(X[~out], y[~out], ridge))
            rho = spearman(pred, y)
            sigma = max(sigma, float(np.sqrt(np.mean((pred - y) ** 2))))
            support = Support(len(y), len(faces), int(n_folds), rho, *_rank_interval(rho, len(faces)))
        return cls(w, mean, scale, max(sigma, 1e-3), float(failure_nme), support)

    def predict_log_nme(self, features: np.ndarray) -> np.ndarray:
        """Predicted ``log NME`` for ``(N, n_features)`` (or one ``(n_features,)``) feature rows.

        Parameters
        ----------
        features : array_like, shape (N, n_features) or (n_features,)
            Feature rows in :data:`FEATURES` order.

        Returns
        -------
        ndarray, shape (N,), or float
            ``w₀ + Σ w_k (f_k − μ_k) / s_k`` per row.
        """
        X = np.asarray(features, float)
        return self.weights[0] + ((X - self.mean) / self.scale) @ self.weights[1:]

    def assess(self, features: np.ndarray) -> tuple[float, float]:
        """(predicted NME, probability that the fit succeeded: NME ≤ ``failure_nme``) of one fit.

        Parameters
        ----------
        features : array_like, shape (n_features,)
            The fit's features in :data:`FEATURES` order.

        Returns
        -------
        predicted_nme : float
            ``exp`` of the predicted log NME.
        p_success : float
            ``Φ((log failure_nme − predicted log NME) / sigma)``, in [0, 1].
        """
        z = float(self.predict_log_nme(np.asarray(features, float).reshape(-1)))
        return float(np.exp(z)), _phi((np.log(self.failure_nme) - z) / self.sigma)

    def to_arrays(self, prefix: str = "conf_") -> dict[str, np.ndarray]:
        """Arrays for a model file.

        Parameters
        ----------
        prefix : str, default "conf_"
            Put before each array name.

        Returns
        -------
        dict of str to ndarray
            ``weights``, ``mean``, ``scale`` and ``sigma_failure`` (sigma, failure_nme), prefixed.
        """
        out = {prefix + "weights": self.weights, prefix + "mean": self.mean, prefix + "scale": self.scale,
               prefix + "sigma_failure": np.array([self.sigma, self.failure_nme])}
        if self.support is not None:
            out[prefix + "support"] = self.support.to_array()
        return out

    @classmethod
    def from_arrays(cls, arrays: dict, path="<model>", prefix: str = "conf_") -> "ConfidenceModel | None":
        """Rebuild from model-file arrays (None when the file has none), checking shapes and values.

        Parameters
        ----------
        arrays : dict of str to ndarray
            Arrays of a loaded model file.
        path : str or Path, default "<model>"
            The file, for error messages.
        prefix : str, default "conf_"
            As given to :meth:`to_arrays`.

        Returns
        -------
        ConfidenceModel or None
            The model; None when the file has no ``weights`` array under ``prefix``.

        Raises
        ------
        ModelError
            A missing, non-numeric, non-finite or misshaped array, a scale that is not positive, sigma
            outside (0, 100), failure_nme outside (0, 10), or a support out of range.
        """
        if prefix + "weights" not in arrays:
            return None
        n = len(FEATURES)
        w = require(arrays, path, prefix + "weights", (n + 1,))
        mean = require(arrays, path, prefix + "mean", (n,))
        scale = require(arrays, path, prefix + "scale", (n,))
        sigma, failure = (float(v) for v in require(arrays, path, prefix + "sigma_failure", (2,)))
        if not (scale > 0).all() or not 0 < sigma < 100 or not 0 < failure < 10:
            raise ModelError(f"{path}: confidence model values out of range")
        support = None
        if prefix + "support" in arrays:
            a = arrays[prefix + "support"]
            if a.dtype.kind != "f" or a.shape != (6,):  # its ranks may be NaN: not :func:`require`
                raise ModelError(f"{path}: confidence support is not 6 floats")
            support = Support.from_array(np.asarray(a, float), path)
        return cls(np.asarray(w, float), np.asarray(mean, float), np.asarray(scale, float), sigma, failure, support)


def _ridge(X: np.ndarray, y: np.ndarray, ridge: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weights, mean, scale) of the ridge fit of ``y`` on standardised ``X`` (no ridge on the intercept)."""
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale < 1e-9] = 1.0
    Z = np.hstack([np.ones((len(X), 1)), (X - mean) / scale])
    reg = ridge * np.eye(Z.shape[1])
    reg[0, 0] = 0.0
    return np.linalg.solve(Z.T @ Z + reg, Z.T @ y), mean, scale


def _predict(X: np.ndarray, w: np.ndarray, mean: np.ndarray, scale: np.ndarray) -> np.ndarray:
    return w[0] + ((X - mean) / scale) @ w[1:]
