"""Expression models over the expressions a data set has, carrying their scheme: a 22-point, three-expression data
set in its own point order (AR22, built from CK+ shapes in a tmp folder), mixing 22- and 68-point files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.cli import main
from engine.constants import EXPRESSIONS
from engine.shapes.dataset import Dataset
from engine.errors import MienError, ModelError
from engine.expressions.expression import ExpressionModel
from engine.expressions.expression_eval import evaluate
from engine.files.model_io import load_model, save_model
from engine.shapes.scheme import bundled_schemes
from engine.shapes.shapes_io import load_shape, read_landmarks, write_landmarks
from tests.faces import AR22_EXPRESSIONS, AR22_ORDER, face68, write_ar22_dataset

import resources

EINSTEIN = resources.path("samples", "einstein.jpg")


@pytest.fixture(scope="module")
def ar22(ckplus_module, tmp_path_factory):
    root = tmp_path_factory.mktemp("ar22")
    assert write_ar22_dataset(ckplus_module, root) > 40
    return root


@pytest.fixture(scope="module")
def ckplus_module():
    from tests.conftest import shared_path

    return shared_path("data", "ckplus-expressions")


@pytest.fixture(scope="module")
def ar22_model(ar22, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "ar22.npz"
    assert main(["train-expressions", str(ar22), "-o", str(path)]) == 0
    return path


def test_the_model_knows_its_expressions_and_carries_its_scheme(ar22_model):
    assert "ar22" not in bundled_schemes()
    model = ExpressionModel.load(ar22_model)  # loads although no such scheme is bundled
    assert model.expressions == AR22_EXPRESSIONS and model.bases == ("happy", "angry")
    assert model.scheme.name == "ar22" and model.n_points == 22
    assert model.intensities("happy") == ("extreme",) and model.intensities("sad") == ()
    assert model.imputed.shape == (len(model.people), 3) and model.offsets.shape[0] == 3
    meta, _ = load_model(ar22_model, "expression")
    assert meta["expressions"] == list(AR22_EXPRESSIONS) and meta["scheme_definition"]["names"][0] == \
        "left_eye_outer_corner"  # face22's point 15 comes first in AR22


def test_synthesis_offers_what_the_model_knows_and_refuses_the_rest(ar22_model, ar22):
    model = ExpressionModel.load(ar22_model)
    person = sorted(p for p in ar22.iterdir() if p.is_dir())[0]
    shape, _ = load_shape(person / "neutral.pts", model.scheme)
    full = model.target_shape(shape, "neutral", {"happy": 1.0})
    half = model.target_shape(shape, "neutral", {"happy": 0.5}, clamp=False)
    # Only the extreme smile is known: strength is linear through neutral (0) and extreme (1), up to the final
    # alignment back onto the source's stable points.
    np.testing.assert_allclose(model._blend_weights([{"happy": 0.5}, {"angry": 1.5}]), [[0, 0.5, 0], [0, 0, 1.5]])
    np.testing.assert_allclose(half - shape, 0.5 * (model.target_shape(shape, "neutral", {"happy": 1.0}, clamp=False)
                                                    - shape), atol=0.05)
    np.testing.assert_allclose(model.target_shape(shape, "neutral", {"happy": 0.0}), shape, atol=1e-8)
    assert np.abs(full - shape).max() > 1.0  # a smile moves the mouth corners by pixels
    assert model.rebuild(shape, "neutral", "transfer").shape == (3, 22, 2)
    with pytest.raises(MienError, match="knows no 'sad' expression; it knows: happy, angry"):
        model.target_shape(shape, "neutral", {"sad": 1.0})
    with pytest.raises(MienError, match="knows no source expression 'fear-extreme'.*neutral, happy-extreme"):
        model.target_shape(shape, "fear-extreme", {"happy": 1.0})


def test_margins_on_the_22_point_set(ar22):
    """As on CK+: transfer beats mean-delta from any expression and ties it from neutral (10 folds by person)."""
    ds = Dataset.open(ar22)
    assert ds.scheme.name == "ar22" and ds.present_expressions() == list(AR22_EXPRESSIONS)
    result = evaluate(ds)
    n, a = result["from_neutral"], result["from_any"]
    assert result["n_pairs"]["from_any"] > 150 and result["unmeasured"] == [] and result["unmeasured_pairs"] == 0
    assert abs(n["transfer"] - n["mean_delta"]) < 0.02 * n["mean_delta"], n  # a tie from neutral
    assert a["transfer"] < 0.97 * a["mean_delta"], a
    assert n["transfer"] < 0.75 * n["none"] and a["paper"] < a["none"], (n, a)
    assert set(result["per_expression"]["sad-extreme"]["from_any"].values()) == {None}  # nobody shows it


def test_synth_cli_with_the_22_point_model(ar22_model, ar22, tmp_path, capsys):
    """--landmarks in the model's own order, 68-point landmarks, --fit (face78 ASM, then derived): each writes a
    photo and landmarks in the input's scheme where it maps back; an unknown expression writes nothing."""
    rng = np.random.default_rng(5)
    p68 = read_landmarks(resources.path("samples", "einstein.pts"))
    model = ExpressionModel.load(ar22_model)
    p22 = model.scheme.derive_from(p68, "ibug68")[0]
    write_landmarks(tmp_path / "e22.pts", p22)
    args = ["synth", str(EINSTEIN), "--model", str(ar22_model), "--from", "neutral", "--expression", "angry"]
    assert main(args + ["--landmarks", str(tmp_path / "e22.pts"), "-o", str(tmp_path / "a.png"),
                        "--save-landmarks", str(tmp_path / "a.pts")]) == 0
    out22 = read_landmarks(tmp_path / "a.pts")
    assert out22.shape == (22, 2) and 0.5 < np.abs(out22 - p22).max() < 40
    assert main(args + ["--landmarks", str(resources.path("samples", "einstein.pts")), "-o", str(tmp_path / "b.png"),
                        "--save-landmarks", str(tmp_path / "b.ljson")]) == 0
    assert "do not map back" in capsys.readouterr().err  # 22 points cannot become the input's 68
    np.testing.assert_allclose(read_landmarks(tmp_path / "b.ljson"), out22, atol=1e-3)
    assert main(args + ["--fit", "-o", str(tmp_path / "c.png"), "--save-landmarks", str(tmp_path / "c.pts")]) == 0
    assert read_landmarks(tmp_path / "c.pts").shape == (22, 2)
    for bad, says in ((["--expression", "sad"], "knows no 'sad'"), (["--expression", "happy-moderate"],
                                                                    "no happy-moderate shapes"),
                      (["--from", "surprise-extreme"], "knows no --from expression")):
        capsys.readouterr()
        assert main(args + ["--landmarks", str(tmp_path / "e22.pts"), "-o", str(tmp_path / "x.png"),
                            "--save-landmarks", str(tmp_path / "x.pts")] + bad) == 2
        assert says in capsys.readouterr().err
        assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.pts").exists()
    del rng


