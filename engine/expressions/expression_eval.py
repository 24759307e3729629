"""Landmark NME of expression prediction: cross-validated by person (or train/test) on a ``<person>/<expression>`` set.

People are split into ``folds`` groups (person ``i`` in fold ``i mod k``; ``folds=None`` or as many folds as people:
leave-one-person-out). For each fold a model is trained on the other people (its own cross-validation of λ and the
deviation scale included) and, for every held-out person, every observed source expression and every other
observed target expression, each method predicts the target shape from the source shape alone:

- ``none``: the source shape unchanged;
- ``mean_delta``: source + the average training displacement source → target (model frame);
- ``paper`` / ``transfer``: :meth:`ExpressionModel.target_shapes` in that mode (clamped, aligned back), the very
  computation :meth:`ExpressionModel.target_shape` does for one shape.

The prediction is aligned onto the true target by a similarity estimated on the scheme's stable points only, then
the mean point error over the *observed* points (points derived from other schemes, e.g. face78's 68–77 from 68-point
files, are left out) is divided by the distance of the scheme's normalisation points (outer eye corners).

Beside the errors, how large the ``transfer`` synthesis is against the truth (:func:`magnitude_summary`): for every
pair from neutral, the synthesised and the real displacement of each observed point from the neutral shape (the
truth aligned onto it on the stable points, as synthesis aligns its target), in eye distances.

Cost: one training per fold (shapes are read once; the fold's own cross-validation starts its imputations from the
fold's), every prediction of a fold in one batched call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.constants import EXPRESSIONS, N_EXPRESSIONS, NEUTRAL
from engine.shapes.dataset import Dataset
from engine.errors import DatasetError, MienError
from engine.expressions.expression import ExpressionModel
from engine.expressions.expression_training import alignment_points
from engine.shapes.procrustes import align_batch, apply_similarity, similarity_params
from engine.progress import ProgressCallback
from engine.shapes.scheme import LandmarkScheme

METHODS = ("none", "mean_delta", "paper", "transfer")
#: Folds by person unless asked otherwise (``folds=None``: leave-one-person-out).
DEFAULT_FOLDS = 10
#: Predictions per batched call (bounds the memory of a fold's predictions).
BATCH = 4096


@dataclass(frozen=True)
class _Data:
    tensor: np.ndarray  # (m, 13, n, 2)
    observed: np.ndarray  # (m, 13)
    measured: np.ndarray  # (n,) bool: points observed (not derived) in every cell
    people: list[str]


def _load(dataset: Dataset) -> _Data:
    """Every shape of the dataset, read once, and which points are observed (not derived) in all of them."""
    people = dataset.labelled_people
    tensor = np.full((len(people), N_EXPRESSIONS, dataset.scheme.n_points, 2), np.nan)
    observed = np.zeros((len(people), N_EXPRESSIONS), dtype=bool)
    derived = np.zeros(dataset.scheme.n_points, dtype=bool)
    for i, p in enumerate(people):
        for j, e in enumerate(EXPRESSIONS):
            if dataset.has_landmarks(p, e):
                tensor[i, j], d = dataset.load_shape(p, e)
                observed[i, j] = True
                derived |= d
    if derived.all():
        raise DatasetError(f"{dataset.root}: every point is derived; nothing observed to measure")
    return _Data(tensor, observed, ~derived, people)


def target_of(expression: str) -> dict[str, float]:
    """The ``targets`` mapping for :meth:`ExpressionModel.target_shape` that means expression id ``expression``.

    Parameters
    ----------
    expression : str
        Expression id, e.g. ``"happy-moderate"``.

    Returns
    -------
    dict of str to float
        ``{}`` for neutral, else ``{base: 0.5}`` (moderate) or ``{base: 1.0}`` (extreme).
    """
    if expression == NEUTRAL:
        return {}  # the empty blend: the person's neutral face
    base, intensity = expression.split("-")
    return {base: 0.5 if intensity == "moderate" else 1.0}


def nme(pred: np.ndarray, truth: np.ndarray, stable: np.ndarray | None, measured: np.ndarray,
        normalisation: tuple[int, int]) -> np.ndarray:
    """NME of ``pred`` against ``truth`` (batched ``(..., n, 2)``): aligned on ``stable``, mean over ``measured``.

    Parameters
    ----------
    pred : ndarray, shape (..., n, 2)
        Predicted shapes, pixel (x, y).
    truth : ndarray, shape (..., n, 2)
        True shapes.
    stable : ndarray of int or None
        Points the alignment of ``pred`` onto ``truth`` is estimated on; None: all.
    measured : ndarray of bool, shape (n,)
        Points the error is averaged over.
    normalisation : (int, int)
        The two points whose distance on ``truth`` normalises the error.

    Returns
    -------
    ndarray, shape (...)
        Mean point error over ``measured`` divided by the normalisation distance.
    """
    aligned = align_batch(pred, truth, stable)
    err = np.linalg.norm(aligned[..., measured, :] - truth[..., measured, :], axis=-1).mean(axis=-1)
    a, b = normalisation
    return err / np.linalg.norm(truth[..., a, :] - truth[..., b, :], axis=-1)


def person_folds(n_people: int, folds: int | None = DEFAULT_FOLDS) -> np.ndarray:
    """The fold of each person: person ``i`` in fold ``i mod k`` (``None`` or ``k ≥ n_people``: one person each).

    Parameters
    ----------
    n_people : int
        Number of people.
    folds : int or None
        Number of folds, at least 2; None means leave-one-person-out.

    Returns
    -------
    ndarray of int, shape (n_people,)
        Fold indices 0 … k−1.

    Raises
    ------
    MienError
        ``folds`` is not a whole number of at least 2 (and below ``n_people``).
    """
    if folds is None or folds >= n_people:
        return np.arange(n_people)
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise MienError(f"folds {folds!r}: expected a whole number of at least 2 (or leave-one-person-out)")
    return np.arange(n_people) % int(folds)


def _mean_deltas(x: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(13, 13, 2n) average displacement s → t over people showing both; via neutral where nobody does."""
    obs = observed.astype(float)
    xz = np.where(observed[..., None], x, 0.0)
    both = obs.T @ obs  # (13, 13) people with s and t
    sum_t = np.einsum("is,itd->std", obs, xz)  # Σ x_t over people having s and t
    sum_s = np.einsum("it,isd->std", obs, xz)
    with np.errstate(invalid="ignore", divide="ignore"):
        paired = (sum_t - sum_s) / both[..., None]
    via = paired[:, :1] + paired[:1, :]  # s → neutral → t
    return np.where(both[..., None] > 0, paired, via)


