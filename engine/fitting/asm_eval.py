"""Evaluating an ASM on labelled photos: NME on the 68 iBUG points normalised by the outer eye corners (36, 45).

Every face is scored. A detector miss is fitted from :meth:`ActiveShapeModel.centre_box` (the training photos'
typical face box placed in the image); a detection whose box does not hold the labelled face (an ear, a face in the
background) is a *wrong box*. Both count as detection failures, and a wrong box counts as a fit failure whatever the
fit's error (the fit was started on something else). The summary holds 300-W's measures besides the means: the
cumulative error distribution (CED) up to :data:`CED_LIMIT` and its normalised area (AUC@0.08).
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from engine.shapes.dataset import labelled_images
from engine.errors import DatasetError
from engine.files.imageio import read_image
from engine.progress import ProgressCallback
from engine.shapes.shapes_io import read_landmarks
from engine.shapes.validation import check_in_image, check_nondegenerate, check_shape

#: Interior points where other fitters' schemes agree with iBUG: nose base, eyes, brows, mouth corners and centres.
INTERIOR_23 = (31, 33, 35, *range(36, 52), 54, 57, 62, 66)
#: Eye corners (36, 45) normalising the error.
EYE_CORNERS = (36, 45)
FAILURE_NME = 0.10
#: The CED runs from 0 to this NME (300-W's AUC@0.08), in steps of CED_STEP.
CED_LIMIT = 0.08
CED_STEP = 0.001
#: A detection is right when the labelled face's centre lies in its (turned) box and the box's diagonal is within
#: this factor of the labelled face's bounding-box diagonal (Haar boxes cover eyes to mouth, YuNet's brow to chin).
BOX_SIZE_FACTOR = 2.5


def nme(predicted: np.ndarray, truth: np.ndarray, indices=None) -> float:
    """Mean point-to-point error over ``indices`` divided by the truth's outer-eye-corner distance.

    Parameters
    ----------
    predicted : array_like, shape (68, 2)
        The fitted iBUG-68 points.
    truth : array_like, shape (68, 2)
        The labelled points.
    indices : sequence of int, optional
        The points to average over (e.g. :data:`INTERIOR_23`); None: all.

    Returns
    -------
    float
        The NME (a fraction of the distance between points 36 and 45 of ``truth``).
    """
    p, t = np.asarray(predicted, float), np.asarray(truth, float)
    idx = slice(None) if indices is None else list(indices)
    d = float(np.linalg.norm(t[EYE_CORNERS[0]] - t[EYE_CORNERS[1]]))
    return float(np.linalg.norm(p[idx] - t[idx], axis=1).mean() / d)


def box_holds_face(box, truth: np.ndarray, angle: float = 0.0) -> bool:
    """Whether a face box ``(x, y, w, h)`` turned by ``angle`` about its centre is on the face ``truth`` marks.

    Parameters
    ----------
    box : (float, float, float, float)
        ``(x, y, w, h)`` in pixels.
    truth : ndarray, shape (n, 2)
        The labelled face's points.
    angle : float, default 0.0
        The box's rotation about its centre, radians.

    Returns
    -------
    bool
        The points' centroid lies in the box and the box's diagonal is within :data:`BOX_SIZE_FACTOR` of the
        points' bounding-box diagonal.
    """
    x, y, w, h = box
    centre = np.array([x + w / 2.0, y + h / 2.0])
    c, s = np.cos(angle), np.sin(angle)
    u = np.array([[c, s], [-s, c]]) @ (np.asarray(truth, float).mean(axis=0) - centre)  # into the box's own axes
    inside = abs(u[0]) <= w / 2.0 and abs(u[1]) <= h / 2.0
    span = float(np.hypot(*np.ptp(truth, axis=0)))
    diagonal = float(np.hypot(w, h))
    return bool(inside and span / BOX_SIZE_FACTOR <= diagonal <= span * BOX_SIZE_FACTOR)


@dataclass(frozen=True)
class FaceScore:
    """One evaluated face (the columns of ``eval-asm --per-face``)."""

    name: str
    nme: float
    nme_interior23: float
    detected: bool  # the detector found a face (right or wrong)
    detect_ms: float
    fit_ms: float
    box_ok: bool = True  # the detection held the labelled face (a miss is not ok either)
    detector: str = ""  # which detector's box started the fit ("" for a miss)
    start_nme: float = float("nan")  # NME of the start shape
    confidence: float = float("nan")  # the fit's own estimate that it succeeded (NaN if the model has none)
    start: str = ""  # the start the fit kept

    @property
    def failed(self) -> bool:
        """NME over :data:`FAILURE_NME`, or started from a wrong box."""
        return self.nme > FAILURE_NME or (self.detected and not self.box_ok)


def score_fit(name: str, predicted68: np.ndarray, truth: np.ndarray, *, detection=None, detect_ms: float = 0.0,
              fit_ms: float = 0.0, start68: np.ndarray | None = None, confidence: float = float("nan"),
              start: str = "") -> FaceScore:
    """Score one fit of the 68 iBUG points against the truth (``detection`` None: the detector missed).

    Parameters
    ----------
    name : str
        The face's name.
    predicted68 : ndarray, shape (68, 2)
        The fitted points in iBUG-68.
    truth : ndarray, shape (68, 2)
        The labelled points.
    detection : FaceDetection, optional
        The detection the fit started from; None for a miss.
    detect_ms, fit_ms : float, default 0.0
        Times taken.
    start68 : ndarray, shape (68, 2), optional
        The start shape in iBUG-68, for ``start_nme``.
    confidence : float, default NaN
        The fit's own estimate that it succeeded.
    start : str, default ""
        The start the fit kept.

    Returns
    -------
    FaceScore
        NME over all 68 and the interior 23 points, whether the box held the face, and the rest as given.
    """
    ok = detection is not None and box_holds_face(detection.box, truth, detection.angle)
    return FaceScore(name, nme(predicted68, truth), nme(predicted68, truth, INTERIOR_23), detection is not None,
                     detect_ms, fit_ms, ok, "" if detection is None else detection.detector,
                     float("nan") if start68 is None else nme(start68, truth), float(confidence), start)


def read_truth(item) -> tuple[np.ndarray, np.ndarray]:
    """The photo and its 68 labelled points, checked (NaN, degenerate, off the photo, eye corners coinciding).

    Parameters
    ----------
    item : LabelledImage
        A photo and its landmark file.

    Returns
    -------
    image : ndarray
        The photo.
    truth : ndarray, shape (68, 2)
        Its labelled points.

    Raises
    ------
    DatasetError
        Not 68 points, or outer eye corners that coincide.
    ShapeError
        NaN, degenerate or off-photo points.
    ImageError
        A photo that cannot be read.
    """
    truth = read_landmarks(item.landmarks)
    if truth.shape[0] != 68:
        raise DatasetError(f"{item.landmarks}: has {truth.shape[0]} points; evaluation needs the 68 iBUG points")
    image = read_image(item.image)
    what = str(item.landmarks)  # a truth with NaN, coinciding eye corners or off the photo gives no score
    check_in_image(check_nondegenerate(check_shape(truth, 68, what=what), what), image.shape, what)
    if np.linalg.norm(truth[EYE_CORNERS[0]] - truth[EYE_CORNERS[1]]) < 1e-6:
        raise DatasetError(f"{item.landmarks}: outer eye corners coincide; the error cannot be normalised")
    return image, truth


def evaluate_faces(model, folder: str | Path, *, method: str | None = None, limit: int | None = None,
                   progress: ProgressCallback | None = None) -> list[FaceScore]:
    """Detect and fit every ``NAME.jpg`` + ``NAME.pts`` (68 points) in ``folder`` and score it.

    Parameters
    ----------
    model : ActiveShapeModel
        The model to evaluate.
    folder : str or Path
        Folder of labelled photos.
    method : str, optional
        ``"sdm"`` or ``"classic"``; None: the model's default.
    limit : int, optional
        Only the first ``limit`` faces (sorted by name).
    progress : callable, optional
        ``progress(done, total, message)`` once per face.

    Returns
    -------
    list of FaceScore
        One per face, a detector miss fitted from :meth:`ActiveShapeModel.centre_box`.

    Raises
    ------
    DatasetError
        A folder without labelled photos, or a truth that cannot be scored (:func:`read_truth`).
    """
    from engine.fitting.asm_fitting import AsmFitter
    from engine.fitting.detect import detect_face

    items = labelled_images(folder)[:limit]
    fitter = AsmFitter(model, method=method)
    scores = []
    for j, item in enumerate(items):
        if progress is not None:
            progress(j, len(items), item.name)
        image, truth = read_truth(item)
        t0 = time.perf_counter()
        det = detect_face(image, fitter.detector)
        t1 = time.perf_counter()
        result = (fitter.fit_from_detection(image, det) if det is not None
                  else fitter.fit_from_bb(image, model.centre_box(image.shape)))
        t2 = time.perf_counter()
        scores.append(score_fit(item.name, fitter.to_ibug68(result.shape), truth, detection=det,
                                detect_ms=1000 * (t1 - t0), fit_ms=1000 * (t2 - t1),
                                start68=fitter.to_ibug68(result.init_shape), confidence=result.confidence,
                                start=result.start))
    if progress is not None:
        progress(len(items), len(items), "done")
    return scores


def ced(errors: np.ndarray, limit: float = CED_LIMIT, step: float = CED_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative error distribution: thresholds ``0, step, …, limit`` and the fraction of errors ≤ each.

    Parameters
    ----------
    errors : array_like
        NMEs.
    limit : float, default CED_LIMIT (0.08)
        The last threshold.
    step : float, default CED_STEP (0.001)
        Distance between thresholds.

    Returns
    -------
    thresholds : ndarray
        ``0, step, …, limit``.
    fractions : ndarray
        Share of the errors at or below each threshold (0 for no errors).
    """
    e = np.sort(np.asarray(errors, float))
    thresholds = np.linspace(0.0, limit, int(round(limit / step)) + 1)
    return thresholds, np.searchsorted(e, thresholds, side="right") / max(len(e), 1)


