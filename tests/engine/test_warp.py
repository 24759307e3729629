"""Properties of the image warp: identity, landing of control points, still background, layouts, fold-overs."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.errors import ImageError, MienError, ShapeError
from engine.warping.rbf import KERNELS
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape
from engine.warping.anchors import RING_FACTORS, face_ring
from engine.warping.folds import JACOBIAN_FLOOR
from engine.warping.warp import Warper, warp_image

ROOT = Path(__file__).resolve().parents[2]
H, W = 360, 300


@pytest.fixture(scope="module")
def scheme():
    return load_scheme("face78")


@pytest.fixture(scope="module")
def face(scheme):
    """The Einstein sample's face78 landmarks (real data), moved and scaled to a face 120 px wide in a 300×360 frame."""
    shape, _ = load_shape(ROOT / "resources" / "samples" / "einstein.pts", scheme)
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    k = 120.0 / (hi[0] - lo[0])
    return (shape - (lo + hi) / 2) * k + [W / 2, H / 2 + 20]


def smile(face, scheme, amount=1.0):
    """An expression-like target: a smooth field lifting and widening the mouth corners (each point moves by a
    Gaussian bump of its distance to a corner, radius a third of the mouth width) and raising the brows."""
    corners = face[[48, 54]]
    radius = (corners[1, 0] - corners[0, 0]) / 3
    target = face.copy()
    for corner, push in zip(corners, ([-6.0, -8.0], [6.0, -8.0])):
        bump = np.exp(-((face - corner) ** 2).sum(axis=1) / (2 * radius ** 2))
        target += amount * bump[:, None] * push
    g = scheme.groups
    target[np.array(g["right_brow"] + g["left_brow"]), 1] -= amount * 6
    return target


def texture(rng, shape=(H, W, 3), dtype=np.uint8):
    """Smooth random texture (blurred noise) so interpolation noise stays small."""
    noise = rng.random(shape[:2] + ((shape[2],) if len(shape) == 3 else ()), dtype=np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 3)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    if dtype == np.uint8:
        return np.round(smooth * 255).astype(np.uint8)
    if dtype == np.uint16:
        return np.round(smooth * 65535).astype(np.uint16)
    return smooth.astype(dtype)


def identity_maps(h, w):
    return np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))


@pytest.mark.parametrize("exact", [False, True])
def test_identity_when_target_equals_source(exact, face, rng):
    image = texture(rng)
    result = warp_image(image, face, face, exact=exact)
    np.testing.assert_array_equal(result.image, image)
    gx, gy = identity_maps(H, W)
    np.testing.assert_allclose(result.map_x, gx, atol=1e-3)
    np.testing.assert_allclose(result.map_y, gy, atol=1e-3)
    assert not result.foldover and result.damping == 1.0 and result.min_jacobian == pytest.approx(1.0)


def dots(points, xs, ys):
    """Small Gaussian dots (σ = 1.5 px) centred on ``points``, evaluated at coordinates (xs, ys)."""
    out = np.zeros(np.shape(xs), dtype=np.float64)
    for x, y in points:
        out += np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * 1.5 ** 2))
    return out


def dot_centroid(image, at, radius=4):
    x0, y0 = np.rint(at).astype(int)
    patch = image[y0 - radius: y0 + radius + 1, x0 - radius: x0 + radius + 1].astype(np.float64)
    gy, gx = np.mgrid[-radius: radius + 1, -radius: radius + 1]
    return np.array([x0 + (patch * gx).sum() / patch.sum(), y0 + (patch * gy).sum() / patch.sum()])


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_dots_land_on_their_targets_fast_path(kernel, face, scheme):
    # Well-separated landmarks only, so each dot can be found on its own.
    idx = [0, 4, 8, 12, 16, 17, 21, 22, 26, 30, 36, 39, 42, 45, 48, 51, 54, 57]
    target = smile(face, scheme)
    gx, gy = identity_maps(H, W)
    result = warp_image(dots(face[idx], gx, gy).astype(np.float32), face, target, kernel=kernel)
    assert not result.foldover
    found = np.array([dot_centroid(result.image, t) for t in target[idx]])
    # Truth: the dots rendered through the RBF evaluated exactly at every pixel (the centroid of a dot seen
    # through a non-linear map is not exactly the mapped centre; this way the estimator's bias cancels).
    back = result.transform(np.column_stack([gx.ravel(), gy.ravel()]))
    truth = dots(face[idx], back[:, 0].reshape(H, W), back[:, 1].reshape(H, W))
    expected = np.array([dot_centroid(truth, t) for t in target[idx]])
    assert np.abs(expected - target[idx]).max() < 1.0  # the truth itself lands near the targets
    assert np.abs(found - expected).max() < 0.5


