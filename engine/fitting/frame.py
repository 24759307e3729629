"""The normalised face frame the ASM works in: a reference shape (mean shape, eyes level, fixed eye distance) and
warping any photo into it (crop + area-resize + similarity warp, so a 1 MP photo costs no more than a crop)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.shapes.procrustes import SimilarityTransform


@dataclass(frozen=True, eq=False)
class FaceFrame:
    """Reference shape in frame pixels and the frame's size ``(width, height)``."""

    reference: np.ndarray  # (n_points, 2)
    size: tuple[int, int]

    @classmethod
    def from_mean(cls, mean: np.ndarray, eye_pair: tuple[int, int], *, eye_distance: float = 50.0,
                  margin: float = 0.5) -> "FaceFrame":
        """Rotate ``mean`` so ``eye_pair`` is level, scale it to ``eye_distance`` px, centre it with a margin.

        Parameters
        ----------
        mean : array_like, shape (n_points, 2)
            Mean shape in any frame (e.g. the PDM's).
        eye_pair : (int, int)
            Indices in ``mean`` of the two points put level, first to second along +x (the ASM passes its
            scheme's normalisation points, the outer eye corners).
        eye_distance : float, default 50.0
            Distance between those two points in frame pixels.
        margin : float, default 0.5
            Border around the shape's bounding box, in eye distances, on every side.

        Returns
        -------
        FaceFrame
            The reference shape in frame pixels and the frame size ``(width, height)`` (rounded up).
        """
        mean = np.asarray(mean, float)
        v = mean[eye_pair[1]] - mean[eye_pair[0]]
        rot = SimilarityTransform(eye_distance / float(np.hypot(*v)), -float(np.arctan2(v[1], v[0])))
        ref = rot(mean)
        pad = margin * eye_distance
        lo = ref.min(axis=0) - pad
        ref = ref - lo
        size = np.ceil(ref.max(axis=0) + pad).astype(int)
        return cls(ref, (int(size[0]), int(size[1])))

    @property
    def centre(self) -> np.ndarray:
        """Centre of the reference shape's bounding box."""
        return (self.reference.min(axis=0) + self.reference.max(axis=0)) / 2.0

    def to_frame(self, shape: np.ndarray, weights: np.ndarray | None = None) -> SimilarityTransform:
        """The image → frame similarity that best maps ``shape`` onto the reference.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Landmarks in image pixels, one per reference point.
        weights : ndarray, shape (n_points,), optional
            Non-negative per-point weights; None weighs all points equally.

        Returns
        -------
        SimilarityTransform
            Least-squares similarity from image to frame pixels.

        Raises
        ------
        ShapeError
            Non-finite or mismatched points, bad weights or a degenerate shape.
        """
        return SimilarityTransform.estimate(shape, self.reference, weights)

    def warp(self, grey: np.ndarray, to_frame: SimilarityTransform) -> np.ndarray:
        """``grey`` resampled into the frame (float32), anti-aliased when the frame is smaller than the face.

        Parameters
        ----------
        grey : ndarray, shape (H, W)
            The photo (grey levels; any dtype OpenCV resizes).
        to_frame : SimilarityTransform
            Image → frame pixels (:meth:`to_frame`).

        Returns
        -------
        ndarray of float32, shape (height, width)
            The frame image (:func:`warp_similarity`).
        """
        return warp_similarity(grey, to_frame, self.size)


#: Below this image → frame scale, a warp first area-resizes the face's part of the photo (anti-aliasing).
FRAME_WARP_SCALE = 0.8


def warp_similarity(grey: np.ndarray, to_frame: SimilarityTransform, size: tuple[int, int]) -> np.ndarray:
    """Backward-warp ``grey`` by the image → frame similarity into a ``size`` (w, h) float32 image.

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        The photo (grey levels; any dtype OpenCV resizes).
    to_frame : SimilarityTransform
        Image → frame pixels; below :data:`FRAME_WARP_SCALE` the face's part of the photo is area-resized first.
    size : (int, int)
        Output ``(width, height)``.

    Returns
    -------
    ndarray of float32, shape (height, width)
        Bilinear samples of ``grey`` (borders replicated).
    """
    w, h = size
    M = to_frame.matrix
    src = grey
    if to_frame.scale < FRAME_WARP_SCALE:
        inv = np.linalg.inv(M)
        corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], float) @ inv.T
        x0, y0 = np.floor(corners[:, :2].min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(corners[:, :2].max(axis=0)).astype(int) + 2
        H, W = grey.shape[:2]
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        if x1 - x0 >= 4 and y1 - y0 >= 4:
            crop = grey[y0:y1, x0:x1]
            nw = max(2, int(round((x1 - x0) * to_frame.scale)))
            nh = max(2, int(round((y1 - y0) * to_frame.scale)))
            src = cv2.resize(crop, (nw, nh), interpolation=cv2.INTER_AREA)
            fx, fy = nw / (x1 - x0), nh / (y1 - y0)
            # small ← image: u + ½ = (x − x0 + ½)·f
            pre = np.array([[fx, 0, fx * (0.5 - x0) - 0.5], [0, fy, fy * (0.5 - y0) - 0.5], [0, 0, 1]])
            M = M @ np.linalg.inv(pre)
    return cv2.warpAffine(np.asarray(src, np.float32), M[:2], (int(w), int(h)), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
