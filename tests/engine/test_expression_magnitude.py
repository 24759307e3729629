"""How large the synthesised expression is, against real data: held-out CK+ people's own displacements, and what
the PDM clamp leaves of the model's displacement on helen-test faces (issue 19: the judge reads shape)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from engine.constants import EXPRESSIONS
from engine.expressions.expression import ExpressionModel, load_default_expression_model
from engine.expressions.expression_eval import _load, person_folds
from engine.expressions.expression_training import alignment_points
from engine.shapes.dataset import Dataset, labelled_images
from engine.shapes.procrustes import align_batch
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape

ROOT = Path(__file__).resolve().parents[2]
BASES = ("happy", "sad", "angry", "fear", "disgust", "surprise")


@pytest.fixture(scope="module")
def held_out(request):
    """Per base expression, (synthesised, real) displacements from neutral of CK+ people held out of 4 folds by
    person, in eye distances: the synthesis clamped (default) and unclamped, the truth aligned onto the neutral
    shape on the stable points as synthesis aligns its target."""
    from tests.conftest import shared_path

    ds = Dataset.open(shared_path("data", "ckplus-expressions"), "face78")
    data = _load(ds)
    T, O = data.tensor, data.observed
    idx = alignment_points(ds.scheme)
    folds = person_folds(len(T), 4)
    out = {b: ([], [], []) for b in BASES}
    for f in range(4):
        keep = folds != f
        known = O[keep].any(axis=0)
        model = ExpressionModel.from_tensor(T[keep][:, known], O[keep][:, known], ds.scheme,
                                            expressions=[e for e, k in zip(EXPRESSIONS, known) if k])
        for p in np.flatnonzero(~keep & O[:, 0]):
            src = T[p, 0]
            eye = np.linalg.norm(src[36] - src[45])
            for b in BASES:
                e = EXPRESSIONS.index(f"{b}-extreme")
                if O[p, e]:
                    real = align_batch(T[p, e][None], src[None], idx)[0] - src
                    out[b][0].append((model.target_shape(src, "neutral", {b: 1.0}) - src) / eye)
                    out[b][1].append((model.target_shape(src, "neutral", {b: 1.0}, clamp=False) - src) / eye)
                    out[b][2].append(real / eye)
    return {b: tuple(np.asarray(v)[:, :68] for v in vals) for b, vals in out.items()}  # the 68 observed points


def test_held_out_people_move_as_far_as_the_synthesis_along_it(held_out):
    """Along its own direction the synthesised displacement is as large as held-out people's real one: the
    least-squares gain of the truth onto it is about 1 (no shrinkage to undo), and a larger synthesis (a gain of
    1.25) is further from the truth than the synthesis itself, for every expression."""
    for b, (synth, _, real) in held_out.items():
        gain = (synth * real).sum() / (synth * synth).sum()
        assert 0.7 < gain < 1.1, (b, gain)
        err = {g: np.linalg.norm(g * synth - real, axis=-1).mean() for g in (1.0, 1.25)}
        assert err[1.25] > err[1.0], (b, err)


def test_the_clamp_leaves_strength_one_as_the_model_predicts_it_on_held_out_people(held_out):
    for b, (synth, unclamped, _) in held_out.items():
        np.testing.assert_allclose(synth, unclamped, atol=1e-12, err_msg=b)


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
