"""The composed layers on synthetic faces (exact truth: we drew them) and synthesis on real HELEN faces: teeth
segmented, rigid and never smeared, the rows continued from their own teeth, a rigid iris disc, and the whole
session's promises — strength 0 is the photo, no fold, nothing moves beyond the face. (The synthetic sessions have
an empty mouth gallery: what they test is the photo's own teeth; the exemplars are tested on real photos in
test_mouth_inside.py.)"""

import cv2
import numpy as np
import pytest

from engine.warping.eyes import iris_radius
from engine.warping.face_warp import SeamShape
from engine.warping.layers import as_float
from engine.warping.mouth import _lightness, segment_teeth, skull_and_jaw
from engine.warping.mouth_gallery import MouthGallery
from engine.warping.synthesis import SynthesisSession
from engine.warping.synthesis_eval import (_find_iris, delivered_ratio, iris_aspect_change, located_points, map_folds,
                                   outside_change, score_render, teeth_ratios)

from tests.engine.synthetic_faces import (CAVITY, LIP, PARTS, TEETH, closed_mouth_target, draw_face, face_shape,
                                          open_mouth_target, wide_eyes_target)


class _Session(SynthesisSession):
    """A SynthesisSession over a synthetic face without an expression model (the tests give the target shapes)."""

    def __init__(self, image, shape):
        self.image, self.shape, self.model = image, shape, None
        self.source, self.mode, self.kernel, self.gallery = "neutral", "transfer", "tps", MouthGallery(())
        self._prepare(PARTS)

    def render_shape(self, target, exact=True, view=None):
        return super().render_shape(target, exact=exact, view=view)


def white(image, box, inside):
    x0, y0, x1, y1 = box
    crop = image[y0:y1, x0:x1].astype(int)
    return inside & (np.abs(crop - TEETH).max(axis=2) < 40)


@pytest.fixture(scope="module")
def toothy():
    shape = face_shape(gap=14.0)
    return _Session(draw_face(shape, teeth="both"), shape)


def test_teeth_are_segmented_and_split_into_their_rows(toothy):
    m = toothy.mouth
    drawn = white(toothy.image, m.box, np.ones(m.crop.shape[:2], bool))
    up, lo = m.seen_upper, m.seen_lower
    assert abs((up | lo).sum() - drawn.sum()) <= 0.12 * drawn.sum()  # the teeth, not the cavity or the lips
    ys_up, ys_lo = np.nonzero(up)[0], np.nonzero(lo)[0]
    assert len(ys_up) > 0.3 * drawn.sum() and len(ys_lo) > 0.3 * drawn.sum()  # two rows…
    assert np.median(ys_up) < np.median(ys_lo)  # … the upper above the lower


def test_opening_wider_moves_the_lower_teeth_with_the_jaw_and_keeps_every_tooth_rigid(toothy):
    target = open_mouth_target(toothy.shape, 12.0)
    r = toothy.render_shape(target)
    ratio, visible = teeth_ratios(toothy, r)
    assert 0.9 <= ratio <= 1.15 and 0.8 <= visible <= 1.15  # neither stretched nor lost
    m = toothy.mouth
    x0, y0 = m.box[:2]
    skull, jaw = skull_and_jaw(toothy.shape, r.target_shape, PARTS)
    seam = next(s for s in r.warp.seams if s.name == "mouth")
    box = seam.box(r.image.shape, 2)
    inside = seam.opening_mask(box) > 0.5
    teeth = segment_teeth(as_float(r.image[box[1]:box[3], box[0]:box[2]]), inside, m.teeth_threshold)
    # Where the pixels show teeth is where the rows moved rigidly (upper with the skull, lower with the jaw) put them.
    size = (box[2] - box[0], box[3] - box[1])
    from engine.warping.layers import warp_rigid

    def moved(rigid, mask):
        return warp_rigid(mask.astype(np.float32), rigid.inverse_affine(np.array([x0, y0], float),
                                                                        np.array(box[:2], float)), size,
                          constant=True) > 0.5

    rigid = (moved(skull, m.seen_upper) | moved(jaw, m.seen_lower)) & inside
    continued = moved(skull, (m.upper_teeth > 0.5) & ~m.seen_upper)  # the upper row's continuation under the lip
    shown = teeth & ~continued
    assert (shown & rigid).sum() / (shown | rigid).sum() > 0.75  # rows ~5 px tall: a pixel's edge costs ~15 %
    c_lo = np.column_stack(np.nonzero(m.seen_lower)[::-1]).mean(axis=0) + [x0, y0]
    c_up = np.column_stack(np.nonzero(m.seen_upper)[::-1]).mean(axis=0) + [x0, y0]
    assert jaw(c_lo[None])[0, 1] - c_lo[1] > 5 and np.abs(skull(c_up[None])[0] - c_up).max() < 0.5
    lower_out = teeth & moved(jaw, m.seen_lower)
    assert np.ptp(np.nonzero(lower_out)[0]) <= np.ptp(np.nonzero(m.seen_lower)[0]) + 1  # never taller: not stretched


