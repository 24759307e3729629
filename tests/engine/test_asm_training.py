"""Training augmentations move the shape with the photo: a bright dot under each point stays under it."""

import numpy as np
import pytest

from engine.fitting.asm_training import AUGMENTATIONS, augment_photo


def _dots(rng, size=(120, 160)):
    img = np.full(size, 60, np.float32)
    shape = np.column_stack([rng.uniform(30, size[1] - 30, 6), rng.uniform(30, size[0] - 30, 6)])
    for x, y in np.round(shape).astype(int):
        img[y - 1:y + 2, x - 1:x + 2] = 250
    return img, np.round(shape)


@pytest.mark.parametrize("kind", AUGMENTATIONS)
def test_each_augmentation_keeps_the_points_on_their_pixels(kind):
    rng = np.random.default_rng(7)
    img, shape = _dots(rng)
    out, moved = augment_photo(img, shape, kind, rng)
    assert out.dtype == np.float32 and out.ndim == 2
    h, w = out.shape
    at = out[np.clip(np.round(moved[:, 1]).astype(int), 0, h - 1), np.clip(np.round(moved[:, 0]).astype(int), 0, w - 1)]
    background = np.median(out)
    assert (at > background + 40).all(), (kind, at, background)  # still on the dots, however transformed
    if kind in ("blur", "contrast", "jpeg"):
        np.testing.assert_array_equal(moved, shape)


def test_unknown_augmentation_is_refused():
    with pytest.raises(ValueError, match="unknown augmentation"):
        augment_photo(np.zeros((10, 10), np.float32), np.zeros((1, 2)), "warp", np.random.default_rng(0))
