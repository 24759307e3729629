"""Training the expression decomposition on arrays: options, the shape tensor checked, the model frame, the
imputation of missing cells, the truncated HOSVD and its Gaussian prior, and the cross-validation of λ and the
deviation scale (:class:`~engine.expressions.expression.ExpressionModel` wraps the result; the evaluation reuses it).

The steps are those of :mod:`engine.expressions.expression`'s description (1–5).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from engine.constants import EXPRESSIONS, N_EXPRESSIONS
from engine.errors import DatasetError, MienError
from engine.expressions.deviations import Deviations
from engine.expressions.expression_ids import N0, check_expressions
from engine.expressions.hosvd import mode_n_product, truncated_hosvd, truncated_projection
from engine.shapes.procrustes import align_batch, apply_similarity, similarity_params
from engine.shapes.scheme import LandmarkScheme, load_scheme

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
class TensorFit:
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
        """Per source expression, ``(K_s, k_s)`` with MAP person vector ``u = K_s x + k_s`` at noise ``λσ²``.

        Parameters
        ----------
        lam : float
            ``λ``, the noise's scale.

        Returns
        -------
        K : ndarray, shape (k, r_person, 2n)
            Gain per source expression.
        k : ndarray, shape (k, r_person)
            Offset per source expression.
        """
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


def fit_tensor(tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme, pdm_mean: np.ndarray,
                opts: dict, start: ImputationStart | None = None, expressions: tuple[str, ...] = EXPRESSIONS) -> TensorFit:
    """Train the decomposition on a shape tensor of ``expressions`` with an observed mask.

    Parameters
    ----------
    tensor : ndarray, shape (m, k, n, 2)
        Checked shapes (:func:`check_tensor`), anything in unobserved cells.
    observed : ndarray of bool, shape (m, k)
        Which cells are data.
    scheme : LandmarkScheme
        Their scheme (its stable points fix the model frame).
    pdm_mean : ndarray, shape (n, 2)
        The model frame.
    opts : dict
        Resolved options (:func:`resolve_options`).
    start : ImputationStart, optional
        Where the imputation of the missing cells begins; None: person mean + expression mean.
    expressions : tuple of str, default EXPRESSIONS
        The k expressions, canonical order.

    Returns
    -------
    TensorFit
        Everything the model and the evaluation need.
    """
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
    return TensorFit(pdm_mean, fmean, basis, filled, core, tuple(factors), prior_mean, prior_cov, noise, n_iter, offsets,
                Deviations.from_shapes(raw, observed, basis if opts["robust_means"] else None, expressions))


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


def _pair_errors(fit: TensorFit, x: np.ndarray, observed: np.ndarray, lams: Sequence[float],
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
        # transfer_predictions: x_s + (d_t − d_s) + (β_st − 1) v_s, in coordinates.
        for lo in range(0, len(src), 65536):
            rows = np.arange(lo, min(lo + 65536, len(src)))
            pred = xc[src[rows]] + shift[t[rows]] - shift[s[rows]] + gain[rows, None] * vx[src[rows]]
            transfer[k] += err(pred, rows)
    return paper, transfer, len(src)


def cross_validate(tensor, observed, scheme, pdm_mean, opts, progress=None, done=0, total=1, start=None,
                    expressions=EXPRESSIONS) -> dict:
    """Choose λ (paper) and the deviation scale (transfer) by K-fold cross-validation over the training people.

    Parameters
    ----------
    tensor : ndarray, shape (m, k, n, 2)
        Checked shapes, as for :func:`fit_tensor`.
    observed : ndarray of bool, shape (m, k)
        Which cells are data.
    scheme : LandmarkScheme
        Their scheme.
    pdm_mean : ndarray, shape (n, 2)
        The model frame.
    opts : dict
        Resolved options (the candidates ``lambdas``, ``deviation_scales``, ``cv_folds``).
    progress : ProgressCallback, optional
        Called after each fold.
    done : int, default 0
        Progress steps already done before the folds.
    total : int, default 1
        Progress steps in all.
    start : ImputationStart, optional
        The whole training's fill, to start each fold's imputation.
    expressions : tuple of str, default EXPRESSIONS
        The k expressions.

    Returns
    -------
    dict
        The candidates, their mean errors per held-out pair, the pair count, the chosen ``paper`` λ and
        ``deviation_scale`` (defaults and a ``note`` when too few people for any fold).
    """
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
        fit = fit_tensor(tensor[train], observed[train], scheme, pdm_mean, opts, None if start is None else start[train],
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


def check_tensor(tensor, observed, scheme, expressions=None):
    """The scheme, shapes, mask and expression list of training data, checked; the expressions come back in
    canonical order, the tensor's columns with them.

    Parameters
    ----------
    tensor : array_like, shape (m, k, n, 2)
        Shapes, NaN where unobserved.
    observed : array_like of bool, shape (m, k)
        Which cells are data.
    scheme : LandmarkScheme or str
        The scheme (or a bundled name / scheme file).
    expressions : sequence of str, optional
        The k expression ids of the columns; None: all 13.

    Returns
    -------
    tuple
        ``(scheme, tensor, observed, expressions)``, checked and in canonical order.

    Raises
    ------
    DatasetError
        Wrong shapes, a bad expression list, NaN in observed cells, fewer than two people, an expression nobody shows.
    """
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