def test_closing_an_open_mouth_hides_the_teeth_under_the_lips(toothy):
    r = toothy.render_shape(closed_mouth_target(toothy.shape))
    m = toothy.mouth
    x0, y0, x1, y1 = m.box
    everywhere = np.ones((y1 - y0, x1 - x0), bool)
    assert white(r.image, m.box, everywhere).sum() <= 2  # no tooth smeared onto the lips
    lips = np.abs(r.image[y0:y1, x0:x1].astype(int) - (90, 90, 190)).max(axis=2) < 40
    assert lips.sum() > 0.5 * (np.abs(toothy.image[y0:y1, x0:x1].astype(int) - (90, 90, 190)).max(axis=2) < 40).sum()


def test_the_iris_radius_is_measured_from_the_photo():
    shape = face_shape(width=220, centre=(200, 220))
    for r_true in (4.5, 6.5, 8.0):
        img = draw_face(shape, size=(440, 400), iris_radius=r_true)
        eye = PARTS.eyes[0]
        seam = SeamShape.from_points("e", shape[list(eye.lids.upper)], shape[list(eye.lids.lower)], np.array([0, 1.0]))
        box = seam.box(img.shape, 12)
        crop = as_float(img[box[1]:box[3], box[0]:box[2]])
        visible = seam.opening_mask(box) > 0.5
        got = iris_radius(crop, visible, shape[eye.pupil] - box[:2], seam.axes, seam.length)
        assert abs(got - r_true) <= 0.12 * r_true + 0.5


def test_the_iris_stays_a_rigid_disc_when_the_eyes_widen():
    shape = face_shape(width=220, centre=(200, 220))
    s = _Session(draw_face(shape, size=(440, 400)), shape)
    target = wide_eyes_target(shape, 5.0)
    r = s.render_shape(target)
    for eye in PARTS.eyes:
        src = s.eyes[f"{eye.name}_eye"]
        found = _find_iris(src, r.image, target[eye.pupil])
        # The disc sits on the target pupil (where the iris sits off its landmark, that far off it)…
        np.testing.assert_allclose(found, target[eye.pupil] + src.offset, atol=0.5)
        seam_s = SeamShape.from_points("s", shape[list(eye.lids.upper)], shape[list(eye.lids.lower)], s._down)
        seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
        assert iris_aspect_change(src, s.image, seam_s, shape[eye.pupil]) <= 0.02  # the measure: 0 on the source
        assert iris_aspect_change(src, r.image, seam_t, found) <= 0.05  # … and the disc is not stretched
        # What the widened eye reveals above the iris is sclera (light), not stretched iris.
        box = seam_t.box(r.image.shape, 0)
        lit = _lightness(as_float(r.image[box[1]:box[3], box[0]:box[2]]))
        new = (seam_t.opening_mask(box) > 0.99) & ~(seam_s.opening_mask(box) > 0.01)
        ys, xs = np.nonzero(new)
        far = np.hypot(xs + box[0] - target[eye.pupil, 0], ys + box[1] - target[eye.pupil, 1]) > src.radius + 1.5
        assert far.sum() > 5 and np.median(lit[ys[far], xs[far]]) > 70


