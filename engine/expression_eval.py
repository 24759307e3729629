"""Landmark NME of expression prediction: leave-one-person-out (or train/test) on a ``<person>/<expression>`` set.

For every held-out person, every observed source expression and every other observed target expression, each
method predicts the target shape from the source shape alone:

- ``none``: the source shape unchanged;
- ``mean_delta``: source + the average training displacement source → target (model frame);
- ``paper`` / ``transfer``: :meth:`ExpressionModel.target_shape` in that mode (clamped, aligned back).

The prediction is aligned onto the true target by a similarity estimated on the scheme's stable points only, then
the mean point error over the *observed* points (points derived from other schemes, e.g. face78's 68–77 from 68-point
files, are left out) is divided by the distance of the scheme's normalisation points (outer eye corners).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, N_EXPRESSIONS, NEUTRAL
from engine.dataset import Dataset
from engine.errors import DatasetError
from engine.expression import ExpressionModel, alignment_points
from engine.procrustes import align_batch, apply_similarity, similarity_params
from engine.progress import ProgressCallback

METHODS = ("none", "mean_delta", "paper", "transfer")


@dataclass(frozen=True)
class _Data:
    tensor: np.ndarray  # (m, 13, n, 2)
    observed: np.ndarray  # (m, 13)
    measured: np.ndarray  # (n,) bool: points observed (not derived) in every cell
    people: list[str]


def _load(dataset: Dataset) -> _Data:
    tensor, observed, people = dataset.shape_tensor()
    derived = np.zeros(dataset.scheme.n_points, dtype=bool)
    for i, p in enumerate(people):
        for e in dataset.expressions_of(p):
            if dataset.has_landmarks(p, e):
                derived |= dataset.load_shape(p, e)[1]
    if derived.all():
        raise DatasetError(f"{dataset.root}: every point is derived; nothing observed to measure")
    return _Data(tensor, observed, ~derived, people)


def target_of(expression: str) -> dict[str, float]:
    """The ``targets`` mapping for :meth:`ExpressionModel.target_shape` that means expression id ``expression``."""
    if expression == NEUTRAL:
        return {BASE_EXPRESSIONS[0]: 0.0}
    base, intensity = expression.split("-")
    return {base: 0.5 if intensity == "moderate" else 1.0}


def nme(pred: np.ndarray, truth: np.ndarray, stable: np.ndarray | None, measured: np.ndarray,
        normalisation: tuple[int, int]) -> np.ndarray:
    """NME of ``pred`` against ``truth`` (batched ``(..., n, 2)``): aligned on ``stable`` points, mean over ``measured``."""
    aligned = align_batch(pred, truth, stable)
    err = np.linalg.norm(aligned[..., measured, :] - truth[..., measured, :], axis=-1).mean(axis=-1)
    a, b = normalisation
    return err / np.linalg.norm(truth[..., a, :] - truth[..., b, :], axis=-1)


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


def _predict_fold(model: ExpressionModel, train_x: np.ndarray, train_obs: np.ndarray, shapes: np.ndarray,
                  observed: np.ndarray, idx: np.ndarray | None) -> dict[str, np.ndarray]:
    """Predictions (m_test, 13 src, 13 tgt, n, 2) per method for held-out shapes (NaN where not applicable);
    ``idx``: the points that fix the model frame."""
    deltas = _mean_deltas(train_x, train_obs)
    m, _, n, _ = shapes.shape
    out = {k: np.full((m, N_EXPRESSIONS, N_EXPRESSIONS, n, 2), np.nan) for k in METHODS}
    for i in range(m):
        for s in np.flatnonzero(observed[i]):
            src = shapes[i, s]
            params = similarity_params(src, model.reference, idx)
            xs = apply_similarity(src, *params)
            for t in np.flatnonzero(observed[i]):
                if t == s:
                    continue
                out["none"][i, s, t] = src
                z, ca, cb = params
                out["mean_delta"][i, s, t] = apply_similarity(xs + deltas[s, t].reshape(-1, 2), 1.0 / z, cb, ca)
                for mode in ("paper", "transfer"):
                    out[mode][i, s, t] = model.target_shape(src, EXPRESSIONS[s], target_of(EXPRESSIONS[t]), mode=mode)
    return out


def evaluate(train: Dataset, test: Dataset | None = None, *, progress: ProgressCallback | None = None,
             **options) -> dict:
    """NME per method from neutral and from any expression (fractions), and per target expression.

    Without ``test``: leave-one-person-out on ``train``. With ``test``: train once on ``train``, measure on ``test``.
    """
    train.check_trainable()
    data = _load(train)
    scheme = train.scheme
    idx = alignment_points(scheme)
    if test is not None:
        if test.scheme.name != scheme.name:
            raise DatasetError(f"test set scheme {test.scheme.name!r} differs from the training set's {scheme.name!r}")
        test_data = _load(test)
        folds = [(np.ones(len(data.people), bool), test_data, np.arange(len(test_data.people)))]
        measured = data.measured & test_data.measured
    else:
        folds = [(np.arange(len(data.people)) != i, data, np.array([i])) for i in range(len(data.people))]
        measured = data.measured
    errors = {k: [] for k in METHODS}  # entries (src, tgt, nme)
    for f, (keep, held, rows) in enumerate(folds):
        t_obs = data.observed[keep]
        if not t_obs.any(axis=0).all():
            continue  # this training subset misses an expression entirely
        model = ExpressionModel.from_tensor(data.tensor[keep], t_obs, scheme, [data.people[k] for k in np.flatnonzero(keep)],
                                            **options)
        shapes = data.tensor[keep][t_obs]
        x = np.zeros(t_obs.shape + (scheme.n_points * 2,))
        x[t_obs] = align_batch(shapes, np.broadcast_to(model.reference, shapes.shape), idx).reshape(len(shapes), -1)
        preds = _predict_fold(model, x, t_obs, held.tensor[rows], held.observed[rows], idx)
        for r, i in enumerate(rows):
            obs = np.flatnonzero(held.observed[i])
            pairs = [(s, t) for s in obs for t in obs if s != t]
            if not pairs:
                continue
            src, tgt = np.array(pairs).T
            truth = held.tensor[i, tgt]
            for k in METHODS:
                v = nme(preds[k][r, src, tgt], truth, idx, measured, scheme.normalisation)
                errors[k].extend(zip(src.tolist(), tgt.tolist(), v.tolist()))
        if progress is not None:
            progress(f + 1, len(folds), "leave-one-person-out" if test is None else "train/test")
    return summarise(errors)


def summarise(errors: dict[str, list[tuple[int, int, float]]]) -> dict:
    """Means over all (person, source, target) pairs: from neutral, from any, and per target expression."""
    out = {"from_neutral": {}, "from_any": {}, "per_expression": {}, "n_pairs": {}}
    for k, rows in errors.items():
        if not rows:
            raise DatasetError("no (source, target) pairs to evaluate: every held-out person shows one expression")
        arr = np.array(rows)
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