def test_face78_model_answers_a_68_point_input_in_68_points_for_every_format(tmp_path):
    p68 = read_landmarks(resources.path("samples", "einstein.pts"))
    for ext in (".pts", ".ljson", ".csv"):
        assert main(["synth", str(EINSTEIN), "--landmarks", str(resources.path("samples", "einstein.pts")), "--from",
                     "neutral", "-o", str(tmp_path / "o.png"), "--save-landmarks", str(tmp_path / f"o{ext}")]) == 0
        out = read_landmarks(tmp_path / f"o{ext}")
        assert out.shape == (68, 2) and np.abs(out - p68).max() > 0.5, ext


def test_old_model_files_load_or_say_to_retrain(tmp_path, ar22_model):
    """A file from before models carried their scheme: it loads where its scheme is bundled, else it is refused
    with a message that says what to do."""
    meta, arrays = load_model(ar22_model, "expression")
    kind = meta.pop("kind")
    for k in ("format", "format_version"):
        meta.pop(k)
    old = {k: v for k, v in meta.items() if k != "scheme_definition"}
    save_model(tmp_path / "old.npz", kind, old, arrays)
    with pytest.raises(ModelError, match="older expression model.*'ar22'.*retrain it with `mien train-expressions`"):
        ExpressionModel.load(tmp_path / "old.npz")
    bad = {**meta, "scheme_definition": {**meta["scheme_definition"], "names": ["a"] * 22}}
    save_model(tmp_path / "bad.npz", kind, bad, arrays)
    with pytest.raises(ModelError, match="scheme is unusable"):
        ExpressionModel.load(tmp_path / "bad.npz")


def test_subsets_train_from_arrays_in_any_column_order(rng):
    """Two expressions given out of canonical order: the model sorts them (and its columns with them)."""
    from engine.shapes.scheme import load_scheme

    s = load_scheme("ibug68")
    faces = np.stack([[face68(rng), face68(rng) + [0.0, 3.0]] for _ in range(6)])  # column 0: surprise-extreme
    faces[:, 0, [55, 56, 57, 58, 59, 65, 66, 67], 1] += 6.0  # the "surprise" shapes drop the lower lip
    obs = np.ones((6, 2), bool)
    model = ExpressionModel.from_tensor(faces, obs, s, expressions=["surprise-extreme", "neutral"], regularisation=1.0)
    assert model.expressions == ("neutral", "surprise-extreme")
    moved = model.target_shape(faces[0, 1], "neutral", {"surprise": 1.0})
    assert (moved[57, 1] - moved[51, 1]) > (faces[0, 1, 57, 1] - faces[0, 1, 51, 1]) + 3  # the mouth opens
    with pytest.raises(Exception, match="neutral and at least one other"):
        ExpressionModel.from_tensor(faces[:, :1], obs[:, :1], s, expressions=["neutral"])
    with pytest.raises(Exception, match="nobody shows surprise-extreme"):
        ExpressionModel.from_tensor(faces, np.c_[np.zeros(6, bool), obs[:, 1]], s,
                                    expressions=["surprise-extreme", "neutral"])
    assert len(EXPRESSIONS) == 13 and AR22_ORDER[0] == 15
