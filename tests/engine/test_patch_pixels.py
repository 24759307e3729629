"""``patch_pixels``: every pixel near a point once, its weight from the distance to the nearest point, that point's
index — checked against a brute-force scan of every pixel."""

from __future__ import annotations

import numpy as np
import pytest

from engine.warping.remapping import patch_pixels, smoothstep


@pytest.mark.parametrize("seed", range(6))
def test_patch_pixels_match_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w, radius = 40, 50, int(rng.integers(1, 6))
    pts = rng.uniform(-4, 54, (int(rng.integers(1, 30)), 2))
    if seed % 2:  # ties: points on half pixels, some repeated
        pts = np.round(pts * 2) / 2
        pts[: len(pts) // 3] = pts[-(len(pts) // 3):] if len(pts) >= 3 else pts[:0]
    ys, xs, weight, nearest = patch_pixels(pts, radius, h, w, nearest=True)
    gy, gx = np.mgrid[0:h, 0:w]
    d = np.hypot(gx.ravel()[:, None] - pts[:, 0], gy.ravel()[:, None] - pts[:, 1])  # (pixels, points)
    dmin = d.min(axis=1)
    near = dmin < radius
    assert np.array_equal(ys * w + xs, np.flatnonzero(near))  # each near pixel once, row by row
    np.testing.assert_allclose(weight, smoothstep(1.0 - dmin[near] / radius), rtol=1e-6, atol=1e-7)
    # the index is a nearest point (of equal distances the last one)
    last = d.shape[1] - 1 - np.argmin(d[near][:, ::-1], axis=1)
    assert np.array_equal(nearest, last)


def test_patch_pixels_empty() -> None:
    ys, xs, weight = patch_pixels(np.array([[-50.0, -50.0]]), 3, 20, 20)
    assert len(ys) == len(xs) == len(weight) == 0
    assert len(patch_pixels(np.zeros((0, 2)), 3, 20, 20)[0]) == 0
