"""Recognition on ordinary photos: the face's appearance fused with its shape, measured on helen faces labelled by
eye (calibrated on helen-train's labels, measured on helen-test's), and ``--from auto`` that never hurts."""

from __future__ import annotations

import json
import shutil
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.cli import main
from engine.expressions.expression import load_default_expression_model
from engine.expressions.face_cnn import CLASSES, ExpressionCNN
from engine.expressions.fusion import (APPEARANCE_WEIGHT, CLASS_BIAS, SHAPE_WEIGHT, Fusion, aligned_crop,
                                       base_probabilities, fit_fusion, five_points)
from engine.expressions.recognition import Recogniser
from engine.expressions.recognition_eval import SURE, read_photo_labels, summarise_photos
from engine.files.imageio import read_image
from engine.shapes.shapes_io import read_landmarks
from engine.workflows.workflow import resolve_source

DATA = Path(__file__).resolve().parents[1] / "data"
TRAIN_LABELS = DATA / "helen-train-expressions.tsv"
TEST_LABELS = DATA / "helen-test-expressions.tsv"


@lru_cache(maxsize=None)
def _fusion() -> Fusion:
    return Fusion(Recogniser(load_default_expression_model()))


@lru_cache(maxsize=None)
def _read(folder: str, labels: str):
    """(labels, appearance probabilities, shape recognitions, fused recognitions) of a labelled folder, read with
    the manual .pts landmarks beside each photo (no fitting: fast, and the landmarks are not what is tested)."""
    fusion = _fusion()
    truth, app, shapes, fused = [], [], [], []
    for name, label in read_photo_labels(labels).items():
        photo = Path(folder) / name
        image, shape = read_image(photo), read_landmarks(photo.with_suffix(".pts"))
        a = fusion.appearance(image, shape)
        shape = fusion.shape_to_read(shape)
        s = fusion.recogniser.recognise(shape)
        truth.append(label)
        app.append(a)
        shapes.append(s)
        fused.append(fusion.combine(a, s, shape))
    return truth, np.array(app), shapes, fused


def test_the_crop_is_roll_and_scale_normalised(helen_test):
    """The same face turned 25° and shown at 1.6× gives the same crop (up to resampling): the crop follows the
    landmarks, so a tilted head is seen upright by the CNN."""
    cnn = ExpressionCNN.bundled("fer")
    photo = helen_test / "2978322154_1.jpg"
    image, shape = cv2.imread(str(photo)), read_landmarks(photo.with_suffix(".pts"))
    h, w = image.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 25.0, 1.6)
    m[:, 2] += (0.3 * w, 0.3 * h)
    big = cv2.warpAffine(image, m, (int(w * 2.2), int(h * 2.2)), flags=cv2.INTER_CUBIC)
    turned = shape @ m[:, :2].T + m[:, 2]
    a, b = aligned_crop(cnn, image, shape), aligned_crop(cnn, big, turned)
    inner = (slice(8, -8), slice(8, -8))  # the border may differ (what lay outside each photo)
    assert np.abs(a[inner] - b[inner]).mean() < 6.0  # grey levels of 255
    assert np.abs(a[inner] - np.roll(a, 6, axis=1)[inner]).mean() > 3 * np.abs(a[inner] - b[inner]).mean()
    # the five points land where the template says (the eyes level)
    p = five_points(shape)
    assert p.shape == (5, 2) and p[0, 0] < p[1, 0] and p[3, 0] < p[4, 0] and p[2, 1] < p[3, 1]


def test_the_calibration_is_what_helen_train_gives(helen_train):
    """The bundled weights are reproduced by fitting on the helen-train labels (never helen-test's)."""
    truth, app, shapes, _ = _read(str(helen_train), str(TRAIN_LABELS))
    p = fit_fusion(app, np.array([base_probabilities(s) for s in shapes]), truth)
    assert p.appearance_weight == pytest.approx(APPEARANCE_WEIGHT, abs=0.02)
    assert p.shape_weight == pytest.approx(SHAPE_WEIGHT, abs=0.02)
    for c, v in CLASS_BIAS.items():
        assert p.bias[c] == pytest.approx(v, abs=0.05)


