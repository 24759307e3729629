"""The appearance measures against images of known blur, noise and colour statistics."""

import cv2
import numpy as np

from engine.warping.appearance import LabTransfer, edge_blur, from_lab, match_blur, noise_sigma, to_lab


def _step(sigma: float) -> np.ndarray:
    """A 96² grey image of vertical steps (40 ↔ 200) 16 px apart, blurred by ``sigma`` (0: sharp)."""
    img = np.where((np.arange(96) // 16) % 2 == 0, 40.0, 200.0).astype(np.float32)[None, :].repeat(96, axis=0)
    return cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0 else img


def test_edge_blur_reads_the_blur_of_a_step():
    """σ = 1, 2, 3 px: the estimate is √(σ² + s0²) for the sampling's own s0 (a pixel-sharp step: under 1 px), within
    10 %."""
    s0 = edge_blur(_step(0.0))
    assert s0 is not None and s0 < 1.0
    for sigma in (1.0, 2.0, 3.0):
        got = edge_blur(_step(sigma))
        assert abs(got - np.hypot(sigma, s0)) < 0.1 * sigma, (sigma, got)


def test_noise_sigma_reads_added_white_noise():
    rng = np.random.default_rng(3)
    base = cv2.GaussianBlur(rng.random((120, 120)).astype(np.float32) * 200, (0, 0), 8)  # smooth shading
    for sigma in (2.0, 5.0):
        got = noise_sigma(base + rng.normal(0, sigma, base.shape).astype(np.float32))
        assert abs(got - sigma) < 0.15 * sigma, (sigma, got)


def test_match_blur_brings_a_sharp_crop_to_a_photos_blur_and_never_sharpens():
    want = edge_blur(_step(2.0))
    out, sigma = match_blur(_step(0.5), want)
    assert abs(edge_blur(out) - want) < 0.1 and 1.5 < sigma < 2.2
    same, zero = match_blur(_step(3.0), want)  # already blurrier: unchanged
    assert zero == 0.0 and np.array_equal(same, _step(3.0))


def test_lab_transfer_gives_one_regions_statistics_to_another_and_round_trips():
    rng = np.random.default_rng(5)
    src = rng.normal([50, 10, 20], [8, 3, 4], (500, 3))
    dst = rng.normal([60, 15, 12], [9, 4, 3], (400, 3))
    t = LabTransfer.between(src, dst)
    moved = t(src)
    np.testing.assert_allclose(moved.mean(axis=0), dst.mean(axis=0), atol=1e-3)
    np.testing.assert_allclose(moved.std(axis=0), dst.std(axis=0), rtol=1e-3)
    bgr = rng.uniform(20, 230, (8, 8, 3)).astype(np.float32)
    np.testing.assert_allclose(from_lab(to_lab(bgr, 255.0), 255.0, 3), bgr, atol=0.5)
