"""Skin detail (folds from the expression's compression) and the independent judge in eval-synthesis."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from engine.errors import DatasetError, MienError
from engine.warping.skin_detail import (GAIN, MAX_SHADE, MIN_COMPRESSION, Fold, apply_detail, check_detail, folds,
                                        light_direction, shade_map)
from tests.conftest import shared_path

LABELS = Path(__file__).resolve().parents[1] / "data" / "helen-test-expressions.tsv"
FACE = "2975463532_1"  # a helen-test face labelled neutral


def _helen(name: str = FACE):
    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    folder = shared_path("data", "faces", "helen-test")
    shape, _ = load_shape(folder / f"{name}.pts", load_scheme("face78"))
    return read_image(folder / f"{name}.jpg"), shape


def _about(shape: np.ndarray, factor: float) -> np.ndarray:
    c = shape.mean(axis=0)
    return c + factor * (shape - c)


@pytest.fixture(scope="module")
def face():
    return _helen()


@pytest.fixture(scope="module")
def shape78(face):
    return face[1]


def test_no_move_no_fold_and_stretch_no_fold(shape78):
    assert folds(shape78, shape78) == []
    # the whole face stretched by 10 %: every span longer, nothing compressed — no shade; the folds across which
    # it stretches (nasolabial, brow furrows) relax by RELAX_GAIN × (1 − 1/1.1 − MIN_COMPRESSION), the forehead's
    # lines (measured against the nose's root, scale-free) not at all
    from engine.warping.skin_detail import RELAX_GAIN

    stretched = folds(shape78, _about(shape78, 1.1))
    assert stretched and all(f.shade.max() == 0 for f in stretched)
    assert {f.kind for f in stretched} == {"nasolabial", "glabella"}
    glabella = max(f.relax.max() for f in stretched if f.kind == "glabella")
    assert glabella == pytest.approx(RELAX_GAIN * (1 - 1 / 1.1 - MIN_COMPRESSION), rel=0.03)
    # another scheme or detail 0: nothing
    assert folds(shape78[:68], shape78[:68] * 0.9) == []
    assert folds(shape78, _about(shape78, 0.9), detail=0.0) == []


def test_uniform_compression_gives_the_hand_computed_depth(shape78):
    # every span shrinks by 0.9: compression 1/0.9 − 1 across every fold; the lip-rise share is past LIP_RISE_FREE
    c = 1 / 0.9 - 1
    out = folds(shape78, _about(shape78, 0.9))
    glabella = [f for f in out if f.kind == "glabella"]
    assert len(glabella) == 2
    expected = min(GAIN["glabella"] * (c - MIN_COMPRESSION), MAX_SHADE)
    assert max(f.shade.max() for f in glabella) == pytest.approx(expected, rel=0.03)  # the profile's peak ≈ 1
    # detail scales the depth linearly below the cap
    half = folds(shape78, _about(shape78, 0.9), detail=0.5)
    g_half = [f for f in half if f.kind == "glabella"]
    assert np.allclose(g_half[0].shade * 2, glabella[0].shade)


def test_brows_lifting_line_the_forehead_lowering_shadows_the_lids(shape78):
    up = shape78.copy()
    up[17:27, 1] -= 6.0
    kinds = {f.kind for f in folds(shape78, up)}
    assert "forehead" in kinds and "brow_shadow" not in kinds
    down = shape78.copy()
    down[17:27, 1] += 4.0
    lowered = folds(shape78, down)
    assert "brow_shadow" in {f.kind for f in lowered}
    # the forehead stretches as the brows come down: its lines relax, none is drawn
    forehead = [f for f in lowered if f.kind == "forehead"]
    assert forehead and all(f.shade.max() == 0 and f.relax.max() > 0 for f in forehead)
    # the forehead lines sit above the target's brows: each point above the brow point nearest it
    e = np.linalg.norm(up[45] - up[36])
    for f in (f for f in folds(shape78, up) if f.kind == "forehead"):
        brow = up[17:27]
        nearest = brow[np.argmin(np.linalg.norm(f.path[:, None] - brow[None], axis=2), axis=1)]
        assert (nearest[:, 1] - f.path[:, 1] > 0.08 * e).all()


def test_shade_map_peak_is_the_folds_shade():
    from engine.warping.skin_detail import Fold

    path = np.column_stack([np.linspace(20, 80, 30), np.full(30, 50.0)])
    f = Fold("glabella", path, np.full(30, 0.2), 2.0)
    m = shade_map([f], (0, 0, 100, 100))
    assert m.max() == pytest.approx(0.2, rel=0.05)
    assert m[50, 50] == pytest.approx(0.2, rel=0.05)
    assert abs(m[60, 50]) < 1e-3  # 5 sigma off the line: nothing
    assert m[:, :10].max() == 0.0  # beyond the path's ends and its blur


def test_shade_map_depth_and_width_do_not_depend_on_direction_or_size():
    """A straight fold peaks at its shade and falls off as a Gaussian of its width across it, drawn in any direction,
    narrow (full resolution) or wide (on a coarser grid)."""
    for width in (2.0, 12.0, 20.0):
        for angle in (0.0, 30.0, 45.0, 80.0):
            d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
            path = 200.3 + np.linspace(-100, 100, 30)[:, None] * d
            m = shade_map([Fold("brow_shadow", path, np.full(30, 0.2), width)], (0, 0, 400, 400))
            across = np.array([-d[1], d[0]])
            for k, expected in ((0, 1.0), (1, np.exp(-0.5)), (2, np.exp(-2.0))):
                x, y = np.rint(np.array([200.3, 200.3]) + k * width * across).astype(int)
                assert m[y, x] == pytest.approx(0.2 * expected, abs=0.2 * 0.03 + 0.2 * (1 - np.exp(-0.5 / width ** 2)))


def test_apply_detail_darkens_the_luma_only(rng):
    """The shade takes its share of the skin's light from every channel alike: the chroma (the channels'
    differences) stays, so a fold reads as deeper skin, not grey; the grain stays; nothing else changes."""
    grain = np.clip(rng.normal(140, 12, (100, 100, 3)) + [-30, 0, 35], 1, 254).astype(np.uint8)  # warm skin
    path = np.column_stack([np.linspace(20, 80, 30), np.full(30, 50.0)])
    f = Fold("glabella", path, np.full(30, 0.25), 3.0)
    out = grain.copy()
    apply_detail(out, [f])
    shade = shade_map([f], (0, 0, 100, 100))
    diff = out.astype(int) - grain.astype(int)
    assert (np.ptp(diff, axis=2) <= 1).all()  # the same from B, G and R, rounding aside
    assert (diff[np.abs(shade) < 1e-6] == 0).all()
    luma = grain.astype(float) @ [0.114, 0.587, 0.299]
    core = shade > 0.95 * shade.max()
    assert -diff[core].mean() == pytest.approx(0.25 * luma[core].mean(), rel=0.1)
    # the grain is still there at its own amplitude (the shade is smooth, the texture added back unchanged)
    lum_out = out.astype(float) @ [0.114, 0.587, 0.299]
    assert (lum_out[core] - luma[core]).std() < 0.25 * luma[core].std()


def test_light_direction_points_to_the_brighter_side(shape78):
    """A face lit from one side (its luma rising across the image that way) has its light from that side; an evenly
    lit one none."""
    h, w = 400, 400
    s = shape78 - shape78.mean(axis=0) + [w / 2, h / 2]
    flat = np.full((h, w, 3), 128, np.uint8)
    assert np.linalg.norm(light_direction(flat, s)) < 1e-6
    ramp = np.clip(60 + np.arange(w)[None, :, None] * 0.4 + np.zeros((h, 1, 3)), 0, 255).astype(np.uint8)
    d = light_direction(ramp, s)
    assert d[0] > 0.05 and abs(d[1]) < 0.3 * d[0]
    assert light_direction(ramp[:, ::-1].copy(), s)[0] < -0.05
    assert np.linalg.norm(light_direction(ramp, s[:68])) == 0.0  # another scheme: none


def test_the_bulge_catches_the_light_on_its_side(shape78):
    lowered = shape78.copy()
    lowered[17:27] += [0.0, 4.0]  # the brows come down and together: furrows with bulges out to each side
    lowered[17:22] += [3.0, 0.0]
    lowered[22:27] -= [3.0, 0.0]
    lit = {f.kind + str(np.sign(f.bulge[0])): f.lit for f in folds(shape78, lowered, light=np.array([0.3, 0.0]))
           if f.kind == "glabella"}
    assert lit["glabella1.0"] > 1.2 and lit["glabella-1.0"] < 0.8
    assert all(f.lit == 1.0 for f in folds(shape78, lowered))


def test_check_detail():
    assert check_detail(0) == 0.0 and check_detail("1.5") == 1.5
    for bad in (-0.1, 3.5, float("nan"), "x"):
        with pytest.raises(MienError, match="--detail"):
            check_detail(bad)


@pytest.fixture(scope="module")
def renders(face):
    from engine.warping.synthesis import SynthesisSession

    image, shape = face
    with_detail = SynthesisSession(image, shape, detail=1.0)
    without = SynthesisSession(image, shape, detail=0.0)
    return image, with_detail, without


@pytest.mark.parametrize("expression", ["angry", "surprise"])
def test_detail_only_changes_the_folds(renders, expression):
    """With detail the output is the warp alone but for its folds (drawn or relaxed): equal elsewhere, and never
    changed beyond the face."""
    from engine.warping.synthesis_eval import outside_change

    image, with_detail, without = renders
    a = with_detail.render({expression: 1.0}, exact=True)
    b = without.render({expression: 1.0}, exact=True)
    assert np.array_equal(a.target_shape, b.target_shape)
    fl = folds(with_detail.shape, a.target_shape, 1.0)
    assert fl, "the expression compresses some skin"
    box = (0, 0, image.shape[1], image.shape[0])
    # Any shade at all can round a pixel by one level (angry on this face: 7.6e-7 changed one pixel by 1).
    touched = (np.abs(shade_map(fl, box)) > 0) | (shade_map(fl, box, relax=True) > 0)
    assert touched.mean() < 0.5  # the folds' area, not the whole photo
    diff = np.abs(a.image.astype(int) - b.image.astype(int)).max(axis=2)
    assert diff.max() > 3  # the folds show
    assert (diff[~touched] == 0).all()  # nothing but the folds (drawn or relaxed) changed
    assert outside_change(a, image) == 0.0


def test_strength_zero_is_the_photo(renders):
    image, with_detail, _ = renders
    for e in ("angry", "disgust", "surprise"):
        assert np.array_equal(with_detail.render({e: 0.0}, exact=True).image, image)


def test_preview_shows_the_folds_of_the_export(renders):
    """The fast preview gets the same folds (the same depth at the same landmarks) as the export."""
    _, with_detail, without = renders
    fast = with_detail.render({"angry": 1.0}, exact=False)
    plain = without.render({"angry": 1.0}, exact=False)
    exact = with_detail.render({"angry": 1.0}, exact=True)
    assert [f.kind for f in folds(with_detail.shape, fast.target_shape)] == \
        [f.kind for f in folds(with_detail.shape, exact.target_shape)]
    assert np.abs(fast.image.astype(int) - plain.image.astype(int)).max() > 3


def test_judge_table_shares():
    from engine.warping.judge_eval import judge_table
    from engine.warping.synthesis_eval import RenderScore

    def score(name, expr, judged, source):
        return RenderScore(name, expr, 1.0, 1, 1, False, 1, 1, 0, None, None, None, 0, 1, judged, source)

    scores = [score("a", "angry", "angry", "neutral"), score("b", "angry", "sad", "angry"),
              score("c", "angry", None, "neutral"), score("a", "sad", "sad", "neutral"),
              score("b", "sad", "neutral", "angry"), score("c", "sad", "neutral", "neutral")]
    t = judge_table(scores)
    assert t["angry@1"] == {"read": 0.5, "n": 2, "sources": 0.5}  # c's output found no face
    assert t["sad@1"]["read"] == pytest.approx(1 / 3) and t["sad@1"]["sources"] == 0.0
    assert t["sources"]["angry"] == pytest.approx(1 / 3) and t["sources"]["neutral"] == pytest.approx(2 / 3)
    assert t["sources"]["n"] == 3


def test_read_photo_labels(tmp_path):
    from engine.warping.judge_eval import read_photo_labels

    labels = read_photo_labels(LABELS)
    raw = [ln.split("\t") for ln in LABELS.read_text().splitlines()[1:] if ln and not ln.startswith("#")]
    assert len(labels) == len(raw) - 1  # less the header
    assert labels[FACE] == "neutral"
    bad = tmp_path / "bad.tsv"
    bad.write_text("name\tlabel\nx\ty\n")
    with pytest.raises(DatasetError, match="columns"):
        read_photo_labels(bad)
    with pytest.raises(DatasetError, match="cannot read"):
        read_photo_labels(tmp_path / "missing.tsv")


def test_judge_reads_the_real_photo(face):
    from engine.warping.judge_eval import judge_reading, judged_class

    image, shape = face
    p = judge_reading(image, shape)
    assert p is not None and p.shape == (7,) and p.sum() == pytest.approx(1.0)
    assert judged_class(p) is not None and judged_class(None) is None
    # landmarks far from any face: no reading
    assert judge_reading(image, shape * 0.05) is None


def test_eval_synthesis_judge_cli(capsys, tmp_path):
    import shutil

    from engine.cli import main

    folder = shared_path("data", "faces", "helen-test")
    for ext in ("jpg", "pts"):
        shutil.copy(folder / f"{FACE}.{ext}", tmp_path / f"{FACE}.{ext}")
        shutil.copy(folder / f"296814969_3.{ext}", tmp_path / f"296814969_3.{ext}")  # labelled happy: left out
    code = main(["eval-synthesis", str(tmp_path), "--judge", "--labels", str(LABELS), "--expressions", "surprise",
                 "--strengths", "1", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["photos"] == 1
    j = out["judge"]
    assert j["surprise@1"]["n"] == 1 and j["sources"]["n"] == 1
    assert 0.0 <= j["surprise@1"]["read"] <= 1.0


@pytest.fixture(scope="module")
def happy_render(face):
    from engine.warping.synthesis import SynthesisSession

    image, shape = face
    return SynthesisSession(image, shape, detail=0.0).render({"happy": 1.0}, exact=True)


def _other_face():
    return _helen("296961468_1")


def test_ratio_image_of_a_pair_with_itself_changes_nothing(face, happy_render):
    from engine.warping.face_parts import FaceParts
    from engine.shapes.scheme import load_scheme
    from engine.warping.ratio_image import transfer

    ref, ref_shape = _other_face()
    parts = FaceParts.from_scheme(load_scheme("face78"))
    before = happy_render.image.copy()
    transfer(happy_render, ref, ref_shape, ref, ref_shape, parts, 1.0)
    assert np.array_equal(happy_render.image, before)


def test_ratio_image_changes_only_the_face_and_scales_with_strength(face, happy_render):
    from dataclasses import replace

    from engine.shapes.scheme import load_scheme
    from engine.warping.face_parts import FaceParts
    from engine.warping.ratio_image import transfer

    import cv2

    other, other_shape = _other_face()
    parts = FaceParts.from_scheme(load_scheme("face78"))
    # a "reference" pair: the other face neutral, and the same photo darkened across its cheeks (a fold it shows)
    expressive = other.copy()
    e = np.linalg.norm(other_shape[45] - other_shape[36])
    c = other_shape[[2, 31, 48]].mean(axis=0)
    cv2.line(expressive, tuple(np.rint(c - [0, 0.15 * e]).astype(int)), tuple(np.rint(c + [0, 0.15 * e]).astype(int)),
             (60, 60, 60), 2)
    zero = replace(happy_render, image=happy_render.image.copy())
    transfer(zero, expressive, other_shape, other, other_shape, parts, 0.0)
    assert np.array_equal(zero.image, happy_render.image)
    out = {}
    for s in (0.5, 1.0):
        r = replace(happy_render, image=happy_render.image.copy())
        transfer(r, expressive, other_shape, other, other_shape, parts, s)
        out[s] = r.image.astype(float) - happy_render.image.astype(float)
    changed = np.abs(out[1.0]).max(axis=2) > 0
    assert changed.any()
    # only within the target's hull
    hull = np.zeros(changed.shape, np.uint8)
    cv2.fillPoly(hull, [cv2.convexHull(np.rint(happy_render.target_shape).astype(np.int32))], 1)
    assert not (changed & (hull == 0)).any()
    # the darkening sits on the face's right cheek (image left), where the line was drawn on the reference
    t = happy_render.target_shape
    ys, xs = np.nonzero(out[1.0].mean(axis=2) < -3)
    assert len(xs) and np.median(xs) < t[30, 0]
    # half the strength, about half the change (ratio ** strength)
    big = np.abs(out[1.0]) > 6
    assert np.median(out[0.5][big] / out[1.0][big]) == pytest.approx(0.5, abs=0.1)


def test_like_neutral_needs_two_photos(tmp_path, capsys):
    from engine.cli import main

    folder = shared_path("data", "faces", "helen-test")
    code = main(["synth", str(folder / f"{FACE}.jpg"), "--landmarks", str(folder / f"{FACE}.pts"),
                 "--like", str(folder / f"{FACE}.pts"), "--like-neutral", str(folder / "296961468_1.jpg"),
                 "-o", str(tmp_path / "o.png")])
    assert code == 2 and "--like-neutral" in capsys.readouterr().err
    assert not (tmp_path / "o.png").exists()


def test_like_neutral_cli(tmp_path):
    """--like-neutral carries the reference's ratio image (its landmarks beside each photo); --detail 0 gives the
    copy's warp alone, the same as --like without a neutral and no detail."""
    import cv2

    from engine.cli import main

    folder = shared_path("data", "faces", "helen-test")
    base = ["synth", str(folder / f"{FACE}.jpg"), "--landmarks", str(folder / f"{FACE}.pts"), "--from", "neutral",
            "--like", str(folder / "296814969_3.jpg")]  # a smiling face, its own neutral taken from another photo
    runs = {"plain": ["--detail", "0"], "ratio0": ["--like-neutral", str(folder / "296961468_1.jpg"), "--detail", "0"],
            "ratio": ["--like-neutral", str(folder / "296961468_1.jpg")]}
    images = {}
    for name, extra in runs.items():
        assert main(base + extra + ["-o", str(tmp_path / f"{name}.png")]) == 0
        images[name] = cv2.imread(str(tmp_path / f"{name}.png"))
    assert np.array_equal(images["plain"], images["ratio0"])
    assert np.abs(images["ratio"].astype(int) - images["plain"].astype(int)).max() > 2


