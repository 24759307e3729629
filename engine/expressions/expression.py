"""Expression decomposition (Yu & Li 2006): a person × expression × feature tensor of PCA shape vectors, HOSVD.

Training (:meth:`ExpressionModel.from_dataset`):

1. every observed shape is moved into the *model frame* (similarity onto the PDM mean, estimated on the scheme's
   stable points) and described by its PCA coordinates (``feature = Bᵀ (x − x̄)``);
2. the tensor ``A`` (people × 13 × features), centred per expression, has holes where a person lacks an expression
   (CK+); they are filled by person mean + expression mean, then refilled from the truncated-HOSVD reconstruction
   until it settles (``imputed`` says which cells were filled);
3. ``A ≈ S ×1 U_person ×2 U_expr ×3 U_feat``; with ``T = S ×2 U_expr ×3 U_feat`` each person is a row vector ``u``
   and shape ``e`` is ``x̄ + B (m_e + T_eᵀ u)``;
4. a person vector from one shape is the MAP estimate under a Gaussian prior learned from the training people's rows
   of ``U_person`` (mean μ, covariance C) with isotropic noise ``λ σ²``; ``λ`` is cross-validated over the
   training people and recorded;
5. for ``transfer``, :class:`Deviations`: a Gaussian model of identity and of each person's deviation from the mean
   expression displacement, whose prior scale is cross-validated too.

Synthesis (:meth:`ExpressionModel.target_shape`): ``paper`` rebuilds the target from the person vector (the paper's
method); ``transfer`` (default) keeps the observed shape and moves it by the predicted displacement: the source's
own expression (posterior mean) is taken off, the target's mean displacement added. Strengths follow
:mod:`engine.expressions.strength`, blends add displacements, the result is clamped to the PDM (only the parameters
beyond ``±3√λ_j`` move) and aligned back onto the source on its stable points.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

import resources
from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, INTENSITIES, N_EXPRESSIONS, NEUTRAL
from engine.shapes.dataset import Dataset
from engine.errors import DatasetError, MienError, ModelError, SchemeError, ShapeError
from engine.expressions.hosvd import mode_n_product, truncated_hosvd, truncated_projection
from engine.files.model_io import load_model, meta_info, require, require_spread, save_model
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.procrustes import align_batch, apply_similarity, similarity_params
from engine.progress import ProgressCallback
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme, require_scheme
from engine.expressions.strength import strength_weights
from engine.shapes.validation import check_expression, check_mode, check_nondegenerate, check_shape, check_targets

KIND = "expression"
DEFAULT_OPTIONS = {
    "person_rank": 8,  # rank of the person mode (≤ n_people)
    "expression_rank": N_EXPRESSIONS,
    "feature_rank": None,  # None = all features
    "feature_variance": 0.9999,  # PCA variance kept for the feature vectors
    "n_iter": 30,  # imputation iterations at most
    "tol": 1e-5,  # relative change of the imputed cells that ends the imputation
    "regularisation": None,  # None = cross-validate over `lambdas`; a number fixes λ for both modes
    "lambdas": (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0),
    "cv_folds": 4,
    # Transfer mode: Gaussian identity + expression-deviation model (shrinkage towards a scaled identity matrix).
    "robust_means": True,  # expression displacements as per-point geometric medians (else means)
    "identity_shrinkage": 0.5,
    "deviation_shrinkage": 0.5,
    "deviation_scales": (0.5, 1.0, 2.0),  # candidates for the prior scale of expression deviations (cross-validated)
}
#: Large tensors (over :data:`engine.expressions.hosvd.EXACT_SIDE` people): subspace iterations per imputation step,
#: each started from the previous step's subspace (the imputation is itself iterative; exact solves cost O(people³)).
IMPUTATION_SUBSPACE_STEPS = 1
DEFAULT_LAMBDA = 1.0  # λ and deviation scale when cross-validation is impossible (CK+ chooses 3 and 1)
DEFAULT_DEVIATION_SCALE = 1.0
EXPR_INDEX = {e: k for k, e in enumerate(EXPRESSIONS)}
N0 = 0  # neutral's place in every model's expression list (canonical order, neutral first)


def check_expressions(expressions: Sequence[str] | None) -> tuple[str, ...]:
    """A model's expression list in canonical order: neutral plus at least one other, each known, none twice.

    Parameters
    ----------
    expressions : sequence of str or None
        Expression ids; None means all 13.

    Returns
    -------
    tuple of str
        The ids in canonical order (neutral first).

    Raises
    ------
    DatasetError
        An unknown or repeated id, no neutral, or neutral alone.
    """
    if expressions is None:
        return EXPRESSIONS
    out = tuple(str(e) for e in expressions)
    unknown = [e for e in out if e not in EXPR_INDEX]
    if unknown:
        raise DatasetError(f"unknown expression id(s) {', '.join(map(repr, unknown))}; expected some of: "
                           f"{', '.join(EXPRESSIONS)}")
    if len(set(out)) != len(out):
        raise DatasetError(f"an expression is listed twice: {', '.join(out)}")
    if NEUTRAL not in out or len(out) < 2:
        raise DatasetError(f"an expression model needs neutral and at least one other expression, got {', '.join(out)}")
    return tuple(sorted(out, key=EXPR_INDEX.__getitem__))


def base_of(expression: str) -> str:
    """The base expression of an expression id (``happy-extreme`` → ``happy``; ``neutral`` → ``neutral``).

    Parameters
    ----------
    expression : str
        Expression id.

    Returns
    -------
    str
        The part before the first ``-``.
    """
    return expression.split("-")[0]


# ----------------------------------------------------------------------------------------------------------------
# The model frame


def alignment_points(scheme: LandmarkScheme) -> np.ndarray | None:
    """The points that fix the model frame: the scheme's stable points (all points if it names fewer than 3).

    Parameters
    ----------
    scheme : LandmarkScheme
        The model's scheme.

    Returns
    -------
    ndarray of int or None
        Indices of the stable points, or None (align on all points) when fewer than 3 are named.
    """
    return np.asarray(scheme.stable, dtype=int) if len(scheme.stable) >= 3 else None


# ----------------------------------------------------------------------------------------------------------------
# Training core (array level, shared with the evaluation)


def impute_tensor(A: np.ndarray, observed: np.ndarray, ranks: Sequence[int | None], *, n_iter: int = 200,
                  tol: float = 1e-6, start: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Fill the unobserved cells of ``A`` (people × expressions × features) by iterated truncated-HOSVD refits.

    Starts from person mean + expression mean offset (or ``start``) and alternates low-rank reconstruction ↔ refill
    until the filled cells change by less than ``tol`` (relative). Returns (filled tensor, iterations used). The
    reconstruction is :func:`engine.expressions.hosvd.truncated_projection` (sequentially truncated HOSVD), each
    iteration's subspaces warm-starting the next.

    Parameters
    ----------
    A : ndarray, shape (m, k, l)
        People × expressions × features; unobserved cells may hold anything.
    observed : ndarray of bool, shape (m, k)
        Which cells are data.
    ranks : sequence of int or None
        Truncation rank per mode (None or the full size: that mode untruncated).
    n_iter : int, default 200
        Most refit iterations.
    tol : float, default 1e-6
        Change of the filled cells, relative to the filled tensor's norm, that ends the iteration.
    start : ndarray, shape (m, k, l), optional
        Initial values of the unobserved cells; None: person mean + expression mean offset.

    Returns
    -------
    filled : ndarray, shape (m, k, l)
        ``A`` with its unobserved cells filled (observed cells unchanged).
    n_iter : int
        Iterations used (0 when nothing was missing).
    """
    m, n_e, _ = A.shape
    F = np.array(A, dtype=float)
    missing = ~observed
    if not missing.any():
        return F, 0
    if start is not None:
        F[missing] = start[missing]
    else:
        expr_mean = np.stack([A[observed[:, e], e].mean(axis=0) for e in range(n_e)])
        offset = np.stack([(A[i, observed[i]] - expr_mean[observed[i]]).mean(axis=0) for i in range(m)])
        F[missing] = (expr_mean[None] + offset[:, None])[missing]
    it = 0
    subspaces = None  # each iteration's leading subspaces start the next one's (large tensors: a few steps each)
    for it in range(1, n_iter + 1):
        R, subspaces = truncated_projection(F, ranks, subspaces, max_steps=IMPUTATION_SUBSPACE_STEPS)
        change = np.linalg.norm(R[missing] - F[missing]) / max(np.linalg.norm(F), 1e-300)
        F[missing] = R[missing]
        if change < tol:
            break
    return F, it