def auc(errors: np.ndarray, limit: float = CED_LIMIT) -> float:
    """Area under the CED from 0 to ``limit``, divided by ``limit`` (exact: the mean of ``max(0, limit − e)``).

    Parameters
    ----------
    errors : array_like
        NMEs.
    limit : float, default CED_LIMIT (0.08)
        Upper end of the area.

    Returns
    -------
    float
        The normalised area, 0 … 1 (1: every error 0).
    """
    e = np.asarray(errors, float)
    return float(np.maximum(0.0, limit - e).mean() / limit)


def summarise(scores: list[FaceScore]) -> dict:
    """The headline figures (the ``--json`` keys of ``mien eval-asm``) plus figures over rightly detected faces.

    Parameters
    ----------
    scores : list of FaceScore
        The evaluated faces.

    Returns
    -------
    dict
        ``n``, NME mean / median / interior-23, failure rate and count, detector misses and wrong boxes,
        ``auc_0.08``, the ``ced``, median timings; ``start_nme_mean`` and ``confidence_mean`` where every face has
        them; ``*_detected`` figures over the rightly detected faces.

    Raises
    ------
    DatasetError
        No scores.
    """
    if not scores:
        raise DatasetError("no faces evaluated")
    e = np.array([s.nme for s in scores])
    e23 = np.array([s.nme_interior23 for s in scores])
    found = np.array([s.detected for s in scores])
    ok = np.array([s.detected and s.box_ok for s in scores])
    failed = np.array([s.failed for s in scores])
    thresholds, fractions = ced(e)
    out = {
        "n": len(scores),
        "nme_mean": float(e.mean()),
        "nme_median": float(np.median(e)),
        "nme_interior23": float(e23.mean()),
        "failure_rate": float(failed.mean()),
        "failures": int(failed.sum()),
        "detector_misses": int((~found).sum()),
        "detector_wrong_boxes": int((found & ~ok).sum()),
        "auc_0.08": auc(e),
        "ced": {"nme": [round(float(t), 6) for t in thresholds], "fraction": [float(f) for f in fractions]},
        "detect_ms_median": float(np.median([s.detect_ms for s in scores])),
        "fit_ms_median": float(np.median([s.fit_ms for s in scores])),
    }
    starts = np.array([s.start_nme for s in scores])
    if np.isfinite(starts).all():
        out["start_nme_mean"] = float(starts.mean())
    conf = np.array([s.confidence for s in scores])
    if np.isfinite(conf).all():
        out["confidence_mean"] = float(conf.mean())
    if ok.any():
        out.update({"nme_mean_detected": float(e[ok].mean()), "nme_interior23_detected": float(e23[ok].mean()),
                    "failure_rate_detected": float(failed[ok].mean())})
    return out


