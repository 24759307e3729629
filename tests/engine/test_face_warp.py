"""The face-aware warp on synthetic faces with exact landmarks: identity, landing, no fold, this face only, local
damping, preview = export; and the parts and consistency it builds on."""

import cv2
import numpy as np
import pytest

from engine.warping.consistency import MIN_AREA_RATIO, ShapeRules, consistent_shape
from engine.warping.face_parts import FaceParts, face_frame
from engine.warping.face_warp import FaceWarper, monotone_cubic
from engine.shapes.scheme import load_scheme
from engine.warping.synthesis_eval import map_folds

from tests.engine.synthetic_faces import PARTS, draw_face, face_shape, open_mouth_target, wide_eyes_target


@pytest.fixture(scope="module")
def closed():
    shape = face_shape()
    return draw_face(shape), shape


def folds_outside_openings(result) -> float:
    """Min finite-difference Jacobian of the applied per-pixel map, outside the openings (grown 2 px)."""
    m = result.box_map.astype(np.float64)
    jx, jy = np.gradient(m, axis=1), np.gradient(m, axis=0)
    det = jx[..., 0] * jy[..., 1] - jy[..., 0] * jx[..., 1]
    x0, y0, x1, y1 = result.box
    mask = np.zeros(det.shape, np.uint8)
    for seam in result.seams:
        if seam.area > 1e-3:
            cv2.fillPoly(mask, [np.rint((seam.polygon - [x0, y0]) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    det[cv2.dilate(mask, np.ones((5, 5), np.uint8)) > 0] = np.inf
    return float(det.min())


def bilinear(field, pts):
    x, y = pts[:, 0], pts[:, 1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    f = field.astype(np.float64)
    return ((1 - fy) * ((1 - fx) * f[y0, x0] + fx * f[y0, x0 + 1]) + fy * ((1 - fx) * f[y0 + 1, x0]
                                                                          + fx * f[y0 + 1, x0 + 1]))


def test_parts_are_found_by_name_in_every_bundled_scheme():
    p78 = FaceParts.from_scheme(load_scheme("face78"))
    assert p78.mouth.upper == (60, 61, 62, 63, 64) and p78.mouth.lower == (60, 67, 66, 65, 64)
    assert [e.pupil for e in p78.eyes] == [68, 69] and p78.eyes[0].lids.upper == (36, 37, 70, 38, 39)
    p68 = FaceParts.from_scheme(load_scheme("ibug68"))
    assert p68.mouth.polygon == (60, 61, 62, 63, 64, 65, 66, 67) and p68.pupils == ()
    p22 = FaceParts.from_scheme(load_scheme("face22"))  # no inner lip contour with corners, no eye outlines
    assert p22.mouth is None and p22.eyes == ()
    regions = p78.regions()
    assert set(regions) == {"mouth", "eyes", "pupils", "brows", "jaw", "nose"}
    assert sorted(i for r in regions.values() for i in r) == list(range(78))  # each point in one region


def test_monotone_cubic_never_overshoots_its_points():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    y = np.array([0.0, 0.0, 5.0, 5.0, 5.0])
    at = np.linspace(0, 4, 401)
    v = monotone_cubic(x, y, at)
    np.testing.assert_allclose(monotone_cubic(x, y, x), y, atol=1e-12)  # interpolates
    assert v.min() >= -1e-12 and v.max() <= 5 + 1e-12 and (np.diff(v) >= -1e-12).all()  # monotone data, monotone fit


def test_crossing_lips_and_lids_meet_and_pupils_stay_inside(closed):
    _, shape = closed
    t = shape.copy()
    m = PARTS.mouth
    t[list(m.lower_only), 1] -= 6.0  # lower inner lip 6 px above the upper: impossible
    eye = PARTS.eyes[0]
    t[list(eye.lids.lower_only), 1] -= 12.0  # lower lid far above the upper one
    t[eye.pupil, 1] += 20.0  # pupil below the eye
    fix = consistent_shape(shape, t, PARTS)
    origin, rot = face_frame(shape, PARTS)
    f = (fix.shape - origin) @ rot
    for seam in (m, eye.lids):
        up = f[list(seam.upper)]
        order = np.argsort(up[:, 0])
        for i in seam.lower_only:  # per column the lower chain is not above the upper one
            assert f[i, 1] >= np.interp(f[i, 0], up[order, 0], up[order, 1]) - 1e-6
    lo = f[list(eye.lids.lower)]
    order = np.argsort(lo[:, 0])
    assert f[eye.pupil, 1] <= np.interp(f[eye.pupil, 0], lo[order, 0], lo[order, 1]) + 1e-6
    assert set(fix.moved["seams"]) >= set(m.lower_only) and eye.pupil in fix.moved["pupils"]
    # What needed no fixing kept its place: the nose and the jaw.
    np.testing.assert_array_equal(fix.shape[27:36], t[27:36])
    np.testing.assert_array_equal(fix.shape[:17], t[:17])


def test_a_consistent_target_is_left_alone(closed):
    _, shape = closed
    for t in (shape, open_mouth_target(shape, 12.0), wide_eyes_target(shape, 3.0)):
        fix = consistent_shape(shape, t, PARTS)
        np.testing.assert_array_equal(fix.shape, t)
        assert not fix.changed


def test_flipped_triangles_are_repaired_by_a_small_local_change(closed, rng):
    _, shape = closed
    rules = ShapeRules(shape, PARTS)
    t = shape.copy()
    t[30] = shape[33] + [0, 8]  # nose tip pushed below the nose base: its triangles flip
    fix = rules.apply(t)
    tri = rules.triangles
    s = rules.local_source
    f = (fix.shape - rules.origin) @ rules.rot

    def areas(p):
        a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
        return (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]

    sign = np.sign(areas(s))
    assert (sign * areas(f) >= MIN_AREA_RATIO * np.abs(areas(s)) - 1e-6).all()
    moved = np.flatnonzero(np.abs(fix.shape - t).max(axis=1) > 1e-9)
    assert 30 in moved and len(moved) <= 8  # a local repair: the tip and a few neighbours
    far = np.setdiff1d(np.arange(78), moved)
    np.testing.assert_array_equal(fix.shape[far], t[far])


def test_the_source_as_target_is_the_identity(closed):
    image, shape = closed
    r = FaceWarper(image, shape, PARTS).warp(shape, exact=True)
    np.testing.assert_array_equal(r.image, image)
    gx, gy = np.meshgrid(np.arange(image.shape[1], dtype=np.float32), np.arange(image.shape[0], dtype=np.float32))
    np.testing.assert_allclose(r.map_x, gx, atol=1e-3)
    np.testing.assert_allclose(r.map_y, gy, atol=1e-3)
    assert not r.foldover and r.damping == 1.0 and (r.keep == 1).all()


@pytest.mark.parametrize("exact", [False, True])
def test_a_closed_mouth_opens_without_folding_and_lands_on_the_target(closed, exact):
    image, shape = closed
    target = open_mouth_target(shape, 14.0)  # a 14 px jaw drop from a mouth closed to 0.1 px
    warper = FaceWarper(image, shape, PARTS)
    r = warper.warp(target, exact=exact)
    np.testing.assert_array_equal(r.target_shape, target)  # delivered as asked: no damping, nothing to fix
    assert r.damping == 1.0 and (r.keep == 1).all() and not r.foldover and not r.final_foldover
    assert folds_outside_openings(r) > 0
    # The map sends each target point to its source point: exactly (the spline), and as rendered per pixel.
    controls = warper.controls
    np.testing.assert_allclose(warper.backward_map(target, target[controls]), shape[controls], atol=1e-6)
    # Points on a seam (its chains and corners) sit where its two sides meet: bilinear sampling there mixes them.
    chain = set(PARTS.mouth.upper + PARTS.mouth.lower) | {i for e in PARTS.eyes for i in e.lids.upper + e.lids.lower}
    plain = [i for i in controls if i not in chain]
    x0, y0 = r.box[:2]
    sampled = bilinear(r.box_map, target[plain] - [x0, y0])
    assert np.hypot(*(sampled - shape[plain]).T).max() < (0.05 if exact else 0.5)
    # The lips part: the upper lip's edge comes from the upper chain, the lower lip's from the lower one.
    mid = target[list(PARTS.mouth.upper_only)] + [0, 0.6]
    low = target[list(PARTS.mouth.lower_only)] - [0, 0.6]
    up_src = bilinear(r.box_map, mid - [x0, y0])
    lo_src = bilinear(r.box_map, low - [x0, y0])
    assert np.abs(up_src[:, 1] - shape[list(PARTS.mouth.upper_only), 1]).max() < 1.5
    assert np.abs(lo_src[:, 1] - shape[list(PARTS.mouth.lower_only), 1]).max() < 1.5


def test_the_exact_path_follows_the_composite_map_at_every_pixel():
    shape = face_shape(width=300, centre=(250, 300))  # a big face: the exact path has 2 px nodes
    image = draw_face(shape, size=(560, 500))
    warper = FaceWarper(image, shape, PARTS)
    assert warper.exact_spacing() == 2
    target = open_mouth_target(wide_eyes_target(shape, 4.0), 20.0)
    r = warper.warp(target, exact=True)
    fast = warper.warp(target)
    x0, y0, x1, y1 = r.box
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(x0 + 1, x1 - 2, 6000), rng.uniform(y0 + 1, y1 - 2, 6000)])
    pts = np.rint(pts)
    outside = np.ones(len(pts), bool)  # away from the openings' jump (it lies inside them)
    for seam in r.seams:
        from engine.warping.consistency import inside_polygon

        grown = seam.polygon + 0.0
        outside &= ~inside_polygon(pts, grown)
        d = np.min(np.hypot(*(pts[:, None, :] - seam.polygon[None]).transpose(2, 0, 1)), axis=1)
        outside &= d > 3
    pts = pts[outside]
    truth = warper.backward_map(r.target_shape, pts)
    got = r.box_map[pts[:, 1].astype(int) - y0, pts[:, 0].astype(int) - x0]
    assert np.hypot(*(got - truth).T).max() < 0.05
    got_fast = fast.box_map[pts[:, 1].astype(int) - fast.box[1], pts[:, 0].astype(int) - fast.box[0]]
    assert np.hypot(*(got_fast - truth).T).mean() < 0.1


def test_only_this_face_moves_and_beyond_its_support_the_photo_is_bit_identical():
    left = face_shape(width=120, centre=(110, 180))
    right = face_shape(width=120, centre=(330, 180))  # a second face beside it
    image = draw_face(right, size=(360, 450), image=draw_face(left, size=(360, 450)))
    r = FaceWarper(image, left, PARTS).warp(open_mouth_target(wide_eyes_target(left, 4.0), 14.0), exact=True)
    lo, hi = right.min(axis=0) - 10, right.max(axis=0) + 10
    np.testing.assert_array_equal(r.image[int(lo[1]):int(hi[1]), int(lo[0]):int(hi[0])],
                                  image[int(lo[1]):int(hi[1]), int(lo[0]):int(hi[0])])
    h, w = image.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w]
    d = r.support.distance(np.column_stack([xs.ravel(), ys.ravel()]).astype(float)).reshape(h, w)
    beyond = d > r.support.core + r.support.margin
    assert beyond.mean() > 0.4
    np.testing.assert_array_equal(r.image[beyond], image[beyond])
    assert (r.map_x[beyond] == xs[beyond]).all() and (r.map_y[beyond] == ys[beyond]).all()
    # The support hugs the face: its margin is a sixth of the face, not the old rings' 2.2×.
    assert r.support.core + r.support.margin <= 0.25 * np.sqrt(np.ptp(left[:, 0]) * np.ptp(left[:, 1]))
    assert np.abs(r.image[~beyond].astype(int) - image[~beyond]).max() > 50  # while this face did change


def test_a_fold_is_resolved_near_it_and_the_rest_is_delivered(closed):
    image, shape = closed
    target = open_mouth_target(shape, 10.0)
    # Brows pulled down through the upper lids would fold the skin between them: a local conflict.
    brow = list(PARTS.brows)
    target[brow, 1] += 0.9 * (shape[[37, 38, 43, 44], 1].mean() - shape[brow, 1].mean())
    warper = FaceWarper(image, shape, PARTS)
    raw = warper.warp(target, avoid_foldover=False)
    r = warper.warp(target)
    assert raw.final_min_jacobian < 0.1  # as asked it (nearly) folds
    assert r.final_min_jacobian >= 0.1 and not r.final_foldover and folds_outside_openings(r) > 0
    assert r.damping == 1.0  # no global factor
    held = np.flatnonzero(r.keep < 1)
    assert len(held) and set(held) & set(brow)
    mouth = list(PARTS.mouth.lower_only) + list(PARTS.outer_lips.lower_only)
    np.testing.assert_allclose(r.target_shape[mouth], target[mouth], atol=1e-9)  # far from it: all delivered


def test_preview_and_export_apply_the_same_target(closed):
    image, shape = closed
    warper = FaceWarper(image, shape, PARTS)
    target = open_mouth_target(shape, 10.0)
    brow = list(PARTS.brows)
    target[brow, 1] += 0.9 * (shape[[37, 38, 43, 44], 1].mean() - shape[brow, 1].mean())
    fast, exact = warper.warp(target), warper.warp(target, exact=True)
    np.testing.assert_array_equal(fast.target_shape, exact.target_shape)
    assert fast.damping == exact.damping and (fast.keep == exact.keep).all()
    assert map_folds(type("R", (), {"warp": exact})())[0] is False


@pytest.mark.parametrize("exact", [False, True])
def test_the_image_is_the_photo_remapped_through_the_reported_map(exact):
    """Independent truth: OpenCV's own remap of the input with the map the result reports (a 300 px face, so that
    both paths interpolate between nodes)."""
    shape = face_shape(width=300, centre=(250, 300))
    image = draw_face(shape, size=(560, 500))
    warper = FaceWarper(image, shape, PARTS)
    assert warper.exact_spacing() > 1
    r = warper.warp(open_mouth_target(wide_eyes_target(shape, 4.0), 20.0), exact=exact)
    interpolation = cv2.INTER_CUBIC if exact else cv2.INTER_LINEAR
    ref = cv2.remap(image, np.ascontiguousarray(r.map_x), np.ascontiguousarray(r.map_y), interpolation,
                    borderMode=cv2.BORDER_REPLICATE)
    assert np.abs(r.image.astype(int) - ref).max() <= 1
    moved = np.hypot(r.map_x - np.arange(image.shape[1]), r.map_y - np.arange(image.shape[0])[:, None])
    assert (np.abs(r.image.astype(int) - image).max(axis=2)[moved > 2] > 0).mean() > 0.5  # and it did move


def test_a_region_of_the_fast_render_is_the_full_render_cropped_bit_for_bit():
    """A preview renders only the part shown (its map assembled over that part): regions cutting through the mouth's
    and the eyes' per-pixel boxes and through the patches around the points give exactly the full render's crop."""
    shape = face_shape(width=300, centre=(250, 300))
    image = draw_face(shape, size=(560, 500), teeth="upper")
    warper = FaceWarper(image, shape, PARTS)
    decision = warper.decide(open_mouth_target(wide_eyes_target(shape, 4.0), 20.0))
    full = warper.render(decision)
    mouth, eye = shape[list(PARTS.mouth.upper)].mean(axis=0), shape[list(PARTS.eyes[0].lids.upper)].mean(axis=0)
    rng = np.random.default_rng(3)
    regions = [(0, 0, 500, 560), (120, 200, 380, 460), (1, 1, 2, 2)]
    for centre in (mouth, eye, shape[30]):
        for _ in range(3):
            x, y = (centre + rng.uniform(-25, 25, 2)).astype(int)
            w, h = rng.integers(8, 140, 2)
            regions.append((int(x), int(y), int(x + w), int(y + h)))
    for x0, y0, x1, y1 in regions:
        part = warper.render(decision, region=(x0, y0, x1, y1))
        np.testing.assert_array_equal(part.image, full.image[y0:y1, x0:x1], err_msg=str((x0, y0, x1, y1)))


def test_the_window_equals_the_full_smooth_maximum_everywhere():
    """The window's distance is evaluated smoothly only in the band where it can matter; window and gradient
    must equal those of the full log-sum-exp over every edge, at every pixel, in and out of that band."""
    from engine.warping.face_warp import SOFT_EDGE, Support, smoothstep

    t = np.linspace(0, 2 * np.pi, 17, endpoint=False)
    support = Support(np.column_stack([200 + 70 * np.cos(t), 220 + 90 * np.sin(t)]), 12.0, 30.0)
    ys, xs = np.mgrid[0:440:0.5, 0:400:0.5]
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    n, c = support._planes
    signed = pts @ n.T - c
    tau = SOFT_EDGE * support.margin
    e = np.exp((signed - signed.max(1, keepdims=True)) / tau)
    d = signed.max(1) + tau * np.log(e.sum(1))
    grad = (e / e.sum(1, keepdims=True)) @ n
    s = np.clip((d - support.core) / support.margin, 0.0, 1.0)
    truth = 1.0 - smoothstep(s)
    slope = np.where((s > 0) & (s < 1), 6 * s * (1 - s) / support.margin, 0.0)[:, None] * -grad
    win, gw = support.window_gradient(pts)
    assert 0.05 < (truth == 1).mean() < 0.95 and (truth == 0).any() and ((truth > 0) & (truth < 1)).any()
    np.testing.assert_allclose(win, truth, atol=1e-12)
    np.testing.assert_allclose(support.window(pts), truth, atol=1e-12)
    np.testing.assert_allclose(gw, slope, atol=1e-12)
    beyond = support.distance(pts) > support.core + support.margin
    np.testing.assert_array_equal(beyond, d > support.core + support.margin)