# -- real photos ------------------------------------------------------------------------------------------------------

REAL = ("2968784797_1", "3213270807_4", "305612849_1")  # closed mouth; a toothy smile; a second face beside


@pytest.fixture(scope="module")
def real_sessions(request):
    from tests.conftest import shared_path

    from engine.expressions.expression import load_default_expression_model
    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from engine.warping.synthesis import SynthesisSession

    folder = shared_path("data", "faces", "helen-test")
    model = load_default_expression_model()
    out = {}
    for name in REAL:
        image = read_image(folder / f"{name}.jpg")
        shape, _ = load_shape(folder / f"{name}.pts", load_scheme(model.scheme))
        out[name] = SynthesisSession(image, shape, model)
    return out


def test_real_faces_strength_zero_gives_back_the_photo(real_sessions):
    for s in real_sessions.values():
        r = s.render({}, exact=True)
        np.testing.assert_array_equal(r.image, s.image)
        np.testing.assert_array_equal(r.target_shape, s.shape)


@pytest.mark.parametrize("expression", ["happy", "sad", "angry", "fear", "disgust", "surprise"])
def test_real_faces_deliver_every_expression_fold_free_and_only_on_the_face(real_sessions, expression):
    for name, s in real_sessions.items():
        score = score_render(s, {expression: 1.0}, name, exact=True)
        assert not score.foldover, (name, score.min_jacobian)
        assert score.outside_change == 0, name
        assert score.damping == 1.0 and score.delivered >= 0.9, (name, score)
        if score.teeth_area_ratio is not None:
            assert 0.6 <= score.teeth_area_ratio <= 1.15, (name, score.teeth_area_ratio)


def test_real_faces_the_applied_landmarks_are_where_the_pixels_went(real_sessions):
    s = real_sessions["2968784797_1"]
    r = s.render({"surprise": 1.0}, exact=True)
    idx, found = located_points(s, r)
    pupils = set(PARTS.pupils)
    plain = np.array([k for k, i in enumerate(idx) if i not in pupils])
    err = np.hypot(*(found[plain] - r.target_shape[idx[plain]]).T)
    assert np.median(err) < 0.1 and err.max() < 0.5  # applied lands on the map within half a pixel
    assert delivered_ratio(s.shape, r.requested_shape, idx, found) >= 0.95
    # The second face beside the child in 305612849_1 does not move: everything beyond the support is the input.
    s2 = real_sessions["305612849_1"]
    r2 = s2.render({"surprise": 1.0}, exact=True)
    assert outside_change(r2, s2.image) == 0


def test_a_view_is_the_render_of_that_region_at_that_scale():
    from engine.warping.synthesis import View

    shape = face_shape(width=300, centre=(250, 300))
    s = _Session(draw_face(shape, size=(560, 500), teeth="upper"), shape)
    target = open_mouth_target(wide_eyes_target(shape, 4.0), 20.0)
    full = s.render_shape(target, exact=False)
    same = s.render_shape(target, exact=False, view=View((0, 0, 500, 560), 1.0))
    np.testing.assert_array_equal(same.image, full.image)  # 1:1 over everything: the full render itself
    part = s.render_shape(target, exact=False, view=View((120, 200, 380, 460), 1.0))
    assert np.abs(part.image.astype(int) - full.image[200:460, 120:380]).max() <= 2  # a region: its crop
    small = s.render_shape(target, exact=False, view=View((0, 0, 500, 560), 0.3))
    assert small.image.shape[:2] == (168, 150)
    ref = cv2.resize(full.image, (150, 168), interpolation=cv2.INTER_AREA)
    assert np.abs(small.image.astype(int) - ref).mean() < 3  # rendered from the halved photo, resampled
    for r in (same, part, small):  # one decision, whatever the view
        np.testing.assert_array_equal(r.target_shape, full.target_shape)
        assert r.damping == full.damping


