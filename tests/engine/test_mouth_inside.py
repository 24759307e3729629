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


def _helen(name):
    from tests.conftest import shared_path

    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from engine.warping.synthesis import SynthesisSession

    folder = shared_path("data", "faces", "helen-test")
    shape, _ = load_shape(folder / f"{name}.pts", load_scheme("face78"))
    return SynthesisSession(read_image(folder / f"{name}.jpg"), shape)


SLIVER = "2973812451_1"  # helen-test: a smile showing only a sliver of its upper teeth (2–3 fragments segmented)


def _upper_row_share(s, r):
    """(columns of the opening's upper-row band, the share of them holding a tooth-bright pixel): the band is the
    upper 35 % of the opening below its upper lip over its middle 70 %; tooth-bright is lighter than the photo's lips
    by 10 CIELAB L and less saturated than them."""
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    box = seam.box(r.image.shape, 0)
    ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
    q = seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(float)).reshape(*ys.shape, 2)
    yu = np.interp(q[..., 0], seam.xs, seam.yu)
    yl = np.interp(q[..., 0], seam.xs, seam.yl)
    band = (seam.opening_mask(box) > 0.99) & (q[..., 1] - yu <= 0.35 * (yl - yu)) \
        & (np.abs(q[..., 0] - 0.5 * seam.length) <= 0.35 * seam.length)
    lips = to_lab(s.mouth.pixels, 255.0)[s.mouth.lip_mask()]
    lab = to_lab(r.image[box[1]:box[3], box[0]:box[2]].astype(np.float32), 255.0)
    bright = band & (lab[..., 0] > np.median(lips[:, 0]) + 10) \
        & (np.hypot(lab[..., 1], lab[..., 2]) < np.median(np.hypot(lips[:, 1], lips[:, 2])))
    col = np.rint(q[..., 0]).astype(int)
    columns = np.unique(col[band])
    return len(columns), len(np.unique(col[bright])) / max(len(columns), 1)


@pytest.mark.parametrize("expression, share", [("surprise", 0.8), ("happy", 0.5)])
def test_a_sliver_of_own_teeth_opens_onto_a_whole_upper_row(expression, share):
    """A face showing only fragments of its teeth: the opened mouth's upper-row band has tooth-bright pixels in most
    of its columns — not a few stray teeth in a dark cavity (before: 37 % of the columns at surprise, none at
    happy)."""
    s = _helen(SLIVER)
    r = s.render({expression: 1.0}, exact=True)
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    assert s.inside.kept_rows(seam) == (False, False)  # fragments: the exemplar's rows instead
    columns, got = _upper_row_share(s, r)
    assert columns > 20 and got >= share, (columns, got)


@pytest.mark.parametrize("strength", [1.0, 1.5])
def test_a_lip_coming_down_over_its_own_row_still_shows_upper_teeth(strength):
    """The smiling astronaut (fitted, taken as happy-extreme) at surprise: the upper lip comes down over her own
    (kept) row; the exemplar's row behind it then hangs from the lip, so the upper-row band shows teeth in most of its
    columns (before: 39 % and 26 %, a dark hole under a ragged edge of tips)."""
    from engine.files.imageio import read_image
    from engine.fitting.asm_fitting import fit_face
    from engine.warping.synthesis import SynthesisSession

    import resources

    image = read_image(resources.path("samples", "astronaut.png"))[..., :3]
    s = SynthesisSession(image, fit_face(image).shape, source="happy-extreme")
    r = s.render({"surprise": strength}, exact=True)
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    assert s.inside.kept_rows(seam)[0]
    columns, got = _upper_row_share(s, r)
    assert columns > 12 and got >= 0.6, (columns, got)