@dataclass(frozen=True)
class _Fit:
    """Array-level result of training on a tensor: everything the model and the evaluation need."""

    reference: np.ndarray  # (n, 2)
    feature_mean: np.ndarray  # (2n,)
    basis: np.ndarray  # (2n, l)
    filled: np.ndarray  # (m, 13, l)
    core: np.ndarray
    factors: tuple[np.ndarray, np.ndarray, np.ndarray]
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    noise: float
    n_iter: int
    offsets: np.ndarray  # (13, 2n) shape of each expression at the mean person: x̄ + B m_e
    deviations: "Deviations"

    @cached_property
    def person_maps(self) -> np.ndarray:
        """``G_e`` (13, 2n, r_person): shape-space response of each expression to the person vector."""
        t = mode_n_product(mode_n_product(self.core, self.factors[1], 1), self.factors[2], 2)  # (rp, 13, l)
        return np.einsum("dl,pel->edp", self.basis, t)

    def estimators(self, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """Per source expression, ``(K_s, k_s)`` with MAP person vector ``u = K_s x + k_s`` at noise ``λσ²``."""
        G = self.person_maps
        Ci = np.linalg.inv(self.prior_cov)
        s2 = lam * self.noise
        Gt = G.transpose(0, 2, 1)
        Hi = np.linalg.inv(Gt @ G / s2 + Ci)
        K = Hi @ Gt / s2
        k = Hi @ (Ci @ self.prior_mean) - (K @ self.offsets[:, :, None])[:, :, 0]
        return K, k


@dataclass(frozen=True)
class ImputationStart:
    """Filled shapes of every cell (a training's imputation), to start the imputations of subsets of its people
    (its cross-validation's trainings)."""

    reference: np.ndarray  # (n, 2) the frame of ``shapes``
    shapes: np.ndarray  # (m, k, 2n) flattened, model frame
    expressions: tuple[str, ...] = EXPRESSIONS  # the k columns (the training's expressions)

    def __getitem__(self, rows) -> "ImputationStart":
        return ImputationStart(self.reference, self.shapes[rows], self.expressions)


def _fit_arrays(tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme, pdm_mean: np.ndarray,
                opts: dict, start: ImputationStart | None = None, expressions: tuple[str, ...] = EXPRESSIONS) -> _Fit:
    """Train the decomposition on a (m, k, n, 2) shape tensor of ``expressions`` with an observed mask (``start``:
    where the imputation of the missing cells begins, instead of person mean + expression mean)."""
    idx = alignment_points(scheme)
    shapes = tensor[observed]
    aligned = align_batch(shapes, np.broadcast_to(pdm_mean, shapes.shape), idx).reshape(len(shapes), -1)
    fmean = aligned.mean(axis=0)
    _, sv, vt = np.linalg.svd(aligned - fmean, full_matrices=False)
    var = sv ** 2
    l = int(np.searchsorted(np.cumsum(var) / var.sum(), opts["feature_variance"] - 1e-12) + 1)
    l = max(1, min(l, int((var > 1e-14 * var[0]).sum())))
    basis = vt[:l].T
    # Fix each component's sign (largest entry positive): LAPACK may return either, and the model file should not
    # change from one training of the same data to the next.
    basis = basis * np.where(basis[np.argmax(np.abs(basis), axis=0), np.arange(l)] < 0, -1.0, 1.0)
    m, k = observed.shape
    A = np.zeros((m, k, l))
    A[observed] = (aligned - fmean) @ basis
    raw = A.copy()
    # Centre each expression slice on its mean, estimated from displacements paired with the same person's neutral
    # shape (lower variance than raw means over different people); the HOSVD then models person deviations.
    emean = _expression_means(A, observed)
    A = np.where(observed[..., None], A - emean[None], 0.0)
    ranks = (min(opts["person_rank"], m), min(opts["expression_rank"], k),
             None if opts["feature_rank"] is None else min(opts["feature_rank"], l))
    first = None
    if start is not None:  # the start's frame → this fit's frame, then its features
        moved = apply_similarity(start.shapes.reshape(m, k, -1, 2),
                                 *similarity_params(start.reference, pdm_mean, idx)).reshape(m, k, -1)
        first = (moved - fmean) @ basis - emean[None]
    filled, n_iter = impute_tensor(A, observed, ranks, n_iter=opts["n_iter"], tol=opts["tol"], start=first)
    core, factors = truncated_hosvd(filled, ranks)
    up = factors[0]
    prior_mean = up.mean(axis=0)
    prior_cov = np.cov(up.T, bias=False).reshape(up.shape[1], up.shape[1]) + 1e-9 * np.eye(up.shape[1])
    # The noise unit is the mean variance per feature of the centred observed cells (not the in-sample residual,
    # which vanishes when the person rank reaches the number of people); λ scales it.
    noise = max(float((A[observed] ** 2).mean()), 1e-300)
    offsets = fmean[None] + emean @ basis.T
    return _Fit(pdm_mean, fmean, basis, filled, core, tuple(factors), prior_mean, prior_cov, noise, n_iter, offsets,
                Deviations.from_shapes(raw, observed, basis if opts["robust_means"] else None, expressions))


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
        sid = _shrunk(self.identity_factor, identity_shrinkage)
        chol = np.linalg.cholesky(sid)
        cinv = np.linalg.inv(chol)
        d = len(sid)
        k = len(self.means)
        P, mu, Pinv = np.zeros((k, d, d)), np.zeros((k, d)), np.zeros((k, d, d))
        for e in range(k):
            if not self.deviation_factors[e].any():
                continue
            lam, q = np.linalg.eigh(cinv @ _shrunk(self.deviation_factors[e], deviation_shrinkage) @ cinv.T)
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


def _shrunk(factor: np.ndarray, shrinkage: float) -> np.ndarray:
    """``(1 − γ) F Fᵀ + γ (tr / d) I``: a covariance from its factor, shrunk towards a scaled identity."""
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


def _transfer_predictions(dev: Deviations, W: np.ndarray, x: np.ndarray, s: int) -> np.ndarray:
    """(13, 2n) transfer prediction of every expression from a model-frame shape ``x`` showing expression ``s``."""
    r = x - dev.neutral_mean - dev.means[s]
    v = W[s] @ r
    neutral = x - dev.means[s] - v
    return neutral[None] + dev.means + dev.beta[s][:, None] * v[None]


def _expression_means(A: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(13, l) mean of each expression: neutral mean + mean paired displacement from neutral (raw mean if unpaired)."""
    n0 = N0
    out = np.stack([A[observed[:, e], e].mean(axis=0) for e in range(A.shape[1])])
    has0 = observed[:, n0]
    if has0.any():
        for e in range(A.shape[1]):
            both = has0 & observed[:, e]
            if e != n0 and both.any():
                out[e] = out[n0] + (A[both, e] - A[both, n0]).mean(axis=0)
    return out


def _pair_errors(fit: _Fit, x: np.ndarray, observed: np.ndarray, lams: Sequence[float],
                 scales: Sequence[float], opts: Mapping) -> tuple[np.ndarray, np.ndarray, int]:
    """Summed point errors (model frame) over held-out observed pairs: paper per λ, transfer per deviation scale.

    Vectorised over every (person, source, target) pair at once: the estimates are grouped by source (person
    vectors, deviations) and by target (rebuilt shapes).
    """
    cells = np.argwhere(observed)  # (C, 2): person, expression of every observed cell
    cell_of = -np.ones(observed.shape, dtype=int)
    cell_of[observed] = np.arange(len(cells))
    pair = observed[:, :, None] & observed[:, None, :] & ~np.eye(observed.shape[1], dtype=bool)[None]
    person, s, t = np.nonzero(pair)
    src, tgt = cell_of[person, s], cell_of[person, t]
    xc = x[observed]  # (C, 2n) in the order of ``cells``
    e_of = cells[:, 1]

    def err(pred: np.ndarray, rows: np.ndarray) -> float:  # summed mean point distance to the target cells
        return float(np.linalg.norm((pred - xc[tgt[rows]]).reshape(len(rows), -1, 2), axis=-1).mean(axis=-1).sum())

    by_target = [np.flatnonzero(t == e) for e in range(observed.shape[1])]
    G = fit.person_maps
    paper = np.zeros(len(lams))
    for k, lam in enumerate(lams):
        K, kk = fit.estimators(lam)
        u = np.zeros((len(cells), K.shape[1]))
        for e in np.unique(e_of):  # person vector from each observed source
            rows = e_of == e
            u[rows] = xc[rows] @ K[e].T + kk[e]
        for e, rows in enumerate(by_target):
            if len(rows):
                paper[k] += err(u[src[rows]] @ G[e].T + fit.offsets[e], rows)
    transfer = np.zeros(len(scales))
    dev = fit.deviations
    eigen = dev.gain_eigen(opts["identity_shrinkage"], opts["deviation_shrinkage"])
    fs = (xc - fit.feature_mean) @ fit.basis
    shift = dev.means @ fit.basis.T  # (13, 2n) each expression's mean displacement in coordinates
    gain = dev.beta[s, t] - 1.0  # the share of the source's deviation kept, less the deviation taken off
    for k, scale in enumerate(scales):
        W = dev.gains(0, 0, scale, eigen)
        v = np.zeros_like(fs)
        for e in np.unique(e_of):
            rows = e_of == e
            v[rows] = (fs[rows] - dev.neutral_mean - dev.means[e]) @ W[e].T
        vx = v @ fit.basis.T
        # _transfer_predictions: x_s + (d_t − d_s) + (β_st − 1) v_s, in coordinates.
        for lo in range(0, len(src), 65536):
            rows = np.arange(lo, min(lo + 65536, len(src)))
            pred = xc[src[rows]] + shift[t[rows]] - shift[s[rows]] + gain[rows, None] * vx[src[rows]]
            transfer[k] += err(pred, rows)
    return paper, transfer, len(src)


def _cross_validate(tensor, observed, scheme, pdm_mean, opts, progress=None, done=0, total=1, start=None,
                    expressions=EXPRESSIONS) -> dict:
    """Choose λ (paper) and the deviation scale (transfer) by K-fold cross-validation over the training people."""
    lams = tuple(float(v) for v in opts["lambdas"])
    scales = tuple(float(v) for v in opts["deviation_scales"])
    m = len(tensor)
    folds = max(2, min(int(opts["cv_folds"]), m))
    assign = np.arange(m) % folds
    paper, transfer, count = np.zeros(len(lams)), np.zeros(len(scales)), 0
    idx = alignment_points(scheme)
    for f in range(folds):
        train, test = assign != f, assign == f
        if train.sum() < 2 or not observed[train].any(axis=0).all():
            continue
        fit = _fit_arrays(tensor[train], observed[train], scheme, pdm_mean, opts, None if start is None else start[train],
                          expressions)
        held = tensor[test]
        x = np.zeros(held.shape[:2] + (held.shape[2] * 2,))
        obs_t = observed[test]
        x[obs_t] = align_batch(held[obs_t], np.broadcast_to(pdm_mean, held[obs_t].shape), idx).reshape(obs_t.sum(), -1)
        p, t, c = _pair_errors(fit, x, obs_t, lams, scales, opts)
        paper, transfer, count = paper + p, transfer + t, count + c
        if progress is not None:
            progress(done + f + 1, total, f"cross-validation fold {f + 1}/{folds}")
    if count == 0:  # too few people to hold any out: keep the defaults and say so
        return {"lambdas": list(lams), "deviation_scales": list(scales), "n_pairs": 0,
                "paper": DEFAULT_LAMBDA, "deviation_scale": DEFAULT_DEVIATION_SCALE,
                "note": "too few people for cross-validation; default λ and deviation scale used"}
    return {"lambdas": list(lams), "paper_errors": (paper / count).tolist(), "deviation_scales": list(scales),
            "transfer_errors": (transfer / count).tolist(), "n_pairs": count,
            "paper": lams[int(paper.argmin())], "deviation_scale": scales[int(transfer.argmin())]}


def _check_tensor(tensor, observed, scheme, expressions=None):
    """The scheme, shapes, mask and expression list of training data, checked (or :class:`DatasetError`); the
    expressions come back in canonical order, the tensor's columns with them."""
    scheme = load_scheme(scheme)
    tensor = np.asarray(tensor, dtype=float)
    observed = np.asarray(observed, dtype=bool)
    given = EXPRESSIONS if expressions is None else tuple(str(e) for e in expressions)
    k = len(given)
    if tensor.ndim != 4 or tensor.shape[1:] != (k, scheme.n_points, 2) or observed.shape != tensor.shape[:2]:
        raise DatasetError(f"expected shapes (people, {k}, {scheme.n_points}, 2) with a matching mask "
                           f"({k} expressions), got {tensor.shape}")
    ordered = check_expressions(given)
    if ordered != given:
        order = [given.index(e) for e in ordered]
        tensor, observed = tensor[:, order], observed[:, order]
    if not np.isfinite(tensor[observed]).all():
        raise DatasetError("observed training shapes contain NaN or inf")
    if len(tensor) < 2:
        raise DatasetError(f"training needs two people at least, got {len(tensor)}")
    nobody = [e for e, seen in zip(ordered, observed.any(axis=0)) if not seen]
    if nobody:
        raise DatasetError(f"nobody shows {', '.join(nobody)}: train on the expressions the data have "
                           f"(leave those out of the expression list)")
    return scheme, tensor, observed, ordered


def resolve_options(options: Mapping) -> dict:
    """Default options updated by ``options``; unknown names raise :class:`MienError`.

    Parameters
    ----------
    options : mapping
        Option names of :data:`DEFAULT_OPTIONS` to values.

    Returns
    -------
    dict
        All options, defaults filled in.

    Raises
    ------
    MienError
        An unknown option, ranks that are not whole or below 1, or a regularisation that is not positive and finite.
    """
    unknown = set(options) - set(DEFAULT_OPTIONS)
    if unknown:
        raise MienError(f"unknown expression-model option(s): {', '.join(sorted(unknown))}")
    opts = {**DEFAULT_OPTIONS, **options}
    try:
        ranks = [int(opts["person_rank"]), int(opts["expression_rank"])]
        reg = None if opts["regularisation"] is None else float(opts["regularisation"])
    except (TypeError, ValueError):
        raise MienError("ranks must be whole numbers and regularisation a number") from None
    if min(ranks) < 1:
        raise MienError("ranks must be at least 1")
    if reg is not None and not (reg > 0 and np.isfinite(reg)):  # an infinite λ saved a model load() refuses
        raise MienError("regularisation must be a positive finite number")
    return opts


# ----------------------------------------------------------------------------------------------------------------
# The model


@dataclass(frozen=True, eq=False)
class ExpressionModel:
    """A trained person × expression decomposition of landmark shapes, with its PDM for clamping.

    The model knows the expressions its data set had (``expressions``: neutral and at least one other, canonical
    order); every per-expression array has one row per known expression. It carries its whole landmark scheme, so it
    loads and synthesises where that scheme is not bundled.
    """

    scheme: LandmarkScheme
    people: tuple[str, ...]
    imputed: np.ndarray  # (n_people, k) bool: cells filled by imputation
    pdm: PointDistributionModel
    reference: np.ndarray  # (n_points, 2) model frame (= PDM mean)
    feature_mean: np.ndarray  # (2 n_points,)
    basis: np.ndarray  # (2 n_points, n_features) orthonormal PCA basis of the feature vectors
    offsets: np.ndarray  # (k, 2 n_points) each expression's shape at the mean person (model frame, flattened)
    core: np.ndarray  # (r_person, r_expr, r_feat)
    person_factor: np.ndarray  # (n_people, r_person)
    expression_factor: np.ndarray  # (k, r_expr)
    feature_factor: np.ndarray  # (n_features, r_feat)
    prior_mean: np.ndarray  # (r_person,)
    prior_cov: np.ndarray  # (r_person, r_person)
    noise: float  # σ²: mean variance per feature of the centred observed cells (λ scales it)
    deviations: Deviations  # Gaussian identity/deviation statistics for ``transfer``
    regularisation: Mapping[str, float]  # "paper": λ; "deviation_scale", "identity_shrinkage", "deviation_shrinkage"
    align_indices: np.ndarray  # points that fix the model frame (stable points), or all points if empty
    info: Mapping  # training record: options, cross-validation errors, imputation iterations
    expressions: tuple[str, ...] = EXPRESSIONS  # the k expressions the model knows, neutral first

    # -- construction -------------------------------------------------------------------------------------------

    @classmethod
    def from_dataset(cls, dataset: Dataset, *, progress: ProgressCallback | None = None,
                     **options) -> "ExpressionModel":
        """Train on a ``<person>/<expression>`` dataset (incomplete data are imputed; λ cross-validated).

        Parameters
        ----------
        dataset : Dataset
            The training data; its scheme becomes the model's.
        progress : ProgressCallback, optional
            Called as ``progress(done, total, message)`` per stage and cross-validation fold.
        **options
            Training options (:data:`DEFAULT_OPTIONS`).

        Returns
        -------
        ExpressionModel
            The model, knowing the expressions the dataset shows.

        Raises
        ------
        DatasetError
            The data cannot train a model (:meth:`Dataset.check_trainable`).
        MienError
            Unknown or bad options.
        """
        resolve_options(options)
        dataset.check_trainable()
        tensor, observed, people = dataset.shape_tensor()
        present = observed.any(axis=0)  # the model knows the expressions the data set has
        return cls.from_tensor(tensor[:, present], observed[:, present], dataset.scheme, people, progress=progress,
                               expressions=[e for e, p in zip(EXPRESSIONS, present) if p], **options)

    @classmethod
    def from_tensor(cls, tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme | str,
                    people: Sequence[str] | None = None, *, progress: ProgressCallback | None = None,
                    expressions: Sequence[str] | None = None, **options) -> "ExpressionModel":
        """Train on shapes ``(n_people, k, n_points, 2)`` of ``expressions`` (default all 13; neutral and at least
        one other, each shown by someone), NaN where ``observed`` is False.

        Parameters
        ----------
        tensor : ndarray, shape (n_people, k, n_points, 2)
            Shapes, pixel (x, y) in each photo's frame; NaN where unobserved.
        observed : ndarray of bool, shape (n_people, k)
            Which cells are data.
        scheme : LandmarkScheme or str
            The shapes' scheme (or a bundled name / scheme file).
        people : sequence of str, optional
            Person names; None: ``p000``, ``p001`` ….
        progress : ProgressCallback, optional
            Called as ``progress(done, total, message)`` per stage and cross-validation fold.
        expressions : sequence of str, optional
            The k expression ids of the tensor's columns, any order; None: all 13.
        **options
            Training options (:data:`DEFAULT_OPTIONS`).

        Returns
        -------
        ExpressionModel
            The model (expressions in canonical order).

        Raises
        ------
        DatasetError
            Wrong tensor or mask shape, a bad expression list, NaN in observed cells, fewer than two people, an
            expression nobody shows, or not one name per person.
        MienError
            Unknown or bad options.
        """
        opts = resolve_options(options)
        scheme, tensor, observed, expressions = _check_tensor(tensor, observed, scheme, expressions)
        people = tuple(people) if people is not None else tuple(f"p{i:03d}" for i in range(len(tensor)))
        if len(people) != len(tensor):
            raise DatasetError(f"{len(people)} person names for {len(tensor)} people")
        cv = opts["regularisation"] is None
        total = 2 + (int(opts["cv_folds"]) if cv else 0)
        if progress is not None:
            progress(0, total, "point distribution model")
        pdm = PointDistributionModel.from_shapes(tensor[observed], scheme=scheme.name)
        if progress is not None:
            progress(1, total, "imputation and HOSVD")
        fit = _fit_arrays(tensor, observed, scheme, pdm.mean, opts, None, expressions)
        if cv:
            # The cross-validation's trainings (subsets of these people) start their imputation from this one's fill:
            # nearer where they end than person + expression means, and nothing from outside these people.
            inner = ImputationStart(pdm.mean, fit.offsets[None] + fit.filled @ fit.basis.T, expressions)
            record = _cross_validate(tensor, observed, scheme, pdm.mean, opts, progress, 1, total, inner, expressions)
            reg = {"paper": record["paper"], "deviation_scale": record["deviation_scale"]}
        else:
            record = {}
            reg = {"paper": float(opts["regularisation"]), "deviation_scale": float(opts["deviation_scales"][0])}
        reg.update(identity_shrinkage=float(opts["identity_shrinkage"]),
                   deviation_shrinkage=float(opts["deviation_shrinkage"]))
        info = {"options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()},
                "imputation_iterations": fit.n_iter, "cross_validation": record}
        idx = alignment_points(scheme)
        model = cls(scheme, people, ~observed, pdm, fit.reference, fit.feature_mean, fit.basis, fit.offsets,
                    fit.core, fit.factors[0], fit.factors[1], fit.factors[2], fit.prior_mean, fit.prior_cov,
                    float(fit.noise), fit.deviations, reg, np.asarray([] if idx is None else idx, dtype=int), info,
                    expressions)
        if progress is not None:
            progress(total, total, "done")
        return model

    # -- precomputation (cached per model: target_shape is called on every slider move) ------------------------------

    @property
    def n_points(self) -> int:
        """Number of landmarks of the model's scheme."""
        return self.reference.shape[0]

    @cached_property
    def _fit(self) -> _Fit:
        return _Fit(self.reference, self.feature_mean, self.basis, np.zeros((0, len(self.expressions), 0)), self.core,
                    (self.person_factor, self.expression_factor, self.feature_factor), self.prior_mean,
                    self.prior_cov, self.noise, 0, self.offsets, self.deviations)

    @cached_property
    def _maps(self) -> np.ndarray:
        return self._fit.person_maps  # (13, 2n, rp)

    @cached_property
    def _paper_estimator(self) -> tuple[np.ndarray, np.ndarray]:
        return self._fit.estimators(self.regularisation["paper"])

    @cached_property
    def _gains(self) -> np.ndarray:
        r = self.regularisation
        return self.deviations.gains(r["identity_shrinkage"], r["deviation_shrinkage"], r["deviation_scale"])

    @cached_property
    def _idx(self):
        return self.align_indices if len(self.align_indices) else None

    @property
    def _scheme(self) -> LandmarkScheme:
        return self.scheme

    @cached_property
    def _index(self) -> dict[str, int]:
        return {e: k for k, e in enumerate(self.expressions)}

    @property
    def bases(self) -> tuple[str, ...]:
        """The base expressions the model knows (at least one of their intensities), in canonical order."""
        return tuple(b for b in BASE_EXPRESSIONS if self.intensities(b))

    @property
    def base_expressions(self) -> tuple[str, ...]:
        """:attr:`bases` by the name main's ``gui.synthesis_state`` asks for (the gui branch reads ``bases``)."""
        return self.bases

    def intensities(self, base: str) -> tuple[str, ...]:
        """Which of ``moderate`` and ``extreme`` the model knows for ``base`` (empty: not this base at all).

        Parameters
        ----------
        base : str
            Base expression, e.g. ``"happy"``.

        Returns
        -------
        tuple of str
            ``("moderate", "extreme")``, one of them, or empty.
        """
        return tuple(i for i in INTENSITIES if f"{base}-{i}" in self._index)

    def check_expression(self, expression: str, what: str = "expression") -> str:
        """``expression`` if the model knows it, else :class:`MienError` listing the ones it knows.

        Parameters
        ----------
        expression : str
            Expression id.
        what : str, default "expression"
            What it is, for the message.

        Returns
        -------
        str
            ``expression`` unchanged.

        Raises
        ------
        MienError
            Not an expression id, or one the model was not trained on.
        """
        check_expression(expression)
        if expression not in self._index:
            raise MienError(f"the model knows no {what} {expression!r}; it was trained on: "
                            f"{', '.join(self.expressions)}")
        return expression

    # -- inference -------------------------------------------------------------------------------------------------

    def _normalise(self, shape: np.ndarray) -> tuple[np.ndarray, tuple]:
        """Shape (n, 2) moved into the model frame (flattened), and the similarity parameters that did it."""
        params = similarity_params(shape, self.reference, self._idx)
        return apply_similarity(shape, *params).reshape(-1), params

    def _check_input(self, shape, expression: str) -> np.ndarray:
        self.check_expression(expression, "source expression")
        return check_nondegenerate(self.scheme.complete_shape(shape, f"{self.scheme.name} shape"))

    def person_vector(self, shape: np.ndarray, expression: str) -> np.ndarray:
        """MAP person vector (HOSVD person mode, Gaussian prior) of an image-frame ``shape`` showing ``expression``.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y) (or of a scheme it derives from).
        expression : str
            The expression ``shape`` shows.

        Returns
        -------
        ndarray, shape (r_person,)
            The person vector.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An expression the model does not know.
        """
        shape = self._check_input(shape, expression)
        x, _ = self._normalise(shape)
        K, k = self._paper_estimator
        e = self._index[expression]
        return K[e] @ x + k[e]

    def cell_shapes(self) -> np.ndarray:
        """(n_people, k, n_points, 2) the model's shape for every training cell (model frame); imputed ones included."""
        return self.person_shapes(self.person_factor)

    def person_shapes(self, u: np.ndarray) -> np.ndarray:
        """Every known expression of HOSVD person vectors ``u`` (..., r_person): shapes (..., k, n_points, 2), model
        frame.

        Parameters
        ----------
        u : ndarray, shape (..., r_person)
            Person vectors.

        Returns
        -------
        ndarray, shape (..., k, n_points, 2)
            Shapes in the model frame.
        """
        u = np.asarray(u, dtype=float)
        out = np.einsum("edp,...p->...ed", self._maps, u) + self.offsets
        return out.reshape(u.shape[:-1] + (len(self.expressions), -1, 2))

    def to_model_frame(self, shape: np.ndarray) -> np.ndarray:
        """An image-frame shape moved into the model frame (similarity on the stable points).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Finite shape, pixel (x, y).

        Returns
        -------
        ndarray, shape (n_points, 2)
            The shape in the model frame.

        Raises
        ------
        ShapeError
            Wrong point count, NaN or inf.
        """
        return self._normalise(check_shape(shape, self.n_points))[0].reshape(-1, 2)

    def _model_frame_all(self, x: np.ndarray, e: int, mode: str) -> np.ndarray:
        """(k, 2n) every known expression of the person in model-frame shape ``x`` (showing ``e``)."""
        if mode == "paper":
            K, k = self._paper_estimator
            return self._maps @ (K[e] @ x + k[e]) + self.offsets
        f = self.basis.T @ (x - self.feature_mean)
        return x + (_transfer_predictions(self.deviations, self._gains, f, e) - f) @ self.basis.T

    def rebuild(self, shape: np.ndarray, expression: str, mode: str = "paper") -> np.ndarray:
        """The shapes ``(k, n_points, 2)`` of every expression the model knows (:attr:`expressions`) for the person in
        ``shape`` (showing ``expression``), in its frame.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y).
        expression : str
            The expression ``shape`` shows.
        mode : str, default "paper"
            ``"paper"`` (from the person vector) or ``"transfer"`` (the observed shape moved).

        Returns
        -------
        ndarray, shape (k, n_points, 2)
            One shape per :attr:`expressions`, in ``shape``'s frame, unclamped.

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An unknown expression or mode.
        """
        shape = self._check_input(shape, expression)
        mode = check_mode(mode)
        x, (z, ca, cb) = self._normalise(shape)
        out = self._model_frame_all(x, self._index[expression], mode).reshape(len(self.expressions), -1, 2)
        return apply_similarity(out, 1.0 / z, cb, ca)

    def target_shape(self, shape: np.ndarray, source: str, targets: Mapping[str, float], *, mode: str = "transfer",
                     clamp: bool = True) -> np.ndarray:
        """``shape`` (showing ``source``) moved to the blend ``targets`` {base: strength}, in ``shape``'s frame.

        Each base expression contributes its Lagrange-interpolated displacement from the person's neutral shape; the
        displacements add up. Strengths above 1 extrapolate, then the PDM clamp keeps the shape plausible.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Complete shape, pixel (x, y) (or of a scheme it derives from).
        source : str
            The expression ``shape`` shows.
        targets : mapping of str to float
            Base expression to strength 0 … 1.5 (0 neutral, ½ moderate, 1 extreme); empty: the person's neutral shape.
        mode : str, default "transfer"
            ``"transfer"`` or ``"paper"``.
        clamp : bool, default True
            Clamp to the PDM (each mode's limit widened to the source's own ``|b_j|``).

        Returns
        -------
        ndarray, shape (n_points, 2)
            The target shape in ``shape``'s frame (aligned back onto it on the stable points).

        Raises
        ------
        ShapeError
            Malformed, incomplete or degenerate shape.
        MienError
            An unknown expression, base or mode, a strength out of range, or a base the model does not know.
        """
        shape = self._check_input(shape, source)
        mode = check_mode(mode)
        weights = self._blend_weights([targets])
        return self._targets(shape[None], np.array([self._index[source]]), weights, mode, clamp)[0]

    def target_shapes(self, shapes: np.ndarray, sources: Sequence[str], targets: Sequence[Mapping[str, float]], *,
                      mode: str = "transfer", clamp: bool = True) -> np.ndarray:
        """Batched :meth:`target_shape` (the same computation): row ``k`` moves ``shapes[k]``, showing
        ``sources[k]``, to the blend ``targets[k]``.

        Parameters
        ----------
        shapes : ndarray, shape (B, n_points, 2)
            Complete shapes of the model's scheme, pixel (x, y), each in its own image frame.
        sources : sequence of str
            The B expression ids the shapes show.
        targets : sequence of mapping of str to float
            The B blends {base expression: strength}.
        mode : str, default "transfer"
            As for :meth:`target_shape`.
        clamp : bool, default True
            As for :meth:`target_shape`.

        Returns
        -------
        ndarray, shape (B, n_points, 2)
            The target shapes, each in its input's frame.

        Raises
        ------
        ShapeError
            ``shapes`` not ``(B, n_points, 2)`` or not finite.
        MienError
            Not one source and one blend per shape, or an unknown expression, base, strength or mode.
        """
        arr = np.asarray(shapes, dtype=float)
        if arr.ndim != 3 or arr.shape[1:] != (self.n_points, 2):
            raise ShapeError(f"shapes must be (B, {self.n_points}, 2), got {arr.shape}")
        if len(sources) != len(arr) or len(targets) != len(arr):
            raise MienError(f"{len(arr)} shapes need as many sources and targets ({len(sources)}, {len(targets)})")
        if not np.isfinite(arr).all():
            raise ShapeError("shapes contain NaN or inf")
        e = np.array([self._index[self.check_expression(src, "source expression")] for src in sources], dtype=int)
        return self._targets(arr, e, self._blend_weights(targets), check_mode(mode), clamp)

    def _blend_weights(self, blends: Sequence[Mapping[str, float]]) -> np.ndarray:
        """(B, k) weights of each blend on the moderate and extreme cells of its base expressions: the Lagrange
        weights through neutral, moderate and extreme (:func:`engine.expressions.strength.strength_weights`, linear
        through neutral and the one intensity the model knows of a base)."""
        w = np.zeros((len(blends), len(self.expressions)))
        rows: dict = {}  # a batch repeats few distinct blends: validate and weigh each once
        for k, targets in enumerate(blends):
            key = tuple(targets.items()) if isinstance(targets, Mapping) else id(targets)
            if key not in rows:
                row = np.zeros(len(self.expressions))
                for base, s in check_targets(targets).items():  # an empty blend is the person's neutral face
                    known = self.intensities(base)
                    if not known:
                        raise MienError(f"the model knows no {base!r} expression; it knows: "
                                        f"{', '.join(self.bases)} (and neutral)")
                    wm, wf = strength_weights(s, "moderate" in known, "extreme" in known)
                    for intensity, weight in (("moderate", wm), ("extreme", wf)):
                        if intensity in known:
                            row[self._index[f"{base}-{intensity}"]] += weight
                rows[key] = row
            w[k] = rows[key]
        return w

    def _targets(self, shapes: np.ndarray, e: np.ndarray, w: np.ndarray, mode: str, clamp: bool) -> np.ndarray:
        """The computation behind :meth:`target_shape`: shapes (B, n, 2) showing cells ``e`` (B,) moved by the
        blend weights ``w`` (B, k) on the expression cells."""
        params = similarity_params(shapes, self.reference, self._idx)
        x = apply_similarity(shapes, *params).reshape(len(shapes), -1)  # (B, 2n) model frame
        if mode == "transfer":
            dev = self.deviations
            f = (x - self.feature_mean) @ self.basis
            v = np.einsum("bij,bj->bi", self._gains[e], f - dev.neutral_mean - dev.means[e])
            # To the person's neutral shape, then each base expression's displacement.
            change = -dev.means[e] - v + w @ dev.means + (w * dev.beta[e]).sum(axis=1)[:, None] * v
            y = x + change @ self.basis.T
        else:
            K, k = self._paper_estimator
            u = np.einsum("bpd,bd->bp", K[e], x) + k[e]
            G = self._maps
            n0 = N0
            y = (1.0 - w.sum(axis=1))[:, None] * (u @ G[n0].T + self.offsets[n0])
            for t in np.flatnonzero(w.any(axis=0)):
                y += w[:, t, None] * (u @ G[t].T + self.offsets[t])
        y = y.reshape(shapes.shape)
        xs = x.reshape(shapes.shape)
        if clamp:
            y = self._clamp(y, xs)
        # Align back onto the source (in the model frame) on the stable points, then to the image frame.
        y = align_batch(y, xs, self._idx)
        z, ca, cb = params
        return apply_similarity(y, 1.0 / z, cb, ca)

    def _clamp(self, y: np.ndarray, source: np.ndarray) -> np.ndarray:
        """Move only the PDM parameters beyond ``±3√λ_j`` back to the limit (the residual detail stays); batched
        over leading dimensions of ``y`` and ``source`` (..., n, 2).

        A face that is itself outside the training range (a turned head, an odd jaw) keeps its own parameters: the
        limit of each mode is widened to the source's ``|b_j|``, so strength 0 never distorts the input.
        """
        return self.pdm.clamp_shape(y, limits=self.pdm.limits(at_least=self.pdm.tangent_params(source)))

    # -- persistence -----------------------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model (kind ``expression``).

        Parameters
        ----------
        path : str or Path
            File to write (atomically).
        """
        meta = {"scheme": self.scheme.name, "scheme_definition": self.scheme.to_dict(), "people": list(self.people),
                "n_points": self.n_points, "noise": self.noise, "regularisation": dict(self.regularisation),
                "info": dict(self.info), "expressions": list(self.expressions)}
        d = self.deviations
        arrays = {"imputed": self.imputed, "reference": self.reference, "feature_mean": self.feature_mean,
                  "offsets": self.offsets, "basis": self.basis, "core": self.core,
                  "person_factor": self.person_factor, "expression_factor": self.expression_factor,
                  "feature_factor": self.feature_factor, "prior_mean": self.prior_mean, "prior_cov": self.prior_cov,
                  "align_indices": self.align_indices, "dev_neutral_mean": d.neutral_mean, "dev_means": d.means,
                  "dev_identity_factor": d.identity_factor, "dev_deviation_factors": d.deviation_factors,
                  "dev_beta": d.beta, **self.pdm.to_arrays("pdm_")}
        save_model(path, KIND, meta, arrays)

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "ExpressionModel":
        """Load a model saved by :meth:`save`; foreign, corrupt or inconsistent files raise :class:`ModelError`.

        Parameters
        ----------
        path : str or Path
            A file written by :meth:`save`.
        scheme : str, optional
            Scheme name the model must be for; None accepts any.

        Returns
        -------
        ExpressionModel
            The model.

        Raises
        ------
        ModelError
            Missing, foreign, corrupt, tampered or inconsistent file, or the wrong scheme.
        """
        meta, arrays = load_model(path, KIND, scheme=scheme)
        try:
            people = tuple(str(p) for p in meta["people"])
            n = int(meta["n_points"])
            noise = float(meta["noise"])
            reg = {k: float(meta["regularisation"][k])
                   for k in ("paper", "deviation_scale", "identity_shrinkage", "deviation_shrinkage")}
            try:
                expressions = check_expressions([str(e) for e in meta["expressions"]])
            except DatasetError as exc:
                raise ModelError(f"{path}: bad expression list ({exc})") from None
            if list(expressions) != [str(e) for e in meta["expressions"]]:
                raise ModelError(f"{path}: expression list out of order (tampered or corrupt)")
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: malformed expression-model metadata ({exc!r})") from None
        m, d2, ne = len(people), 2 * n, len(expressions)
        ref = require(arrays, path, "reference", (n, 2))
        fmean = require(arrays, path, "feature_mean", (d2,))
        basis = require(arrays, path, "basis", (d2, None))
        offsets = require(arrays, path, "offsets", (ne, d2))
        core = require(arrays, path, "core", (None, None, None))
        rp, re_, rf = core.shape
        up = require(arrays, path, "person_factor", (m, rp))
        ue = require(arrays, path, "expression_factor", (ne, re_))
        uf = require(arrays, path, "feature_factor", (basis.shape[1], rf))
        mu = require(arrays, path, "prior_mean", (rp,))
        cov = require(arrays, path, "prior_cov", (rp, rp))
        imputed = require(arrays, path, "imputed", (m, ne))
        idx = require(arrays, path, "align_indices", (None,))
        nf = basis.shape[1]
        ident = require(arrays, path, "dev_identity_factor", (nf, None))
        dev = Deviations(require(arrays, path, "dev_neutral_mean", (nf,)), require(arrays, path, "dev_means", (ne, nf)),
                         ident, require(arrays, path, "dev_deviation_factors", (ne, nf, ident.shape[1])),
                         require(arrays, path, "dev_beta", (ne, ne)))
        pdm = PointDistributionModel.from_arrays(arrays, meta, path, prefix="pdm_")
        scheme = _model_scheme(meta, path, n)
        if pdm.n_points != n or imputed.dtype != bool or idx.dtype.kind not in "iu" or \
                (idx.size and (idx.min() < 0 or idx.max() >= n)):
            raise ModelError(f"{path}: inconsistent expression-model arrays (tampered or corrupt)")
        require_spread(ref[np.unique(idx)], path, "alignment points")  # else the user's face.pts would be blamed
        for name, u in (("person", up), ("expression", ue), ("feature", uf), ("feature basis", basis)):
            if not np.allclose(u.T @ u, np.eye(u.shape[1]), atol=1e-6):
                raise ModelError(f"{path}: {name} factor is not orthonormal (tampered or corrupt)")
        if not (noise > 0 and np.isfinite(noise)) or not all(np.isfinite(v) and v >= 0 for v in reg.values()) \
                or reg["paper"] <= 0 or reg["deviation_scale"] <= 0:
            raise ModelError(f"{path}: bad noise or regularisation values")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise ModelError(f"{path}: prior covariance is not positive definite (tampered or corrupt)") from None
        return cls(scheme, people, imputed, pdm, ref, fmean, basis, offsets, core, up, ue, uf, mu, cov,
                   noise, dev, reg, idx.astype(int), meta_info(meta, path), expressions)


def _model_scheme(meta: dict, path, n_points: int) -> LandmarkScheme:
    """The scheme a model file carries (``scheme_definition``); a file from before models carried it names a
    bundled one, or is refused saying to retrain it."""
    if "scheme_definition" in meta:
        try:
            scheme = LandmarkScheme.from_dict(meta["scheme_definition"])
        except SchemeError as exc:
            raise ModelError(f"{path}: the model's scheme is unusable ({exc})") from None
        if scheme.n_points != n_points or scheme.name != str(meta.get("scheme")):
            raise ModelError(f"{path}: the model's scheme {scheme.name!r} ({scheme.n_points} points) does not match "
                             f"the model ({meta.get('scheme')!r}, {n_points} points)")
        return scheme
    if str(meta.get("scheme")) not in bundled_schemes():
        raise ModelError(f"{path}: an older expression model that names scheme {meta.get('scheme')!r} without "
                         f"carrying it, and this Mien has no such scheme; retrain it with `mien train-expressions`")
    return require_scheme(meta, path, n_points)


def default_model_path() -> Path:
    """Path of the bundled default model (``resources/models/expressions-face78.npz``)."""
    return resources.path("models", "expressions-face78.npz")


@cache
def load_default_expression_model() -> ExpressionModel:
    """The bundled default face78 expression model (loaded once)."""
    path = default_model_path()
    if not path.exists():
        raise ModelError(f"{path}: the bundled expression model is missing; build it with `mien train-expressions`")
    return ExpressionModel.load(path, scheme="face78")