def test_moves_are_the_largest_landmark_distances():
    """Hand-computed: point 0 moved 5 px (3-4-5) where none was asked, point 1 was asked 1 px and did not move."""
    from engine.warping.synthesis import SynthesisResult

    source = np.zeros((2, 2))
    r = SynthesisResult(np.zeros((1, 1, 3), np.uint8), source, target_shape=np.array([[3.0, 4.0], [0.0, 0.0]]),
                        requested_shape=np.array([[0.0, 0.0], [0.0, 1.0]]), warp=None)
    m = r.moves()
    assert (m.applied_px, m.asked_px, m.deviation_px, m.worst) == (5.0, 1.0, 5.0, 0)


def test_a_widening_smile_continues_the_upper_teeth_into_the_sides_without_stretching_them():
    """The source shows upper teeth in the middle 3/4 of its opening; a smile pulls the corners out and up and
    lifts the upper lip. Beside the teeth it showed, the opening shows the row going on (teeth-light, not the dark
    cavity), while the teeth it showed stay rigid (teeth_area_ratio counts only them)."""
    shape = face_shape(width=220.0, centre=(220.0, 280.0), gap=30.0)
    s = _Session(draw_face(shape, size=(560, 440), teeth="upper"), shape)
    m = s.mouth
    assert m.side_upper is not None
    target = shape.copy()
    mouth = PARTS.mouth
    for corners in (mouth.corners, PARTS.outer_lips.corners):
        left, right = sorted(corners, key=lambda i: shape[i, 0])
        target[left] += (-9.0, -4.0)
        target[right] += (9.0, -4.0)
    target[list(mouth.upper_only), 1] -= 3.0
    target[list(PARTS.outer_lips.upper_only), 1] -= 3.0
    r = s.render_shape(target)
    ratio, _ = teeth_ratios(s, r)
    assert 0.9 <= ratio <= 1.15
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    box = seam.box(r.image.shape, 2)
    skull, _ = skull_and_jaw(s.shape, r.target_shape, PARTS)
    inside = seam.opening_mask(box) > 0.99
    moved = np.zeros(inside.shape, bool)  # the teeth the source shows, where the skull puts them
    from engine.warping.layers import Rigid, warp_rigid
    mat = Rigid.inverse_affine(skull, np.array(m.box[:2], float), np.array(box[:2], float))
    moved = warp_rigid(m.seen_upper.astype(np.float32), mat, inside.shape[::-1], constant=True) > 0.01
    side = warp_rigid(m.side_upper, mat, inside.shape[::-1], constant=True)  # the row mirrored beyond its ends
    ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
    u = seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(float))[:, 0].reshape(inside.shape) / seam.length
    beside = inside & (side > 0.9) & ~cv2.dilate(moved.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) \
        & (np.abs(2 * u - 1) < 0.95)
    light = _lightness(as_float(r.image[box[1]:box[3], box[0]:box[2]]))
    teeth_l = _lightness(np.array([[TEETH]], np.float32))[0, 0]
    cavity_l = _lightness(np.array([[CAVITY]], np.float32))[0, 0]
    assert beside.sum() >= 10
    assert np.median(light[beside]) >= 0.55 * teeth_l and np.median(light[beside]) > 2 * cavity_l


@pytest.fixture(scope="module")
def wide_eyes():
    shape = face_shape(width=220, centre=(200, 220))
    s = _Session(draw_face(shape, size=(440, 400)), shape)
    target = wide_eyes_target(shape, 4.0)
    return s, target, s.render_shape(target)


def _eye_frame(seam, box):
    """(depth inside the opening in px, u along it 0…1) over ``box``."""
    from engine.warping.mouth import _depth

    ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
    u = seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(float))[:, 0].reshape(ys.shape) / seam.length
    return _depth(seam.opening_mask(box) > 0.5), u


