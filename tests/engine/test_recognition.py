"""Expression recognition: class means are recognised as their class at their strength, pose does not matter,
subsets of expressions work, CK+ people never seen are recognised better than by the nearest-mean baseline, and
`mien recognise` / `--from auto` end to end."""

import json

import numpy as np
import pytest

import resources
from engine.cli import main
from engine.constants import EXPRESSIONS
from engine.errors import MienError
from engine.expressions.expression import load_default_expression_model
from engine.expressions.recognition import Recogniser, recognise
from engine.shapes.shapes_io import read_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


@pytest.fixture(scope="module")
def model():
    return load_default_expression_model()


def _class_mean_shape(model, expression, scale=1.0, angle=0.0, shift=(0.0, 0.0)):
    """The model's mean shape of one expression (model frame), moved by a similarity into some image frame."""
    dev = model.deviations
    e = EXPRESSIONS.index(expression)
    x = (model.feature_mean + model.basis @ (dev.neutral_mean + dev.means[e])).reshape(-1, 2)
    c, s = np.cos(angle), np.sin(angle)
    return scale * x @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


@pytest.mark.parametrize("method", ["transfer", "hosvd", "nearest-mean"])
def test_class_means_are_recognised_as_their_class(model, method):
    rec = Recogniser(model, method, neutral_prior=1.0)  # equal priors: the likelihoods alone decide
    right = [rec.recognise(_class_mean_shape(model, e)).expression == e for e in EXPRESSIONS]
    assert sum(right) >= (13 if method != "hosvd" else 11), dict(zip(EXPRESSIONS, right))
    # The default prior (neutral weighed 2:1) only ever moves an answer to neutral.
    prior = Recogniser(model, method)
    for e, ok in zip(EXPRESSIONS, right):
        if ok:
            assert prior.recognise(_class_mean_shape(model, e)).expression in (e, "neutral")


def test_strength_follows_the_intensity(model):
    rec = Recogniser(model, neutral_prior=1.0)
    for base in ("happy", "surprise", "sad"):
        moderate = rec.recognise(_class_mean_shape(model, f"{base}-moderate"))
        extreme = rec.recognise(_class_mean_shape(model, f"{base}-extreme"))
        assert moderate.base == extreme.base == base
        assert moderate.strength == pytest.approx(0.5, abs=0.12) and extreme.strength == pytest.approx(1.0, abs=0.12)
    assert rec.recognise(_class_mean_shape(model, "neutral")).strength == 0.0


def test_pose_does_not_change_the_answer(model):
    rec = Recogniser(model)
    shape = read_landmarks(EINSTEIN_PTS)
    a = rec.recognise(shape)
    c, s = np.cos(0.4), np.sin(0.4)
    b = rec.recognise(2.7 * shape @ np.array([[c, s], [-s, c]]) + [300.0, -40.0])
    assert a.expression == b.expression and a.strength == b.strength
    assert a.confidence == pytest.approx(b.confidence, abs=1e-6)
    assert sum(a.probabilities.values()) == pytest.approx(1.0)


def test_a_subset_of_expressions(model):
    rec = Recogniser(model, expressions=["neutral", "happy-moderate", "happy-extreme"])
    found = rec.recognise(_class_mean_shape(model, "surprise-extreme"))
    assert set(found.probabilities) == {"neutral", "happy-moderate", "happy-extreme"}
    assert rec.recognise(_class_mean_shape(model, "happy-extreme")).expression == "happy-extreme"
    with pytest.raises(MienError, match="no expression grumpy"):
        Recogniser(model, expressions=["neutral", "grumpy"])
    with pytest.raises(MienError, match="unknown recognition method"):
        Recogniser(model, "magic")


