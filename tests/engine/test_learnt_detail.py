"""Skin detail learnt from a dataset's photos (engine/warping/learnt_detail.py, engine/expressions/skin_ratios.py):
``mien train-expressions`` on a small person × expression set built in tmp from real photos — Biden's two portraits
as one person's neutral and happy, a helen face with a crease drawn on its cheek as another's, a third person
whose "sad" photo is their neutral one — its model file, and synthesis with it."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.errors import ModelError
from tests.conftest import shared_path

FACE = "2975463532_1"  # the photo synthesised (helen-test, neutral)
SYN = "296961468_1"  # the synthetic person: this photo, then the same with a crease drawn on its cheek
SAME = "2968784797_1"  # the person whose sad photo is their neutral photo


def _crease(image: np.ndarray, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The photo with a dark line down its right cheek (image left), and the line's two ends."""
    e = np.linalg.norm(shape[45] - shape[36])
    c = shape[[2, 31, 48]].mean(axis=0)
    ends = np.array([c - [0, 0.15 * e], c + [0, 0.15 * e]])
    out = image.copy()
    cv2.line(out, tuple(np.rint(ends[0]).astype(int)), tuple(np.rint(ends[1]).astype(int)), (60, 60, 60), 2)
    return out, ends


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The dataset (10 CK+ people with landmarks only, three with photos) and the model trained on it."""
    from engine.cli import main
    from engine.fitting.asm import load_default_asm
    from engine.fitting.asm_fitting import AsmFitter
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import write_landmarks

    root = tmp_path_factory.mktemp("grid")
    ds = root / "dataset"
    ck = shared_path("data", "ckplus-expressions")
    for person in sorted(p for p in ck.iterdir() if p.is_dir())[:10]:
        shutil.copytree(person, ds / person.name)
    fitter = AsmFitter(load_default_asm())
    samples = shared_path("samples")
    for expr, photo in (("neutral", samples / "biden.jpg"), ("happy-extreme", samples / "mouths" / "biden-smile.jpg")):
        (ds / "biden").mkdir(parents=True, exist_ok=True)
        image = cv2.imread(str(photo))
        cv2.imwrite(str(ds / "biden" / f"{expr}.png"), image)
        write_landmarks(ds / "biden" / f"{expr}.pts", fitter.fit(image).shape[:68], load_scheme("ibug68"))
    helen = shared_path("data", "faces", "helen-test")
    image = cv2.imread(str(helen / f"{SYN}.jpg"))
    from engine.shapes.shapes_io import load_shape

    shape, _ = load_shape(helen / f"{SYN}.pts", load_scheme("face78"))
    creased, ends = _crease(image, shape)
    (ds / "syn").mkdir()
    for expr, img in (("neutral", image), ("happy-extreme", creased)):
        cv2.imwrite(str(ds / "syn" / f"{expr}.png"), img)
        shutil.copy(helen / f"{SYN}.pts", ds / "syn" / f"{expr}.pts")
    (ds / "same").mkdir()
    for expr in ("neutral", "sad-extreme"):
        shutil.copy(helen / f"{SAME}.jpg", ds / "same" / f"{expr}.jpg")
        shutil.copy(helen / f"{SAME}.pts", ds / "same" / f"{expr}.pts")
    out = root / "model.npz"
    assert main(["train-expressions", str(ds), "-o", str(out), "--regularisation", "0.1"]) == 0
    return ds, out, shape, ends


@pytest.fixture(scope="module")
def model(trained):
    from engine.expressions.expression import ExpressionModel

    return ExpressionModel.load(trained[1])


def test_the_model_learns_each_expressions_mean_ratio(trained, model, capsys):
    """happy from two people (the geometric mean of each one's ratio, each taken as a reference's ratio is), sad
    from a pair of identical photos: exactly 1; the crease drawn on one person's cheek darkens the learnt happy
    ratio where the cheek lies in the model's frame."""
    from engine.files.imageio import read_image
    from engine.shapes.dataset import Dataset
    from engine.warping.learnt_detail import raster_shape
    from engine.warping.ratio_image import expression_ratio

    ds, _, shape, ends = trained
    skin = model.skin
    assert skin.expressions == ("happy-extreme", "sad-extreme") and skin.people == (2, 1)
    assert np.all(skin.ratio("sad-extreme") == 1.0)
    target, (w, h) = raster_shape(model)
    assert skin.ratios.shape == (2, h, w) and np.allclose(skin.shape, target)
    data = Dataset.open(ds)
    logs = []
    for person in ("biden", "syn"):
        n = data.samples[(person, "neutral")]
        e = data.samples[(person, "happy-extreme")]
        r, _ = expression_ratio(read_image(e.image), data.load_shape(person, "happy-extreme")[0],
                                read_image(n.image), data.load_shape(person, "neutral")[0], target, (0, 0, w, h))
        logs.append(np.log(r.astype(float)))
    assert np.allclose(skin.ratio("happy-extreme"), np.exp(np.mean(logs, axis=0)), atol=1e-5)
    # the crease, in the raster: the syn person's landmarks → the mean shape (a similarity is close enough here)
    from engine.shapes.procrustes import apply_similarity, similarity_params

    mid = apply_similarity(ends.mean(axis=0)[None], *similarity_params(shape, target))[0]
    x, y = np.rint(mid).astype(int)
    assert skin.ratio("happy-extreme")[y - 2:y + 3, x - 2:x + 3].min() < 0.97


