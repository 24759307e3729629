"""The mouth's inside from real photographs: the bundled gallery (with provenance, clear errors for bad files), a
data set's own open mouths, and what a closed mouth opens onto on real photos — an exemplar's pixels, never a flat
fill, with the photo's colour, sharpness and grain, its rows never stretched."""

import json
import shutil

import cv2
import numpy as np
import pytest

from engine.errors import MienError
from engine.warping.appearance import edge_blur, noise_sigma, to_lab
from engine.warping.mouth_gallery import GALLERY_FORMAT, GALLERY_VERSION, MouthGallery, default_gallery

CLOSED = "2968784797_1"  # helen-test: a girl, mouth closed, a mouth ~45 px wide


def test_the_bundled_gallery_loads_with_its_provenance():
    import resources

    g = default_gallery()
    assert {e.name for e in g.entries} == {"biden-smile", "obama-smile", "obama-speaking", "astronaut"}
    root = resources.path()
    for e in g.entries:
        assert e.image.is_file() and e.landmarks.is_file() and root in e.image.parents
        assert "public domain" in e.licence and e.source
    assert "public domain" in resources.path("mouths", "PROVENANCE.md").read_text(encoding="utf-8")
    ex = {x.name: x for x in g.exemplars()}
    assert set(ex) == {e.name for e in g.entries}  # every one shows an opening to take from
    assert all(x.upper_y is not None for x in ex.values())  # each shows its upper row …
    assert ex["obama-speaking"].lower_y is not None  # … the speaking one its lower row too, with a cavity between
    up, lo, gap = ex["obama-speaking"].rows()
    assert gap > up and gap > lo


def _gallery_file(tmp_path, **change):
    data = {"format": GALLERY_FORMAT, "format_version": GALLERY_VERSION,
            "exemplars": [{"name": "a", "image": "a.jpg", "landmarks": "a.pts"}]}
    data.update(change)
    p = tmp_path / "g" / "gallery.json"
    p.parent.mkdir(exist_ok=True)
    p.write_text(json.dumps(data) if not isinstance(change.get("raw"), str) else change["raw"], encoding="utf-8")
    return p


@pytest.mark.parametrize("change, message", [
    ({"raw": "{not json"}, "cannot read"),
    ({"format": "other"}, "not a mouth gallery"),
    ({"format_version": 99}, "version 99"),
    ({"exemplars": [{"name": "a", "image": "a.jpg"}]}, "needs a name, an image and landmarks"),
    ({"exemplars": [{"name": "a", "image": "../../x.jpg", "landmarks": "a.pts"}]}, "outside"),
])
def test_bad_gallery_files_give_one_clear_error(tmp_path, change, message):
    p = _gallery_file(tmp_path, **change)
    with pytest.raises(MienError) as err:
        MouthGallery.from_file(p, tmp_path / "g")
    assert message in str(err.value) and str(p) in str(err.value) and "\n" not in str(err.value)


def test_a_datasets_open_mouths_are_found(tmp_path):
    """From the landmarks alone: faces whose inner lips stand apart (by the 68 points' own inner-lip pairs over the
    mouth's width, measured here independently) are found, closed ones are not, and the found ones analyse."""
    from tests.conftest import shared_path

    folder = shared_path("data", "faces", "helen-test")
    names = ["2981942448_1", "3008360513_1", CLOSED, "2970690152_2"]
    for n in names:
        for ext in (".jpg", ".pts"):
            shutil.copy(folder / f"{n}{ext}", tmp_path / f"{n}{ext}")

    def gap(n):  # mean of the inner lips' facing pairs (61–67, 62–66, 63–65, 0-based) over corner to corner
        p = np.loadtxt(folder / f"{n}.pts", skiprows=3, max_rows=68)
        return np.mean([p[a, 1] - p[b, 1] for a, b in ((67, 61), (66, 62), (65, 63))]) / np.hypot(*(p[54] - p[48]))

    truth = {n for n in names if gap(n) > 0.15}
    assert truth == {"2981942448_1", "3008360513_1"} and all(gap(n) < 0.02 for n in set(names) - truth)
    g = MouthGallery.from_dataset(tmp_path)
    assert {e.name for e in g.entries} == {f"dataset:{n}" for n in truth}
    assert len(g.exemplars()) == len(truth)
    assert len(g + default_gallery()) == len(truth) + len(default_gallery())