def _pairs(observed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (person, source, target) with both observed and source ≠ target, as three index arrays."""
    both = observed[:, :, None] & observed[:, None, :] & ~np.eye(observed.shape[1], dtype=bool)[None]
    return np.nonzero(both)


def _predict(model: ExpressionModel, deltas: np.ndarray, shapes: np.ndarray, person: np.ndarray, src: np.ndarray,
             tgt: np.ndarray, idx: np.ndarray | None) -> dict[str, np.ndarray]:
    """Predictions (P, n, 2) per method for the pairs (person, src, tgt) of held-out ``shapes`` (m, 13, n, 2)."""
    source = shapes[person, src]
    z, ca, cb = similarity_params(source, model.reference, idx)
    xs = apply_similarity(source, z, ca, cb)
    out = {"none": source,
           "mean_delta": apply_similarity(xs + deltas[src, tgt].reshape(xs.shape), 1.0 / z, cb, ca)}
    sources = [EXPRESSIONS[s] for s in src]
    blends = [target_of(EXPRESSIONS[t]) for t in tgt]
    for mode in ("paper", "transfer"):
        out[mode] = np.concatenate([
            model.target_shapes(source[k:k + BATCH], sources[k:k + BATCH], blends[k:k + BATCH], mode=mode)
            for k in range(0, len(source), BATCH)]) if len(source) else source.copy()
    return out


def evaluate(train: Dataset, test: Dataset | None = None, *, folds: int | None = DEFAULT_FOLDS,
             progress: ProgressCallback | None = None, **options) -> dict:
    """NME per method from neutral and from any expression (fractions), and per target expression.

    Without ``test``: cross-validation by person on ``train`` (``folds`` folds; None: leave-one-person-out). With
    ``test``: train once on ``train``, measure on ``test``.

    Parameters
    ----------
    train : Dataset
        Training people (and, without ``test``, the held-out ones).
    test : Dataset, optional
        A separate test set in the same scheme; None cross-validates on ``train``.
    folds : int or None, default DEFAULT_FOLDS (10)
        Folds by person, at least 2; None: leave-one-person-out. Ignored with ``test``.
    progress : ProgressCallback, optional
        ``progress(done, total, message)`` after each fold.
    **options
        Expression-model options (:data:`engine.expressions.expression_training.DEFAULT_OPTIONS`).

    Returns
    -------
    dict
        As :func:`evaluate_shapes`.

    Raises
    ------
    DatasetError
        Untrainable data, different schemes, every point derived, or no pairs to evaluate.
    MienError
        Bad ``folds`` or options.
    """
    train.check_trainable()
    data = _load(train)
    held = None
    if test is not None:
        if test.scheme.name != train.scheme.name:
            raise DatasetError(f"test set scheme {test.scheme.name!r} differs from the training set's {train.scheme.name!r}")
        t = _load(test)
        held = (t.tensor, t.observed, t.measured)
    return evaluate_shapes(data.tensor, data.observed, train.scheme, measured=data.measured, test=held, folds=folds,
                           progress=progress, people=data.people, **options)


def evaluate_shapes(tensor: np.ndarray, observed: np.ndarray, scheme: LandmarkScheme, *,
                    measured: np.ndarray | None = None, test: tuple | None = None, folds: int | None = DEFAULT_FOLDS,
                    progress: ProgressCallback | None = None, people: list[str] | None = None, **options) -> dict:
    """:func:`evaluate` on arrays: shapes ``(m, 13, n, 2)`` with their observed mask.

    Parameters
    ----------
    tensor, observed : ndarray, shape (m, 13, n, 2) and (m, 13)
        The training shapes, pixel (x, y) (NaN where not observed), and the mask.
    scheme : LandmarkScheme
        The shapes' scheme (alignment and normalisation points).
    measured : ndarray of bool, shape (n,), optional
        The points the error is measured on (default all).
    test : (tensor, observed, measured), optional
        A separate test set: one model is trained on all of ``tensor`` and measured there.
    folds : int or None
        Cross-validation folds by person (None: leave-one-person-out); ignored with ``test``.
    progress : callable, optional
        ``progress(done, total, message)`` after each fold.
    people : list of str, optional
        Names of the training people (recorded in the models).
    **options
        Expression-model options (:data:`engine.expressions.expression_training.DEFAULT_OPTIONS`).

    Returns
    -------
    dict
        As :func:`summarise`, plus ``"folds"``: the number of folds (1 with a test set); ``"unmeasured"``: the
        held-out people of folds whose training people show no neutral or no other expression (no model to
        measure); ``"unmeasured_pairs"``: held-out pairs with an expression the fold's model does not know (nobody
        else showed it); ``"expressions"``: the expressions of the data set.

    Raises
    ------
    DatasetError
        No (source, target) pairs to evaluate, or training data a fold's model refuses.
    MienError
        Bad ``folds`` or options.
    """
    idx = alignment_points(scheme)
    m = len(tensor)
    people = list(people) if people is not None else [f"p{i:04d}" for i in range(m)]
    measured = np.ones(scheme.n_points, bool) if measured is None else np.asarray(measured, bool)
    if test is not None:
        t_tensor, t_obs, t_measured = test
        plan = [(np.ones(m, bool), t_tensor, t_obs)]
        measured = measured & np.asarray(t_measured, bool)
    else:
        assign = person_folds(m, folds)
        plan = [(assign != f, tensor[assign == f], observed[assign == f]) for f in range(int(assign.max()) + 1)]
    # Nothing of a fold's held-out people enters its training: its imputation starts cold (a start from the whole
    # set's fill would carry them in through the shared person subspace); its own cross-validation starts warm from
    # the fold's fill (ExpressionModel.from_tensor).
    present = observed.any(axis=0)
    errors = {k: [] for k in METHODS}  # arrays (src, tgt, nme)
    moves: dict[int, list] = {}  # target index -> [(synth, real)] displacements from neutral, eye distances
    unmeasured: list[str] = []
    unmeasured_pairs = 0
    for f, (keep, h_tensor, h_obs) in enumerate(plan):
        t_obs = observed[keep]
        known = t_obs.any(axis=0)  # the fold's model knows the expressions its training people show
        if not known[0] or known.sum() < 2:
            unmeasured += [people[k] for k in np.flatnonzero(~keep)] if test is None else ["(test set)"]
            continue
        model = ExpressionModel.from_tensor(tensor[keep][:, known], t_obs[:, known], scheme,
                                            [people[k] for k in np.flatnonzero(keep)], expressions=_ids(known),
                                            **options)
        shapes = tensor[keep][t_obs]
        x = np.zeros(t_obs.shape + (scheme.n_points * 2,))
        x[t_obs] = align_batch(shapes, np.broadcast_to(model.reference, shapes.shape), idx).reshape(len(shapes), -1)
        unmeasured_pairs += len(_pairs(h_obs)[0])
        h_obs = h_obs & known  # pairs with an expression the model does not know cannot be predicted
        person, src, tgt = _pairs(h_obs)
        unmeasured_pairs -= len(person)
        preds = _predict(model, _mean_deltas(x, t_obs), h_tensor, person, src, tgt, idx)
        truth = h_tensor[person, tgt]
        for k in METHODS:
            errors[k].append(np.stack([src, tgt, nme(preds[k], truth, idx, measured, scheme.normalisation)], axis=1))
        _collect_moves(moves, h_tensor[person, src], preds["transfer"], truth, src, tgt, idx, measured,
                       scheme.normalisation)
        if progress is not None:
            progress(f + 1, len(plan), "train/test" if test is not None else
                     f"fold {f + 1}/{len(plan)}" + (" (leave-one-person-out)" if len(plan) == m else ""))
    out = summarise({k: np.concatenate(v) if v else np.zeros((0, 3)) for k, v in errors.items()})
    out["folds"] = len(plan) if test is None else 1
    out["unmeasured"] = unmeasured
    out["unmeasured_pairs"] = int(unmeasured_pairs)
    out["expressions"] = list(_ids(present))
    out["magnitude"] = magnitude_summary({EXPRESSIONS[t]: (np.concatenate([m[0] for m in v]),
                                                           np.concatenate([m[1] for m in v]))
                                          for t, v in sorted(moves.items())},
                                         _measured_regions(scheme, measured))
    return out


def _collect_moves(moves: dict, source: np.ndarray, pred: np.ndarray, truth: np.ndarray, src: np.ndarray,
                   tgt: np.ndarray, idx, measured: np.ndarray, normalisation: tuple[int, int]) -> None:
    """Append the pairs from neutral's (synthesised, real) displacements over ``measured`` points, in eye distances
    of the source, to ``moves[target]``."""
    keep = src == 0
    if not keep.any():
        return
    s, p, t = source[keep], pred[keep], truth[keep]
    real = align_batch(t, s, idx) - s
    a, b = normalisation
    eye = np.linalg.norm(s[:, a] - s[:, b], axis=-1)[:, None, None]
    synth, real = ((p - s) / eye)[:, measured], (real / eye)[:, measured]
    for target in np.unique(tgt[keep]):
        sel = tgt[keep] == target
        moves.setdefault(int(target), []).append((synth[sel], real[sel]))


def _measured_regions(scheme: LandmarkScheme, measured: np.ndarray) -> dict[str, np.ndarray]:
    """Region name -> positions among the measured points (engine.expressions.regions), and ``all``."""
    from engine.expressions.regions import region_points

    where = np.cumsum(measured) - 1
    out = {r: where[p[measured[p]]] for r, p in region_points(scheme).items() if measured[p].any()}
    out["all"] = np.arange(int(measured.sum()))
    return out


#: Gains tried for the NME-minimising gain of :func:`magnitude_summary`.
GAINS = np.round(np.arange(0.5, 2.0001, 0.01), 2)


def magnitude_summary(moves: dict[str, tuple[np.ndarray, np.ndarray]], regions: dict[str, np.ndarray]) -> dict:
    """How large synthesised displacements ``s`` are against real ones ``r`` of the same people, per expression.

    Parameters
    ----------
    moves : dict of str to (ndarray, ndarray)
        Expression -> (synthesised, real) displacements, each (pairs, points, 2), in eye distances.
    regions : dict of str to ndarray of int
        Region -> point positions (the second axis of the displacements).

    Returns
    -------
    dict
        Per expression: ``n`` pairs; ``gain`` ``Σ s·r / Σ s·s`` over all points (the least-squares gain of the truth
        onto the synthesis: 1 = as large as the truth along its own direction, above 1 = too small); ``rms_ratio``
        ``√(Σ s² / Σ r²)`` (below 1 also from the truth's spread around the average); ``regions`` {region: ``gain``
        and ``moves``, the synthesis's RMS point displacement}; ``nme_at_gain`` {"1", "1.25", "1.5"}: mean point error
        of ``g·s`` against ``r`` (no re-alignment); ``best_gain``: the :data:`GAINS` value minimising it.
    """
    def gain(s, r):
        ss = float((s * s).sum())
        return float((s * r).sum() / ss) if ss > 0 else float("nan")

    def err(g, s, r):
        return float(np.linalg.norm(g * s - r, axis=-1).mean())

    out = {}
    for e, (s, r) in moves.items():
        if not len(s):
            continue
        rr = float((r * r).sum())
        errs = [err(g, s, r) for g in GAINS]
        out[e] = {"n": int(len(s)), "gain": gain(s, r),
                  "rms_ratio": float(np.sqrt((s * s).sum() / rr)) if rr > 0 else float("nan"),
                  "regions": {k: {"gain": gain(s[:, p], r[:, p]),
                                  "moves": float(np.sqrt((s[:, p] ** 2).sum(axis=-1).mean()))}
                              for k, p in regions.items()},
                  "nme_at_gain": {f"{g:g}": err(g, s, r) for g in (1.0, 1.25, 1.5)},
                  "best_gain": float(GAINS[int(np.argmin(errs))])}
    return out


def _ids(mask: np.ndarray) -> list[str]:
    """The expression ids of a (13,) mask."""
    return [e for e, m in zip(EXPRESSIONS, mask) if m]


def summarise(errors: dict[str, np.ndarray]) -> dict:
    """Means over all (person, source, target) pairs: from neutral, from any, and per target expression.

    ``errors[method]`` holds rows ``(source index, target index, nme)``.

    Parameters
    ----------
    errors : dict of str to ndarray
        Method to rows ``(source index, target index, nme)``; indices into ``EXPRESSIONS``.

    Returns
    -------
    dict
        ``from_neutral`` and ``from_any`` (method → mean NME; NaN without neutral sources), ``per_expression``
        (expression → the same two, None where it has no pairs) and ``n_pairs``.

    Raises
    ------
    DatasetError
        A method has no pairs.
    """
    out = {"from_neutral": {}, "from_any": {}, "per_expression": {}, "n_pairs": {}}
    for k, rows in errors.items():
        arr = np.asarray(rows, dtype=float).reshape(-1, 3)
        if not len(arr):
            raise DatasetError("no (source, target) pairs to evaluate: every held-out person shows one expression")
        neutral = arr[arr[:, 0] == 0]
        out["from_neutral"][k] = float(neutral[:, 2].mean()) if len(neutral) else float("nan")
        out["from_any"][k] = float(arr[:, 2].mean())
        for t, e in enumerate(EXPRESSIONS):
            sel = arr[arr[:, 1] == t]
            sel_n = neutral[neutral[:, 1] == t]
            per = out["per_expression"].setdefault(e, {"from_neutral": {}, "from_any": {}})
            per["from_any"][k] = float(sel[:, 2].mean()) if len(sel) else None
            per["from_neutral"][k] = float(sel_n[:, 2].mean()) if len(sel_n) else None
        out["n_pairs"] = {"from_neutral": int(len(neutral)), "from_any": int(len(arr))}
    return out
