"""Learning where fits start: the start maps of :class:`~engine.fitting.starts.StartModel` as medians over training
faces, and the pose errors of those starts that the refinement cascade is trained to correct."""

from __future__ import annotations

import numpy as np

from engine.fitting.detect import FaceDetection
from engine.fitting.frame import FaceFrame
from engine.fitting.start_poses import box_params, eye_params
from engine.fitting.starts import BOX_DETECTORS, StartModel
from engine.shapes.procrustes import SimilarityTransform

#: Fewest detections a map is learnt from; with fewer, the truth's bounding box stands in for the detector's box.
MIN_RECORDS = 5


def bounding_box(shape: np.ndarray) -> tuple[float, float, float, float]:
    """``(x, y, w, h)`` of a shape's points.

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Points, pixels.

    Returns
    -------
    (float, float, float, float)
        Their axis-aligned bounding box.
    """
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def relative_box(box, image_shape) -> np.ndarray:
    """A box as (centre x / width, centre y / height, side / shorter image side).

    Parameters
    ----------
    box : (float, float, float, float)
        ``(x, y, w, h)`` in pixels.
    image_shape : tuple of int
        The image's shape, ``(H, W, …)``.

    Returns
    -------
    ndarray, shape (3,)
        The box relative to the image (its width stands for its side).
    """
    x, y, w, h = box
    ih, iw = image_shape[:2]
    return np.array([(x + w / 2) / iw, (y + h / 2) / ih, w / min(ih, iw)])


def learn_starts(frame: FaceFrame, truths: np.ndarray, image_shapes: list[tuple[int, ...]],
                 records: dict[str, list[tuple[int, FaceDetection]]], default: str) -> StartModel:
    """Medians over training faces: each detector's box map, Haar's eye map, YuNet's five points in the frame.

    ``records[detector]`` lists (training index, detection) of faces that detector found correctly; ``default``
    is the detector a user's box is likened to.

    Parameters
    ----------
    frame : FaceFrame
        The model's face frame.
    truths : ndarray, shape (n_faces, n_points, 2)
        The training faces' true shapes.
    image_shapes : list of tuple of int
        Each training photo's shape.
    records : dict of str to list of (int, FaceDetection)
        Correct detections per detector.
    default : str
        The detector a user's box is likened to.

    Returns
    -------
    StartModel
        A map per detector with at least :data:`MIN_RECORDS` detections (the truths' bounding boxes stand in for
        ``default`` with fewer), the eye map and five-point positions when learnt, the fallback box and the
        default detector's box aspect.
    """
    anchor = frame.centre
    poses = {i: SimilarityTransform.estimate(frame.reference, truths[i]) for recs in records.values() for i, _ in recs}
    maps = {}
    for name in BOX_DETECTORS:
        recs = records.get(name, [])
        if len(recs) >= MIN_RECORDS:
            maps[name] = np.median([box_params(poses[i], d.box, anchor, d.angle) for i, d in recs], axis=0)
    main = records.get(default, [])
    if len(main) >= MIN_RECORDS:
        fallback = np.median([relative_box(d.box, image_shapes[i]) for i, d in main], axis=0)
    else:  # too few detections: map the truths' bounding boxes instead
        fallback = np.median([relative_box(bounding_box(s), shp) for s, shp in zip(truths, image_shapes)], axis=0)
    if default not in maps:
        bp = [box_params(SimilarityTransform.estimate(frame.reference, s), bounding_box(s), anchor) for s in truths]
        maps[default] = np.median(bp, axis=0)
    with_eyes = [(i, d) for i, d in records.get("haar", []) if d.eyes is not None]
    eye_map = (np.median([eye_params(poses[i], d.eyes, anchor) for i, d in with_eyes], axis=0)
               if len(with_eyes) >= MIN_RECORDS else np.zeros(4))
    with_points = [(i, d) for i, d in records.get("yunet", []) if d.points is not None]
    points = (np.median([poses[i].inverse()(np.asarray(d.points)) for i, d in with_points], axis=0)
              if len(with_points) >= MIN_RECORDS else None)
    aspect = float(np.median([d.box[3] / d.box[2] for _, d in main])) if len(main) >= MIN_RECORDS else 1.0
    return StartModel(maps, eye_map, bool(eye_map[0] > 0), points, fallback, default, aspect)


def start_residuals(model: StartModel, frame: FaceFrame, truths: np.ndarray,
                    records: list[tuple[int, FaceDetection]]) -> list[SimilarityTransform]:
    """The pose errors ``E`` (``start = truth ∘ E``, reference → reference) of every start on the training faces
    the detector found: what the cascade is trained to correct.

    Parameters
    ----------
    model : StartModel
        The start maps.
    frame : FaceFrame
        The model's face frame.
    truths : ndarray, shape (n_faces, n_points, 2)
        The training faces' true shapes.
    records : list of (int, FaceDetection)
        Training index and detection of each face the detector found.

    Returns
    -------
    list of SimilarityTransform
        One pose error per start of each detection (:meth:`StartModel.starts`).
    """
    out = []
    for i, det in records:
        t_true = SimilarityTransform.estimate(frame.reference, truths[i])
        for _, start in model.starts(frame, det):
            out.append(t_true.inverse().compose(SimilarityTransform.estimate(frame.reference, start)))
    return out
