"""Evaluating an ASM on labelled photos: NME on the 68 iBUG points normalised by the outer eye corners (36, 45).

Detector misses are counted and then fitted from :meth:`ActiveShapeModel.centre_box` (the training photos'
typical face box placed in the image), so every face is scored; figures over detected faces are reported as well.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.asm import ActiveShapeModel
from engine.dataset import labelled_images
from engine.detect import detect_face
from engine.errors import DatasetError
from engine.imageio import read_image
from engine.progress import ProgressCallback
from engine.scheme import load_scheme
from engine.shapes_io import read_landmarks
from engine.validation import check_in_image, check_nondegenerate, check_shape

#: Interior points where other fitters' schemes agree with iBUG: nose base, eyes, brows, mouth corners and centres.
INTERIOR_23 = (31, 33, 35, *range(36, 52), 54, 57, 62, 66)
#: Eye corners (36, 45) normalising the error.
EYE_CORNERS = (36, 45)
FAILURE_NME = 0.10


def nme(predicted: np.ndarray, truth: np.ndarray, indices=None) -> float:
    """Mean point-to-point error over ``indices`` divided by the truth's outer-eye-corner distance."""
    p, t = np.asarray(predicted, float), np.asarray(truth, float)
    idx = slice(None) if indices is None else list(indices)
    d = float(np.linalg.norm(t[EYE_CORNERS[0]] - t[EYE_CORNERS[1]]))
    return float(np.linalg.norm(p[idx] - t[idx], axis=1).mean() / d)


@dataclass(frozen=True)
class FaceScore:
    """One evaluated face."""

    name: str
    nme: float
    nme_interior23: float
    detected: bool
    detect_ms: float
    fit_ms: float


def evaluate_faces(model: ActiveShapeModel, folder: str | Path, *, method: str | None = None,
                   limit: int | None = None, progress: ProgressCallback | None = None) -> list[FaceScore]:
    """Fit every ``NAME.jpg`` + ``NAME.pts`` (68 points) in ``folder`` and score it."""
    items = labelled_images(folder)[:limit]
    sch = load_scheme(model.scheme)
    scores = []
    for j, item in enumerate(items):
        if progress is not None:
            progress(j, len(items), item.name)
        truth = read_landmarks(item.landmarks)
        if truth.shape[0] != 68:
            raise DatasetError(f"{item.landmarks}: has {truth.shape[0]} points; evaluation needs the 68 iBUG points")
        image = read_image(item.image)
        what = str(item.landmarks)  # a truth with NaN, coinciding eye corners or off the photo gives no score
        check_in_image(check_nondegenerate(check_shape(truth, 68, what=what), what), image.shape, what)
        if np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]]) < 1e-6:
            raise DatasetError(f"{item.landmarks}: outer eye corners coincide; the error cannot be normalised")
        t0 = time.perf_counter()
        det = detect_face(image)
        t1 = time.perf_counter()
        result = model.fit(image, det if det is not None else model.centre_box(image.shape), method=method)
        t2 = time.perf_counter()
        pred = sch.project_to(result.shape, "ibug68") if sch.n_points != 68 else result.shape
        scores.append(FaceScore(item.name, nme(pred, truth), nme(pred, truth, INTERIOR_23), det is not None,
                                1000 * (t1 - t0), 1000 * (t2 - t1)))
    if progress is not None:
        progress(len(items), len(items), "done")
    return scores


def summarise(scores: list[FaceScore]) -> dict:
    """The headline figures (the ``--json`` keys of ``mien eval-asm``) plus figures over detected faces only."""
    if not scores:
        raise DatasetError("no faces evaluated")
    e = np.array([s.nme for s in scores])
    e23 = np.array([s.nme_interior23 for s in scores])
    det = np.array([s.detected for s in scores])
    out = {
        "n": len(scores),
        "nme_mean": float(e.mean()),
        "nme_median": float(np.median(e)),
        "nme_interior23": float(e23.mean()),
        "failure_rate": float((e > FAILURE_NME).mean()),
        "detector_misses": int((~det).sum()),
        "detect_ms_median": float(np.median([s.detect_ms for s in scores])),
        "fit_ms_median": float(np.median([s.fit_ms for s in scores])),
    }
    if det.any():
        out.update({"nme_mean_detected": float(e[det].mean()), "nme_interior23_detected": float(e23[det].mean()),
                    "failure_rate_detected": float((e[det] > FAILURE_NME).mean())})
    return out