def test_an_iris_that_stays_keeps_its_edge_pixels(wide_eyes):
    """The pupil does not move: the iris disc's edge (iris and sclera as the photo mixes them) is the photo's own,
    not a ring of the sclera colour under the disc showing through."""
    s, target, r = wide_eyes
    for eye in PARTS.eyes:
        src = s.eyes[f"{eye.name}_eye"]
        seam_s = SeamShape.from_points("s", s.shape[list(eye.lids.upper)], s.shape[list(eye.lids.lower)], s._down)
        seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
        box = seam_s.box(r.image.shape, 0)
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        dist = np.hypot(xs - target[eye.pupil, 0], ys - target[eye.pupil, 1])
        ring = (np.abs(dist - src.radius) <= 1.0) & (_eye_frame(seam_s, box)[0] >= 2) \
            & (_eye_frame(seam_t, box)[0] >= 2)
        assert ring.sum() >= 10
        diff = np.abs(r.image[box[1]:box[3], box[0]:box[2]].astype(int) - s.image[box[1]:box[3], box[0]:box[2]])
        assert diff.max(axis=2)[ring].max() <= 12


def test_revealed_sclera_is_the_photos_and_the_lashes_move_with_the_lid(wide_eyes):
    """Lids lifted 4 px: the sclera they reveal is the photo's own (here drawn flat: no darker towards the corners
    than in its middle, by more than the lids' shadow; test_eye_layer.py has a photo that is), and the dark lid line
    drawn along the source's upper lid is along the target's upper lid now, not left behind on the eyeball."""
    s, target, r = wide_eyes
    for eye in PARTS.eyes:
        seam_s = SeamShape.from_points("s", s.shape[list(eye.lids.upper)], s.shape[list(eye.lids.lower)], s._down)
        seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
        box = seam_t.box(r.image.shape, 2)
        depth, u = _eye_frame(seam_t, box)
        light = _lightness(as_float(r.image[box[1]:box[3], box[0]:box[2]]))
        src_inside = seam_s.opening_mask(box) > 0.01
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        far = np.hypot(xs - target[eye.pupil, 0], ys - target[eye.pupil, 1]) > s.eyes[f"{eye.name}_eye"].radius + 2.5
        new = (depth >= 1.5) & ~src_inside & far
        side, middle = new & (np.abs(2 * u - 1) > 0.45), new & (np.abs(2 * u - 1) < 0.3)
        assert side.sum() >= 5 and middle.sum() >= 5
        assert abs(light[side].mean() - light[middle].mean()) <= 4.0
        # The lid line: within a pixel and a half of the target's upper outline (its middle third), dark.
        q = seam_t.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(float))
        yu = np.interp(q[:, 0], seam_t.xs, seam_t.yu).reshape(u.shape)
        band = (depth > 0) & (depth <= 1.5) & (q[:, 1].reshape(u.shape) - yu < 2.0) & (np.abs(2 * u - 1) < 0.33)
        assert band.sum() >= 5 and light[band].mean() <= light[middle].mean() - 15.0


def test_the_iris_measure_declines_a_strip_between_narrowed_lids():
    """Lids narrowed to a strip across the iris: its height cannot be told from what shows, so the measure says
    None instead of a number; the same eye open is measured (and, rigid, reads near 0)."""
    shape = face_shape(width=220, centre=(200, 220))
    s = _Session(draw_face(shape, size=(440, 400)), shape)
    for lift, measured in ((-0.35, False), (0.0, True)):
        target = shape.copy()
        for eye in PARTS.eyes:
            up, lo = list(eye.lids.upper_only), list(eye.lids.lower_only)
            pupil_y = shape[eye.pupil, 1]
            if lift:  # both lids to within 0.35 of the iris radius of the pupil's line
                r = s.eyes[f"{eye.name}_eye"].radius
                target[up, 1] = np.maximum(shape[up, 1], pupil_y + lift * r)
                target[lo, 1] = np.minimum(shape[lo, 1], pupil_y - lift * r)
        r = s.render_shape(target)
        for eye in PARTS.eyes:
            src = s.eyes[f"{eye.name}_eye"]
            seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
            got = iris_aspect_change(src, r.image, seam_t, target[eye.pupil])
            if measured:
                assert got is not None and got <= 0.05
            else:
                assert got is None
