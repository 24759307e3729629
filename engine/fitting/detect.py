"""Face detection: OpenCV's YuNet CNN (``cv2.FaceDetectorYN``, the bundled ONNX model: a box and five points per
face), with OpenCV's Haar cascades (``cv2.data.haarcascades``, box plus eye cascade) as the fallback."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

import resources
from engine.errors import FitError
from engine.files.imageio import to_bgr8, to_grey_float

#: Detectors :func:`detect_face` can run first; the other one is the fallback.
DETECTORS = ("yunet", "haar")
DEFAULT_DETECTOR = "yunet"
#: The bundled YuNet model (OpenCV Zoo, MIT; ``YUNET_LICENSE.txt`` beside it).
YUNET_MODEL = ("models", "face_detection_yunet_2026may.onnx")
#: YuNet runs on a copy whose longest side is at most this (its cost grows with the pixels: ~2 ms at 160 px,
#: ~12 ms at 320, ~50 ms at 640 on this machine); photos where it finds nothing are searched again at the second size.
YUNET_SIDES = (320, 640)
YUNET_SCORE = 0.5
YUNET_NMS = 0.3
YUNET_TOP_K = 50

#: Images are searched at most this large (longest side, pixels); boxes are scaled back.
DETECT_MAX_SIDE = 480
#: Smallest face searched for, as a fraction of the (searched) image's shorter side.
MIN_FACE_FRACTION = 0.06
#: (cascade, min neighbours, scale step) tried in turn until one finds a face; the last, finer and more lenient pass
#: finds 12 of the 21 helen-train faces the first two miss (11 correctly: box around the nose).
FACE_CASCADES = (("haarcascade_frontalface_default.xml", 4, 1.1), ("haarcascade_frontalface_alt2.xml", 2, 1.1),
                 ("haarcascade_frontalface_default.xml", 2, 1.05))
EYE_CASCADE = "haarcascade_eye.xml"
#: In-plane rotations (degrees, counter-clockwise on screen) of the searched image tried, in turn, when no upright
#: candidate has two plausible eyes: the frontal cascades miss faces tilted by more than about 15°.
#: Face boxes found in a rotated copy are resampled at least this wide (pixels) before the eye search.
EYE_SEARCH_WIDTH = 160.0
#: Cascades run on each rotated copy: alt2 alone (it found Einstein's face at 15° where the default cascade gave
#: only false boxes; on the helen-train hold-out alt2 alone did as well as alt2 + default at half the time).
ROTATED_CASCADES = (FACE_CASCADES[1],)
#: A face found in a rotated copy is dropped if its turned box leaves the image by more than this (box widths).
ROTATED_BOX_MARGIN = 0.05
#: Each group is searched whole; later groups only when the earlier found no face with eyes.
ROTATED_SEARCH_DEGREES = ((15.0, -15.0), (30.0, -30.0))


@dataclass(frozen=True)
class FaceDetection:
    """A face box ``(x, y, w, h)`` in image pixels, turned by ``angle`` about its centre, and eye centres if found.

    ``angle`` (radians, image axes: positive turns x towards y, i.e. clockwise on screen) is the face's in-plane
    rotation: 0 for upright boxes (YuNet's always are); a face found by the Haar cascades in a rotated copy of the image
    carries the rotation it was found at.
    Eyes are image-left eye first in the face's own frame. YuNet detections carry its five ``points`` (image-left
    eye, image-right eye, nose tip, image-left and image-right mouth corner) and ``score``; ``detector`` names the
    source: ``"yunet"``, ``"haar"`` or ``"user"`` (a box drawn or given by the user).
    """

    box: tuple[float, float, float, float]
    eyes: tuple[tuple[float, float], tuple[float, float]] | None = None
    angle: float = 0.0
    points: tuple[tuple[float, float], ...] | None = None
    score: float | None = None
    detector: str = "haar"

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


def _grey8(image: np.ndarray, equalise: bool = True) -> np.ndarray:
    g = image if image.dtype == np.uint8 and image.ndim == 2 else np.clip(to_grey_float(image), 0, 255).astype(np.uint8)
    return cv2.equalizeHist(g) if equalise else g


_YUNET_LOCK = threading.Lock()  # one network, called from the GUI thread and from fit workers


@lru_cache(maxsize=1)
def _yunet():
    path = resources.path(*YUNET_MODEL)
    if not path.is_file():
        raise FitError(f"{path}: the bundled YuNet face detector is missing")
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # OpenCV 5 warns about DNN targets on load
    try:
        return cv2.FaceDetectorYN.create(str(path), "", (320, 320), YUNET_SCORE, YUNET_NMS, YUNET_TOP_K)
    except cv2.error as exc:
        raise FitError(f"{path}: OpenCV cannot load the YuNet detector ({str(exc).strip().splitlines()[-1]})") from None
    finally:
        cv2.utils.logging.setLogLevel(level)


def detect_faces_yunet(image: np.ndarray) -> list[FaceDetection]:
    """Every face YuNet finds in ``image`` (grey or BGR, any size), best score first; boxes and points in image
    pixels (0-based pixel centres).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo, grey or BGR.

    Returns
    -------
    list of FaceDetection
        Box, eyes, the five points and the score of each face, best score first; empty when there is none or the
        image is not 2-D / 3-D or under 16 px a side.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or min(image.shape[:2]) < 16:
        return []
    bgr = to_bgr8(image)
    h, w = bgr.shape[:2]
    for side in YUNET_SIDES:
        small, fx, fy = _shrunk(bgr, side)
        f = min(fx, fy)
        with _YUNET_LOCK:
            net = _yunet()
            net.setInputSize((small.shape[1], small.shape[0]))
            _, faces = net.detect(np.ascontiguousarray(small))
        if faces is not None and len(faces):
            break
        if f == 1.0:
            return []
    else:
        return []
    out = []
    for row in faces[np.argsort(-faces[:, -1])]:
        # small ← image for pixel centres: u + ½ = (x + ½)·f; boxes scale about the image corner
        pts = (row[4:14].reshape(5, 2) + 0.5) / [fx, fy] - 0.5
        box = (float(row[0] / fx), float(row[1] / fy), float(row[2] / fx), float(row[3] / fy))
        eyes = ((float(pts[0, 0]), float(pts[0, 1])), (float(pts[1, 0]), float(pts[1, 1])))
        out.append(FaceDetection(box, eyes, 0.0, tuple((float(x), float(y)) for x, y in pts), float(row[-1]), "yunet"))
    return out


