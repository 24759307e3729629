"""Where a fit starts: learnt maps from a face detection (box, eye centres, YuNet's five points) to a start shape.

A start is the model's reference shape (:class:`~engine.fitting.frame.FaceFrame`) placed in the photo by a similarity
(scale, rotation, position). Box maps are medians over training faces of the true pose relative to the box (per
detector: Haar boxes cover eyes to mouth, YuNet's brow to chin); a drawn box goes through the default detector's map, so
it should look like that detector's box (:meth:`StartModel.expected_box`). Five points are mapped by the similarity that
best carries their mean positions in the reference frame (learnt on training faces) onto the detected ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.fitting.detect import DEFAULT_DETECTOR, FaceDetection
from engine.errors import FitError, ModelError
from engine.fitting.frame import FaceFrame
from engine.files.model_io import require
from engine.shapes.procrustes import SimilarityTransform

#: Box maps a model file may hold (``"user"`` boxes use the default detector's).
BOX_DETECTORS = ("haar", "yunet")
#: Inputs of the five-point shape regression: the five points and the box's top-left and bottom-right corners, all
#: seen through the points' similarity (so in reference-frame pixels).
N_POINT_INPUTS = 14
#: Inputs further than this many standard deviations from their training mean are clipped (no extrapolation).
POINT_INPUT_CLIP = 3.0


# ------------------------------------------------------------------------------------------------ pose helpers

def _pose_params(t: SimilarityTransform, anchor: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(scale, rotation, image position of ``anchor``) of a reference → image transform."""
    return t.scale, t.rotation, t(anchor[None])[0]


def pose_from(scale: float, rotation: float, anchor_image: np.ndarray, anchor: np.ndarray) -> SimilarityTransform:
    """The reference → image similarity of this scale and rotation that puts ``anchor`` at ``anchor_image``.

    Parameters
    ----------
    scale : float
        Scale of the similarity.
    rotation : float
        Its rotation, radians.
    anchor_image : ndarray, shape (2,)
        Where the anchor goes in the image.
    anchor : ndarray, shape (2,)
        A point of the reference frame (e.g. :attr:`FaceFrame.centre`).

    Returns
    -------
    SimilarityTransform
        Reference frame → image pixels.
    """
    c, s = np.cos(rotation), np.sin(rotation)
    t = anchor_image - scale * np.array([[c, -s], [s, c]]) @ anchor
    return SimilarityTransform(float(scale), float(rotation), (float(t[0]), float(t[1])))


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def box_params(t: SimilarityTransform, box, anchor, angle: float = 0.0) -> np.ndarray:
    """A pose relative to a box turned by ``angle``: (scale / w, rotation − angle, anchor offset / w in its axes).

    Parameters
    ----------
    t : SimilarityTransform
        A reference → image pose (e.g. of a training face's true shape).
    box : (float, float, float, float)
        ``(x, y, w, h)`` in pixels.
    anchor : ndarray, shape (2,)
        The reference point whose image position is measured from the box's centre.
    angle : float, default 0.0
        The box's rotation about its centre, radians.

    Returns
    -------
    ndarray, shape (4,)
        ``[scale / w, rotation − angle, dx / w, dy / w]`` (:func:`from_box` inverts it).
    """
    x, y, w, h = box
    s, r, q = _pose_params(t, anchor)
    off = _rotate(q - np.array([x + w / 2, y + h / 2]), -angle) / w  # in the turned box's frame (inverse of from_box)
    return np.array([s / w, r - angle, off[0], off[1]])


def eye_params(t: SimilarityTransform, eyes, anchor) -> np.ndarray:
    """A pose relative to the two eye centres (scale / eye distance, rotation − eye line, offset in its axes).

    Parameters
    ----------
    t : SimilarityTransform
        A reference → image pose.
    eyes : ((float, float), (float, float))
        The two eye centres, pixels.
    anchor : ndarray, shape (2,)
        The reference point whose image position is measured from the eyes' midpoint.

    Returns
    -------
    ndarray, shape (4,)
        ``[scale / d, rotation − φ, dx / d, dy / d]`` with d and φ the eye distance and line (:func:`from_eyes`
        inverts it).
    """
    a, b = np.asarray(eyes[0], float), np.asarray(eyes[1], float)
    v = b - a
    de, phi = float(np.hypot(*v)), float(np.arctan2(v[1], v[0]))
    s, r, q = _pose_params(t, anchor)
    off = _rotate(q - (a + b) / 2, -phi) / de
    return np.array([s / de, r - phi, off[0], off[1]])