def test_clear_smiles_and_neutral_faces_are_recognised_on_helen_test(helen_test):
    """On the by-eye labelled helen-test faces (never calibrated on): ≥ 85 % right on smiles and on neutral faces,
    no wrong answer with confidence ≥ 0.8, and better than either reader alone. Measured at commit: happy 96.0 %,
    neutral 95.8 % (appearance alone 94.7 / 69.5 %, shape alone, frontalised, 75.3 / 81.1 %), 0 wrong at ≥ 0.8."""
    truth, _, _, fused = _read(str(helen_test), str(TEST_LABELS))
    s = summarise_photos(truth, fused)
    pc = s["per_class"]
    assert pc["happy"]["n"] == 150 and pc["neutral"]["n"] == 95
    assert pc["happy"]["fused"] >= 0.85 and pc["neutral"]["fused"] >= 0.85
    assert s["wrong_sure"] == 0
    for c in ("happy", "neutral"):
        assert pc[c]["fused"] >= max(pc[c]["appearance"], pc[c]["shape"]) - 0.02
    assert s["mean_confidence_right"] > s["mean_confidence_wrong"] + 0.15  # the confidence means something
    wrong = [r.confidence for r, t in zip(fused, truth) if r.base != t]
    assert max(wrong) < SURE


def test_auto_never_takes_an_expression_off_a_neutral_helen_face(helen_test):
    """Every helen-test face labelled neutral is taken as neutral by --from auto, so synthesis from it is synthesis
    from neutral (checked end to end on a few below)."""
    truth, _, _, fused = _read(str(helen_test), str(TEST_LABELS))
    taken = {r.taken()[0] for r, t in zip(fused, truth) if t == "neutral"}
    assert taken == {"neutral"}
    smiles = [r.taken()[0].startswith("happy") for r, t in zip(fused, truth) if t == "happy"]
    assert np.mean(smiles) >= 0.8  # and it is not neutral by default: most smiles are taken as smiles


