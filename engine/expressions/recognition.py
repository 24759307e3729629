"""Which expression a face shows, and how strongly, from its landmarks and the expression model.

Two classifiers read the trained :class:`~engine.expressions.expression.ExpressionModel`; both are generative (a
Gaussian per expression class in the model's PCA feature space, equal class priors) and give posteriors:

* ``transfer`` (default) — the model's transfer statistics: a shape showing expression ``e`` is
  ``n̄ + d_e + identity + deviation_e`` with ``identity ~ N(0, Σ_id)``, ``deviation_e ~ N(0, k Σ_e)``
  (:class:`engine.expressions.deviations.Deviations`, shrunk as for synthesis), so ``x | e ~ N(n̄ + d_e, Σ)`` with one
  covariance ``Σ = Σ_id + mean_e(k Σ_e) + τI`` shared by the classes (a linear discriminant).
* ``hosvd`` — the paper's decomposition, as Wang & Ahuja recognise expressions: under expression ``e`` the shape is
  ``G_e u + o_e`` for a person vector ``u ~ N(μ, C)`` plus isotropic noise ``λσ²``; the class score is the marginal
  likelihood, i.e. the HOSVD reconstruction residual of the best person vector (Mahalanobis-weighted) plus the
  person vector's prior cost and the log-determinant.

``nearest-mean`` is the baseline: the class whose mean shape (model frame) is nearest in Euclidean distance.

The strength is read along the recognised base expression's Lagrange curve: the ``s`` in [0, 1.5] whose shape
``n̄ + w_m(s) d_moderate + w_f(s) d_extreme`` best explains the face, weighing differences by the inverse identity
covariance (differences between people count little, differences between expressions much).

Everything runs over the model's own list of expressions (``model.expressions`` where the model carries one, else
the 13 of :data:`engine.constants.EXPRESSIONS`), so a model trained on a subset recognises that subset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from engine.constants import EXPRESSIONS, NEUTRAL, STRENGTH_OF
from engine.errors import MienError
from engine.expressions.deviations import shrunk
from engine.expressions.expression_ids import base_of
from engine.expressions.strength import lagrange_weights

if TYPE_CHECKING:
    from engine.expressions.expression import ExpressionModel

METHODS = ("transfer", "hosvd", "nearest-mean")
STRENGTH_GRID = np.round(np.arange(0.0, 1.5001, 0.01), 2)
#: Observation noise added to every class covariance, as a fraction of the mean identity variance per feature:
#: landmarks on a new photo (an ASM fit) are noisier than CK+'s, and no class may be a near-singular spike.
OBSERVATION_NOISE = 0.05
#: Prior weight of neutral against each other class (1 = all classes equally likely).
NEUTRAL_PRIOR = 2.0  # CK+ leave-one-person-out, 7-way: 1 → 77.4 %, 2 → 77.9 % (neutral recall 54 → 81 %), 4 → 73.3 %


@dataclass(frozen=True)
class Recognition:
    """The recognised expression of one shape.

    ``expression`` is the most probable class (``happy-extreme``), ``base`` its base expression (``happy``, or
    ``neutral``), ``strength`` the continuous strength along that base's curve (0 for neutral), ``confidence`` the
    posterior probability of ``base`` (its moderate and extreme classes together) and ``expression_confidence``
    that of ``expression`` itself; ``probabilities`` maps every class to its posterior.
    """

    expression: str
    base: str
    strength: float
    confidence: float
    expression_confidence: float
    probabilities: dict[str, float]

    def as_dict(self) -> dict:
        """JSON-ready summary (probabilities rounded)."""
        return {"expression": self.expression, "base": self.base, "strength": round(self.strength, 2),
                "confidence": round(self.confidence, 3), "expression_confidence": round(self.expression_confidence, 3)}


def model_expressions(model: "ExpressionModel") -> tuple[str, ...]:
    """The expressions a model was trained on, in its own order.

    Parameters
    ----------
    model : ExpressionModel
        A trained model.

    Returns
    -------
    tuple of str
        ``model.expressions``, or all 13 for a model without that attribute.
    """
    return tuple(getattr(model, "expressions", EXPRESSIONS))


@dataclass(frozen=True, eq=False)
class _Gaussians:
    """Class means (k, d) and the Cholesky factors (k, d, d) of their covariances."""

    means: np.ndarray
    chol: np.ndarray

    def log_likelihoods(self, f: np.ndarray) -> np.ndarray:
        """(k,) log N(f; mean_k, cov_k) up to a shared constant."""
        from scipy.linalg import solve_triangular

        out = np.empty(len(self.means))
        for k, (m, L) in enumerate(zip(self.means, self.chol)):
            z = solve_triangular(L, f - m, lower=True, check_finite=False)
            out[k] = -0.5 * z @ z - np.log(np.diag(L)).sum()
        return out


class Recogniser:
    """Expression recognition with one expression model (precomputed once; :meth:`recognise` per shape).

    Parameters
    ----------
    model : ExpressionModel
        The trained model.
    method : str, default "transfer"
        One of :data:`METHODS`.
    expressions : sequence of str, optional
        Classes to choose among, all known to the model; None: every expression the model knows.
    neutral_prior : float, optional
        Prior weight of neutral against each other class (> 0); None: :data:`NEUTRAL_PRIOR`.

    Raises
    ------
    MienError
        Unknown method, an expression the model does not know, or a prior that is not positive.
    """

    def __init__(self, model: "ExpressionModel", method: str = "transfer",
                 expressions: Sequence[str] | None = None, *, neutral_prior: float | None = None) -> None:
        if method not in METHODS:
            raise MienError(f"unknown recognition method {method!r}; expected one of {', '.join(METHODS)}")
        self.model = model
        self.method = method
        own = model_expressions(model)
        self.expressions = tuple(expressions) if expressions is not None else own
        unknown = [e for e in self.expressions if e not in own]
        if unknown:
            raise MienError(f"the model has no expression {', '.join(unknown)} (it knows {', '.join(own)})")
        self._index = np.array([own.index(e) for e in self.expressions])
        prior = NEUTRAL_PRIOR if neutral_prior is None else float(neutral_prior)
        if not prior > 0:
            raise MienError(f"neutral prior must be positive, got {prior}")
        weights = np.array([prior if e == NEUTRAL else 1.0 for e in self.expressions])
        self._log_prior = np.log(weights / weights.sum())

    # -- the model read once -------------------------------------------------------------------------------------

    @cached_property
    def _scheme(self):
        from engine.shapes.scheme import load_scheme

        return load_scheme(self.model.scheme)

    @cached_property
    def _identity_cov(self) -> np.ndarray:
        r = self.model.regularisation
        return shrunk(self.model.deviations.identity_factor, r["identity_shrinkage"])

    @cached_property
    def _noise(self) -> float:
        return OBSERVATION_NOISE * float(np.trace(self._identity_cov)) / len(self._identity_cov)

    @cached_property
    def _gaussians(self) -> _Gaussians:
        m, dev, r = self.model, self.model.deviations, self.model.regularisation
        d = len(dev.neutral_mean)
        means, covs = [], []
        for e in self._index:
            if self.method == "transfer":
                mean = dev.neutral_mean + dev.means[e]
                cov = self._identity_cov + self._noise * np.eye(d)
                if dev.deviation_factors[e].any():
                    cov = cov + r["deviation_scale"] * shrunk(dev.deviation_factors[e], r["deviation_shrinkage"])
            else:  # hosvd: x = G_e u + o_e + noise, u ~ N(μ, C), in feature coordinates
                G = m.basis.T @ m._maps[e]  # (d, r_person)
                mean = G @ m.prior_mean + m.basis.T @ (m.offsets[e] - m.feature_mean)
                cov = G @ m.prior_cov @ G.T + (r["paper"] * m.noise + self._noise) * np.eye(d)
            means.append(mean)
            covs.append(cov)
        if self.method == "transfer":
            # One covariance for all classes (their mean): with a covariance of its own, neutral (no deviation
            # term) and the moderate classes won on their smaller determinants alone. Measured on CK+, 4 person
            # folds: 7-way 55.7 % per class → 77.4 % pooled (nearest-mean 57.9 %).
            covs = [np.mean(covs, axis=0)] * len(covs)
        return _Gaussians(np.array(means), np.array([np.linalg.cholesky(c) for c in covs]))

    @cached_property
    def _class_means(self) -> np.ndarray:
        dev = self.model.deviations
        return dev.neutral_mean[None] + dev.means[self._index]

    @cached_property
    def _identity_inv(self) -> np.ndarray:
        return np.linalg.inv(self._identity_cov + self._noise * np.eye(len(self._identity_cov)))

    # -- per shape -----------------------------------------------------------------------------------------------

    def features(self, shape: np.ndarray) -> np.ndarray:
        """An image-frame shape (the model's scheme, or one it derives from, e.g. iBUG-68) as model features.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y).

        Returns
        -------
        ndarray, shape (n_features,)
            PCA feature coordinates in the model frame.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        """
        from engine.shapes.validation import check_nondegenerate

        full = check_nondegenerate(self._scheme.complete_shape(shape, f"{self.model.scheme} shape"))
        x = self.model.to_model_frame(full).reshape(-1)
        return self.model.basis.T @ (x - self.model.feature_mean)

    def scores(self, shape: np.ndarray) -> np.ndarray:
        """(k,) class log-posteriors (normalised), or negative squared distances for ``nearest-mean``.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y).

        Returns
        -------
        ndarray, shape (k,)
            One score per class of :attr:`expressions`.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        """
        f = self.features(shape)
        if self.method == "nearest-mean":
            return -((self._class_means - f) ** 2).sum(axis=1)
        ll = self._gaussians.log_likelihoods(f) + self._log_prior
        return ll - _logsumexp(ll)

    def recognise(self, shape: np.ndarray) -> Recognition:
        """The expression ``shape`` shows, its strength and the posterior confidence.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y).

        Returns
        -------
        Recognition
            Best class, its base, strength, confidences and every class's posterior (``nearest-mean``: 1 for the nearest
            class, 0 for the others).

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        """
        f = self.features(shape)
        if self.method == "nearest-mean":
            d2 = ((self._class_means - f) ** 2).sum(axis=1)
            post = np.zeros(len(d2))
            post[int(d2.argmin())] = 1.0  # a distance is no probability: the baseline is all or nothing
        else:
            ll = self._gaussians.log_likelihoods(f) + self._log_prior
            post = np.exp(ll - _logsumexp(ll))
        probs = {e: float(p) for e, p in zip(self.expressions, post)}
        best = self.expressions[int(post.argmax())]
        base = base_of(best)
        base_p = float(sum(p for e, p in probs.items() if base_of(e) == base))
        strength = 0.0 if base == NEUTRAL else self.strength(f, base, best)
        return Recognition(best, base, strength, base_p, probs[best], probs)

    def strength(self, f: np.ndarray, base: str, fallback: str) -> float:
        """The strength in [0, 1.5] along ``base``'s Lagrange curve that best explains features ``f``.

        Parameters
        ----------
        f : ndarray, shape (n_features,)
            Features (:meth:`features`).
        base : str
            Base expression, e.g. ``"happy"``.
        fallback : str
            Expression id whose nominal strength (0, ½, 1) is returned when the model lacks an intensity of
            ``base``.

        Returns
        -------
        float
            Strength on the grid 0, 0.01 … 1.5.
        """
        own = model_expressions(self.model)
        mod, ext = f"{base}-moderate", f"{base}-extreme"
        if mod not in own or ext not in own:  # a model without both intensities: the class's nominal strength
            return STRENGTH_OF[fallback.partition("-")[2] or NEUTRAL]
        dev = self.model.deviations
        dm, df = dev.means[own.index(mod)], dev.means[own.index(ext)]
        w = np.array([lagrange_weights(float(s)) for s in STRENGTH_GRID])  # (g, 3)
        curve = dev.neutral_mean[None] + w[:, 1:2] * dm[None] + w[:, 2:3] * df[None]  # (g, d)
        r = f[None] - curve
        cost = np.einsum("gi,ij,gj->g", r, self._identity_inv, r)
        return float(STRENGTH_GRID[int(cost.argmin())])


def _logsumexp(v: np.ndarray) -> float:
    top = float(v.max())
    return top + float(np.log(np.exp(v - top).sum()))


def recognise(shape: np.ndarray, model: "ExpressionModel | None" = None, method: str = "transfer") -> Recognition:
    """Recognise the expression of one image-frame ``shape`` (the bundled model by default).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Complete shape, pixel (x, y).
    model : ExpressionModel, optional
        The model; None: the bundled default.
    method : str, default "transfer"
        One of :data:`METHODS`.

    Returns
    -------
    Recognition
        As :meth:`Recogniser.recognise`.

    Raises
    ------
    MienError
        Unknown method; :class:`~engine.errors.ModelError` if the bundled model is missing or unreadable.
    ShapeError
        Malformed, incomplete or degenerate shape.
    """
    from engine.expressions.expression import load_default_expression_model

    return Recogniser(model if model is not None else load_default_expression_model(), method).recognise(shape)
