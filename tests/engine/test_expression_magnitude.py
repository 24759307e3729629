"""How large the synthesised expression is, against real data: held-out CK+ people's own displacements, and what
the PDM clamp leaves of the model's displacement on helen-test faces (issue 19: the judge reads shape)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine.expressions.expression import load_default_expression_model
from engine.expressions.expression_eval import evaluate, magnitude_summary
from engine.shapes.dataset import Dataset, labelled_images
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape

ROOT = Path(__file__).resolve().parents[2]
BASES = ("happy", "sad", "angry", "fear", "disgust", "surprise")


@pytest.fixture(scope="module")
def held_out():
    """:func:`evaluate`'s magnitude figures on CK+, 4 folds by person (each fold's model trained without them)."""
    from tests.conftest import shared_path

    return evaluate(Dataset.open(shared_path("data", "ckplus-expressions"), "face78"), folds=4)["magnitude"]


def test_magnitude_summary_reads_a_known_gain(rng):
    """Real displacements 1.3 times the synthesised ones (plus a spread orthogonal to them, per pair): the truth's
    gain onto the synthesis is 1.3, and so is the gain that minimises the error."""
    s = rng.normal(size=(40, 10, 2))
    spread = rng.normal(size=s.shape)
    spread -= ((spread * s).sum(axis=(1, 2)) / (s * s).sum(axis=(1, 2)))[:, None, None] * s  # orthogonal per pair
    r = 1.3 * s + 0.2 * spread
    out = magnitude_summary({"happy-extreme": (s, r)}, {"all": np.arange(10), "first": np.arange(3)})["happy-extreme"]
    assert out["n"] == 40 and abs(out["gain"] - 1.3) < 1e-12
    assert abs(out["best_gain"] - 1.3) <= 0.02
    assert out["rms_ratio"] < 1 / 1.3  # the spread makes the truth larger still
    assert out["nme_at_gain"]["1.25"] < out["nme_at_gain"]["1"]
    exact = magnitude_summary({"e": (s, 1.3 * s)}, {"all": np.arange(10)})["e"]
    np.testing.assert_allclose(exact["nme_at_gain"]["1"], 0.3 * np.linalg.norm(s, axis=-1).mean())
    assert exact["best_gain"] == 1.3 and abs(exact["rms_ratio"] - 1 / 1.3) < 1e-12


def test_held_out_people_move_as_far_as_the_synthesis_along_it(held_out):
    """Along its own direction the synthesised displacement (transfer, from neutral) is about as large as held-out
    people's real one — the least-squares gain of the truth onto it is about 1, never much above (no shrinkage to
    undo) — and a larger synthesis (gain 1.25) is further from the truth, for every extreme expression."""
    extremes = [e for e in held_out if e.endswith("-extreme")]
    assert len(extremes) == 6
    for e in extremes:
        row = held_out[e]
        assert 0.7 < row["gain"] < 1.1, (e, row["gain"])
        assert row["nme_at_gain"]["1.25"] > row["nme_at_gain"]["1"], e
        assert row["best_gain"] <= 1.05, e
        for region, r in row["regions"].items():  # where a region moves, it moves as far as real faces do
            if r["moves"] > 0.04:
                assert 0.85 < r["gain"] < 1.1, (e, region, r)


def test_the_clamp_leaves_strength_one_as_the_model_predicts_it_on_ckplus_faces():
    from tests.conftest import shared_path

    ds = Dataset.open(shared_path("data", "ckplus-expressions"), "face78")
    model = load_default_expression_model()
    for person in ds.labelled_people[:20]:
        shape, _ = ds.load_shape(person, "neutral")
        for b in BASES:
            for st in (0.5, 1.0):
                np.testing.assert_allclose(model.target_shape(shape, "neutral", {b: st}),
                                           model.target_shape(shape, "neutral", {b: st}, clamp=False), atol=1e-9)


def test_the_clamp_keeps_the_expression_on_helen_test_faces():
    """On helen-test's neutral faces (no expression model saw them) the PDM's box alone cut part of the model's
    displacement (the faces' identity lies near CK+'s edge in some modes): the clamp keeps every expression at
    strength 1 as the model predicts it, and still bounds the exaggeration at 1.5 — within the box widened to the
    source's and the strength-1 targets' own parameters, exactly where it moves a parameter."""
    from engine.warping.judge_eval import read_photo_labels
    from tests.conftest import shared_path

    folder = shared_path("data", "faces", "helen-test")
    labels = read_photo_labels(ROOT / "tests" / "data" / "helen-test-expressions.tsv")
    items = [it for it in labelled_images(folder) if labels.get(it.name) == "neutral"][:30]
    model = load_default_expression_model()
    pdm, scheme = model.pdm, load_scheme("face78")
    box_cut, bounded = 0, 0
    for it in items:
        shape = model.scheme.complete_shape(load_shape(it.landmarks, scheme)[0])
        eye = np.linalg.norm(shape[36] - shape[45])
        src_b = pdm.tangent_params(shape)
        ones = []
        for b in BASES:
            free = model.target_shape(shape, "neutral", {b: 1.0}, clamp=False)
            np.testing.assert_allclose(model.target_shape(shape, "neutral", {b: 1.0}), free, atol=1e-9)
            ones.append(pdm.tangent_params(free))
            # What the box alone (widened to the source only) would have made of it:
            boxed = pdm.clamp_shape(free, limits=pdm.limits(at_least=src_b))
            box_cut += np.linalg.norm(boxed - free, axis=1).max() > 0.01 * eye
        for b, one in zip(BASES, ones):
            wild = pdm.tangent_params(model.target_shape(shape, "neutral", {b: 1.5}, clamp=False))
            got = pdm.tangent_params(model.target_shape(shape, "neutral", {b: 1.5}))
            lim = np.maximum(3 * np.sqrt(pdm.eigenvalues), np.maximum(np.abs(src_b), np.abs(one)))
            np.testing.assert_allclose(got, np.clip(wild, -lim, lim), atol=1e-6 * lim.max())
            bounded += (np.abs(wild) > lim).any()
    assert box_cut >= 0.2 * len(items) * len(BASES), box_cut  # the premise: the box alone did cut expressions
    assert bounded > 0  # and the clamp still acts on exaggerations


def test_strength_zero_is_the_identity_on_helen_test_faces():
    from tests.conftest import shared_path

    folder = shared_path("data", "faces", "helen-test")
    model = load_default_expression_model()
    scheme = load_scheme("face78")
    for it in labelled_images(folder)[:20]:
        shape = model.scheme.complete_shape(load_shape(it.landmarks, scheme)[0])
        for b in BASES:
            np.testing.assert_allclose(model.target_shape(shape, "neutral", {b: 0.0}), shape, atol=1e-6)
