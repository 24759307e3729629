"""Expression recognition accuracy, leave-one-person-out (or K folds by person) on a labelled dataset.

Each fold trains an expression model on the other people (the given model options; the regularisation fixed to
the values given, so folds do not cross-validate again) and recognises every observed shape of the held-out people
with each method. Reported per method: 13-way accuracy (the exact class), 7-way accuracy (the base expression:
neutral or one of six), the mean absolute strength error against the class's nominal strength (0, ½, 1) over
shapes whose base was right, and the mean confidence beside the accuracy (a calibrated confidence matches it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from engine.constants import EXPRESSIONS, NEUTRAL, STRENGTH_OF
from engine.progress import ProgressCallback
from engine.expressions.expression_ids import base_of
from engine.expressions.recognition import METHODS, Recogniser

#: Regularisation used in every fold: what cross-validation chose for the bundled CK+ model.
FOLD_OPTIONS = {"regularisation": 3.0, "deviation_scales": (1.0,)}


def nominal_strength(expression: str) -> float:
    """0 for neutral, ½ for moderate, 1 for extreme.

    Parameters
    ----------
    expression : str
        Expression id.

    Returns
    -------
    float
        Its nominal strength.
    """
    return STRENGTH_OF[expression.partition("-")[2] or NEUTRAL]


def evaluate(tensor: np.ndarray, observed: np.ndarray, scheme, people: Sequence[str] | None = None, *,
             folds: int | None = None, methods: Sequence[str] = METHODS, options: Mapping | None = None,
             expressions: Sequence[str] = EXPRESSIONS, progress: ProgressCallback | None = None) -> dict:
    """Recognition figures over person folds (``folds=None``: leave one person out).

    Parameters
    ----------
    tensor : ndarray, shape (m, 13, n_points, 2)
        Shapes, pixel (x, y); NaN where unobserved.
    observed : ndarray of bool, shape (m, 13)
        Which cells are data.
    scheme : LandmarkScheme or str
        The shapes' scheme.
    people : sequence of str, optional
        Person names; not used (the figures count people by ``len(tensor)``).
    folds : int or None, default None
        Folds by person (clamped to 2 … m); None: leave-one-person-out.
    methods : sequence of str, default METHODS
        Recognition methods to measure.
    options : mapping, optional
        Expression-model options, over :data:`FOLD_OPTIONS`.
    expressions : sequence of str, default EXPRESSIONS
        Classes to recognise (shapes of other expressions are not tested).
    progress : ProgressCallback, optional
        ``progress(done, total, message)`` after each fold.

    Returns
    -------
    dict
        As :func:`summarise`.

    Raises
    ------
    DatasetError
        A fold cannot train a model (e.g. nobody in its training people shows an expression).
    MienError
        Unknown method or options, or an unknown expression id in ``expressions``.
    """
    from engine.expressions.expression import ExpressionModel

    m = len(tensor)
    k = m if folds is None else max(2, min(int(folds), m))
    assign = np.arange(m) % k
    opts = {**FOLD_OPTIONS, **(options or {})}
    truth: list[str] = []
    pred: dict[str, list] = {meth: [] for meth in methods}
    for f in range(k):
        train, test = assign != f, assign == f
        model = ExpressionModel.from_tensor(tensor[train], observed[train], scheme, **opts)
        recognisers = {meth: Recogniser(model, meth, expressions) for meth in methods}
        for i in np.flatnonzero(test):
            for e in np.flatnonzero(observed[i]):
                if EXPRESSIONS[e] not in expressions:
                    continue
                truth.append(EXPRESSIONS[e])
                for meth, rec in recognisers.items():
                    pred[meth].append(rec.recognise(tensor[i, e]))
        if progress is not None:
            progress(f + 1, k, f"fold {f + 1}/{k}")
    return summarise(truth, pred, n_people=m, n_folds=k)


def summarise(truth: Sequence[str], pred: Mapping[str, Sequence], *, n_people: int, n_folds: int) -> dict:
    """Accuracy, strength error, confidence and the 7-way confusion matrix per method.

    Parameters
    ----------
    truth : sequence of str
        True expression id per shape.
    pred : mapping of str to sequence of Recognition
        Method to its recognitions, in the order of ``truth``.
    n_people : int
        People evaluated (recorded).
    n_folds : int
        Folds used (recorded).

    Returns
    -------
    dict
        ``n_shapes``, ``n_people``, ``n_folds``, ``chance_13``, ``bases`` and per method ``accuracy_13``,
        ``accuracy_7``, ``strength_mae``, confidences, ``per_base_accuracy_7`` and ``confusion_7`` (rows true, columns
        predicted, in the order of ``bases``).
    """
    bases = [NEUTRAL] + sorted({base_of(t) for t in truth} - {NEUTRAL})
    out: dict = {"n_shapes": len(truth), "n_people": n_people, "n_folds": n_folds,
                 "chance_13": 1.0 / max(len(set(truth)), 1), "bases": bases, "methods": {}}
    t13 = np.array(truth)
    t7 = np.array([base_of(t) for t in truth])
    for meth, rs in pred.items():
        p13 = np.array([r.expression for r in rs])
        p7 = np.array([r.base for r in rs])
        ok7 = p7 == t7
        strength_err = [abs(r.strength - nominal_strength(t)) for r, t, ok in zip(rs, truth, ok7) if ok]
        confusion = [[int(((t7 == a) & (p7 == b)).sum()) for b in bases] for a in bases]
        out["methods"][meth] = {
            "accuracy_13": float((p13 == t13).mean()), "accuracy_7": float(ok7.mean()),
            "strength_mae": float(np.mean(strength_err)) if strength_err else None,
            "mean_confidence_7": float(np.mean([r.confidence for r in rs])),
            "confidence_when_right_7": float(np.mean([r.confidence for r, ok in zip(rs, ok7) if ok])) if ok7.any() else None,
            "confidence_when_wrong_7": float(np.mean([r.confidence for r, ok in zip(rs, ok7) if not ok]))
            if (~ok7).any() else None,
            "per_base_accuracy_7": {b: float(ok7[t7 == b].mean()) for b in bases if (t7 == b).any()},
            "confusion_7": confusion,
        }
    return out


#: Confidence from which a wrong answer counts as a confident mistake (the failure recognition on photos designs out).
SURE = 0.8


def read_photo_labels(path) -> dict[str, str]:
    """By-eye expression labels of photos: a tab-separated file with a ``photo`` and an ``expression`` column
    (``#`` lines are comments), e.g. ``tests/data/helen-test-expressions.tsv``.

    Parameters
    ----------
    path : str or Path
        The labels file.

    Returns
    -------
    dict of str to str
        Photo file name to base expression, in the file's order.

    Raises
    ------
    DatasetError
        A file that cannot be read, lacks the columns, or names an unknown expression.
    """
    import csv
    from pathlib import Path

    from engine.errors import DatasetError
    from engine.expressions.face_cnn import CLASSES

    try:
        lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read the labels ({exc.strerror or exc})") from None
    rows = list(csv.DictReader(lines, delimiter="\t"))
    if not rows or not {"photo", "expression"} <= set(rows[0]):
        raise DatasetError(f"{path}: expected a tab-separated table with 'photo' and 'expression' columns")
    out = {}
    for r in rows:
        e = (r["expression"] or "").strip()
        if base_of(e) not in CLASSES:
            raise DatasetError(f"{path}: {r['photo']}: unknown expression {e!r} (expected one of {', '.join(CLASSES)})")
        out[r["photo"].strip()] = base_of(e)
    return out


def summarise_photos(labels: Sequence[str], results: Sequence) -> dict:
    """Accuracy of fused recognitions on labelled photos, beside each reader alone, and the confident mistakes.

    Parameters
    ----------
    labels : sequence of str
        True base expression per photo.
    results : sequence of FusedRecognition
        The recognitions, in the order of ``labels``.

    Returns
    -------
    dict
        ``n_photos``; ``per_class`` (label → count, accuracy of the fused answer, of the appearance alone, of the shape
        alone, of what ``--from auto`` takes); ``accuracy`` (fused, all photos); ``wrong_sure`` (wrong fused answers
        with confidence ≥ :data:`SURE`); ``mean_confidence_right`` / ``_wrong``; ``auto_non_neutral_on_neutral``
        (neutral photos ``--from auto`` takes as showing an expression); ``auto_wrong_expression`` (photos it takes as
        showing an expression they do not show: the harmful mistake, an expression taken off that is not there).
    """
    y = np.array(labels)
    fused = np.array([r.base for r in results])
    app = np.array([r.appearance_base for r in results])
    shp = np.array([r.shape.base for r in results])
    auto = np.array([base_of(r.taken()[0]) for r in results])
    conf = np.array([r.confidence for r in results])
    right = fused == y
    per_class = {}
    for c in sorted(set(labels), key=lambda c: (-int((y == c).sum()), c)):
        m = y == c
        per_class[c] = {"n": int(m.sum()), "fused": float(right[m].mean()), "appearance": float((app[m] == c).mean()),
                        "shape": float((shp[m] == c).mean()), "auto": float((auto[m] == c).mean())}
    return {"n_photos": len(y), "per_class": per_class, "accuracy": float(right.mean()) if len(y) else 0.0,
            "wrong_sure": int((~right & (conf >= SURE)).sum()),
            "mean_confidence_right": float(conf[right].mean()) if right.any() else None,
            "mean_confidence_wrong": float(conf[~right].mean()) if (~right).any() else None,
            "auto_non_neutral_on_neutral": int(((y == NEUTRAL) & (auto != NEUTRAL)).sum()),
            "auto_wrong_expression": int(((auto != NEUTRAL) & (auto != y)).sum())}
