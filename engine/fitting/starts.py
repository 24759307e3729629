"""Where a fit starts: learnt maps from a face detection (box, eye centres, YuNet's five points) to a start shape.

A start is the model's reference shape (:class:`~engine.fitting.frame.FaceFrame`) placed in the photo by a similarity
(scale, rotation, position). Box maps are medians over training faces of the true pose relative to the box (per
detector: Haar boxes cover eyes to mouth, YuNet's brow to chin); a drawn box goes through the default detector's map, so
it should look like that detector's box (:meth:`StartModel.expected_box`). Five points are mapped by the similarity that
best carries their mean positions in the reference frame (learnt on training faces) onto the detected ones.

The poses relative to a box or the eyes are :mod:`engine.fitting.start_poses`, the five-point shape regression
:mod:`engine.fitting.points_regression`, the learning of the maps :mod:`engine.fitting.start_learning`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.fitting.detect import DEFAULT_DETECTOR, FaceDetection
from engine.errors import FitError, ModelError
from engine.fitting.frame import FaceFrame
from engine.fitting.points_regression import N_POINT_INPUTS, PointsRegression, point_inputs
from engine.fitting.start_poses import check_box, from_box, from_eyes, rotate
from engine.files.model_io import require
from engine.shapes.procrustes import SimilarityTransform

#: Box maps a model file may hold (``"user"`` boxes use the default detector's).
BOX_DETECTORS = ("haar", "yunet")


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
        q = t(frame.centre[None])[0] - rotate(p[2:] * w, 0.0)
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