def from_box(p: np.ndarray, box, anchor, angle: float = 0.0) -> SimilarityTransform:
    """The pose ``p`` (:func:`box_params`) placed on a box turned by ``angle``.

    Parameters
    ----------
    p : ndarray, shape (4,)
        A pose relative to a box.
    box : (float, float, float, float)
        ``(x, y, w, h)`` in pixels.
    anchor : ndarray, shape (2,)
        The reference point the pose was measured at.
    angle : float, default 0.0
        The box's rotation about its centre, radians.

    Returns
    -------
    SimilarityTransform
        Reference frame → image pixels.
    """
    x, y, w, h = box
    q = np.array([x + w / 2, y + h / 2]) + _rotate(p[2:] * w, angle)  # a box turned by angle turns the pose with it
    return pose_from(p[0] * w, p[1] + angle, q, anchor)


def from_eyes(p: np.ndarray, eyes, anchor) -> SimilarityTransform:
    """The pose ``p`` (:func:`eye_params`) placed on two eye centres.

    Parameters
    ----------
    p : ndarray, shape (4,)
        A pose relative to the eyes.
    eyes : ((float, float), (float, float))
        The two eye centres, pixels.
    anchor : ndarray, shape (2,)
        The reference point the pose was measured at.

    Returns
    -------
    SimilarityTransform
        Reference frame → image pixels.
    """
    a, b = np.asarray(eyes[0], float), np.asarray(eyes[1], float)
    v = b - a
    de, phi = float(np.hypot(*v)), float(np.arctan2(v[1], v[0]))
    q = (a + b) / 2 + _rotate(p[2:] * de, phi)
    return pose_from(p[0] * de, p[1] + phi, q, anchor)


def check_box(box) -> tuple[float, float, float, float]:
    """``(x, y, w, h)`` as four finite floats with positive size, or :class:`FitError`.

    Parameters
    ----------
    box : array_like
        A face box.

    Returns
    -------
    (float, float, float, float)
        The box.

    Raises
    ------
    FitError
        Not four finite numbers, or a width or height that is not positive.
    """
    try:
        arr = np.asarray(box, float)
    except (TypeError, ValueError):
        raise FitError(f"a face box must be x, y, w, h numbers, got {box!r}") from None
    if arr.shape != (4,) or not np.isfinite(arr).all() or arr[2] <= 0 or arr[3] <= 0:
        raise FitError(f"a face box must be x, y, w, h with positive size, got {np.ravel(arr).tolist()}")
    return tuple(float(v) for v in arr)  # type: ignore[return-value]


# ------------------------------------------------------------------------------------------------ the model

@dataclass(frozen=True, eq=False)
class PointsRegression:
    """The start shape from YuNet's five points and box, seen through their similarity: ``y = ȳ + ((q − q̄) / s) W``
    (frame pixels), then placed back by the similarity. ``ȳ`` is the mean shape as the five points see it (each
    point's mean offset); ``W`` says how the face's shape follows the points' configuration (a turned head's nose
    and mouth, a long chin)."""

    input_mean: np.ndarray  # (N_POINT_INPUTS,)
    input_scale: np.ndarray  # (N_POINT_INPUTS,)
    weights: np.ndarray  # (N_POINT_INPUTS, 2 n_points)
    shape_mean: np.ndarray  # (n_points, 2)

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """Frame shapes for rows of regression inputs.

        Parameters
        ----------
        inputs : ndarray, shape (N, N_POINT_INPUTS)
            Rows of :func:`point_inputs`; each is standardised and clipped at :data:`POINT_INPUT_CLIP` first.

        Returns
        -------
        ndarray, shape (N, n_points, 2)
            The predicted shapes in reference-frame pixels.
        """
        z = np.clip((np.asarray(inputs, float) - self.input_mean) / self.input_scale, -POINT_INPUT_CLIP,
                    POINT_INPUT_CLIP)
        return self.shape_mean + (z @ self.weights).reshape(len(z), *self.shape_mean.shape)

    @classmethod
    def fit(cls, inputs: np.ndarray, shapes: np.ndarray, ridge: float = 1.0) -> "PointsRegression":
        """Ridge least squares of frame shapes on standardised inputs.

        Parameters
        ----------
        inputs : ndarray, shape (N, N_POINT_INPUTS)
            Rows of :func:`point_inputs`.
        shapes : ndarray, shape (N, n_points, 2)
            The true shapes, seen through the same similarities (reference-frame pixels).
        ridge : float
            Ridge on the standardised inputs.

        Returns
        -------
        PointsRegression
            The fitted regression.
        """
        X, Y = np.asarray(inputs, float), np.asarray(shapes, float).reshape(len(shapes), -1)
        mean, scale = X.mean(axis=0), X.std(axis=0)
        scale[scale < 1e-9] = 1.0
        Z = np.clip((X - mean) / scale, -POINT_INPUT_CLIP, POINT_INPUT_CLIP)
        y_mean = Y.mean(axis=0)
        w = np.linalg.solve(Z.T @ Z + ridge * np.eye(Z.shape[1]), Z.T @ (Y - y_mean))
        return cls(mean, scale, w, y_mean.reshape(-1, 2))