def test_unseen_ckplus_people_beat_the_baseline(ckplus):
    """Two person folds (each trained on the other half): the model's classifier against nearest-mean."""
    from engine.shapes.dataset import Dataset
    from engine.expressions.recognition_eval import evaluate

    ds = Dataset.open(ckplus, "face78")
    tensor, observed, people = ds.shape_tensor()
    res = evaluate(tensor, observed, ds.scheme, people, folds=2, methods=("transfer", "nearest-mean"))
    t, nm = res["methods"]["transfer"], res["methods"]["nearest-mean"]
    assert res["n_shapes"] == int(observed.sum())
    assert t["accuracy_7"] > nm["accuracy_7"] + 0.05 and t["accuracy_13"] > nm["accuracy_13"]
    assert t["accuracy_7"] > 0.6 and t["accuracy_13"] > 3 * res["chance_13"]
    assert t["confidence_when_right_7"] > t["confidence_when_wrong_7"]  # the confidence means something
    assert t["strength_mae"] < 0.3


def test_recognise_cli(tmp_path, capsys, model):
    folder = tmp_path / "faces"
    (folder / "p1").mkdir(parents=True)
    happy = _class_mean_shape(model, "happy-extreme", scale=3.0, shift=(200, 200))
    lines = ["version: 1", "n_points: 78", "{"] + [f"{x:.3f} {y:.3f}" for x, y in happy] + ["}"]
    (folder / "p1" / "smile.pts").write_text("\n".join(lines) + "\n")
    (folder / "p1" / "broken.pts").write_text("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n")
    assert main(["recognise", str(folder), "--json"]) == 1  # one file broken: said, the rest recognised
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["file"].split("/")[-1] for r in rows] == ["broken.pts", "smile.pts"]
    assert "error" in rows[0]
    assert rows[1]["expression"] == "happy-extreme" and rows[1]["base"] == "happy" and 0.8 <= rows[1]["strength"] <= 1.2
    assert set(rows[1]) == {"file", "expression", "base", "strength", "confidence", "expression_confidence"}
    assert main(["recognise", str(folder / "p1" / "broken.pts")]) == 2  # a single bad file: one line, exit 2
    assert capsys.readouterr().err.count("\n") == 1


def test_synth_from_auto_is_synth_from_the_recognised_expression(tmp_path, capsys):
    """On a photo, --from auto reads the face and its landmarks together and synthesises from what it took."""
    from engine.expressions.expression import load_default_expression_model
    from engine.expressions.fusion import Fusion
    from engine.files.imageio import read_image

    model = load_default_expression_model()
    found = Fusion(Recogniser(model)).recognise(read_image(EINSTEIN), read_landmarks(EINSTEIN_PTS))
    taken, why = found.taken()
    common = [str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--expression", "sad", "--fast"]
    assert main(["synth", *common, "-o", str(tmp_path / "auto.png")]) == 0
    assert f"taken as {taken} ({why}" in capsys.readouterr().err
    assert main(["synth", *common, "--from", taken, "-o", str(tmp_path / "given.png")]) == 0
    assert (tmp_path / "auto.png").read_bytes() == (tmp_path / "given.png").read_bytes()


def test_a_model_trained_on_a_subset_recognises_that_subset(ckplus):
    """The model's own list of expressions (schemes' subsets): classes, probabilities and strengths follow it."""
    from engine.shapes.dataset import Dataset
    from engine.expressions.expression import ExpressionModel

    ds = Dataset.open(ckplus, "face78")
    tensor, observed, _ = ds.shape_tensor()
    subset = ["neutral", "happy-moderate", "happy-extreme", "surprise-moderate", "surprise-extreme"]
    cols = [EXPRESSIONS.index(e) for e in subset]
    model = ExpressionModel.from_tensor(tensor[1:, cols], observed[1:, cols], "face78", expressions=subset,
                                        regularisation=3.0, deviation_scales=(1.0,))
    rec = Recogniser(model)
    assert rec.expressions == tuple(subset)
    happy = rec.recognise(tensor[0, EXPRESSIONS.index("happy-extreme")])  # person 0 was held out
    assert happy.expression == "happy-extreme" and set(happy.probabilities) == set(subset)
    assert 0.7 <= happy.strength <= 1.3