@pytest.fixture(scope="module")
def closed_faces():
    """(name, session) for two closed mouths: Biden (fitted, a mouth ~200 px wide) and a small helen face."""
    from tests.conftest import shared_path

    from engine.files.imageio import read_image
    from engine.fitting.asm_fitting import fit_face
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from engine.warping.synthesis import SynthesisSession

    out = []
    biden = read_image(shared_path("samples", "biden.jpg"))
    out.append(("biden", SynthesisSession(biden, fit_face(biden).shape)))
    folder = shared_path("data", "faces", "helen-test")
    shape, _ = load_shape(folder / f"{CLOSED}.pts", load_scheme("face78"))
    out.append((CLOSED, SynthesisSession(read_image(folder / f"{CLOSED}.jpg"), shape)))
    return out


def _inside(session, result, erode=2):
    seam = next(s for s in result.warp.seams if s.name == "mouth")
    box = seam.box(result.image.shape, 0)
    inside = seam.opening_mask(box) > 0.99
    inside = cv2.erode(inside.astype(np.uint8), np.ones((2 * erode + 1,) * 2, np.uint8)) > 0
    crop = result.image[box[1]:box[3], box[0]:box[2]].astype(np.float32)
    return seam, box, inside, crop


@pytest.mark.parametrize("expression", ["happy", "surprise"])
def test_a_closed_mouth_opens_onto_a_photographed_inside(closed_faces, expression):
    """No flat fill (a drawn cavity or band: every 3×3 neighbourhood varies), the photo's grain in it, its pixels
    those of the chosen exemplar (teeth lighter than the lips in a smile, a cavity darker than them when it
    opens wide), and nothing beyond the face changed."""
    from engine.warping.synthesis_eval import outside_change

    for name, s in closed_faces:
        r = s.render({expression: 1.0}, exact=True)
        seam, box, inside, crop = _inside(s, r)
        assert inside.sum() > 30, name
        grey = crop.mean(axis=2)
        local = np.sqrt(np.maximum(cv2.blur(grey ** 2, (3, 3)) - cv2.blur(grey, (3, 3)) ** 2, 0))
        assert (local[inside] < 0.5).mean() < 0.02, name
        lab = to_lab(crop, 255.0)
        lips = to_lab(s.mouth.pixels, 255.0)[s.mouth.lip_mask()]
        lips_l = np.median(lips[:, 0])
        if expression == "happy":
            assert np.percentile(lab[..., 0][inside], 90) > lips_l + 10, name  # teeth
        else:
            assert np.percentile(lab[..., 0][inside], 25) < 0.6 * lips_l, name  # the dark of a cavity
        want = noise_sigma(s.mouth.pixels, s.mouth.skin_mask())
        got = noise_sigma(crop, inside)
        assert got is not None and got >= 0.6 * want, (name, got, want)
        assert outside_change(r, s.image) == 0, name


