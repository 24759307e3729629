"""HOG-like local descriptors: soft-binned gradient-orientation channels, box-filtered, sampled on cell grids.

Used by the trained refinement stage (:mod:`engine.fitting.refine`). Everything is vectorised: one image gives
``n_bins`` orientation channels once; each landmark's descriptor is the channels sampled (bilinearly) at the
centres of a ``grid × grid`` block of cells around it, L2-normalised per landmark.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

#: Soft L2 normalisation floor (grey levels 0–255 per pixel of gradient magnitude).
NORM_FLOOR = 4.0


def orientation_channels(grey: np.ndarray, n_bins: int = 8) -> np.ndarray:
    """``(H, W, n_bins)`` float32 gradient magnitudes soft-assigned to signed orientation bins.

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        Grey-level image.
    n_bins : int, default 8
        Orientation bins over the full circle (bin k centred on ``2πk / n_bins``).

    Returns
    -------
    ndarray of float32, shape (H, W, n_bins)
        Each pixel's gradient magnitude (central differences) split linearly between its two nearest bins.
    """
    g = np.asarray(grey, dtype=np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=1)
    mag, ang = cv2.cartToPolar(gx, gy)
    pos = ang * np.float32(n_bins / (2 * np.pi))
    channels = []
    for k in range(n_bins):  # triangular (linear) soft assignment to the two nearest bins, circularly
        d = np.abs(pos - np.float32(k))
        d = np.minimum(d, n_bins - d)
        channels.append(np.maximum(1 - d, 0) * mag)
    return cv2.merge(channels)


def cell_channels(channels: np.ndarray, cell: int) -> np.ndarray:
    """Mean of each channel over a ``cell × cell`` box around every pixel.

    Parameters
    ----------
    channels : ndarray, shape (H, W, C)
        Orientation channels (:func:`orientation_channels`).
    cell : int
        Box side in pixels.

    Returns
    -------
    ndarray, shape (H, W, C)
        The box-filtered channels (borders replicated).
    """
    return cv2.blur(channels, (int(cell), int(cell)), borderType=cv2.BORDER_REPLICATE)


@lru_cache(maxsize=64)
def cell_offsets(grid: int, cell: float) -> np.ndarray:
    """``(grid², 2)`` offsets of cell centres from the landmark (a block centred on it; read-only, cached).

    Parameters
    ----------
    grid : int
        Cells per side of the block.
    cell : float
        Distance between neighbouring cell centres in pixels.

    Returns
    -------
    ndarray, shape (grid², 2)
        (dx, dy) per cell, row by row; not writeable (the array is shared between calls).
    """
    c = (np.arange(grid) - (grid - 1) / 2.0) * cell
    gx, gy = np.meshgrid(c, c)
    out = np.stack([gx.ravel(), gy.ravel()], axis=1)
    out.flags.writeable = False
    return out


def bilinear(channels: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Sample ``(H, W, C)`` channels at ``(m, 2)`` (x, y) points, clamped to the image: ``(m, C)``.

    Parameters
    ----------
    channels : ndarray, shape (H, W, C)
        Image channels; H and W at least 2.
    points : ndarray, shape (m, 2)
        Where to sample, pixels (x, y); points outside are clamped to the image.

    Returns
    -------
    ndarray, shape (m, C)
        Bilinear interpolation of the channels at each point.
    """
    h, w = channels.shape[:2]
    x = np.clip(points[:, 0], 0, w - 1.001)
    y = np.clip(points[:, 1], 0, h - 1.001)
    x0 = x.astype(np.int64)
    y0 = y.astype(np.int64)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    c00 = channels[y0, x0]
    c01 = channels[y0, x0 + 1]
    c10 = channels[y0 + 1, x0]
    c11 = channels[y0 + 1, x0 + 1]
    return (c00 * (1 - fx) + c01 * fx) * (1 - fy) + (c10 * (1 - fx) + c11 * fx) * fy


def describe(cells: np.ndarray, points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Descriptor vector of all landmarks: ``(n_points · n_cells · n_bins,)``, each landmark L2-normalised.

    Parameters
    ----------
    cells : ndarray, shape (H, W, n_bins)
        Box-filtered orientation channels (:func:`cell_channels`).
    points : ndarray, shape (n_points, 2)
        Landmarks, pixels (x, y).
    offsets : ndarray, shape (n_cells, 2)
        Cell centres relative to each landmark (:func:`cell_offsets`).

    Returns
    -------
    ndarray, shape (n_points · n_cells · n_bins,)
        Each landmark's samples divided by ``√(|d|² + NORM_FLOOR²)``, landmark by landmark.
    """
    n = len(points)
    where = (points[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    d = bilinear(cells, where).reshape(n, -1)
    norm = np.sqrt((d * d).sum(axis=1, keepdims=True) + NORM_FLOOR ** 2)
    return (d / norm).reshape(-1)
