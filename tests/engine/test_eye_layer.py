"""The eye layer's analysis of the photo: the iris circle fitted to the photo itself (synthetic eyes whose circle we
drew; real HELEN faces, whose two eyes must agree), and the sclera a widened eye reveals, filled from the photo's
own (its colour along the eye and its grain), with the iris disc moved whole with its rim."""

import cv2
import numpy as np
import pytest

from engine.warping.eyes import iris_circle, sclera_model
from engine.warping.face_warp import SeamShape
from engine.warping.layers import as_float
from engine.warping.mouth import _lab, _lightness
from engine.warping.synthesis_eval import _find_iris, sclera_and_ring

from tests.engine.synthetic_faces import PARTS, SCLERA, draw_face, face_shape, wide_eyes_target
from tests.engine.test_synthesis_layers import _Session, _eye_frame


def synthetic_eye(width, radius, offset, open_=0.55, blur=0.8, noise=3.0, seed=0):
    """(crop, visible, opening centre): an almond opening ``width`` px wide (two arcs, ``open_`` × width tall) on
    skin, light sclera inside, a dark iris disc of ``radius`` px centred ``offset`` px off the opening's centre
    with a darker pupil (all clipped to the opening: the lids cover the rest), drawn at 8× and area-averaged down,
    then blurred (Gaussian ``blur`` px) with Gaussian noise (σ ``noise`` grey levels)."""
    rng, s = np.random.default_rng(seed), 8
    w, h = int(width * 1.8), int(width * 1.2)
    ox, oy = w / 2, h / 2
    ys, xs = np.mgrid[0:h * s, 0:w * s] / s + 0.5 / s - 0.5
    u = (xs - ox) / (width / 2)
    bulge = open_ * width / 2 * np.clip(1 - u ** 2, 0, None)
    inside = (np.abs(u) < 1) & (ys > oy - bulge) & (ys < oy + 0.8 * bulge)
    img = np.empty(ys.shape + (3,), np.float32)
    img[:] = (150, 170, 210)
    img[inside] = (225, 228, 232)
    d = np.hypot(xs - ox - offset[0], ys - oy - offset[1])
    img[inside & (d <= radius)] = (60, 90, 120)
    img[inside & (d <= 0.4 * radius)] = (15, 15, 15)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0, noise, (h, w, 3)).astype(np.float32)
    opening = cv2.resize(inside.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0.5
    visible = cv2.erode(opening.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return np.clip(img, 0, 255).astype(np.float32), visible, np.array([ox, oy])


def test_the_iris_circle_is_recovered_on_synthetic_eyes():
    """48 drawn eyes (18–60 px wide, irises of 0.17–0.24 of the width anywhere from 20 % left to 15 % right of the
    middle, a landmark pupil scattered by 4 % of the width): the fitted centre within 2.1 px (median 0.5 px) and
    the radius within 1 px of the drawn circle, every one fitted. (The worst: the smallest irises, whose rim beside
    the iris is a few pixels of arc — a circle a pixel larger and shifted matches one side nearly as well.)"""
    errs, rads = [], []
    for width in (18, 25, 40, 60):
        for share in (0.17, 0.2, 0.24):
            for off in ((0.0, 0.0), (0.15, 0.03), (-0.2, -0.05), (0.05, 0.06)):
                seed = len(errs)
                r, c = share * width, np.array(off) * width
                crop, visible, mid = synthetic_eye(width, r, c, seed=seed)
                guess = mid + np.random.default_rng(seed).normal(0, 0.04 * width, 2)
                got = iris_circle(crop, visible, guess, np.eye(2), width)
                assert got.fitted, (width, share, off, got.reason)
                errs.append(float(np.hypot(*(got.centre - (mid + c)))))
                rads.append(abs(got.radius - r))
    assert max(errs) <= 2.1 and np.median(errs) <= 0.5, (max(errs), np.median(errs))
    assert max(rads) <= 1.0 + 1e-9, max(rads)


def test_the_iris_circle_falls_back_to_the_landmark_with_a_reason():
    """A closed eye, a tiny one and one with no iris: the landmark pupil and the given radius, and why."""
    pupil = np.array([30.0, 20.0])
    closed, visible, _ = synthetic_eye(40, 8.0, (0, 0), open_=0.08)
    tiny, tiny_visible, _ = synthetic_eye(7, 1.4, (0, 0))
    blank, blank_visible, _ = synthetic_eye(40, 0.0, (0, 0))
    for crop, vis, width, word in ((closed, visible, 40, "closed"), (tiny, tiny_visible, 7, "wide"),
                                   (blank, blank_visible, 40, "edge")):
        got = iris_circle(crop, vis, pupil, np.eye(2), width, fallback_radius=5.5)
        assert not got.fitted and word in got.reason, got
        np.testing.assert_array_equal(got.centre, pupil)
        assert got.radius == 5.5


def test_a_faces_two_irises_agree_on_real_photos():
    """The two eyes of one face have the same iris (and look the same way): on 120 HELEN test faces, where both eyes
    are fitted and about as wide (within 15 %), their radii agree within 25 % on at least 80 % of faces, the iris is
    0.17–0.25 of the eye's width at the median (an adult iris of 11.7 mm in a 28–30 mm wide eye is ~0.2), and the
    two irises lie off their landmark pupils the same way along the eyes on at least 70 % of faces where both
    are off by 5 % of the width or more."""
    from tests.conftest import shared_path

    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from engine.warping.eyes import EyeSource
    from engine.warping.face_parts import face_frame

    folder = shared_path("data", "faces", "helen-test")
    scheme = load_scheme("face78")
    radii, shares, gaze = [], [], []
    for path in sorted(folder.glob("*.jpg"))[:120]:
        image = read_image(path)
        shape, _ = load_shape(path.with_suffix(".pts"), scheme)
        _, rot = face_frame(shape, PARTS)
        eyes = [EyeSource.from_photo(image, shape, eye, rot[:, 1]) for eye in PARTS.eyes]
        if any(e is None or e.circle is None or not e.circle.fitted for e in eyes):
            continue
        a, b = eyes
        shares += [a.radius / a.width, b.radius / b.width]
        if abs(a.width - b.width) < 0.15 * (a.width + b.width) / 2:
            radii.append(abs(a.radius - b.radius) / ((a.radius + b.radius) / 2))
            ua, ub = (a.offset @ rot[:, 0]) / a.width, (b.offset @ rot[:, 0]) / b.width
            if min(abs(ua), abs(ub)) >= 0.05:
                gaze.append(np.sign(ua) == np.sign(ub))
    assert len(radii) >= 30 and len(gaze) >= 10, (len(radii), len(gaze))
    assert np.mean(np.asarray(radii) < 0.25) >= 0.8, np.mean(np.asarray(radii) < 0.25)
    assert 0.17 <= np.median(shares) <= 0.25, np.median(shares)
    assert np.mean(gaze) >= 0.7, np.mean(gaze)


def test_the_sclera_model_follows_the_photos_colour_along_the_eye_and_its_grain():
    """A sclera drawn lighter in the middle than at the corners (a quadratic in u) with noise of σ 4: the model's
    colour along the eye within 4 grey levels of the drawn one over the u it saw, and its grain within 40 % of the
    drawn noise's fine detail (its spread about a 1 px blur)."""
    rng = np.random.default_rng(3)
    h, w = 30, 80
    ys, xs = np.mgrid[0:h, 0:w]
    u = xs / (w - 1)
    truth = (225.0 - 40.0 * (2 * u - 1) ** 2)[..., None] * np.array([1.0, 0.98, 0.95])
    crop = (truth + rng.normal(0, 4.0, (h, w, 1))).astype(np.float32)
    known = (np.abs(ys - h / 2) < 8) & (u > 0.1) & (u < 0.9)
    model = sclera_model(crop, known, u.astype(np.float64))
    # The model keeps the lightest pixels (lashes and shadow mix into the rest): compare with the drawn colour's
    # upper part, the truth plus the noise's mean over its lightest 40 % (+0.97 σ), generously.
    err = np.abs(model.field - truth)[known].max(axis=0)
    assert (err <= 4.0 + 0.97 * 4.0 + 2.0).all(), err
    detail = crop - cv2.GaussianBlur(crop, (0, 0), 1.0)
    drawn = 1.4826 * np.median(np.abs(detail[known] - np.median(detail[known], axis=0)), axis=0)
    assert (np.abs(model.grain - drawn) <= 0.4 * drawn).all(), (model.grain, drawn)
    assert model.field[known][:, 0].min() < model.field[known][:, 0].max() - 20  # not one flat colour


def _gradient_sclera_face(shape, size=(440, 400)):
    """``draw_face`` with each eye's sclera shaded along the eye: 35 grey levels darker at the corners than in the
    middle (a quadratic in u), grain of σ 3 added."""
    img = draw_face(shape, size=size).astype(np.float32)
    rng = np.random.default_rng(11)
    for eye in PARTS.eyes:
        seam = SeamShape.from_points("e", shape[list(eye.lids.upper)], shape[list(eye.lids.lower)],
                                     np.array([0, 1.0]))
        box = seam.box(img.shape, 2)
        x0, y0, x1, y1 = box
        crop = img[y0:y1, x0:x1]
        white = np.abs(crop - SCLERA).max(axis=2) < 3
        _, u = _eye_frame(seam, box)
        shade = 35.0 * (2 * np.clip(u, 0, 1) - 1) ** 2
        crop[white] -= shade[white][:, None]
        crop[white] += rng.normal(0, 3.0, (int(white.sum()), 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def test_revealed_sclera_is_the_photos_own_and_the_iris_moves_whole():
    """Upper lids lifted 5 px and the pupils moved 3 px along the eyes on a face whose sclera is darker at the
    corners: what the lids reveal is the photo's own sclera — within 8 ΔE of the visible sclera (the evaluation's
    measure; the new lid's shadow darkens what lies near it by design, LID_SHADOW), and darker beside the corners
    than in the middle as the photo's is — and the ring round the moved iris within 6 L of the photo's (the disc took
    its rim along; what is left is the drawn lid line's pixels beside it, measured 4.8)."""
    shape = face_shape(width=220, centre=(200, 220))
    s = _Session(_gradient_sclera_face(shape), shape)
    target = wide_eyes_target(shape, 5.0)
    for eye in PARTS.eyes:
        target[eye.pupil, 0] += 3.0
    r = s.render_shape(target)
    delta, ring = sclera_and_ring(s, r)
    assert delta is not None and delta <= 8.0, delta
    assert ring is not None and abs(ring) <= 6.0, ring
    for eye in PARTS.eyes:
        src = s.eyes[f"{eye.name}_eye"]
        seam_s = SeamShape.from_points("s", shape[list(eye.lids.upper)], shape[list(eye.lids.lower)], s._down)
        seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
        box = seam_t.box(r.image.shape, 2)
        depth, u = _eye_frame(seam_t, box)
        light = _lightness(as_float(r.image[box[1]:box[3], box[0]:box[2]]))
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        centre = target[eye.pupil] + src.offset
        far = np.hypot(xs - centre[0], ys - centre[1]) > src.radius + 2.5
        new = (depth >= 1.5) & ~(seam_s.opening_mask(box) > 0.01) & far
        side, middle = new & (np.abs(2 * u - 1) > 0.45), new & (np.abs(2 * u - 1) < 0.3)
        assert side.sum() >= 5 and middle.sum() >= 5
        assert light[side].mean() <= light[middle].mean() - 1.0  # the drawn 14 grey levels there: ~5 L, in shadow


def test_the_iris_disc_is_centred_on_the_iris_not_on_a_landmark_off_it():
    """The landmark pupils 2 px off the drawn irises (as a 68-point file's derived pupils are): the disc is centred
    on the drawn iris, moves rigidly with the target pupil keeping that offset (found where it was put, within
    0.5 px), and the eyeball where the iris was shows sclera, not the iris's rim left behind."""
    shape = face_shape(width=220, centre=(200, 220))
    image = draw_face(shape, size=(440, 400))
    off = shape.copy()
    for eye in PARTS.eyes:
        off[eye.pupil] += (2.0, 0.5)
    s = _Session(image, off)
    target = off.copy()
    for eye in PARTS.eyes:
        target[eye.pupil, 0] -= 4.0
    r = s.render_shape(target)
    lab_src = _lab(as_float(image))
    for eye in PARTS.eyes:
        src = s.eyes[f"{eye.name}_eye"]
        assert src.circle.fitted
        np.testing.assert_allclose(src.pupil, shape[eye.pupil], atol=0.6)  # the drawn iris, not the landmark
        found = _find_iris(src, r.image, target[eye.pupil])
        np.testing.assert_allclose(found, target[eye.pupil] + src.offset, atol=0.5)
        # Where the iris's far rim was (beyond the moved disc, inside both openings): sclera-light.
        c_old, c_new = shape[eye.pupil], found
        ys, xs = np.mgrid[0:image.shape[0], 0:image.shape[1]]
        old_rim = np.abs(np.hypot(xs - c_old[0], ys - c_old[1]) - src.radius) <= 1.0
        clear = np.hypot(xs - c_new[0], ys - c_new[1]) > src.radius + 2.5
        seam_t = next(x for x in r.warp.seams if x.name == f"{eye.name}_eye")
        box = seam_t.box(r.image.shape, 0)
        inside = np.zeros(old_rim.shape, bool)
        inside[box[1]:box[3], box[0]:box[2]] = _eye_frame(seam_t, box)[0] >= 2
        band = old_rim & clear & inside
        assert band.sum() >= 4
        sclera_l = np.median(lab_src[..., 0][np.all(np.abs(image.astype(int) - SCLERA) < 3, axis=2)])
        out_l = _lightness(as_float(r.image))[band]
        assert np.median(out_l) >= sclera_l - 6.0, (np.median(out_l), sclera_l)


def test_the_eyes_are_analysed_once_per_photo_not_per_frame(monkeypatch):
    """The iris circle and the sclera are measured when the session is made; rendering frames (three strengths of
    widened eyes) measures nothing again."""
    import engine.warping.eyes as eyes

    shape = face_shape(width=220, centre=(200, 220))
    s = _Session(draw_face(shape, size=(440, 400)), shape)
    calls = []
    monkeypatch.setattr(eyes, "iris_circle", lambda *a, **k: calls.append("circle"))
    monkeypatch.setattr(eyes, "sclera_model", lambda *a, **k: calls.append("sclera"))
    for lift in (1.0, 3.0, 5.0):
        s.render_shape(wide_eyes_target(shape, lift))
    assert calls == []