def per_face_csv(scores: list[FaceScore]) -> str:
    """One CSV row per face: name, NMEs, detection, timings, start, confidence.

    Parameters
    ----------
    scores : list of FaceScore
        The evaluated faces.

    Returns
    -------
    str
        The CSV text: a header of :class:`FaceScore`'s fields and ``failed``, floats to 6 decimals.
    """
    buf = io.StringIO()
    names = [f.name for f in fields(FaceScore)]
    writer = csv.DictWriter(buf, fieldnames=names + ["failed"], lineterminator="\n")
    writer.writeheader()
    for s in scores:
        row = {k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in asdict(s).items()}
        writer.writerow({**row, "failed": s.failed})
    return buf.getvalue()


def plot_ced(curves: dict[str, np.ndarray], size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """A BGR picture of the CED of each named set of errors (0 … :data:`CED_LIMIT`), drawn with OpenCV.

    Parameters
    ----------
    curves : dict of str to ndarray
        NMEs per label (one curve each, with its AUC@0.08 in the legend).
    size : (int, int), default (640, 480)
        Picture ``(width, height)``.

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        The plot.
    """
    import cv2

    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 64, 20, 30, 50
    pw, ph = w - left - right, h - top - bottom

    def to_px(x: float, y: float) -> tuple[int, int]:
        return int(round(left + x / CED_LIMIT * pw)), int(round(top + (1.0 - y) * ph))

    font, grey = cv2.FONT_HERSHEY_SIMPLEX, (200, 200, 200)
    for k in range(9):  # NME grid every 0.01
        x = k * 0.01
        cv2.line(img, to_px(x, 0), to_px(x, 1), grey, 1)
        cv2.putText(img, f"{x:.2f}", (to_px(x, 0)[0] - 14, h - bottom + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(6):  # fraction grid every 0.2
        y = k * 0.2
        cv2.line(img, to_px(0, y), to_px(CED_LIMIT, y), grey, 1)
        cv2.putText(img, f"{y:.1f}", (left - 32, to_px(0, y)[1] + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, to_px(0, 1), to_px(CED_LIMIT, 0), (0, 0, 0), 1)
    cv2.putText(img, "NME (outer eye corners)", (left + pw // 2 - 90, h - 12), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "fraction", (4, 16), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    colours = [(200, 80, 0), (0, 0, 220), (0, 150, 0), (150, 0, 150)]
    for k, (label, errors) in enumerate(curves.items()):
        t, f = ced(errors, step=CED_LIMIT / pw)
        pts = np.array([to_px(x, y) for x, y in zip(t, f)], np.int32)
        colour = colours[k % len(colours)]
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        text = f"{label}: AUC@0.08 {auc(errors):.3f}"
        cv2.putText(img, text, (left + 10, top + 22 + 20 * k), font, 0.5, colour, 1, cv2.LINE_AA)
    return img
