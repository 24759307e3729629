"""The independent judge of what synthesis shows: an appearance-based expression CNN that takes no part in
synthesis or recognition (:meth:`engine.expressions.face_cnn.ExpressionCNN.bundled` ``("judge")``, PyEmotion's
network), used exactly as its own package uses it: the crop of a face *detector*'s box on the image being judged
(YuNet, the face nearest the synthesised one), never one built from Mien's landmarks, so that the judge does not
depend on the pipeline it judges.

Nothing in Mien is tuned, selected or chosen against it: :func:`judge_reading` is only called by
``mien eval-synthesis --judge``, which reports the share of outputs read as the intended expression beside the share
of the untouched sources read so.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from engine.errors import DatasetError


def judge_reading(image: np.ndarray, near: np.ndarray) -> np.ndarray | None:
    """The judge's class probabilities for the face of ``image`` nearest the landmarks ``near``.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The image judged (a source or an output).
    near : ndarray, shape (n_points, 2)
        Landmarks of the face meant (only their centre picks the detector's face).

    Returns
    -------
    ndarray, shape (7,) or None
        Probabilities in :data:`engine.expressions.face_cnn.CLASSES` order; None when the detector finds no face
        whose box holds the landmarks' centre.
    """
    from engine.expressions.face_cnn import ExpressionCNN
    from engine.fitting.detect import detect_faces_yunet

    faces = detect_faces_yunet(image)
    if not faces:
        return None
    centre = np.asarray(near, dtype=float).mean(axis=0)
    face = min(faces, key=lambda d: float(np.linalg.norm(d.centre - centre)))
    x, y, w, h = face.box
    if not (x <= centre[0] <= x + w and y <= centre[1] <= y + h):
        return None
    return ExpressionCNN.bundled("judge").predict(image, face.box)


def judged_class(probabilities: np.ndarray | None) -> str | None:
    """The class the judge reads (its most probable), None without a reading.

    Parameters
    ----------
    probabilities : ndarray, shape (7,) or None
        A :func:`judge_reading`.

    Returns
    -------
    str or None
        One of :data:`engine.expressions.face_cnn.CLASSES`.
    """
    from engine.expressions.face_cnn import CLASSES

    return None if probabilities is None else CLASSES[int(np.argmax(probabilities))]


def read_photo_labels(path: str | Path) -> dict[str, str]:
    """By-eye expression labels of photos: a TSV with columns ``photo`` and ``expression`` (``#`` lines are
    comments), e.g. ``tests/data/helen-test-expressions.tsv``.

    Parameters
    ----------
    path : str or Path
        The TSV file.

    Returns
    -------
    dict of str to str
        Photo stem → expression.

    Raises
    ------
    DatasetError
        An unreadable file, or one without those columns.
    """
    try:
        lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln and not ln.startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read the labels ({exc.__class__.__name__})") from None
    rows = list(csv.DictReader(lines, delimiter="\t"))
    if not rows or "photo" not in rows[0] or "expression" not in rows[0]:
        raise DatasetError(f"{path}: expected a TSV with the columns photo and expression")
    return {Path(r["photo"]).stem: r["expression"].strip() for r in rows if r.get("photo")}


def judge_table(scores) -> dict:
    """Per expression and strength, the share of outputs the judge reads as the expression intended, beside the
    share of their sources it reads so (what the photos show before any synthesis).

    Parameters
    ----------
    scores : list of RenderScore
        Renders judged (:func:`engine.warping.synthesis_eval.evaluate_synthesis` with ``judge=True``).

    Returns
    -------
    dict
        ``EXPR@S`` → ``{"read": share of outputs read as EXPR, "n": renders judged, "sources": share of their
        sources read as EXPR}``, and ``"sources"`` → per class, the share of the photos read so (``"n"``: photos
        judged). Renders or photos where the detector found no face are left out.
    """
    from engine.expressions.face_cnn import CLASSES

    groups: dict = {}
    for s in scores:
        if s.judged is not None:
            groups.setdefault(f"{s.expression}@{s.strength:g}", []).append(s)
    table: dict = {}
    for key, g in groups.items():
        expr = g[0].expression
        src = [s.source_judged for s in g if s.source_judged is not None]
        table[key] = {"read": float(np.mean([s.judged == expr for s in g])), "n": len(g),
                      "sources": float(np.mean([c == expr for c in src])) if src else float("nan")}
    photos = {s.name: s.source_judged for s in scores if s.source_judged is not None}
    table["sources"] = {c: float(np.mean([x == c for x in photos.values()])) if photos else float("nan")
                        for c in CLASSES}
    table["sources"]["n"] = len(photos)
    return table
