"""The Gaussian statistics behind ``transfer`` synthesis (and the recognisers): a shape is the neutral mean plus
identity plus the expression's mean displacement plus a person's deviation from it.

:class:`Deviations` is estimated from the training tensor by :mod:`engine.expressions.expression_training` and
stored in the :class:`~engine.expressions.expression.ExpressionModel`; :func:`transfer_predictions` moves a shape
from one expression to every other with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from engine.constants import EXPRESSIONS
from engine.expressions.expression_ids import N0, base_of


@dataclass(frozen=True)
class Deviations:
    """Gaussian statistics behind ``transfer``: shape = neutral mean + identity + expression mean + deviation.

    In the model frame (flattened coordinates): ``x_{i,e} = n̄ + id_i + d_e + v_{i,e}`` with ``id ~ N(0, Σ_id)``
    (from the training people's neutral shapes) and ``v_e ~ N(0, Σ_e)`` (from displacements paired with the same
    person's neutral shape, ``v = x_e − x_0 − d_e``). Both are stored as factors ``Σ = F Fᵀ``.
    """

    neutral_mean: np.ndarray  # (2n,)
    means: np.ndarray  # (13, 2n): d_e, mean displacement from neutral (d_neutral = 0)
    identity_factor: np.ndarray  # (2n, r)
    deviation_factors: np.ndarray  # (13, 2n, r) (zero for neutral)
    beta: np.ndarray  # (13, 13): regression of deviation t on deviation s for the same base expression

    @classmethod
    def from_shapes(cls, X: np.ndarray, observed: np.ndarray, basis: np.ndarray | None = None,
                    expressions: Sequence[str] = EXPRESSIONS) -> "Deviations":
        """Estimate from feature vectors ``X`` (m, k, d) of ``expressions`` (neutral first) with an observed mask.

        With ``basis`` (coordinates = basis @ features), each expression's displacement ``d_e`` is the per-point
        geometric median of the paired displacements (it minimises the mean point distance, the measure of NME)
        rather than their mean.

        Parameters
        ----------
        X : ndarray, shape (m, k, d)
            Feature vectors (or flattened coordinates) of m people × k expressions.
        observed : ndarray of bool, shape (m, k)
            Which cells are data.
        basis : ndarray, shape (2n, d), optional
            Feature basis; given, displacements are per-point geometric medians, else means.
        expressions : sequence of str, default EXPRESSIONS
            The k expression ids (neutral first), to pair intensities of one base expression.

        Returns
        -------
        Deviations
            The neutral mean, mean displacements, identity and deviation factors and the regression ``beta``.
        """
        n0, k = N0, X.shape[1]
        has0 = observed[:, n0]
        neutral = X[has0, n0] if has0.sum() >= 2 else X[observed]
        nbar = neutral.mean(axis=0)
        d = np.zeros((k, X.shape[2]))
        dev_rows: list[np.ndarray] = [np.zeros((0, X.shape[2]))] * k
        for e in range(k):
            both = has0 & observed[:, e]
            if e == n0:
                continue
            if both.any():
                disp = X[both, e] - X[both, n0]
                d[e] = disp.mean(axis=0) if basis is None else basis.T @ _point_medians(disp @ basis.T)
                dev_rows[e] = disp - d[e]
            else:  # nobody shows e together with neutral: raw mean displacement, no deviation statistics
                d[e] = X[observed[:, e], e].mean(axis=0) - nbar
        identity = _factor(neutral - nbar)
        r = max([identity.shape[1]] + [len(v) for v in dev_rows])
        dev = np.zeros((k, X.shape[2], r))
        for e, rows in enumerate(dev_rows):
            f = _factor(rows)
            dev[e, :, :f.shape[1]] = f
        beta = np.eye(k)  # a shape's own deviation is itself
        for s in range(k):
            for t in range(k):
                if s == n0 or t == n0 or s == t or base_of(expressions[s]) != base_of(expressions[t]):
                    continue
                both = has0 & observed[:, s] & observed[:, t]
                if both.sum() >= 2:
                    vs = X[both, s] - X[both, n0] - d[s]
                    vt = X[both, t] - X[both, n0] - d[t]
                    beta[s, t] = float((vs * vt).sum() / max((vs * vs).sum(), 1e-300))
        ident = np.zeros((X.shape[2], r))
        ident[:, :identity.shape[1]] = identity
        return cls(nbar, d, ident, dev, beta)

    def gain_eigen(self, identity_shrinkage: float, deviation_shrinkage: float) -> tuple[np.ndarray, ...]:
        """Per expression ``(P, μ, P⁻¹)`` with ``W(k) = P diag(kμ / (1 + kμ)) P⁻¹`` for any deviation scale ``k``.

        ``W = k Σ_e (Σ_id + k Σ_e)⁻¹``; with ``Σ_id = L Lᵀ`` and ``L⁻¹ Σ_e L⁻ᵀ = Q diag(μ) Qᵀ``, ``P = L Q``.

        Parameters
        ----------
        identity_shrinkage : float
            Shrinkage γ of ``Σ_id`` towards a scaled identity, 0 … 1.
        deviation_shrinkage : float
            Shrinkage γ of each ``Σ_e``, 0 … 1.

        Returns
        -------
        P : ndarray, shape (k, d, d)
            Per expression, the generalised eigenvectors ``L Q`` (zero for an expression without deviations).
        mu : ndarray, shape (k, d)
            Their eigenvalues, clipped at 0.
        Pinv : ndarray, shape (k, d, d)
            ``P⁻¹`` per expression.
        """
        sid = shrunk(self.identity_factor, identity_shrinkage)
        chol = np.linalg.cholesky(sid)
        cinv = np.linalg.inv(chol)
        d = len(sid)
        k = len(self.means)
        P, mu, Pinv = np.zeros((k, d, d)), np.zeros((k, d)), np.zeros((k, d, d))
        for e in range(k):
            if not self.deviation_factors[e].any():
                continue
            lam, q = np.linalg.eigh(cinv @ shrunk(self.deviation_factors[e], deviation_shrinkage) @ cinv.T)
            P[e], mu[e], Pinv[e] = chol @ q, np.maximum(lam, 0.0), q.T @ cinv
        return P, mu, Pinv

    def gains(self, identity_shrinkage: float, deviation_shrinkage: float, scale: float,
              eigen: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        """(13, d, d) posterior-mean maps ``W_s``: ``E[v_s | x_s] = W_s (x_s − n̄ − d_s)``.

        Parameters
        ----------
        identity_shrinkage : float
            As :meth:`gain_eigen`.
        deviation_shrinkage : float
            As :meth:`gain_eigen`.
        scale : float
            Prior scale ``k`` of the expression deviations.
        eigen : tuple of ndarray, optional
            A :meth:`gain_eigen` result to reuse (the shrinkages are then ignored); None computes it.

        Returns
        -------
        ndarray, shape (k, d, d)
            ``W_s`` per source expression.
        """
        P, mu, Pinv = eigen if eigen is not None else self.gain_eigen(identity_shrinkage, deviation_shrinkage)
        g = scale * mu / (1.0 + scale * mu)
        return (P * g[:, None, :]) @ Pinv


def _point_medians(rows: np.ndarray, n_iter: int = 20) -> np.ndarray:
    """Per-point geometric median of flattened (k, 2n) point displacements (Weiszfeld), flattened (2n,)."""
    px, py = rows[:, 0::2], rows[:, 1::2]
    mx, my = px.mean(axis=0), py.mean(axis=0)
    for _ in range(n_iter):
        w = 1.0 / np.maximum(np.sqrt((px - mx) ** 2 + (py - my) ** 2), 1e-12)  # (k, n)
        ws = w.sum(axis=0)
        mx, my = (w * px).sum(axis=0) / ws, (w * py).sum(axis=0) / ws
    return np.stack([mx, my], axis=1).reshape(-1)


def shrunk(factor: np.ndarray, shrinkage: float) -> np.ndarray:
    """``(1 − γ) F Fᵀ + γ (tr / d) I``: a covariance from its factor, shrunk towards a scaled identity.

    Parameters
    ----------
    factor : ndarray, shape (d, r)
        ``F`` with covariance ``F Fᵀ``.
    shrinkage : float
        ``γ``, 0 … 1.

    Returns
    -------
    ndarray, shape (d, d)
        The shrunk covariance.
    """
    cov = factor @ factor.T
    tau = np.trace(cov) / len(cov)
    return (1.0 - shrinkage) * cov + shrinkage * max(tau, 1e-300) * np.eye(len(cov))


def _factor(rows: np.ndarray) -> np.ndarray:
    """``F`` with ``F Fᵀ`` = the sample covariance of ``rows`` (already centred), rank-trimmed."""
    if len(rows) < 2:
        return np.zeros((rows.shape[1], 0))
    _, sv, vt = np.linalg.svd(rows, full_matrices=False)
    keep = sv > 1e-10 * max(sv[0], 1e-300)
    return (vt[keep].T * sv[keep]) / np.sqrt(len(rows) - 1)


def transfer_predictions(dev: Deviations, W: np.ndarray, x: np.ndarray, s: int) -> np.ndarray:
    """The transfer prediction of every expression from a model-frame shape ``x`` showing expression ``s``.

    Parameters
    ----------
    dev : Deviations
        The model's statistics.
    W : ndarray, shape (k, d, d)
        Posterior-mean maps per source expression (:meth:`Deviations.gains`).
    x : ndarray, shape (d,)
        The shape (features or flattened model-frame coordinates, as ``dev``).
    s : int
        Index of the expression ``x`` shows.

    Returns
    -------
    ndarray, shape (k, d)
        One predicted shape per expression.
    """
    r = x - dev.neutral_mean - dev.means[s]
    v = W[s] @ r
    neutral = x - dev.means[s] - v
    return neutral[None] + dev.means + dev.beta[s][:, None] * v[None]


