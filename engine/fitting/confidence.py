"""How sure a fit is of itself: a linear model of log NME on features of the finished fit, learnt on faces the
regression cascade never saw, and the probability that the fit failed (NME above the failure threshold) that follows
from it under a log-normal residual.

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


@dataclass(frozen=True, eq=False)
class ConfidenceModel:
    """``log NME ≈ w₀ + Σ w_k (f_k − μ_k) / s_k``; residual standard deviation ``sigma``."""

    weights: np.ndarray  # (1 + n_features,)
    mean: np.ndarray  # (n_features,)
    scale: np.ndarray  # (n_features,)
    sigma: float
    failure_nme: float = 0.10

    @classmethod
    def fit(cls, features: np.ndarray, nme: np.ndarray, *, ridge: float = 1.0,
            failure_nme: float = 0.10) -> "ConfidenceModel":
        """Ridge least squares of ``log min(nme, CAP_NME)`` on standardised ``(N, n_features)`` features.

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

        Returns
        -------
        ConfidenceModel
            Weights, the features' means and scales, and the residual σ (at least 1e-3).

        Raises
        ------
        ValueError
            Features not ``(N, n_features)``, N not matching the NMEs, or too few fits.
        """
        X = np.asarray(features, float)
        y = np.log(np.clip(np.asarray(nme, float), LOG_FLOOR, CAP_NME))
        if X.ndim != 2 or X.shape[1] != len(FEATURES) or len(X) != len(y) or len(y) < 2 * len(FEATURES):
            raise ValueError(f"confidence needs (N ≥ {2 * len(FEATURES)}, {len(FEATURES)}) features and N NMEs")
        mean = X.mean(axis=0)
        scale = X.std(axis=0)
        scale[scale < 1e-9] = 1.0
        Z = np.hstack([np.ones((len(X), 1)), (X - mean) / scale])
        reg = ridge * np.eye(Z.shape[1])
        reg[0, 0] = 0.0
        w = np.linalg.solve(Z.T @ Z + reg, Z.T @ y)
        sigma = float(np.sqrt(np.mean((Z @ w - y) ** 2)))
        return cls(w, mean, scale, max(sigma, 1e-3), float(failure_nme))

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
        return {prefix + "weights": self.weights, prefix + "mean": self.mean, prefix + "scale": self.scale,
                prefix + "sigma_failure": np.array([self.sigma, self.failure_nme])}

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
            A missing, non-numeric, non-finite or misshaped array, a scale that is not positive, or sigma
            outside (0, 100) or failure_nme outside (0, 10).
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
        return cls(np.asarray(w, float), np.asarray(mean, float), np.asarray(scale, float), sigma, failure)
