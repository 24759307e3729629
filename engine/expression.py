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
:mod:`engine.strength`, blends add displacements, the result is clamped to the PDM (only the parameters beyond
``±3√λ_j`` move) and aligned back onto the source on its stable points.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path

import numpy as np

import resources
from engine.constants import EXPRESSIONS, N_EXPRESSIONS, NEUTRAL
from engine.dataset import Dataset
from engine.errors import DatasetError, MienError, ModelError, ShapeError
from engine.hosvd import mode_n_product, truncated_hosvd, truncated_reconstruction
from engine.model_io import load_model, meta_info, require, require_scheme, save_model
from engine.pdm import PointDistributionModel
from engine.procrustes import align_batch, apply_similarity, similarity_params
from engine.progress import ProgressCallback
from engine.scheme import LandmarkScheme, load_scheme
from engine.strength import lagrange_weights
from engine.validation import check_expression, check_mode, check_nondegenerate, check_shape, check_targets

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
DEFAULT_LAMBDA = 1.0  # λ and deviation scale when cross-validation is impossible (CK+ chooses 3 and 1)
DEFAULT_DEVIATION_SCALE = 1.0
EXPR_INDEX = {e: k for k, e in enumerate(EXPRESSIONS)}


# ----------------------------------------------------------------------------------------------------------------
# The model frame


def alignment_points(scheme: LandmarkScheme) -> np.ndarray | None:
    """The points that fix the model frame: the scheme's stable points (all points if it names fewer than 3)."""
    return np.asarray(scheme.stable, dtype=int) if len(scheme.stable) >= 3 else None


# ----------------------------------------------------------------------------------------------------------------
# Training core (array level, shared with the evaluation)