@pytest.mark.parametrize("kernel", sorted(KERNELS))
def test_map_sends_every_target_point_to_its_source(kernel, face, scheme):
    target = smile(face, scheme)
    for exact, tol in ((False, 0.5), (True, 0.05)):
        result = warp_image(np.zeros((H, W), np.uint8), face, target, kernel=kernel, exact=exact)
        assert not result.foldover and result.damping == 1.0
        # The transform interpolates exactly; the applied per-pixel map, sampled bilinearly at the targets, too.
        np.testing.assert_allclose(result.transform(target), face, atol=1e-4)
        sampled = np.column_stack([bilinear(result.map_x, target), bilinear(result.map_y, target)])
        assert np.hypot(*(sampled - face).T).max() < tol


def bilinear(m, pts):
    x, y = pts[:, 0], pts[:, 1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    m = m.astype(np.float64)
    return ((1 - fx) * (1 - fy) * m[y0, x0] + fx * (1 - fy) * m[y0, x0 + 1]
            + (1 - fx) * fy * m[y0 + 1, x0] + fx * fy * m[y0 + 1, x0 + 1])


def test_exact_path_is_within_005_px_of_the_rbf_at_every_pixel(face, scheme):
    target = smile(face, scheme, amount=1.5)
    warper = Warper(np.zeros((H, W), np.uint8), face)
    exact = warper.warp(target, exact=True)
    truth = warper.reference(target)
    dev = np.hypot(exact.map_x - truth.map_x, exact.map_y - truth.map_y)
    assert dev.max() < 0.05
    # "pixel" is the backward map evaluated at every pixel.
    gx, gy = identity_maps(H, W)
    some = np.column_stack([gx.ravel(), gy.ravel()])[::97]
    np.testing.assert_allclose(warper.backward_map(target, some),
                               np.column_stack([truth.map_x.ravel(), truth.map_y.ravel()])[::97], atol=1e-3)
    fast = warper.warp(target)
    dev = np.hypot(fast.map_x - truth.map_x, fast.map_y - truth.map_y)
    assert dev.mean() < 0.25


def test_small_face_in_a_large_photo_fast_path_matches_per_pixel_rbf(face, scheme, monkeypatch):
    # Face box ≪ image: the fast path uses sparse nodes beyond the outer ring; it must stay close to the RBF.
    big_h, big_w = 900, 1000
    shifted = face + [400, 300]
    warper = Warper(np.zeros((big_h, big_w), np.uint8), shifted)
    target = smile(shifted, scheme, amount=1.5)
    fast, truth = warper.warp(target), warper.reference(target)
    dev = np.hypot(fast.map_x - truth.map_x, fast.map_y - truth.map_y)
    assert dev.mean() < 0.05 and np.percentile(dev, 99.9) < 0.5
    sampled = np.column_stack([bilinear(fast.map_x, target), bilinear(fast.map_y, target)])
    assert np.hypot(*(sampled - shifted).T).max() < 0.5
    # A target leaving the face box takes the uncached route (dense nodes everywhere), as accurate.
    monkeypatch.setattr(Warper, "_region", lambda self, target, inset: self._whole)
    dense = warper.warp(target)
    dev = np.hypot(dense.map_x - truth.map_x, dense.map_y - truth.map_y)
    assert dev.mean() < 0.05 and np.percentile(dev, 99.9) < 0.5
    assert np.abs(dense.map_x - fast.map_x).max() > 1e-3  # it did take the other route


def test_exact_path_on_a_larger_face_with_sparser_nodes_stays_within_005_px(face, scheme):
    # A 300 px face: the exact path uses 2 px nodes plus per-pixel patches; compare with the RBF at every pixel.
    big = (face - face.mean(axis=0)) * 2.5 + [280, 300]
    warper = Warper(np.zeros((560, 560), np.uint8), big)
    assert warper.exact_spacing() == 2
    target = smile(big, scheme, amount=2.5)
    exact, truth = warper.warp(target, exact=True), warper.reference(target)
    assert not exact.foldover
    dev = np.hypot(exact.map_x - truth.map_x, exact.map_y - truth.map_y)
    assert dev.max() < 0.05


def test_far_background_is_unchanged(face, scheme, rng):
    big_h, big_w = 600, 700
    shifted = face + [200, 120]
    image = texture(rng, (big_h, big_w, 3))
    result = warp_image(image, shifted, smile(shifted, scheme, amount=1.5))
    outer = face_ring(shifted, factor=RING_FACTORS[-1] * 1.15)
    inside = np.zeros((big_h, big_w), np.uint8)
    cv2.fillPoly(inside, [np.rint(outer).astype(np.int32)], 1)
    far = inside == 0
    gx, gy = identity_maps(big_h, big_w)
    moved = np.hypot(result.map_x - gx, result.map_y - gy)
    assert moved[far].max() < 0.25
    diff = np.abs(result.image.astype(int) - image.astype(int))
    assert diff[far].mean() < 0.2
    # Beyond the face box the warp is the identity: those pixels are the input's, bit for bit.
    x0, y0, x1, y1 = result.box
    assert 0 < x0 < x1 < big_w and 0 < y0 < y1 < big_h
    outside = np.ones((big_h, big_w), bool)
    outside[y0:y1, x0:x1] = False
    np.testing.assert_array_equal(result.image[outside], image[outside])
    assert (moved[outside] == 0).all()
    assert moved[~far].max() > 3  # while the face did move


LAYOUTS = [
    ("grey8", (H, W), np.uint8),
    ("bgr8", (H, W, 3), np.uint8),
    ("bgra8", (H, W, 4), np.uint8),
    ("one-channel", (H, W, 1), np.uint8),
    ("bgr16", (H, W, 3), np.uint16),
    ("grey16", (H, W), np.uint16),
    ("grey-f32", (H, W), np.float32),
    ("bgr-f32", (H, W, 3), np.float32),
    ("bgra-f64", (H, W, 4), np.float64),
    ("five-channel", (H, W, 5), np.float32),
]


@pytest.mark.parametrize("name,shape,dtype", LAYOUTS, ids=[n for n, _, _ in LAYOUTS])
def test_every_layout_and_depth_warps_like_a_direct_remap(name, shape, dtype, face, scheme, rng):
    image = texture(rng, shape, dtype)
    result = warp_image(image, face, smile(face, scheme))
    assert result.image.shape == image.shape and result.image.dtype == image.dtype
    # Independent truth: OpenCV's remap of each channel with the map the warp reports.
    mx, my = np.ascontiguousarray(result.map_x), np.ascontiguousarray(result.map_y)
    channels = image.reshape(H, W, -1)
    ref = np.dstack([cv2.remap(np.ascontiguousarray(channels[:, :, c]), mx, my, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE) for c in range(channels.shape[2])])
    got = result.image.reshape(H, W, -1).astype(np.float64)
    tol = 1.0 if dtype in (np.uint8, np.uint16) else 1e-5
    assert np.abs(got - ref).max() <= tol
    assert np.abs(got - image.reshape(H, W, -1)).max() > 10 * tol  # and it did warp


@pytest.mark.parametrize("h,w", [(1, 1), (3, 500), (500, 3), (2, 3000), (17, 23)])
def test_odd_sizes(h, w, rng):
    image = texture(rng, (h, w, 3))
    src = np.array([[w * 0.3, h * 0.3], [w * 0.7, h * 0.4], [w * 0.5, h * 0.8]])
    same = warp_image(image, src, src)
    np.testing.assert_array_equal(same.image, image)
    moved = warp_image(image, src, src + [0.3, 0.2], exact=True)
    assert moved.image.shape == image.shape and moved.map_x.shape == (h, w)
    assert np.isfinite(moved.map_x).all() and np.isfinite(moved.map_y).all()


def test_translating_the_face_moves_its_pixels_by_that_amount(face, rng):
    image = texture(rng)
    shift = np.array([5.0, -3.0])
    result = warp_image(image, face, face + shift)
    # Near the face's centre (nose, eyes: well inside the fixed ring) content moves by the shift.
    for i in (30, 33, 39, 42, 51, 57):
        x, y = np.rint(face[i]).astype(int)
        before = image[y - 3: y + 4, x - 3: x + 4].astype(int)
        tx, ty = x + int(shift[0]), y + int(shift[1])
        after = result.image[ty - 3: ty + 4, tx - 3: tx + 4].astype(int)
        assert np.abs(after - before).mean() < 1.5
        assert np.abs(result.image[y - 3: y + 4, x - 3: x + 4].astype(int) - before).mean() > 3


def test_duplicated_target_points_give_a_finite_sane_warp(face, rng):
    image = texture(rng)
    target = face.copy()
    target[61] = target[67]  # inner lip upper and lower collapse onto one point (mouth closing)
    target[62] = target[66]
    target[49] = target[50] + 1e-9  # and a near-duplicate with a different source
    result = warp_image(image, face, target, exact=True)
    assert np.isfinite(result.map_x).all() and np.isfinite(result.map_y).all()
    gx, gy = identity_maps(H, W)
    assert np.hypot(result.map_x - gx, result.map_y - gy).max() < 2 * np.abs(face - target).max() + 1


def test_folding_target_is_detected_and_damped(face, scheme):
    target = face.copy()
    target[[48, 54]] = face[[54, 48]]  # swap the mouth corners: the mouth turns inside out
    warper = Warper(np.zeros((H, W), np.uint8), face)
    raw = warper.warp(target, avoid_foldover=False)
    assert raw.foldover and raw.min_jacobian < 0 and 0 < raw.foldover_fraction < 0.5 and raw.damping == 1.0
    damped = warper.warp(target)
    assert damped.foldover and 0 < damped.damping < 1
    assert damped.final_min_jacobian >= JACOBIAN_FLOOR
    np.testing.assert_allclose(damped.target_shape, face + damped.damping * (target - face))
    smooth = warper.warp(smile(face, scheme))
    assert not smooth.foldover and smooth.damping == 1.0 and smooth.min_jacobian > 0


def test_warper_reuse_matches_one_shot_warps(face, scheme, rng):
    image = texture(rng)
    warper = Warper(image, face, kernel="tps")
    a, b = smile(face, scheme, 0.5), smile(face, scheme, 1.2)
    first = warper.warp(a).image
    warper.warp(b)
    np.testing.assert_array_equal(warper.warp(a).image, first)
    np.testing.assert_array_equal(first, warp_image(image, face, a).image)
    np.testing.assert_array_equal(warper.warp(b, exact=True).image, warp_image(image, face, b, exact=True).image)


def test_forward_transform_carries_source_to_target_and_keeps_anchors(face, scheme):
    warper = Warper(np.zeros((H, W), np.uint8), face)
    target = smile(face, scheme)
    forward = warper.forward(target)
    np.testing.assert_allclose(forward(face), target, atol=1e-4)
    np.testing.assert_allclose(forward(warper.fixed_points), warper.fixed_points, atol=1e-4)
    # Near the face, forward ∘ backward is close to the identity (they are different interpolants, not inverses).
    back = warper.transform(target)
    inner = face[[30, 33, 39, 42]]
    assert np.abs(forward(back(inner)) - inner).max() < 0.5


def test_without_anchors_the_far_field_is_free(face, rng):
    image = texture(rng)
    result = warp_image(image, face, face + [4.0, 0.0], anchors=False)
    # A pure translation of every control point with no anchors is an affine map: everything shifts.
    np.testing.assert_allclose(result.map_x, identity_maps(H, W)[0] - 4.0, atol=1e-3)


def test_bad_input_raises_specific_errors(face):
    image = np.zeros((H, W), np.uint8)
    with pytest.raises(ShapeError):
        warp_image(image, face, face[:10])
    with pytest.raises(ShapeError):
        warp_image(image, face, np.full_like(face, np.nan))
    with pytest.raises(ImageError):
        warp_image(np.zeros((H, W), np.int64), face, face)
    with pytest.raises(ImageError):
        warp_image(np.zeros((0, 5), np.uint8), face, face)
    with pytest.raises(MienError, match="kernel"):
        warp_image(image, face, face, kernel="nope")
    with pytest.raises(MienError, match="exact"):
        warp_image(image, face, face, exact="yes")
    with pytest.raises(MienError, match="exact"):  # the per-pixel reference is its own method, not a third flag
        warp_image(image, face, face, exact="pixel")


def test_jacobian_determinants_match_the_transforms_jacobian(face, scheme, rng):
    from engine.warping.folds import jacobian_determinants

    warper = Warper(np.zeros((H, W), np.uint8), face)
    tform = warper.transform(smile(face, scheme, 2.0))
    pts = warper.check_points(smile(face, scheme, 2.0))
    pts = np.vstack([pts, rng.uniform([0, 0], [W - 1, H - 1], size=(200, 2))])
    jac = tform.jacobian(pts)
    np.testing.assert_allclose(jacobian_determinants(tform, pts),
                               jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0], atol=2e-3)


def test_rbf_module_type_hints_resolve_and_its_example_runs():
    """The module's imports are code, not docstring text: every annotation resolves, the docstring example runs."""
    import doctest
    import typing

    import engine.warping.rbf as rbf

    for name in ("distance_factors", "squared_distances", "get_kernel"):
        typing.get_type_hints(getattr(rbf, name))
    for name in ("estimate", "displacement", "jacobian", "__call__", "normalised"):
        typing.get_type_hints(getattr(rbf.RBFTransform, name))
    result = doctest.testmod(rbf)
    assert result.attempted >= 4 and result.failed == 0
