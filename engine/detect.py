"""Face (and eye) detection with OpenCV's bundled Haar cascades (``cv2.data.haarcascades``)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from engine.errors import FitError
from engine.imageio import to_grey_float

#: Images are searched at most this large (longest side, pixels); boxes are scaled back.
DETECT_MAX_SIDE = 480
#: Smallest face searched for, as a fraction of the (searched) image's shorter side.
MIN_FACE_FRACTION = 0.06
#: (cascade, min neighbours, scale step) tried in turn until one finds a face; the last, finer and more lenient pass
#: finds 12 of the 21 helen-train faces the first two miss (11 correctly: box around the nose).
FACE_CASCADES = (("haarcascade_frontalface_default.xml", 4, 1.1), ("haarcascade_frontalface_alt2.xml", 2, 1.1),
                 ("haarcascade_frontalface_default.xml", 2, 1.05))
EYE_CASCADE = "haarcascade_eye.xml"


@dataclass(frozen=True)
class FaceDetection:
    """A face box ``(x, y, w, h)`` in image pixels and, if both were found, eye centres (image-left eye first)."""

    box: tuple[float, float, float, float]
    eyes: tuple[tuple[float, float], tuple[float, float]] | None = None

    @property
    def centre(self) -> np.ndarray:
        """Centre of the box."""
        x, y, w, h = self.box
        return np.array([x + w / 2.0, y + h / 2.0])


@lru_cache(maxsize=8)
def _cascade(name: str) -> cv2.CascadeClassifier:
    c = cv2.CascadeClassifier(cv2.data.haarcascades + name)
    if c.empty():
        raise FitError(f"OpenCV's Haar cascade {name} could not be loaded")
    return c


def _grey8(image: np.ndarray) -> np.ndarray:
    g = image if image.dtype == np.uint8 and image.ndim == 2 else np.clip(to_grey_float(image), 0, 255).astype(np.uint8)
    return cv2.equalizeHist(g)


def detect_face(image: np.ndarray) -> FaceDetection | None:
    """The most face-like frontal face in ``image`` (grey or BGR), with its eyes when both are found; None if none."""
    image = np.asarray(image)
    if image.ndim not in (2, 3) or min(image.shape[:2]) < 16:
        return None
    grey = _grey8(image)
    h, w = grey.shape
    f = min(1.0, DETECT_MAX_SIDE / max(h, w))
    small = cv2.resize(grey, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA) if f < 1 else grey
    min_side = max(24, int(MIN_FACE_FRACTION * min(small.shape)))
    for name, neighbours, step in FACE_CASCADES:
        faces = _cascade(name).detectMultiScale(small, step, neighbours, minSize=(min_side, min_side))
        if len(faces):
            break
    else:
        return None
    # Candidates with two plausible eyes first, then the largest: the largest box alone picked the space shuttle
    # beside the astronaut in the bundled sample. (Ranking by the cascade's confidence instead of size made the
    # helen-train hold-out fits much worse, NME 4.95 → 5.96 %, interior-23 3.30 → 4.27 %.)
    candidates = []
    for face in faces:
        box = tuple(float(v) / f for v in face)
        eyes = _eyes(grey, box)  # type: ignore[arg-type]
        candidates.append(((eyes is not None, box[2]), box, eyes))
    _, box, eyes = max(candidates, key=lambda c: c[0])
    return FaceDetection(box, eyes)  # type: ignore[arg-type]


def _eyes(grey: np.ndarray, box: tuple[float, float, float, float]):
    """Two plausible eye centres in the upper half of the face box, or None."""
    x, y, w, h = box
    x0, y0 = int(max(0, x)), int(max(0, y + 0.15 * h))
    roi = grey[y0:int(y + 0.6 * h), x0:int(x + w)]
    if roi.size == 0:
        return None
    f = min(1.0, 160.0 / max(1, roi.shape[1]))
    if f < 1:
        roi = cv2.resize(roi, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    side = max(8, int(0.12 * roi.shape[1]))
    found = _cascade(EYE_CASCADE).detectMultiScale(roi, 1.1, 3, minSize=(side, side), maxSize=(roi.shape[1] // 2,) * 2)
    if len(found) < 2:
        return None
    centres = np.array([[ex + ew / 2.0, ey + eh / 2.0] for ex, ey, ew, eh in found]) / f + [x0, y0]
    left = centres[centres[:, 0] < x + w / 2]
    right = centres[centres[:, 0] >= x + w / 2]
    if not len(left) or not len(right):
        return None
    a = left[np.argmax(left[:, 0])] if len(left) > 1 else left[0]
    b = right[np.argmin(right[:, 0])] if len(right) > 1 else right[0]
    d = b - a
    dist = float(np.hypot(*d))
    if not 0.25 * w <= dist <= 0.65 * w or abs(np.degrees(np.arctan2(d[1], d[0]))) > 25:
        return None
    return (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))