def test_synth_from_auto_is_synth_from_neutral_on_neutral_photos(helen_test, tmp_path, capsys):
    names = [n for n, e in read_photo_labels(TEST_LABELS).items() if e == "neutral"][:4]
    model = load_default_expression_model()
    for name in names:
        photo = helen_test / name
        pts = photo.with_suffix(".pts")
        assert resolve_source("auto", read_landmarks(pts), model, read_image(photo))[0] == "neutral"
        common = [str(photo), "--landmarks", str(pts), "--expression", "happy", "--fast"]
        assert main(["synth", *common, "-o", str(tmp_path / "auto.png")]) == 0
        assert main(["synth", *common, "--from", "neutral", "-o", str(tmp_path / "neutral.png")]) == 0
        assert (tmp_path / "auto.png").read_bytes() == (tmp_path / "neutral.png").read_bytes(), name
    capsys.readouterr()
    assert main(["synth", *common, "-o", str(tmp_path / "auto.png"), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["source"] == "neutral" and record["recognition"]["auto"] == "neutral"
    assert {"appearance", "shape", "strength", "confidence"} <= set(record["recognition"])


def test_biden_reads_neutral_whatever_his_shape_says():
    """Biden's official portrait, neutral with the mouth closed, landmarks fitted: the shape alone read anger
    (issue 20); with his face's appearance it is neutral, and --from auto takes it as such."""
    from engine.workflows.workflow import load_photo
    from tests.conftest import shared_path

    model = load_default_expression_model()
    photo = load_photo(shared_path("samples", "biden.jpg"), model.scheme, landmarks="fit")
    found = _fusion().recognise(photo.image, photo.shape)
    assert found.base == "neutral" and found.appearance_base == "neutral"
    assert resolve_source("auto", photo.shape, model, photo.image)[0] == "neutral"


def test_recognise_json_reports_both_readings(helen_test, tmp_path, capsys):
    for name in ("2978322154_1.jpg", "2978322154_2.jpg"):  # a smile and a neutral face of one photo
        shutil.copy(helen_test / name, tmp_path / name)
        shutil.copy((helen_test / name).with_suffix(".pts"), (tmp_path / name).with_suffix(".pts"))
    assert main(["recognise", str(tmp_path), "--json"]) == 0
    rows = {Path(r["file"]).name: r for r in map(json.loads, capsys.readouterr().out.splitlines())}
    smile, calm = rows["2978322154_1.jpg"], rows["2978322154_2.jpg"]
    assert smile["base"] == "happy" and smile["auto"].startswith("happy") and smile["strength"] > 0.2
    assert calm["base"] == "neutral" and calm["auto"] == "neutral" and calm["strength"] == 0
    for r in (smile, calm):
        assert set(r) >= {"expression", "base", "strength", "confidence", "auto", "auto_reason", "appearance",
                          "shape", "probabilities"}
        assert set(r["appearance"]["probabilities"]) == set(CLASSES)
        assert abs(sum(r["probabilities"].values()) - 1) < 0.01
        assert r["confidence"] == pytest.approx(r["probabilities"][r["base"]], abs=0.002) or r["confidence"] <= 0.79


def test_eval_recognition_on_labelled_photos(helen_test, tmp_path, capsys):
    labels = tmp_path / "labels.tsv"
    chosen = list(read_photo_labels(TEST_LABELS).items())[:6]
    labels.write_text("# a few\nphoto\texpression\n" + "".join(f"{n}\t{e}\n" for n, e in chosen)
                      + "missing.jpg\tneutral\n")
    assert main(["eval-recognition", "--photos", str(helen_test), "--labels", str(labels), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["n_photos"] == 6 and out["failed"] == ["missing.jpg"] and "missing.jpg" in captured.err
    assert sum(v["n"] for v in out["per_class"].values()) == 6
    # the same figures the library gives on the same photos
    truth, _, _, fused = _read(str(helen_test), str(TEST_LABELS))
    assert out["accuracy"] == pytest.approx(np.mean([r.base == t for r, t in zip(fused[:6], truth[:6])]))
    assert main(["eval-recognition", "--photos", str(helen_test)]) == 2  # --labels missing: one line
    assert "--labels" in capsys.readouterr().err
    bad = tmp_path / "bad.tsv"
    bad.write_text("photo\texpression\nx.jpg\tsmug\n")
    assert main(["eval-recognition", "--photos", str(helen_test), "--labels", str(bad)]) == 2
    assert "smug" in capsys.readouterr().err


def test_recognise_says_which_face_it_read_when_there_are_several(helen_test, tmp_path, capsys):
    """Two helen-test faces side by side, no landmarks: fitted, and the output names the face read."""
    a = cv2.imread(str(helen_test / "2978322154_1.jpg"))
    b = cv2.imread(str(helen_test / "2985256877_1.jpg"))
    h = max(a.shape[0], b.shape[0])
    pad = lambda im: cv2.copyMakeBorder(im, 0, h - im.shape[0], 0, 0, cv2.BORDER_REPLICATE)  # noqa: E731
    cv2.imwrite(str(tmp_path / "two.png"), np.hstack([pad(a), pad(b)]))
    assert main(["recognise", str(tmp_path / "two.png"), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["face"]["faces"] == 2
    x, y, w, hh = row["face"]["box"]
    assert w > 40 and hh > 40 and (x + w <= a.shape[1] + 5 or x >= a.shape[1] - 5)  # on one face, not across both
    assert main(["recognise", str(tmp_path / "two.png")]) == 0
    assert "one of 2 found" in capsys.readouterr().out


def test_a_model_without_ibug_points_is_not_fused():
    """A face22 model cannot place the crop (no eye corners, nose tip, mouth corners of iBUG's): the fusion says so
    in one line, and ``supports`` (which resolve_source and recognise ask first) tells it apart."""
    from engine.expressions.fusion import supports
    from engine.errors import MienError

    class Face22:
        scheme = "face22"

    assert supports(load_default_expression_model()) and not supports(Face22())
    with pytest.raises(MienError, match="iBUG-68 or face78"):
        Fusion(type("R", (), {"model": Face22()})())


def test_the_fixed_design_on_faces_labelled_after_it(helen_train):
    """helen-train faces labelled by eye only after the design was fixed (never fitted on,
    ``tests/data/helen-check-expressions.tsv``): smiles and neutral faces still ≥ 85 % right, and --from auto takes
    an expression off that is not there on at most 2 of the 201. Measured at commit: happy 94.2 %, neutral 94.6 %,
    3 wrong answers at confidence ≥ 0.8 (two slight smiles read neutral, a neutral face read angry by both readers),
    2 photos auto takes as showing an expression they do not show (that angry one, a sneer taken as anger)."""
    truth, _, _, fused = _read(str(helen_train), str(DATA / "helen-check-expressions.tsv"))
    s = summarise_photos(truth, fused)
    assert s["n_photos"] == 201
    assert s["per_class"]["happy"]["fused"] >= 0.85 and s["per_class"]["neutral"]["fused"] >= 0.85
    assert s["auto_wrong_expression"] <= 2 and s["wrong_sure"] <= 4
    train = set(read_photo_labels(TRAIN_LABELS))
    assert not train & set(read_photo_labels(DATA / "helen-check-expressions.tsv"))  # disjoint from the fitting set