def test_round_trip_and_models_without_it(trained, model, tmp_path):
    from engine.expressions.expression import ExpressionModel, load_default_expression_model

    again = tmp_path / "again.npz"
    model.save(again)
    back = ExpressionModel.load(again)
    assert back.skin.expressions == model.skin.expressions and back.skin.people == model.skin.people
    assert np.array_equal(back.skin.ratios, model.skin.ratios) and np.array_equal(back.skin.shape, model.skin.shape)
    bundled = load_default_expression_model()
    assert bundled.skin is None
    plain = tmp_path / "plain.npz"
    replace(model, skin=None).save(plain)
    with np.load(plain) as z:
        assert not any(k.startswith("skin") for k in z.files)
    assert ExpressionModel.load(plain).skin is None


def _rewrite(src: Path, dst: Path, meta_change=None, arrays_change=None) -> Path:
    import json

    from engine.files.model_io import META_KEY

    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop(META_KEY).tobytes().decode("utf-8"))
    if meta_change:
        meta_change(meta)
    if arrays_change:
        arrays_change(arrays)
    blob = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    np.savez_compressed(dst, **{META_KEY: blob}, **arrays)
    return dst


def test_a_foreign_or_corrupt_skin_block_is_one_clear_error(trained, tmp_path, capsys):
    from engine.cli import main
    from engine.expressions.expression import ExpressionModel

    src = trained[1]
    cases = {
        "version": (lambda m: m["skin_ratio"].update(version=7), None, "learnt skin detail of format version 7"),
        "shape": (None, lambda a: a.update(skin_ratio=a["skin_ratio"][:1]), "corrupt learnt skin detail"),
        "range": (None, lambda a: a.update(skin_ratio=a["skin_ratio"] * 3), "ratios outside 0.5 … 2"),
        "missing": (None, lambda a: a.pop("skin_ratio_shape"), "malformed learnt skin detail"),
        "expression": (lambda m: m["skin_ratio"].update(expressions=["happy-extreme", "neutral"]), None,
                       "the model does not know"),
    }
    helen = shared_path("data", "faces", "helen-test")
    for name, (meta, arrays, words) in cases.items():
        bad = _rewrite(src, tmp_path / f"{name}.npz", meta, arrays)
        with pytest.raises(ModelError, match=words):
            ExpressionModel.load(bad)
        code = main(["synth", str(helen / f"{FACE}.jpg"), "--landmarks", str(helen / f"{FACE}.pts"), "--model",
                     str(bad), "-o", str(tmp_path / "o.png")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code != 0 and len(err) == 1 and str(bad) in err[0] and not (tmp_path / "o.png").exists(), err


@pytest.fixture(scope="module")
def sessions(model):
    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from engine.warping.synthesis import SynthesisSession

    helen = shared_path("data", "faces", "helen-test")
    image = read_image(helen / f"{FACE}.jpg")
    shape, _ = load_shape(helen / f"{FACE}.pts", load_scheme("face78"))
    learnt = SynthesisSession(image, shape, model, source="neutral", detail=1.0)
    warp = SynthesisSession(image, shape, model, source="neutral", detail=0.0)
    folds = SynthesisSession(image, shape, replace(model, skin=None), source="neutral", detail=1.0)
    return image, learnt, warp, folds


def test_synthesis_uses_the_learnt_ratio_instead_of_the_folds(sessions):
    from engine.warping.synthesis_eval import outside_change

    image, learnt, warp, folds = sessions
    assert np.array_equal(learnt.render({"happy": 0.0}, exact=True).image, image)  # strength 0: the photo
    a = learnt.render({"happy": 1.0}, exact=True)
    b = warp.render({"happy": 1.0}, exact=True)
    c = folds.render({"happy": 1.0}, exact=True)
    assert np.array_equal(a.target_shape, b.target_shape)
    diff = np.abs(a.image.astype(int) - b.image.astype(int)).max(axis=2)
    assert diff.max() > 6 and not np.array_equal(a.image, c.image)
    hull = np.zeros(diff.shape, np.uint8)
    cv2.fillPoly(hull, [cv2.convexHull(np.rint(a.target_shape).astype(np.int32))], 1)
    assert not ((diff > 0) & (hull == 0)).any() and outside_change(a, image) == 0.0
    # the learnt sad ratio is exactly 1 (identical photos): it adds nothing (the same as a model that learnt happy
    # alone)
    from engine.expressions.skin_ratios import SkinRatios
    from engine.warping.synthesis import SynthesisSession

    skin = learnt.model.skin
    happy_only = replace(learnt.model, skin=SkinRatios(skin.expressions[:1], skin.ratios[:1], skin.shape,
                                                        skin.people[:1]))
    sad = learnt.render({"sad": 1.0}, exact=True)
    other = SynthesisSession(image, learnt.shape, happy_only, source="neutral", detail=1.0)
    assert np.array_equal(sad.image, other.render({"sad": 1.0}, exact=True).image)
    # angry (nothing learnt for it): none of the model's furrows, nearly the warp alone
    warp_angry = warp.render({"angry": 1.0}, exact=True).image.astype(int)
    assert np.abs(learnt.render({"angry": 1.0}, exact=True).image.astype(int) - warp_angry).max() <= 2
    assert np.abs(folds.render({"angry": 1.0}, exact=True).image.astype(int) - warp_angry).max() > 6
    # half the strength, about half the detail (the coefficient follows the movement)
    half = learnt.render({"happy": 0.5}, exact=True)
    half_warp = warp.render({"happy": 0.5}, exact=True)
    d1 = np.log((a.image.astype(float) + 1) / (b.image.astype(float) + 1))
    d5 = np.log((half.image.astype(float) + 1) / (half_warp.image.astype(float) + 1))
    assert np.abs(d5).sum() / np.abs(d1).sum() == pytest.approx(0.5, abs=0.15)


def test_the_split_of_the_movement(model, sessions):
    from engine.warping.learnt_detail import coefficients

    _, learnt, _, _ = sessions
    for strength in (0.5, 1.0):
        c = coefficients(model, learnt.shape, learnt.render({"happy": strength}, exact=True).target_shape)
        assert c["happy-extreme"] == pytest.approx(strength, abs=0.1)
    c = coefficients(model, learnt.shape, learnt.render({"surprise": 1.0}, exact=True).target_shape)
    assert abs(c["happy-extreme"]) < 0.1
    assert coefficients(model, learnt.shape, learnt.shape) == {"happy-extreme": 0.0, "sad-extreme": 0.0}


def test_preview_shows_the_learnt_detail_of_the_export(sessions):
    """The fast path and a preview's view (a region at a scale, as the GUI renders) show the export's detail."""
    from engine.warping.synthesis import View

    image, learnt, warp, _ = sessions
    h, w = image.shape[:2]
    exact = learnt.render({"happy": 1.0}, exact=True).image.astype(int)
    plain = warp.render({"happy": 1.0}, exact=True).image.astype(int)
    fast = learnt.render({"happy": 1.0}).image.astype(int)
    fast_plain = warp.render({"happy": 1.0}).image.astype(int)
    assert np.corrcoef((exact - plain).ravel(), (fast - fast_plain).ravel())[0, 1] > 0.98
    view = View((w // 4, h // 4, w, h), 1.0)  # the face's lower right, cut by the view's edge
    part = learnt.render({"happy": 1.0}, view=view).image.astype(int)
    part_plain = warp.render({"happy": 1.0}, view=view).image.astype(int)
    ref = (exact - plain)[h // 4:, w // 4:]
    assert np.corrcoef(ref.ravel(), (part - part_plain).ravel())[0, 1] > 0.98