@pytest.mark.parametrize("name", ["30427236_2", "3213231361_1"])
def test_a_coherent_own_row_is_kept_rigid(name):
    """A face showing a whole upper row (across the mouth, several px high): at surprise the row is kept, and where
    it shows (3 px inside the opening, 1 px inside the row) the output is the photo's own pixels moved by the
    skull's rigid motion — sampled here bilinearly at the inverse motion (scipy), within OpenCV's fixed-point
    interpolation (2 grey levels)."""
    from scipy.ndimage import map_coordinates

    from engine.warping.mouth import skull_and_jaw

    s = _helen(name)
    r = s.render({"surprise": 1.0}, exact=True)
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    assert s.inside.kept_rows(seam)[0]
    skull, _ = skull_and_jaw(s.shape, r.target_shape, s.parts)
    box = seam.box(r.image.shape, 0)
    ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
    pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    back = (pts - skull.translation) @ skull.rotation  # the source point each output pixel shows (R⁻¹ = Rᵀ)
    m = s.mouth
    core = cv2.erode(m.seen_upper.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    bx, by = np.rint(back[:, 0] - m.box[0]).astype(int), np.rint(back[:, 1] - m.box[1]).astype(int)
    ok = (bx >= 0) & (by >= 0) & (bx < core.shape[1]) & (by < core.shape[0])
    on_row = np.zeros(len(pts), bool)
    on_row[ok] = core[by[ok], bx[ok]]
    deep = cv2.erode((seam.opening_mask(box) > 0.99).astype(np.uint8), np.ones((7, 7), np.uint8)).ravel() > 0
    sel = on_row & deep
    assert sel.sum() >= 40, sel.sum()
    photo = s.image.astype(float)
    want = np.stack([map_coordinates(photo[..., c], [back[sel, 1], back[sel, 0]], order=1) for c in range(3)], axis=1)
    got = r.image[box[1]:box[3], box[0]:box[2]].reshape(-1, 3)[sel].astype(float)
    assert np.abs(got - want).max() <= 2.0


@pytest.mark.parametrize("name", ["3213270807_4", "3059914145_1"])
def test_a_lip_lifting_off_its_own_teeth_shows_teeth_not_a_dark_band(name):
    """Smiles showing their upper row, at happy 1: the lip lifts above the (rigid) row; what the opening shows above
    the row (per column, above its moved top, 1 px inside the opening) is under 8 % darker than half the lips'
    lightness (before: 44 % and 39 %, a dark band with a ragged edge)."""
    from engine.warping.layers import warp_rigid
    from engine.warping.mouth import skull_and_jaw

    s = _helen(name)
    r = s.render({"happy": 1.0}, exact=True)
    seam = next(x for x in r.warp.seams if x.name == "mouth")
    skull, _ = skull_and_jaw(s.shape, r.target_shape, s.parts)
    box = seam.box(r.image.shape, 0)
    m = s.mouth
    mat = skull.inverse_affine(np.array(m.box[:2], float), np.array(box[:2], float))
    row = warp_rigid(m.seen_upper.astype(np.float32), mat, (box[2] - box[0], box[3] - box[1]), constant=True) > 0.5
    inside = cv2.erode((seam.opening_mask(box) > 0.99).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    above = np.zeros_like(inside)
    for c in np.flatnonzero(row.any(axis=0)):
        above[:np.flatnonzero(row[:, c]).min(), c] = True
    band = above & inside
    assert band.sum() > 150
    lab = to_lab(r.image[box[1]:box[3], box[0]:box[2]].astype(np.float32), 255.0)
    lips = to_lab(m.pixels, 255.0)[m.lip_mask()]
    dark = band & (lab[..., 0] < 0.5 * np.median(lips[:, 0]))
    assert dark.sum() < 0.08 * band.sum(), dark.sum() / band.sum()


def test_an_exemplars_teeth_take_the_photos_own_teeth_colour():
    """The exemplar prepared for a photo showing (some of) its teeth: the lit half of its teeth has the chroma of the
    lit half of the photo's own (a, b within 3 CIELAB units, measured here on the segmented teeth of both)."""
    s = _helen(SLIVER)
    inside = s.inside
    own = to_lab(s.mouth.pixels, 255.0)[s.mouth.seen_upper | s.mouth.seen_lower]
    own = own[own[:, 0] >= np.median(own[:, 0])].mean(axis=0)
    for k, ex in enumerate(inside.exemplars):
        p = inside.prepared(k)
        h, w = p.pixels.shape[:2]
        teeth = cv2.resize(ex.teeth, (w, h), interpolation=cv2.INTER_AREA) > 0.5
        lab = to_lab(p.pixels, 255.0)[teeth]
        lit = lab[lab[:, 0] >= np.median(lab[:, 0])].mean(axis=0)
        assert np.abs(lit[1:] - own[1:]).max() < 3.0, (ex.name, lit, own)


def test_the_gallery_is_analysed_only_when_an_opening_needs_it(closed_faces):
    """A render that opens no mouth (sad on a closed mouth) never analyses the gallery; the first opening does, once,
    and gets the same mouth as a session given the analysed exemplars up front."""
    from engine.warping.synthesis import SynthesisSession

    calls = []

    class Counting:
        def exemplars(self):
            calls.append(1)
            return default_gallery().exemplars()

    _, base = closed_faces[0]
    s = SynthesisSession(base.image, base.shape, gallery=Counting())
    s.render({"sad": 1.0})
    assert calls == []
    opened = s.render({"surprise": 1.0})
    assert calls == [1]
    s.render({"happy": 1.0})
    assert calls == [1]
    assert np.array_equal(opened.image, base.render({"surprise": 1.0}).image)


def _sweep_steps(s, expression, view=None, step=0.02, top=1.5):
    """The mean change (grey levels) of the inner mouth's pixels between consecutive strengths of a fine sweep:
    over the pixels inside both frames' openings (1 px in), for each pair where they share more than 20."""
    prev, steps = None, []
    for v in np.arange(0.0, top + 1e-9, step):
        r = s.render({expression: float(v)}, view=view) if view is not None else \
            s.render({expression: float(v)}, exact=True)
        mask = np.zeros(r.image.shape[:2], bool)
        seam = next((x for x in r.warp.seams if x.name == "mouth"), None)
        box = seam.box(r.image.shape, 0) if seam is not None and seam.area > 0.05 else None
        if box is not None:
            inside = cv2.erode((seam.opening_mask(box) > 0.99).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            mask[box[1]:box[3], box[0]:box[2]] = inside
        image = r.image.astype(np.float32)
        if prev is not None and (mask & prev[1]).sum() > 20:
            steps.append(float(np.abs(image - prev[0]).mean(axis=2)[mask & prev[1]].mean()))
        prev = (image, mask)
    return np.array(steps)


@pytest.mark.parametrize("expression", ["surprise", "happy"])
def test_with_a_fade_band_the_mouth_never_jumps_from_one_exemplar_to_another(closed_faces, expression, monkeypatch):
    """Along a fine sweep (0 → 1.5 in 0.02 steps; the opening grows through several exemplars') the inner mouth
    changes by a bounded amount from one strength to the next: no step over 8× the median step (before the
    cross-fade, one exemplar swapped for another between two strengths: surprise Biden 37×, the girl 26×; happy 25×,
    29×; now 6.8, 5.3; 3.5, 1.8). Biden is swept as a half-size preview shows it (what a slider drag shows), the
    girl at full size. The band is off by default (a mix of two differently shaped rows reads as a double exposure
    in a still); this checks the cross-fade does what it says when it is set."""
    from engine.warping import mouth_inside
    from engine.warping.synthesis import View

    monkeypatch.setattr(mouth_inside, "FADE_BAND", 0.45)

    for name, s in closed_faces:
        h, w = s.image.shape[:2]
        view = View((0, 0, w, h), 0.5) if name == "biden" else None
        steps = _sweep_steps(s, expression, view)
        assert len(steps) > 50, name
        assert steps.max() <= 8.0 * np.median(steps), (name, steps.max(), np.median(steps), int(steps.argmax()))


def test_mouth_seam_tells_a_hard_cut_from_a_soft_blend(closed_faces):
    """eval-synthesis's ``mouth_seam``: a new opening blended under the lips reads about as soft as the photo's own
    edges (0.5 … 1.5), the same render with its opening pasted hard (the inside's pixels set without any softening,
    from a bright copy: a step at the outline) reads sharper than the blended one."""
    from dataclasses import replace

    from engine.warping.synthesis_eval import mouth_seam

    for name, s in closed_faces:
        r = s.render({"surprise": 1.0}, exact=True)
        soft = mouth_seam(s, r)
        assert soft is not None and 0.5 <= soft <= 1.5, (name, soft)
        seam = next(x for x in r.warp.seams if x.name == "mouth")
        box = seam.box(r.image.shape, 0)
        inside = seam.opening_mask(box) > 0.5
        cut = r.image.copy()
        region = cut[box[1]:box[3], box[0]:box[2]]
        region[inside] = np.clip(region[inside].astype(int) + 80, 0, 255).astype(cut.dtype)
        hard = mouth_seam(s, replace(r, image=cut))
        assert hard is not None and hard > 1.2 * soft, (name, soft, hard)


def test_mouth_colour_is_the_matched_exemplars_distance_to_the_photo(closed_faces):
    """eval-synthesis's ``mouth_colour``: after matching, the exemplar's lips and skin lie closer to the photo's
    (CIELAB means) than they did before it (their own colours, measured here from the exemplar's photo), and within
    a few ΔE."""
    from engine.warping.synthesis_eval import mouth_colour

    for name, s in closed_faces:
        s.render({"surprise": 1.0}, exact=True)
        got = mouth_colour(s)
        m = s.mouth
        own = to_lab(m.pixels, 255.0)[m.lip_mask() | m.skin_mask()].mean(axis=0)
        before = sum(w * np.linalg.norm(np.vstack([s.inside.exemplars[k].lips_lab, s.inside.exemplars[k].skin_lab])
                                        .mean(axis=0) - own) for k, w in s.inside.last_blend)
        assert got is not None and got < 6.0 and got < before, (name, got, before)


def test_without_a_fade_band_one_exemplar_fills_the_opening(closed_faces):
    """The default (no band): the best exemplar alone, whatever the others' costs (a still never mixes two)."""
    from engine.warping.mouth_inside import blend_weights, costs

    for name, s in closed_faces:
        for expression in ("happy", "surprise"):
            for strength in (0.6, 1.0, 1.2):
                r = s.render({expression: strength}, exact=False)
                seams = [x for x in r.warp.seams if x.name == "mouth"]
                if not seams:
                    continue
                args = (seams[0], s.inside.face, s.inside.exemplars, s.inside.resolution)
                assert blend_weights(*args) == [(int(np.argmin(costs(*args))), 1.0)], (name, expression, strength)
