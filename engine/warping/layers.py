"""Pixel helpers shared by the composed layers (mouth, eyes): rigid motions, float crops, blending, filling."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Rigid:
    """A rotation and translation ``p ↦ R p + t`` (no scale)."""

    rotation: np.ndarray  # (2, 2)
    translation: np.ndarray  # (2,)

    @classmethod
    def fit(cls, src: np.ndarray, dst: np.ndarray) -> "Rigid":
        """Least-squares rotation + translation taking ``src`` (k, 2) onto ``dst`` (Kabsch).

        Parameters
        ----------
        src : ndarray, shape (k, 2)
            Points, (x, y).
        dst : ndarray, shape (k, 2)
            Where each should go.

        Returns
        -------
        Rigid
            The proper rotation (no reflection) and translation minimising ``Σ |R src + t − dst|²``.
        """
        cs, cd = src.mean(axis=0), dst.mean(axis=0)
        h = (src - cs).T @ (dst - cd)
        u, _, vt = np.linalg.svd(h)
        r = (u @ vt).T
        if np.linalg.det(r) < 0:
            vt[-1] *= -1
            r = (u @ vt).T
        return cls(r, cd - r @ cs)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return points @ self.rotation.T + self.translation

    def inverse_affine(self, origin: np.ndarray, to: np.ndarray) -> np.ndarray:
        """(2, 3) ``cv2.warpAffine`` matrix (WARP_INVERSE_MAP) sampling, for each pixel of a crop at ``to``, the
        pixel of a crop at ``origin`` it comes from.

        Parameters
        ----------
        origin : ndarray, shape (2,)
            Top-left (x, y) of the source crop in image pixels.
        to : ndarray, shape (2,)
            Top-left (x, y) of the target crop in image pixels.

        Returns
        -------
        ndarray, shape (2, 3)
            Target crop pixel → source crop pixel, for ``cv2.warpAffine`` with ``WARP_INVERSE_MAP``.
        """
        rinv = self.rotation.T
        # target crop pixel q ↦ image point q + to ↦ source point Rᵀ(q + to − t) ↦ source crop Rᵀ q + Rᵀ(to − t) −
        # origin
        return np.hstack([rinv, (rinv @ (to - self.translation) - origin)[:, None]])


def as_float(pixels: np.ndarray) -> np.ndarray:
    """(h, w, C) float32 copy of an image crop (grey crops get a channel axis).

    Parameters
    ----------
    pixels : ndarray, shape (h, w) or (h, w, C)
        Image pixels of any dtype.

    Returns
    -------
    ndarray of float32, shape (h, w, C)
        The same values, C = 1 for a grey crop.
    """
    p = pixels.astype(np.float32)
    return p[..., None] if p.ndim == 2 else p


def from_float(pixels: np.ndarray, dtype) -> np.ndarray:
    """Float pixels back to ``dtype`` (rounded and clipped for integer types).

    Parameters
    ----------
    pixels : ndarray
        Float pixel values.
    dtype : data-type
        The image's pixel type.

    Returns
    -------
    ndarray
        ``pixels`` in ``dtype``: rounded to the nearest integer and clipped to the type's range for integer types.
    """
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        return np.clip(np.rint(pixels), info.min, info.max).astype(dtype)
    return pixels.astype(dtype)


def warp_rigid(img: np.ndarray, matrix: np.ndarray, size: tuple[int, int], *, constant: bool = False) -> np.ndarray:
    """``cv2.warpAffine`` (bilinear, inverse map) of an (h, w) or (h, w, C) float crop, any channel count.

    Parameters
    ----------
    img : ndarray, shape (h, w) or (h, w, C)
        The crop, float.
    matrix : ndarray, shape (2, 3)
        Output pixel → input pixel (e.g. :meth:`Rigid.inverse_affine`).
    size : (int, int)
        Output ``(width, height)``.
    constant : bool, default False
        Pixels sampled outside the crop are 0 (else the border is replicated).

    Returns
    -------
    ndarray, shape (height, width) or (height, width, C)
        The warped crop, as many channels as ``img``.
    """
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    border = cv2.BORDER_CONSTANT if constant else cv2.BORDER_REPLICATE
    if img.ndim == 2:
        return cv2.warpAffine(img, matrix, size, flags=flags, borderMode=border, borderValue=0)
    if img.shape[2] == 1:  # a grey layer: one plane, no stacking
        return cv2.warpAffine(np.ascontiguousarray(img[..., 0]), matrix, size, flags=flags, borderMode=border,
                              borderValue=0)[..., None]
    # Channel by channel: OpenCV's SIMD paths for 3 and 4 float32 channels round differently from its 1-channel one
    # (in the last bit) and its 2-channel one differs by up to 2 % of the range, so one call over the channels would
    # change the layers' pixels.
    return np.dstack([cv2.warpAffine(np.ascontiguousarray(img[..., c]), matrix, size, flags=flags, borderMode=border,
                                     borderValue=0) for c in range(img.shape[2])])


def blend_into(out: np.ndarray, box: tuple[int, int, int, int], layer: np.ndarray, alpha: np.ndarray,
               origin=(0, 0)) -> None:
    """``out[box] = out[box] (1 − alpha) + layer alpha`` in place, in ``out``'s dtype (``box`` in photo pixels,
    ``out`` a crop of the photo at ``origin``).

    Parameters
    ----------
    out : ndarray, shape (H, W) or (H, W, C)
        The photo or a crop of it; changed in place.
    box : (x0, y0, x1, y1) of int
        Where to blend, photo pixels, inside ``out``.
    layer : ndarray, shape (y1 − y0, x1 − x0, C)
        Float pixels to blend in.
    alpha : ndarray, shape (y1 − y0, x1 − x0)
        Weight of ``layer`` per pixel, 0 … 1.
    origin : (int, int), default (0, 0)
        Top-left (x, y) of ``out`` in photo pixels.
    """
    x0, y0, x1, y1 = box
    ox, oy = origin
    region = out[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
    mixed = as_float(region) * (1 - alpha[..., None]) + layer * alpha[..., None]
    region[...] = from_float(mixed, out.dtype).reshape(region.shape)


def fill(crop: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The float crop with every pixel outside ``known`` filled from it (Telea inpainting per channel); with next to
    nothing known, the known pixels' median (or a light grey of the crop's range).

    Parameters
    ----------
    crop : ndarray of float32, shape (h, w, C)
        Pixels (:func:`as_float`).
    known : ndarray of bool, shape (h, w)
        The pixels to keep.

    Returns
    -------
    ndarray of float32, shape (h, w, C)
        A new crop: known pixels as given, the others inpainted (radius 3); with fewer than 6 known pixels, the
        others set to their median (to the crop's 90th percentile per channel if none is known).
    """
    if known.all():
        return crop.copy()
    if known.sum() < 6:
        colour = np.median(crop[known], axis=0) if known.any() else np.percentile(
            crop.reshape(-1, crop.shape[2]), 90, axis=0)
        out = crop.copy()
        out[~known] = colour
        return out
    mask = (~known).astype(np.uint8)
    return np.dstack([cv2.inpaint(np.ascontiguousarray(crop[..., c]), mask, 3, cv2.INPAINT_TELEA)
                      for c in range(crop.shape[2])]).astype(np.float32)