def impute_tensor(A: np.ndarray, observed: np.ndarray, ranks: Sequence[int | None], *, n_iter: int = 200,
                  tol: float = 1e-6, start: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Fill the unobserved cells of ``A`` (people × expressions × features) by iterated truncated-HOSVD refits.

    Starts from person mean + expression mean offset (or ``start``) and alternates low-rank reconstruction ↔ refill
    until the filled cells change by less than ``tol`` (relative). Returns (filled tensor, iterations used). The
    reconstruction is :func:`engine.hosvd.truncated_reconstruction` (sequentially truncated HOSVD).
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
    for it in range(1, n_iter + 1):
        R = truncated_reconstruction(F, ranks)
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


def _fit_arrays(tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme, pdm_mean: np.ndarray,
                opts: dict) -> _Fit:
    """Train the decomposition on a (m, 13, n, 2) shape tensor with an observed mask."""
    idx = alignment_points(scheme)
    shapes = tensor[observed]
    aligned = align_batch(shapes, np.broadcast_to(pdm_mean, shapes.shape), idx).reshape(len(shapes), -1)
    fmean = aligned.mean(axis=0)
    _, sv, vt = np.linalg.svd(aligned - fmean, full_matrices=False)
    var = sv ** 2
    l = int(np.searchsorted(np.cumsum(var) / var.sum(), opts["feature_variance"] - 1e-12) + 1)
    l = max(1, min(l, int((var > 1e-14 * var[0]).sum())))
    basis = vt[:l].T
    m = len(tensor)
    A = np.zeros((m, N_EXPRESSIONS, l))
    A[observed] = (aligned - fmean) @ basis
    raw = A.copy()
    # Centre each expression slice on its mean, estimated from displacements paired with the same person's neutral
    # shape (lower variance than raw means over different people); the HOSVD then models person deviations.
    emean = _expression_means(A, observed)
    A = np.where(observed[..., None], A - emean[None], 0.0)
    ranks = (min(opts["person_rank"], m), min(opts["expression_rank"], N_EXPRESSIONS),
             None if opts["feature_rank"] is None else min(opts["feature_rank"], l))
    filled, n_iter = impute_tensor(A, observed, ranks, n_iter=opts["n_iter"], tol=opts["tol"])
    core, factors = truncated_hosvd(filled, ranks)
    up = factors[0]
    prior_mean = up.mean(axis=0)
    prior_cov = np.cov(up.T, bias=False).reshape(up.shape[1], up.shape[1]) + 1e-9 * np.eye(up.shape[1])
    # The noise unit is the mean variance per feature of the centred observed cells (not the in-sample residual,
    # which vanishes when the person rank reaches the number of people); λ scales it.
    noise = max(float((A[observed] ** 2).mean()), 1e-300)
    offsets = fmean[None] + emean @ basis.T
    return _Fit(pdm_mean, fmean, basis, filled, core, tuple(factors), prior_mean, prior_cov, noise, n_iter, offsets,
                Deviations.from_shapes(raw, observed, basis if opts["robust_means"] else None))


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
    def from_shapes(cls, X: np.ndarray, observed: np.ndarray, basis: np.ndarray | None = None) -> "Deviations":
        """Estimate from feature vectors ``X`` (m, 13, d) with an observed mask.

        With ``basis`` (coordinates = basis @ features), each expression's displacement ``d_e`` is the per-point
        geometric median of the paired displacements (it minimises the mean point distance, the measure of NME)
        rather than their mean.
        """
        n0 = EXPR_INDEX[NEUTRAL]
        has0 = observed[:, n0]
        neutral = X[has0, n0] if has0.sum() >= 2 else X[observed]
        nbar = neutral.mean(axis=0)
        d = np.zeros((N_EXPRESSIONS, X.shape[2]))
        dev_rows: list[np.ndarray] = [np.zeros((0, X.shape[2]))] * N_EXPRESSIONS
        for e in range(N_EXPRESSIONS):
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
        dev = np.zeros((N_EXPRESSIONS, X.shape[2], r))
        for e, rows in enumerate(dev_rows):
            f = _factor(rows)
            dev[e, :, :f.shape[1]] = f
        beta = np.eye(N_EXPRESSIONS)  # a shape's own deviation is itself
        for s in range(N_EXPRESSIONS):
            for t in range(N_EXPRESSIONS):
                if s == n0 or t == n0 or s == t or EXPRESSIONS[s].split("-")[0] != EXPRESSIONS[t].split("-")[0]:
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
        """
        sid = _shrunk(self.identity_factor, identity_shrinkage)
        chol = np.linalg.cholesky(sid)
        cinv = np.linalg.inv(chol)
        d = len(sid)
        P, mu, Pinv = np.zeros((N_EXPRESSIONS, d, d)), np.zeros((N_EXPRESSIONS, d)), np.zeros((N_EXPRESSIONS, d, d))
        for e in range(N_EXPRESSIONS):
            if not self.deviation_factors[e].any():
                continue
            lam, q = np.linalg.eigh(cinv @ _shrunk(self.deviation_factors[e], deviation_shrinkage) @ cinv.T)
            P[e], mu[e], Pinv[e] = chol @ q, np.maximum(lam, 0.0), q.T @ cinv
        return P, mu, Pinv

    def gains(self, identity_shrinkage: float, deviation_shrinkage: float, scale: float,
              eigen: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        """(13, d, d) posterior-mean maps ``W_s``: ``E[v_s | x_s] = W_s (x_s − n̄ − d_s)``."""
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
    n0 = EXPR_INDEX[NEUTRAL]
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
    """Summed point errors (model frame) over held-out observed pairs: paper per λ, transfer per deviation scale."""
    G = fit.person_maps
    people = [np.flatnonzero(observed[i]) for i in range(len(x))]
    people = [(i, obs) for i, obs in enumerate(people) if len(obs) >= 2]

    def err(pred, xs, off):  # pred (src, tgt, 2n) against xs (tgt, 2n)
        e = np.linalg.norm((pred - xs[None]).reshape(len(xs), len(xs), -1, 2), axis=-1).mean(axis=-1)
        return float(e[off].sum())

    paper = np.zeros(len(lams))
    for k, lam in enumerate(lams):
        K, kk = fit.estimators(lam)
        for i, obs in people:
            xs = x[i, obs]
            u = np.einsum("opd,od->op", K[obs], xs) + kk[obs]  # person vector from each observed source
            paper[k] += err(np.einsum("edp,op->oed", G[obs], u) + fit.offsets[obs], xs, ~np.eye(len(obs), dtype=bool))
    transfer = np.zeros(len(scales))
    eigen = fit.deviations.gain_eigen(opts["identity_shrinkage"], opts["deviation_shrinkage"])
    for k, scale in enumerate(scales):
        W = fit.deviations.gains(0, 0, scale, eigen)
        dev = fit.deviations
        for i, obs in people:  # _transfer_predictions for every observed source at once
            xs = x[i, obs]
            fs = (xs - fit.feature_mean) @ fit.basis
            v = np.einsum("oij,oj->oi", W[obs], fs - dev.neutral_mean - dev.means[obs])
            neutral = fs - dev.means[obs] - v
            pred_f = neutral[:, None] + dev.means[obs][None] + dev.beta[np.ix_(obs, obs)][..., None] * v[:, None]
            pred = xs[:, None] + (pred_f - fs[:, None]) @ fit.basis.T
            transfer[k] += err(pred, xs, ~np.eye(len(obs), dtype=bool))
    count = sum(len(obs) * (len(obs) - 1) for _, obs in people)
    return paper, transfer, count


def _cross_validate(tensor, observed, scheme, pdm_mean, opts, progress=None, done=0, total=1) -> dict:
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
        if train.sum() < 2 or not all(observed[train][:, e].any() for e in range(N_EXPRESSIONS)):
            continue
        fit = _fit_arrays(tensor[train], observed[train], scheme, pdm_mean, opts)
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


def resolve_options(options: Mapping) -> dict:
    """Default options updated by ``options``; unknown names raise :class:`MienError`."""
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
    """A trained person × expression decomposition of landmark shapes, with its PDM for clamping."""

    scheme: str
    people: tuple[str, ...]
    imputed: np.ndarray  # (n_people, 13) bool: cells filled by imputation
    pdm: PointDistributionModel
    reference: np.ndarray  # (n_points, 2) model frame (= PDM mean)
    feature_mean: np.ndarray  # (2 n_points,)
    basis: np.ndarray  # (2 n_points, n_features) orthonormal PCA basis of the feature vectors
    offsets: np.ndarray  # (13, 2 n_points) each expression's shape at the mean person (model frame, flattened)
    core: np.ndarray  # (r_person, r_expr, r_feat)
    person_factor: np.ndarray  # (n_people, r_person)
    expression_factor: np.ndarray  # (13, r_expr)
    feature_factor: np.ndarray  # (n_features, r_feat)
    prior_mean: np.ndarray  # (r_person,)
    prior_cov: np.ndarray  # (r_person, r_person)
    noise: float  # σ²: mean variance per feature of the centred observed cells (λ scales it)
    deviations: Deviations  # Gaussian identity/deviation statistics for ``transfer``
    regularisation: Mapping[str, float]  # "paper": λ; "deviation_scale", "identity_shrinkage", "deviation_shrinkage"
    align_indices: np.ndarray  # points that fix the model frame (stable points), or all points if empty
    info: Mapping  # training record: options, cross-validation errors, imputation iterations

    # -- construction -------------------------------------------------------------------------------------------

    @classmethod
    def from_dataset(cls, dataset: Dataset, *, progress: ProgressCallback | None = None,
                     **options) -> "ExpressionModel":
        """Train on a ``<person>/<expression>`` dataset (incomplete data are imputed; λ cross-validated)."""
        resolve_options(options)
        dataset.check_trainable()
        tensor, observed, people = dataset.shape_tensor()
        return cls.from_tensor(tensor, observed, dataset.scheme, people, progress=progress, **options)

    @classmethod
    def from_tensor(cls, tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme | str,
                    people: Sequence[str] | None = None, *, progress: ProgressCallback | None = None,
                    **options) -> "ExpressionModel":
        """Train on shapes ``(n_people, 13, n_points, 2)`` (NaN where ``observed`` is False)."""
        opts = resolve_options(options)
        scheme = load_scheme(scheme) if isinstance(scheme, str) else scheme
        tensor = np.asarray(tensor, dtype=float)
        observed = np.asarray(observed, dtype=bool)
        if tensor.ndim != 4 or tensor.shape[1:] != (N_EXPRESSIONS, scheme.n_points, 2) or \
                observed.shape != tensor.shape[:2]:
            raise DatasetError(f"expected shapes (people, {N_EXPRESSIONS}, {scheme.n_points}, 2) with a matching mask")
        if not np.isfinite(tensor[observed]).all():
            raise DatasetError("observed training shapes contain NaN or inf")
        if len(tensor) < 2 or not observed.any(axis=0).all():
            raise DatasetError("training needs two people at least and every expression shown by someone")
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
        fit = _fit_arrays(tensor, observed, scheme, pdm.mean, opts)
        if cv:
            record = _cross_validate(tensor, observed, scheme, pdm.mean, opts, progress, 1, total)
            reg = {"paper": record["paper"], "deviation_scale": record["deviation_scale"]}
        else:
            record = {}
            reg = {"paper": float(opts["regularisation"]), "deviation_scale": float(opts["deviation_scales"][0])}
        reg.update(identity_shrinkage=float(opts["identity_shrinkage"]),
                   deviation_shrinkage=float(opts["deviation_shrinkage"]))
        info = {"options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()},
                "imputation_iterations": fit.n_iter, "cross_validation": record}
        idx = alignment_points(scheme)
        model = cls(scheme.name, people, ~observed, pdm, fit.reference, fit.feature_mean, fit.basis, fit.offsets,
                    fit.core, fit.factors[0], fit.factors[1], fit.factors[2], fit.prior_mean, fit.prior_cov,
                    float(fit.noise), fit.deviations, reg, np.asarray([] if idx is None else idx, dtype=int), info)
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
        return _Fit(self.reference, self.feature_mean, self.basis, np.zeros((0, N_EXPRESSIONS, 0)), self.core,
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

    @cached_property
    def _scheme(self) -> LandmarkScheme:
        return load_scheme(self.scheme)

    # -- inference -------------------------------------------------------------------------------------------------

    def _normalise(self, shape: np.ndarray) -> tuple[np.ndarray, tuple]:
        """Shape (n, 2) moved into the model frame (flattened), and the similarity parameters that did it."""
        params = similarity_params(shape, self.reference, self._idx)
        return apply_similarity(shape, *params).reshape(-1), params

    def _check_input(self, shape, expression: str) -> np.ndarray:
        check_expression(expression)
        return check_nondegenerate(self._scheme.complete_shape(shape, f"{self.scheme} shape"))

    def person_vector(self, shape: np.ndarray, expression: str) -> np.ndarray:
        """MAP person vector (HOSVD person mode, Gaussian prior) of an image-frame ``shape`` showing ``expression``."""
        shape = self._check_input(shape, expression)
        x, _ = self._normalise(shape)
        K, k = self._paper_estimator
        e = EXPR_INDEX[expression]
        return K[e] @ x + k[e]

    def cell_shapes(self) -> np.ndarray:
        """(n_people, 13, n_points, 2) the model's shape for every training cell (model frame); imputed ones included."""
        out = np.einsum("edp,ip->ied", self._maps, self.person_factor) + self.offsets[None]
        return out.reshape(len(self.people), N_EXPRESSIONS, -1, 2)

    def to_model_frame(self, shape: np.ndarray) -> np.ndarray:
        """An image-frame shape moved into the model frame (similarity on the stable points)."""
        return self._normalise(check_shape(shape, self.n_points))[0].reshape(-1, 2)

    def _model_frame_all(self, x: np.ndarray, e: int, mode: str) -> np.ndarray:
        """(13, 2n) every expression of the person in model-frame shape ``x`` (showing ``e``)."""
        if mode == "paper":
            K, k = self._paper_estimator
            return self._maps @ (K[e] @ x + k[e]) + self.offsets
        f = self.basis.T @ (x - self.feature_mean)
        return x + (_transfer_predictions(self.deviations, self._gains, f, e) - f) @ self.basis.T

    def rebuild(self, shape: np.ndarray, expression: str, mode: str = "paper") -> np.ndarray:
        """All 13 shapes ``(13, n_points, 2)`` of the person in ``shape`` (showing ``expression``), in its frame."""
        shape = self._check_input(shape, expression)
        mode = check_mode(mode)
        x, (z, ca, cb) = self._normalise(shape)
        out = self._model_frame_all(x, EXPR_INDEX[expression], mode).reshape(N_EXPRESSIONS, -1, 2)
        return apply_similarity(out, 1.0 / z, cb, ca)

    def target_shape(self, shape: np.ndarray, source: str, targets: Mapping[str, float], *, mode: str = "transfer",
                     clamp: bool = True) -> np.ndarray:
        """``shape`` (showing ``source``) moved to the blend ``targets`` {base: strength}, in ``shape``'s frame.

        Each base expression contributes its Lagrange-interpolated displacement from the person's neutral shape; the
        displacements add up. Strengths above 1 extrapolate, then the PDM clamp keeps the shape plausible.
        """
        shape = self._check_input(shape, source)
        mode = check_mode(mode)
        weights = []
        for base, s in check_targets(targets).items():  # an empty blend is the person's neutral face
            _, wm, wf = lagrange_weights(s)
            weights.append((EXPR_INDEX[f"{base}-moderate"], wm, EXPR_INDEX[f"{base}-extreme"], wf))
        x, params = self._normalise(shape)
        e = EXPR_INDEX[source]
        n0 = EXPR_INDEX[NEUTRAL]
        if mode == "transfer":
            dev = self.deviations
            f = self.basis.T @ (x - self.feature_mean)
            v = self._gains[e] @ (f - dev.neutral_mean - dev.means[e])
            change = -dev.means[e] - v  # to the person's neutral shape …
            for em, wm, ef, wf in weights:  # … then each base expression's displacement
                change += wm * (dev.means[em] + dev.beta[e, em] * v) + wf * (dev.means[ef] + dev.beta[e, ef] * v)
            y = x + self.basis @ change
        else:
            K, k = self._paper_estimator
            u = K[e] @ x + k[e]
            G = self._maps
            base = G[n0] @ u + self.offsets[n0]
            y = base.copy()
            for em, wm, ef, wf in weights:
                y += wm * (G[em] @ u + self.offsets[em] - base) + wf * (G[ef] @ u + self.offsets[ef] - base)
        y = y.reshape(-1, 2)
        if clamp:
            y = self._clamp(y, x.reshape(-1, 2))
        # Align back onto the source (in the model frame) on the stable points, then to the image frame.
        y = align_batch(y, x.reshape(-1, 2), self._idx)
        z, ca, cb = params
        return apply_similarity(y, 1.0 / z, cb, ca)

    def _clamp(self, y: np.ndarray, source: np.ndarray) -> np.ndarray:
        """Move only the PDM parameters beyond ``±3√λ_j`` back to the limit (the residual detail stays).

        A face that is itself outside the training range (a turned head, an odd jaw) keeps its own parameters: the
        limit of each mode is widened to the source's ``|b_j|``, so strength 0 never distorts the input.
        """
        return self.pdm.clamp_shape(y, limits=self.pdm.limits(at_least=self.pdm.tangent_params(source)))

    # -- persistence -----------------------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model (kind ``expression``)."""
        meta = {"scheme": self.scheme, "people": list(self.people), "n_points": self.n_points,
                "noise": self.noise, "regularisation": dict(self.regularisation), "info": dict(self.info),
                "expressions": list(EXPRESSIONS)}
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
        """Load a model saved by :meth:`save`; foreign, corrupt or inconsistent files raise :class:`ModelError`."""
        meta, arrays = load_model(path, KIND, scheme=scheme)
        try:
            people = tuple(str(p) for p in meta["people"])
            n = int(meta["n_points"])
            noise = float(meta["noise"])
            reg = {k: float(meta["regularisation"][k])
                   for k in ("paper", "deviation_scale", "identity_shrinkage", "deviation_shrinkage")}
            if tuple(meta["expressions"]) != EXPRESSIONS:
                raise ModelError(f"{path}: model's expression list differs from this Mien's")
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: malformed expression-model metadata ({exc!r})") from None
        m, d2, ne = len(people), 2 * n, N_EXPRESSIONS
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
        require_scheme(meta, path, n)
        if pdm.n_points != n or imputed.dtype != bool or idx.dtype.kind not in "iu" or \
                (idx.size and (idx.min() < 0 or idx.max() >= n)):
            raise ModelError(f"{path}: inconsistent expression-model arrays (tampered or corrupt)")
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
        return cls(str(meta["scheme"]), people, imputed, pdm, ref, fmean, basis, offsets, core, up, ue, uf, mu, cov,
                   noise, dev, reg, idx.astype(int), meta_info(meta, path))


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