def test_a_relaxing_fold_is_lifted_towards_its_surroundings(rng):
    """Where skin stretches across a fold the photo shows, its darkness is lifted by the relax share: the groove
    comes closer to its surroundings, the grain finer than it stays, nothing away from the path changes."""
    import cv2

    from engine.warping.skin_detail import Fold

    base = np.full((120, 120), 160.0)
    groove = base - 50 * np.exp(-((np.arange(120) - 60.0) ** 2) / (2 * 3.0 ** 2))[:, None]  # a dark row at y 60
    image = np.clip(groove + rng.normal(0, 4, groove.shape), 0, 255).astype(np.uint8)
    image = cv2.merge([image, image, image])
    path = np.column_stack([np.linspace(20, 100, 30), np.full(30, 60.0)])
    f = Fold("nasolabial", path, np.zeros(30), 3.0, None, np.full(30, 0.8))
    out = image.copy()
    apply_detail(out, [f])
    before = image[55:66, 40:80].astype(float).mean()
    after = out[55:66, 40:80].astype(float).mean()
    assert after - before > (160 - before) / 3  # the groove lifted a good part of the way towards 160
    assert after < 165
    assert np.array_equal(out[:30], image[:30])  # far from the path: untouched
    relax = shade_map([f], (0, 0, 120, 120), relax=True)
    assert relax.max() == pytest.approx(0.8, rel=0.05)