def test_the_exemplar_takes_the_photos_colour_and_sharpness(closed_faces):
    """The exemplar prepared for a photo: its lips' mean chroma is the photo's lips' and skin's (a, b within 3
    CIELAB units of the transfer's target, measured here on the photo), its lightness the ratio of theirs, and it
    is never sharper than the photo."""
    for name, s in closed_faces:
        inside = s.inside
        photo = np.vstack([inside.lips_lab, inside.skin_lab])
        for k, ex in enumerate(inside.exemplars):
            p = inside.prepared(k)
            scale = p.scale
            mouth = ex.mouth
            h, w = p.pixels.shape[:2]
            lips = cv2.resize(mouth.lip_mask().astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
            skin = cv2.resize(mouth.skin_mask().astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
            lab = to_lab(p.pixels, 255.0)
            got = np.vstack([lab[lips], lab[skin]]).mean(axis=0)
            want = photo.mean(axis=0)
            assert np.abs(got[1:] - want[1:]).max() < 3.0, (name, ex.name, got, want)
            src = np.vstack([ex.lips_lab, ex.skin_lab])[:, 0].mean()
            ratio = np.clip(want[0] / src, 0.7, 1.4)
            assert abs(got[0] - ratio * src) < 3.0, (name, ex.name, got[0], ratio * src)
            assert edge_blur(p.pixels) >= inside.blur - 0.15, (name, ex.name, scale)


def test_the_exemplars_rows_are_moved_never_stretched(closed_faces):
    """One exemplar carried into two openings of Biden's mouth, the lower lip dropped by 30 and by 45 px: its upper
    row shows the same height at the middle in both, the prepared row's height (it hangs from the lip at the
    photo's scale; only the cavity below it stretches)."""
    from engine.warping.face_warp import SeamShape
    from engine.warping.mouth_inside import MouthInside

    name, s = closed_faces[0]
    ex = next(x for x in default_gallery().exemplars() if x.name == "biden-smile")
    inside = MouthInside(s.mouth, s.image, [ex])
    p = inside.prepared(0)
    mouth = s.parts.mouth
    lower = [i for i in mouth.lower if i not in mouth.corners]
    heights = []
    for drop in (30.0, 45.0):
        target = s.shape.copy()
        target[lower, 1] += drop
        seam = SeamShape.from_points("mouth", target[list(mouth.upper)], target[list(mouth.lower)], s._down)
        box = seam.box(s.image.shape, 0)
        layer = inside.layer(seam, box)
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        q = seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(float)).reshape(*layer.shape[:2], 2)
        open_ = seam.opening_mask(box) > 0.99
        middle = open_ & (np.abs(q[..., 0] - 0.5 * seam.length) < 0.03 * seam.length)
        light = to_lab(layer, 255.0)[..., 0]
        # The row's lower edge: below its lightest pixel, where the lightness first falls half-way to the cavity's.
        yu = np.interp(q[..., 0], seam.xs, seam.yu)
        depth = (q[..., 1] - yu)[middle]
        order = np.argsort(depth)
        d, l = depth[order], light[middle][order]
        top = int(np.argmax(l))
        half = 0.5 * (l[top] + np.percentile(l[d > 0.6 * d.max()], 50))
        below = top + np.flatnonzero(l[top:] < half)
        heights.append(d[below[0]])
    e_seam = p.seam
    row = p.upper * (np.interp(0.5 * e_seam.length, e_seam.xs, e_seam.yl)
                     - np.interp(0.5 * e_seam.length, e_seam.xs, e_seam.yu))
    assert abs(heights[0] - heights[1]) < 1.5, heights
    assert abs(heights[0] - row) < 3.0, (heights, row)


def test_a_preview_shows_the_mouth_the_export_shows(closed_faces):
    """A preview at a quarter of Biden's size renders from a smaller copy of the photo: it picks the same exemplar
    as the full-size render, and its mouth is the full render's, resampled (mean difference over the opening under
    10 grey levels — the smaller copy's own sharpness — and under a quarter of the closed mouth's to the opened)."""
    from engine.warping.synthesis import View

    name, s = closed_faces[0]
    h, w = s.image.shape[:2]
    for expression in ("happy", "surprise"):
        full = s.render({expression: 1.0}, exact=True)
        chosen = s.inside.last
        view = View((0, 0, w, h), 0.25)
        preview = s.render({expression: 1.0}, view=view)
        level, _ = s._level(0.25)
        assert level is not s and level.inside.last == chosen
        seam = next(x for x in full.warp.seams if x.name == "mouth")
        box = seam.box(full.image.shape, 0)
        inside = cv2.erode((seam.opening_mask(box) > 0.99).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        small = cv2.resize(full.image, view.size, interpolation=cv2.INTER_AREA)
        up = cv2.resize(preview.image, (w, h), interpolation=cv2.INTER_LINEAR).astype(float)
        ref = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR).astype(float)
        region = (slice(box[1], box[3]), slice(box[0], box[2]))
        diff = np.abs(up[region] - ref[region]).mean(axis=2)[inside].mean()
        opened = np.abs(ref[region] - cv2.resize(cv2.resize(s.image, view.size, interpolation=cv2.INTER_AREA),
                                                 (w, h)).astype(float)[region]).mean(axis=2)[inside].mean()
        assert diff < 10 and diff < 0.25 * opened, (expression, diff, opened)


def test_mouth_flat_tells_a_drawn_fill_from_a_photographed_inside(closed_faces):
    """eval-synthesis's ``mouth_flat``: Biden's new opening reads as photographed (≤ 2 % flat), the same render with
    its opening painted one colour reads as drawn (≥ 90 %), one with a flat band over its upper third in between."""
    from dataclasses import replace

    from engine.warping.synthesis_eval import mouth_flat

    name, s = closed_faces[0]
    r = s.render({"surprise": 1.0}, exact=True)
    assert mouth_flat(r) <= 0.02
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    box = seam.box(r.image.shape, 0)
    inside = seam.opening_mask(box) > 0.5
    painted = r.image.copy()
    painted[box[1]:box[3], box[0]:box[2]][inside] = (40, 30, 60)
    assert mouth_flat(replace(r, image=painted)) >= 0.9
    band = r.image.copy()
    rows = np.zeros_like(inside)
    ys = np.nonzero(inside)[0]
    rows[ys.min():ys.min() + (ys.max() - ys.min()) // 3] = True
    band[box[1]:box[3], box[0]:box[2]][inside & rows] = (200, 200, 200)
    assert 0.1 <= mouth_flat(replace(r, image=band)) <= 0.6
