"""A reference video's skin detail carried onto an animation (``mien animate PHOTO --like VIDEO``): per output frame,
the expression ratio image (:mod:`engine.warping.ratio_image`; Liu, Shan & Zhang 2001) of the video's frame over
one neutral frame of the same video.

The neutral frame is the one the user names, or by default the one the project's expression recogniser finds the
most neutral (:func:`most_neutral_frame`: appearance and shape fused, as ``--from auto`` reads a photo; 5–8 ms a
frame). Not the frame closest in shape to the reference's *fitted* neutral: that estimate comes from one frame
(the first, which the copied geometry is measured from), so it is closest to that frame by construction — on a
video that starts smiling it picked the smile.

Against flicker (each frame's landmarks carry a pixel or two of fitting noise), the ratio of frame ``k`` is that of
the video's frames ``k − 2 … k + 2`` aligned and averaged (weights 1, 2, 3, 2, 1) by landmarks that are themselves
a centred moving mean over :data:`SMOOTH_RADIUS` frames on either side; both weigh a neighbour down by how far its
landmarks are from the frame's (:data:`SAME_FACE`), so a cut or a fast movement is not averaged across. Measured
(`--like` a lossless clip, the output held at one target so that only the detail can change): on a still clip of
one helen photo (8 frames, the tracker's landmarks 1.5 px apart) the landmarks' mean takes the largest change of a
pixel from 8 to 3 grey levels (mean 0.032 → 0.004); on a shaken clip of Biden's smile (16 frames, ±1.5 px, ±0.6°)
the frame-to-frame change of the detail is 16 % of its size frame by frame, 12 % with the 3-frame average, 7 %
with the 5-frame one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: Frames on either side of the centred moving mean of the reference's landmarks.
SMOOTH_RADIUS = 2
#: Weights of the frames k − 2 … k + 2 averaged before the ratio.
FRAME_WEIGHTS = (1.0, 2.0, 3.0, 2.0, 1.0)
#: Landmarks further apart than about this share of the eyes' distance (RMS) are not averaged together.
SAME_FACE = 0.05


def neighbour_weights(shapes: list[np.ndarray], k: int, base) -> tuple[list[int], np.ndarray]:
    """The frames around ``k`` (``len(base)`` of them, centred) within the video, each weighted by ``base`` times
    how alike its landmarks are to frame ``k``'s: ``exp(−(d / (SAME_FACE · iod))²)``, ``d`` the RMS distance of the
    points, so a cut or a fast movement is not averaged across.

    Parameters
    ----------
    shapes : list of ndarray
        The tracked landmarks.
    k : int
        The frame.
    base : sequence of float
        The window's weights (odd length, centred on ``k``).

    Returns
    -------
    tuple of (list of int, ndarray)
        The frames and their weights (frame ``k``'s is ``base``'s centre).
    """
    r = len(base) // 2
    ks = [j for j in range(k - r, k + r + 1) if 0 <= j < len(shapes)]
    from engine.warping.ratio_image import eyes_distance

    scale = SAME_FACE * max(eyes_distance(shapes[k]), 1e-9)
    d = [float(np.sqrt(((np.asarray(shapes[j]) - shapes[k]) ** 2).sum(axis=1).mean())) for j in ks]
    return ks, np.array([base[j - k + r] * np.exp(-(dj / scale) ** 2) for j, dj in zip(ks, d)])


def smooth_shapes(shapes: list[np.ndarray], radius: int = SMOOTH_RADIUS) -> list[np.ndarray]:
    """A centred weighted moving mean of a landmark track (:func:`neighbour_weights`, the window truncated at the
    ends): landmark noise averaged out, a cut left as it is.

    Parameters
    ----------
    shapes : list of ndarray, each (n, 2)
        One shape per frame.
    radius : int
        Frames on either side.

    Returns
    -------
    list of ndarray
        The smoothed shapes (identical shapes stay identical, bit for bit).
    """
    arr = [np.asarray(s, float) for s in shapes]
    out = []
    for k in range(len(arr)):
        ks, w = neighbour_weights(arr, k, np.ones(2 * radius + 1))
        window = np.asarray([arr[j] for j in ks])
        out.append(window[0].copy() if (window == window[0]).all()
                   else np.tensordot(w / w.sum(), window, axes=1))
    return out


def most_neutral_frame(model, frames: list[np.ndarray], shapes: list[np.ndarray]) -> int:
    """The frame the project's recogniser finds the most neutral: the highest probability of ``neutral`` from the
    face's appearance and shape together (:class:`engine.expressions.fusion.Fusion`, as ``--from auto`` reads a
    photo), or from the shape alone where the model's scheme has no appearance reader.

    Parameters
    ----------
    model : ExpressionModel
        Recognises the expression.
    frames : list of ndarray
        The video's frames (grey or BGR).
    shapes : list of ndarray
        Their tracked landmarks.

    Returns
    -------
    int
        The frame index (the first of equals).
    """
    from engine.constants import NEUTRAL
    from engine.expressions.fusion import Fusion, supports
    from engine.expressions.recognition import Recogniser

    recogniser = Recogniser(model)
    if supports(model):
        fusion = Fusion(recogniser)
        p = [fusion.recognise(f, s).probabilities.get(NEUTRAL, 0.0) for f, s in zip(frames, shapes)]
    else:
        p = [recogniser.recognise(s).probabilities.get(NEUTRAL, 0.0) for s in shapes]
    return int(np.argmax(p))


@dataclass
class VideoDetail:
    """The video reference's frames (grey) and landmarks, and its neutral frame, applied per output frame."""

    frames: list[np.ndarray]
    shapes: list[np.ndarray]
    neutral: int
    parts: object
    strength: float = 1.0
    smoothed: list[np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        if not 0 <= self.neutral < len(self.frames):
            from engine.errors import MienError

            raise MienError(f"--like-neutral-frame {self.neutral}: the video has frames 0 … {len(self.frames) - 1}")
        self.smoothed = smooth_shapes(self.shapes, SMOOTH_RADIUS)

    def apply(self, result, k: int) -> None:
        """Multiply the ratio image of video frame ``k`` (its neighbours averaged in) over the neutral frame into
        ``result`` (in place).

        Parameters
        ----------
        result : SynthesisResult
            The output frame ``k``, rendered at its target (its ``target_shape``).
        k : int
            The video frame it copies.
        """
        from engine.warping.ratio_image import apply_ratio, expression_ratio_mean, face_box, feature_polygons

        if self.strength <= 0:
            return
        target = np.asarray(result.target_shape, float)
        box = face_box(target, result.image.shape)
        ks, weights = neighbour_weights(self.shapes, k, FRAME_WEIGHTS)
        ratio, weight = expression_ratio_mean([(self.frames[j], self.smoothed[j]) for j in ks],
                                              self.frames[self.neutral], self.smoothed[self.neutral], target, box,
                                              feature_polygons(target, self.parts), weights)
        apply_ratio(result.image, ratio, weight, box, self.strength)


def grey(frame: np.ndarray) -> np.ndarray:
    """A video frame as the ratio takes it: 8-bit grey (a third of the memory).

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3) or (H, W)
        A BGR (or already grey) 8-bit frame.

    Returns
    -------
    ndarray, shape (H, W)
        Grey, uint8.
    """
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