def point_inputs(points_reference: np.ndarray, detection: FaceDetection) -> tuple[SimilarityTransform, np.ndarray]:
    """The similarity carrying the five points' reference positions onto the detected ones, and the regression's
    inputs: the detected points and box corners seen through it (reference-frame pixels).

    Parameters
    ----------
    points_reference : ndarray, shape (5, 2)
        The five points' mean positions in the reference frame (:attr:`StartModel.points_reference`).
    detection : FaceDetection
        A detection with five points (YuNet) and its box.

    Returns
    -------
    tuple of (SimilarityTransform, ndarray of shape (N_POINT_INPUTS,))
        Reference frame → photo, and the inputs.
    """
    pts = np.asarray(detection.points, float)
    t = SimilarityTransform.estimate(points_reference, pts)
    x, y, w, h = detection.box
    back = t.inverse()
    return t, np.concatenate([back(pts).ravel(), back(np.array([[x, y], [x + w, y + h]])).ravel()])


@dataclass(frozen=True, eq=False)
class StartModel:
    """Detection → start-shape maps learnt on training faces."""

    box_maps: dict[str, np.ndarray]  # detector → (4,) pose relative to its box (box_params)
    eye_map: np.ndarray  # (4,) pose relative to the Haar eye centres; zeros if not learnt
    use_eyes: bool  # whether a Haar detection with eyes also starts from its eyes
    points_reference: np.ndarray | None  # (5, 2) mean frame positions of YuNet's five points; None if not learnt
    fallback_box: np.ndarray  # (3,) centre x, y (fractions of the image) and side (fraction of the shorter side)
    box_detector: str = DEFAULT_DETECTOR  # whose box map a user's box goes through
    box_aspect: float = 1.0  # median height / width of that detector's boxes (the box a user is shown to draw)
    points_regression: PointsRegression | None = None  # the shape from the five points and box; None: the reference

    def box_map(self, detector: str) -> np.ndarray:
        """The map for boxes from ``detector`` (``"user"``: :attr:`box_detector`'s).

        Parameters
        ----------
        detector : str
            ``"haar"``, ``"yunet"`` or ``"user"``.

        Returns
        -------
        ndarray, shape (4,)
            The pose relative to the box (:func:`box_params`); the first map learnt when there is none for it.
        """
        name = self.box_detector if detector == "user" else detector
        if name not in self.box_maps:
            name = next(iter(self.box_maps))
        return self.box_maps[name]

    def from_box(self, frame: FaceFrame, box, angle: float = 0.0, detector: str = "user") -> np.ndarray:
        """The start shape (image pixels) for a face box turned by ``angle``.

        Parameters
        ----------
        frame : FaceFrame
            The model's face frame (its reference shape is placed).
        box : (float, float, float, float)
            ``(x, y, w, h)`` in pixels.
        angle : float, default 0.0
            The box's rotation, radians.
        detector : str, default "user"
            Whose box it is (picks the map, :meth:`box_map`).

        Returns
        -------
        ndarray, shape (n_points, 2)
            The reference shape placed on the box.

        Raises
        ------
        FitError
            A malformed box (:func:`check_box`).
        """
        return from_box(self.box_map(detector), check_box(box), frame.centre, angle)(frame.reference)

    def from_points(self, frame: FaceFrame, points, box=None) -> np.ndarray:
        """The start shape for YuNet's five points (and its box): the similarity of the points' learnt frame
        positions onto them places the shape the points regression predicts (without one, the reference).

        Parameters
        ----------
        frame : FaceFrame
            The model's face frame (its reference shape is placed).
        points : array_like, shape (5, 2)
            YuNet's eyes, nose tip and mouth corners, pixels.
        box : (float, float, float, float), optional
            YuNet's box ``(x, y, w, h)``, an input of the points regression; None: the reference shape is placed.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The start shape in image pixels.

        Raises
        ------
        FitError
            The model has no five-point start, or a malformed box.
        ShapeError
            Non-finite or degenerate points.
        """
        if self.points_reference is None:
            raise FitError("this model has no five-point start (trained without YuNet detections)")
        if self.points_regression is None or box is None:
            t = SimilarityTransform.estimate(self.points_reference, np.asarray(points, float))
            return t(frame.reference)
        t, q = point_inputs(self.points_reference, FaceDetection(check_box(box), points=tuple(map(tuple, points))))
        return t(self.points_regression.predict(q[None])[0])

    def from_eyes(self, frame: FaceFrame, eyes) -> np.ndarray:
        """The start shape for two eye centres.

        Parameters
        ----------
        frame : FaceFrame
            The model's face frame (its reference shape is placed).
        eyes : ((float, float), (float, float))
            The two eye centres, pixels.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The reference shape placed on the eyes.
        """
        return from_eyes(self.eye_map, eyes, frame.centre)(frame.reference)

    def starts(self, frame: FaceFrame, detection: FaceDetection) -> list[tuple[str, np.ndarray]]:
        """Named start shapes for a detection, the preferred first: five points (YuNet), box, eyes (Haar).

        Parameters
        ----------
        frame : FaceFrame
            The model's face frame (its reference shape is placed).
        detection : FaceDetection
            A face detection.

        Returns
        -------
        list of (str, ndarray)
            ``("points", …)`` when the detection has five points and the model a five-point map, ``("box", …)``
            always, ``("eyes", …)`` for a Haar detection with eyes when the model uses them.
        """
        out = []
        if detection.points is not None and self.points_reference is not None:
            out.append(("points", self.from_points(frame, detection.points, detection.box)))
        out.append(("box", self.from_box(frame, detection.box, detection.angle, detection.detector)))
        if detection.points is None and self.use_eyes and detection.eyes is not None:
            out.append(("eyes", self.from_eyes(frame, detection.eyes)))
        return out

    def expected_box(self, frame: FaceFrame, shape: np.ndarray, detector: str = "user") -> tuple[float, float, float, float]:
        """The upright box that :meth:`from_box` maps to ``shape``'s pose: the kind of box a user should draw.

        Parameters
        ----------
        frame : FaceFrame
            The model's face frame (its reference shape is placed).
        shape : ndarray, shape (n_points, 2)
            A face's landmarks, pixels.
        detector : str, default "user"
            Whose box map to invert.

        Returns
        -------
        (float, float, float, float)
            ``(x, y, w, h)``, its height :attr:`box_aspect` times its width.
        """
        t = SimilarityTransform.estimate(frame.reference, shape)
        p = self.box_map(detector)
        w = t.scale / p[0]
        h = w * self.box_aspect
        q = t(frame.centre[None])[0] - _rotate(p[2:] * w, 0.0)
        return (float(q[0] - w / 2), float(q[1] - h / 2), float(w), float(h))

    def centre_box(self, image_shape: tuple[int, ...]) -> tuple[float, float, float, float]:
        """The face box typical of the training photos, placed in an image of this size (detector-miss fallback).

        Parameters
        ----------
        image_shape : tuple of int
            The image's shape, ``(H, W, …)``.

        Returns
        -------
        (float, float, float, float)
            A square box ``(x, y, w, h)`` in pixels.
        """
        h, w = image_shape[:2]
        side = self.fallback_box[2] * min(h, w)
        return (self.fallback_box[0] * w - side / 2, self.fallback_box[1] * h - side / 2, side, side)

    # -------------------------------------------------------------------------------------------- files
    def to_arrays(self, prefix: str = "start_") -> dict[str, np.ndarray]:
        """Arrays for a model file.

        Parameters
        ----------
        prefix : str, default "start_"
            Put before each array name.

        Returns
        -------
        dict of str to ndarray
            ``box_<detector>`` per map, ``eyes``, ``fallback_box``, and when learnt ``points`` and the points
            regression's ``preg_mean``, ``preg_scale``, ``preg_weights``, ``preg_shape``, prefixed.
        """
        out = {f"{prefix}box_{k}": v for k, v in self.box_maps.items()}
        out.update({prefix + "eyes": self.eye_map, prefix + "fallback_box": self.fallback_box})
        if self.points_reference is not None:
            out[prefix + "points"] = self.points_reference
        r = self.points_regression
        if r is not None:
            out.update({prefix + "preg_mean": r.input_mean, prefix + "preg_scale": r.input_scale,
                        prefix + "preg_weights": r.weights, prefix + "preg_shape": r.shape_mean})
        return out

    def meta(self) -> dict:
        """JSON metadata for a model file."""
        return {"use_eyes": bool(self.use_eyes), "box_detector": self.box_detector, "box_aspect": self.box_aspect}

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict, path="<model>", prefix: str = "start_") -> "StartModel":
        """Rebuild from model-file arrays, checking shapes and values.

        Parameters
        ----------
        arrays : dict of str to ndarray
            Arrays of a loaded model file (files from before YuNet, with ``box_map``, read as Haar-only).
        meta : dict
            The file's metadata (``use_eyes``, ``box_detector``, ``box_aspect``).
        path : str or Path, default "<model>"
            The file, for error messages.
        prefix : str, default "start_"
            As given to :meth:`to_arrays`.

        Returns
        -------
        StartModel
            The start maps.

        Raises
        ------
        ModelError
            A missing, non-numeric, non-finite or misshaped array, no box map, or maps, fallback box, box aspect
            or five-point regression out of range.
        """
        if "box_map" in arrays and not any(k.startswith(prefix) for k in arrays):  # Mien before YuNet: Haar only
            arrays = {f"{prefix}box_haar": arrays["box_map"], prefix + "eyes": require(arrays, path, "eye_map"),
                      prefix + "fallback_box": require(arrays, path, "fallback_box")}
            meta = {**meta, "box_detector": "haar"}
        maps = {k: require(arrays, path, f"{prefix}box_{k}", (4,)) for k in BOX_DETECTORS
                if f"{prefix}box_{k}" in arrays}
        if not maps:
            raise ModelError(f"{path}: model lacks a box → start map ({prefix}box_haar or {prefix}box_yunet)")
        for k, p in maps.items():
            if not 1e-3 < p[0] < 1e3 or np.abs(p[1:]).max() > 10:
                raise ModelError(f"{path}: box → start map for {k} is out of range ({np.round(p, 4).tolist()})")
        eye_map = require(arrays, path, prefix + "eyes", (4,))
        points = require(arrays, path, prefix + "points", (5, 2)) if prefix + "points" in arrays else None
        fallback = require(arrays, path, prefix + "fallback_box", (3,))
        if not (0 < fallback[2] <= 10 and np.abs(fallback[:2]).max() <= 10):
            raise ModelError(f"{path}: fallback face box is out of range ({np.round(fallback, 4).tolist()})")
        box_detector = str(meta.get("box_detector", DEFAULT_DETECTOR))
        if box_detector not in maps:
            box_detector = next(iter(maps))
        aspect = meta.get("box_aspect", 1.0)
        if not isinstance(aspect, (int, float)) or not 0.2 <= aspect <= 5:
            raise ModelError(f"{path}: box aspect {aspect!r} out of range (0.2…5)")
        return cls({k: np.asarray(v, float) for k, v in maps.items()}, np.asarray(eye_map, float),
                   bool(meta.get("use_eyes")) and eye_map[0] > 0,
                   None if points is None else np.asarray(points, float), np.asarray(fallback, float), box_detector,
                   float(aspect), _load_regression(arrays, path, prefix) if points is not None else None)


def _load_regression(arrays: dict, path, prefix: str) -> PointsRegression | None:
    """The five-point shape regression of a model file (None in models from before it), checked."""
    if prefix + "preg_weights" not in arrays:
        return None
    shape = require(arrays, path, prefix + "preg_shape", (None, 2))
    n = N_POINT_INPUTS
    mean = require(arrays, path, prefix + "preg_mean", (n,))
    scale = require(arrays, path, prefix + "preg_scale", (n,))
    w = require(arrays, path, prefix + "preg_weights", (n, 2 * len(shape)))
    if not (scale > 0).all() or np.abs(w).max() > 1e4 or np.abs(mean).max() > 1e4 or np.abs(shape).max() > 1e4:
        raise ModelError(f"{path}: five-point start regression values out of range")
    return PointsRegression(*(np.asarray(a, float) for a in (mean, scale, w, shape)))


# ------------------------------------------------------------------------------------------------ learning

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