def _shrunk(bgr: np.ndarray, side: int) -> tuple[np.ndarray, float, float]:
    """``bgr`` area-resized to at most ``side`` px on its longest side, and the x and y scales (small ← image for
    pixel centres: u + ½ = (x + ½)·f). An integer reduction first (OpenCV's fast path for whole factors: a 1 MP
    photo in 2 ms instead of 5), then the rest on the small copy."""
    h, w = bgr.shape[:2]
    fx = fy = 1.0
    k = max(h, w) // side
    if k >= 2:  # the last (w mod k) columns and (h mod k) rows are dropped: less than one output pixel
        bgr = cv2.resize(bgr[: h // k * k, : w // k * k], (w // k, h // k), interpolation=cv2.INTER_AREA)
        fx = fy = 1.0 / k
    sh, sw = bgr.shape[:2]
    f = side / max(sh, sw)
    if f < 1.0:
        nw, nh = max(1, round(sw * f)), max(1, round(sh * f))
        bgr = cv2.resize(bgr, (nw, nh), interpolation=cv2.INTER_AREA)
        fx, fy = fx * nw / sw, fy * nh / sh
    return bgr, fx, fy


def detect_face(image: np.ndarray, detector: str = DEFAULT_DETECTOR) -> FaceDetection | None:
    """The best face in ``image`` (grey or BGR): by default YuNet's highest-scoring face, else the Haar cascades'
    most face-like frontal face (with its eyes when both are found); None if neither finds one.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo, grey or BGR.
    detector : str, default DEFAULT_DETECTOR
        One of :data:`DETECTORS`: ``"yunet"`` (the Haar cascades when it finds nothing) or ``"haar"`` alone.

    Returns
    -------
    FaceDetection or None
        The face found, or None.

    Raises
    ------
    FitError
        An unknown detector.
    """
    if detector not in DETECTORS:
        raise FitError(f"unknown face detector {detector!r}; use one of {', '.join(DETECTORS)}")
    if detector == "yunet":
        found = detect_faces_yunet(image)
        if found:
            return found[0]
    return detect_face_haar(image)


def detect_face_haar(image: np.ndarray) -> FaceDetection | None:
    """The most face-like frontal face found by the Haar cascades, with its eyes when both are found; None if none.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo, grey or colour.

    Returns
    -------
    FaceDetection or None
        The candidate with two plausible eyes first, else the largest; a face with eyes found in rotated copies
        is preferred to one without; None when no face is found (or the image is under 16 px a side).
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or min(image.shape[:2]) < 16:
        return None
    grey = _grey8(image)
    h, w = grey.shape
    f = min(1.0, DETECT_MAX_SIDE / max(h, w))
    small = cv2.resize(grey, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA) if f < 1 else grey
    min_side = max(24, int(MIN_FACE_FRACTION * min(small.shape)))
    faces = _find_faces(small, min_side, FACE_CASCADES)
    if not len(faces):
        best = None
    else:
        # Candidates with two plausible eyes first, then the largest: the largest box alone picked the space shuttle
        # beside the astronaut in the bundled sample. (Ranking by the cascade's confidence instead of size made the
        # helen-train hold-out fits much worse, NME 4.95 → 5.96 %, interior-23 3.30 → 4.27 %.)
        best = max((_candidate(grey, tuple(float(v) / f for v in face)) for face in faces), key=lambda d: _rank(d))
        if best.eyes is not None:
            return best
    rotated = _rotated_search(_grey8(image, equalise=False), small, f, min_side)
    if rotated is not None:
        return rotated
    return best


def _rank(d: FaceDetection) -> tuple[bool, float]:
    return d.eyes is not None, d.box[2]


def _find_faces(small: np.ndarray, min_side: int, cascades) -> np.ndarray:
    """Boxes (in ``small``) of the first cascade pass that finds any."""
    for name, neighbours, step in cascades:
        faces = _cascade(name).detectMultiScale(small, step, neighbours, minSize=(min_side, min_side))
        if len(faces):
            return faces
    return np.zeros((0, 4))


def _candidate(grey: np.ndarray, box: tuple[float, float, float, float]) -> FaceDetection:
    return FaceDetection(box, _eyes(grey, box))  # type: ignore[arg-type]


def _rotated_search(grey: np.ndarray, small: np.ndarray, f: float, min_side: int) -> FaceDetection | None:
    """The best face with two eyes found in copies of ``small`` rotated by :data:`ROTATED_SEARCH_DEGREES`, or None.

    Each copy is rotated about its centre onto a canvas that holds all of it; a face found there is mapped back to
    the image (box centre, same size, ``angle``), its eyes are searched in a rotated crop of the full-size image.
    """
    for group in ROTATED_SEARCH_DEGREES:
        found = [d for degrees in group for d in _turned_candidates(grey, small, f, min_side, degrees)]
        if found:
            return max(found, key=_rank)
    return None


def _turned_candidates(grey: np.ndarray, small: np.ndarray, f: float, min_side: int, degrees: float):
    """Faces with two eyes found in ``small`` rotated by ``degrees``, mapped back to the image."""
    h, w = small.shape
    found = []
    m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), degrees, 1.0)
    c, s = abs(m[0, 0]), abs(m[0, 1])
    cw, ch = int(np.ceil(w * c + h * s)), int(np.ceil(w * s + h * c))
    m[:, 2] += ((cw - w) / 2.0, (ch - h) / 2.0)
    turned = cv2.warpAffine(small, m, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # Image (full size) → rotated canvas at full size: the small-image rotation conjugated by the scale f.
    full = np.vstack([m, [0.0, 0.0, 1.0]]) @ np.diag([f, f, 1.0])
    full[:2] /= f
    inverse = np.linalg.inv(full)
    # Both cascades' boxes, not the first pass that finds any: at 15° the default cascade's false boxes on
    # Einstein's lectern came first while alt2 found his face.
    faces = [face for name, neighbours, step in ROTATED_CASCADES
             for face in _cascade(name).detectMultiScale(turned, step, neighbours, minSize=(min_side, min_side))]
    for face in faces:
        bx, by, bw, bh = (float(v) / f for v in face)
        # Image → the box in the rotated image, enlarged to at least EYE_SEARCH_WIDTH px: the eye cascade's 20 px
        # window is larger than the eyes of a face 100 px wide (Einstein's).
        k = max(1.0, EYE_SEARCH_WIDTH / bw)
        crop = np.array([[k, 0, -k * bx], [0, k, -k * by], [0, 0, 1.0]]) @ full
        patch = cv2.warpAffine(grey, crop[:2], (int(np.ceil(k * bw)), int(np.ceil(k * bh))), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
        eyes = _eye_pair(patch)
        if eyes is None:
            continue
        crop_inv = np.linalg.inv(crop)
        back = [tuple(float(v) for v in crop_inv[:2] @ [ex, ey, 1.0]) for ex, ey in eyes]
        cx, cy = inverse[:2] @ [bx + bw / 2.0, by + bh / 2.0, 1.0]
        # The eye line measures the tilt better than the search angle (steps of 15°): the box start turns with it.
        angle = float(np.arctan2(back[1][1] - back[0][1], back[1][0] - back[0][0]))
        corners = cv2.boxPoints(((float(cx), float(cy)), (bw, bh), float(np.degrees(angle))))
        margin = ROTATED_BOX_MARGIN * bw
        if (corners < -margin).any() or (corners > np.array(grey.shape[::-1]) + margin).any():
            continue  # boxes leaving the photo were foreheads with "eyes" in the hair (helen-train hold-out)
        found.append(FaceDetection((float(cx) - bw / 2.0, float(cy) - bh / 2.0, bw, bh),
                                   (back[0], back[1]), angle))
    return found


def _eye_pair(patch: np.ndarray):
    """The most symmetric plausible pair of eye-cascade hits in an upright face patch (the box), or None.

    Used on faces found in rotated copies, where the false boxes are many: the pair must lie in the upper half,
    one each side of the centre, 0.25–0.65 box widths apart, within 15° of level; the pair whose midpoint is
    nearest the vertical centre line wins. (Einstein's eyes are deep under his brows: the image-wide histogram
    equalisation hid them, and the innermost hit each side was his nose.)
    """
    h, w = patch.shape
    y0, y1 = int(0.15 * h), int(0.6 * h)
    side = max(8, int(0.12 * w))
    hits = _cascade(EYE_CASCADE).detectMultiScale(patch[y0:y1], 1.05, 3, minSize=(side, side),
                                                  maxSize=(w // 2,) * 2)
    if len(hits) < 2:
        return None
    c = np.array([[ex + ew / 2.0, ey + eh / 2.0 + y0] for ex, ey, ew, eh in hits])
    a, b = np.meshgrid(np.arange(len(c)), np.arange(len(c)), indexing="ij")
    d = c[b] - c[a]
    dist = np.hypot(d[..., 0], d[..., 1])
    ok = ((c[a][..., 0] < w / 2) & (c[b][..., 0] >= w / 2) & (dist >= 0.25 * w) & (dist <= 0.65 * w)
          & (np.abs(d[..., 1]) <= np.tan(np.radians(15)) * np.abs(d[..., 0])))
    if not ok.any():
        return None
    offcentre = np.where(ok, np.abs((c[a][..., 0] + c[b][..., 0]) / 2 - w / 2), np.inf)
    i, j = np.unravel_index(np.argmin(offcentre), offcentre.shape)
    return (float(c[i, 0]), float(c[i, 1])), (float(c[j, 0]), float(c[j, 1]))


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
