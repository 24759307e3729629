"""How a photo looks, measured, so that pixels taken from another photo can be made to look like it: its colour
statistics (CIELAB), its sharpness (the blur of its edges) and its grain (the noise of its flat parts).

* :func:`edge_blur`: the Gaussian σ (px) of the photo's edges, by re-blurring (Zhuo & Sim, *Defocus map estimation
  from a single image*, 2011): a step blurred by σ and re-blurred by σ₀ loses gradient by
  ``R = √(σ² + σ₀²) / σ`` at its centre, so ``σ = σ₀ / √(R² − 1)``, the median over the strongest edges;
* :func:`noise_sigma`: the standard deviation of the photo's noise (Immerkær, *Fast noise variance estimation*,
  1996: the mean absolute response to a Laplacian difference mask that cancels planes and edges' first order,
  ``σ = √(π/2) · mean|I ∗ N| / 6``) over the flatter half of a region;
* :class:`LabTransfer`: a per-channel gain and offset in CIELAB mapping one region's colour statistics (mean, spread)
  onto another's (Reinhard et al., *Color transfer between images*, 2001, with the gains bounded);
* :func:`match_blur`: what makes a sharper crop as blurred as a photo (the grain it lacks is added by the caller).

The estimates measure the same operator on both photos, so their intrinsic offsets (the sampling's own half pixel
of blur, the mask's response to texture) cancel in the differences that are applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: Re-blur σ₀ (px) of :func:`edge_blur`, and the share of a region's strongest gradients it measures.
REBLUR = 1.0
EDGE_TOP = 0.1
#: :func:`noise_sigma` measures the pixels whose gradient is below this quantile of the region's.
FLAT_SHARE = 0.5
#: Bounds of a :class:`LabTransfer`'s gains (a region's spread is a noisy statistic).
GAIN_RANGE = (0.6, 1.6)


def _grey(pixels: np.ndarray) -> np.ndarray:
    p = np.asarray(pixels, np.float32)
    return p.mean(axis=2) if p.ndim == 3 else p


def _gradient(grey: np.ndarray) -> np.ndarray:
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return np.hypot(gx, gy)


def edge_blur(pixels: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    """The Gaussian σ (px) of the edges in ``pixels`` (where ``mask``), by re-blurring.

    Parameters
    ----------
    pixels : ndarray, shape (h, w) or (h, w, C)
        Image pixels (any range; colour is averaged to grey).
    mask : ndarray of bool, shape (h, w), optional
        Where to measure; None: everywhere but a 2 px border.

    Returns
    -------
    float or None
        The median σ over the strongest :data:`EDGE_TOP` of the gradients there (it includes the ~0.8 px a
        pixel-sharp step reads: σ of a blurred step reads √(σ² + 0.8²)); None where there are fewer than 8 edge pixels or no contrast.
    """
    g = _grey(pixels)
    if min(g.shape) < 7:
        return None
    m1 = _gradient(g)
    m2 = _gradient(cv2.GaussianBlur(g, (0, 0), REBLUR))
    region = np.zeros(g.shape, bool)
    region[2:-2, 2:-2] = True
    if mask is not None:
        region &= np.asarray(mask, bool)
    if region.sum() < 20:
        return None
    strong = m1[region]
    if strong.max() <= 1e-6:
        return None
    edges = region & (m1 >= np.quantile(strong, 1 - EDGE_TOP)) & (m2 > 1e-6)
    ratio = m1[edges] / m2[edges]
    ratio = ratio[ratio > 1.0 + 1e-3]
    if len(ratio) < 8:
        return None
    return float(np.median(REBLUR / np.sqrt(ratio ** 2 - 1.0)))


#: Immerkær's mask: a difference of two Laplacians, zero on planes.
_NOISE_MASK = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def noise_sigma(pixels: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    """The standard deviation of the (white, Gaussian) noise in ``pixels`` where ``mask``, over its flatter part.

    Parameters
    ----------
    pixels : ndarray, shape (h, w) or (h, w, C)
        Image pixels (colour is averaged to grey: the noise of the luminance).
    mask : ndarray of bool, shape (h, w), optional
        Where to measure; None: everywhere but a 1 px border.

    Returns
    -------
    float or None
        Immerkær's estimate over the pixels of the region whose gradient is below its :data:`FLAT_SHARE`
        quantile; None for fewer than 20 such pixels.
    """
    g = _grey(pixels)
    if min(g.shape) < 5:
        return None
    response = np.abs(cv2.filter2D(g, cv2.CV_32F, _NOISE_MASK, borderType=cv2.BORDER_REFLECT))
    region = np.zeros(g.shape, bool)
    region[1:-1, 1:-1] = True
    if mask is not None:
        region &= np.asarray(mask, bool)
    if region.sum() < 40:
        return None
    grad = _gradient(cv2.GaussianBlur(g, (0, 0), 1.0))
    flat = region & (grad <= np.quantile(grad[region], FLAT_SHARE))
    if flat.sum() < 20:
        return None
    return float(np.sqrt(np.pi / 2.0) * response[flat].mean() / 6.0)


def match_blur(pixels: np.ndarray, want: float | None, mask: np.ndarray | None = None,
               steps: int = 8) -> tuple[np.ndarray, float]:
    """``pixels`` blurred until their :func:`edge_blur` (where ``mask``) is ``want``: the Gaussian σ found by
    bisection on the measure itself (so the estimator's own bias cancels); unchanged when already as blurred.

    Parameters
    ----------
    pixels : ndarray of float32, shape (h, w) or (h, w, C)
        The sharper crop.
    want : float or None
        The photo's :func:`edge_blur`; None leaves the crop as it is.
    mask : ndarray of bool, shape (h, w), optional
        Where the crop's edges are measured.
    steps : int, default 8
        Bisection steps (the σ found is within ``2·want / 2**steps`` of the one that matches).

    Returns
    -------
    blurred : ndarray of float32
        The blurred crop (a copy), as many channels as given.
    sigma : float
        The Gaussian σ applied (0 when none).
    """
    out = np.asarray(pixels, np.float32)
    have = edge_blur(out, mask)
    if have is None or want is None or want <= have + 0.02:
        return out.copy(), 0.0

    def blur(sigma):
        return cv2.GaussianBlur(out, (0, 0), sigma, borderType=cv2.BORDER_REFLECT).reshape(out.shape)

    lo, hi = 0.0, 2.0 * float(want)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        got = edge_blur(blur(mid), mask)
        if got is not None and got > want:
            hi = mid
        else:
            lo = mid
    sigma = 0.5 * (lo + hi)
    return blur(sigma), sigma


def to_lab(pixels: np.ndarray, peak: float) -> np.ndarray:
    """(…, 3) float32 CIELAB (L 0–100) of BGR (or grey, C = 1) float pixels whose white is ``peak``.

    Parameters
    ----------
    pixels : ndarray, shape (h, w, C)
        Float pixels, C = 3 (BGR), 4 (BGRA: alpha ignored) or 1 (grey).
    peak : float
        The value of white (255 for 8-bit photos).

    Returns
    -------
    ndarray of float32, shape (h, w, 3)
        L, a, b (a = b = 0 for grey).
    """
    p = np.clip(np.asarray(pixels, np.float32) / peak, 0.0, 1.0)
    if p.shape[-1] == 1:
        lab = cv2.cvtColor(np.ascontiguousarray(np.repeat(p, 3, axis=-1)), cv2.COLOR_BGR2LAB)
        lab[..., 1:] = 0
        return lab
    return cv2.cvtColor(np.ascontiguousarray(p[..., :3]), cv2.COLOR_BGR2LAB)


def from_lab(lab: np.ndarray, peak: float, channels: int) -> np.ndarray:
    """Float pixels (``channels`` = 3 BGR or 1 grey, white = ``peak``) of (h, w, 3) CIELAB.

    Parameters
    ----------
    lab : ndarray, shape (h, w, 3)
        L (0–100), a, b.
    peak : float
        The value of white.
    channels : int
        1 (grey: the luminance) or 3 (BGR).

    Returns
    -------
    ndarray of float32, shape (h, w, channels)
        The pixels, clipped to 0 … peak.
    """
    bgr = cv2.cvtColor(np.ascontiguousarray(lab, dtype=np.float32), cv2.COLOR_LAB2BGR)
    bgr = np.clip(bgr, 0.0, 1.0) * peak
    if channels == 1:
        return bgr.mean(axis=-1, keepdims=True).astype(np.float32)
    return bgr.astype(np.float32)


@dataclass(frozen=True)
class LabTransfer:
    """``lab ↦ gain · lab + offset`` per CIELAB channel (L, a, b)."""

    gain: np.ndarray  # (3,)
    offset: np.ndarray  # (3,)

    @classmethod
    def identity(cls) -> "LabTransfer":
        """The transfer that changes nothing.

        Returns
        -------
        LabTransfer
            Gains 1, offsets 0.
        """
        return cls(np.ones(3, np.float32), np.zeros(3, np.float32))

    @classmethod
    def between(cls, source: np.ndarray, target: np.ndarray, gain_range=GAIN_RANGE) -> "LabTransfer":
        """The transfer that gives ``source``'s pixels ``target``'s mean and spread per channel.

        Parameters
        ----------
        source : ndarray, shape (k, 3)
            CIELAB pixels of the region to change (e.g. an exemplar's lips).
        target : ndarray, shape (m, 3)
            CIELAB pixels of the region to match (the photo's lips).
        gain_range : (float, float), default GAIN_RANGE
            Bounds of each gain (spread ratio).

        Returns
        -------
        LabTransfer
            ``gain = clip(std_target / std_source)``, ``offset = mean_target − gain · mean_source``; the identity
            with fewer than 4 pixels on either side.
        """
        source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
        if len(source) < 4 or len(target) < 4:
            return cls.identity()
        ms, mt = source.mean(axis=0), target.mean(axis=0)
        ss, st = source.std(axis=0), target.std(axis=0)
        gain = np.clip(st / np.maximum(ss, 1e-3), *gain_range)
        gain[ss < 1e-3] = 1.0
        return cls(gain.astype(np.float32), (mt - gain * ms).astype(np.float32))

    def __call__(self, lab: np.ndarray) -> np.ndarray:
        return (np.asarray(lab, np.float32) * self.gain + self.offset).astype(np.float32)
