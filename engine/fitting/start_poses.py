"""A face's pose (the similarity placing the model's reference shape in a photo) relative to what a detector gives:
a box, possibly turned, or two eye centres. :class:`~engine.fitting.starts.StartModel` holds the learnt maps.
"""

from __future__ import annotations

import numpy as np

from engine.errors import FitError
from engine.shapes.procrustes import SimilarityTransform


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


def rotate(v: np.ndarray, angle: float) -> np.ndarray:
    """The 2-vector ``v`` turned by ``angle`` radians.

    Parameters
    ----------
    v : ndarray, shape (2,)
        A vector.
    angle : float
        Radians, counter-clockwise in (x, y).

    Returns
    -------
    ndarray, shape (2,)
        The turned vector.
    """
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
    off = rotate(q - np.array([x + w / 2, y + h / 2]), -angle) / w  # in the turned box's frame (inverse of from_box)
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
    off = rotate(q - (a + b) / 2, -phi) / de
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
    q = np.array([x + w / 2, y + h / 2]) + rotate(p[2:] * w, angle)  # a box turned by angle turns the pose with it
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
    q = (a + b) / 2 + rotate(p[2:] * de, phi)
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
