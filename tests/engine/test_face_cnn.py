"""The bundled appearance-based expression CNNs: crops, probabilities, and what they read on real faces."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest

import resources
from engine.errors import ModelError
from engine.expressions.face_cnn import BUNDLED, CLASSES, ExpressionCNN
from engine.fitting.detect import detect_faces_yunet

LABELS = Path(__file__).resolve().parents[1] / "data" / "helen-test-expressions.tsv"


def read_labels() -> list[tuple[str, str]]:
    """(photo file name, expression) of the by-eye labelled helen-test faces."""
    rows = [line for line in LABELS.read_text().splitlines() if line and not line.startswith("#")]
    return [(r["photo"], r["expression"]) for r in csv.DictReader(rows, delimiter="\t")]


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_networks_give_probabilities(name):
    cnn = ExpressionCNN.bundled(name)
    crops = np.random.default_rng(0).uniform(0, 255, (3, cnn.side, cnn.side))
    p = cnn.predict_crops(crops)
    assert p.shape == (3, len(CLASSES))
    assert np.allclose(p.sum(axis=1), 1.0) and (p >= 0).all()
    # a batch gives what each crop gives alone
    assert np.allclose(cnn.predict_crops(crops[1]), p[1], atol=1e-6)
    assert ExpressionCNN.bundled(name) is cnn  # loaded once


def test_crop_is_the_resized_square_around_the_box():
    cnn = ExpressionCNN.bundled("fer")
    img = np.zeros((200, 300), np.uint8)
    img[50:150, 100:200] = 200  # the box's square, bright
    crop = cnn.crop(img, (100, 50, 100, 100))
    assert crop.shape == (cnn.side, cnn.side) and crop.dtype == np.float32
    assert np.allclose(crop, 200)
    # a box wider than tall is squared about its centre: the bright square fills the middle rows fully
    wide = cnn.crop(img, (100, 75, 100, 50))
    assert np.allclose(wide, 200)
    # half the square outside the photo repeats the border (the dark left column), never wraps
    edge = cnn.crop(img, (-50, 50, 100, 100))
    assert np.allclose(edge, 0)
    colour = cnn.crop(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), (100, 50, 100, 100))
    assert np.allclose(colour, 200)


@pytest.mark.parametrize("box", [(0, 0, 0, 10), (np.nan, 0, 10, 10), (500, 500, 10, 10)])
def test_crop_refuses_bad_boxes(box):
    with pytest.raises(ValueError):
        ExpressionCNN.bundled("fer").crop(np.zeros((100, 100), np.uint8), box)


def test_unknown_or_missing_network_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="no bundled expression CNN"):
        ExpressionCNN.bundled("nope")
    with pytest.raises(ModelError, match="missing"):
        ExpressionCNN("x", tmp_path / "absent.onnx", 48)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not an onnx file")
    with pytest.raises(ModelError, match="cannot load"):
        ExpressionCNN("x", junk, 48)


def test_licences_travel_with_the_networks():
    assert "MIT License" in resources.path("models", "FER_LICENSE.txt").read_text()
    assert "MIT License" in resources.path("models", "judge", "PYEMOTION_LICENSE.txt").read_text()


@pytest.mark.parametrize("name, happy, neutral", [("fer", 0.85, 0.6), ("judge", 0.75, 0.62)])
def test_networks_read_real_smiles_and_neutral_faces(helen_test, name, happy, neutral):
    """On the by-eye labelled helen-test faces, cropped by YuNet's box, each network reads clear smiles and clear
    neutral faces far above chance (1/7): a wrong conversion (weight layout, padding, normalisation) reads noise.
    Measured when converted (happy / neutral read as such): fer 0.93 / 0.68, judge 0.84 / 0.72."""
    cnn = ExpressionCNN.bundled(name)
    right = {"happy": [], "neutral": []}
    for photo, label in read_labels():
        if label not in right:
            continue
        img = cv2.imread(str(helen_test / photo))
        faces = detect_faces_yunet(img)
        assert faces, photo
        centre = np.array(img.shape[1::-1]) / 2.0
        face = min(faces, key=lambda d: np.linalg.norm(d.centre - centre))  # the crop's own face: its centre
        right[label].append(CLASSES[int(np.argmax(cnn.predict(img, face.box)))] == label)
    assert len(right["happy"]) >= 100 and len(right["neutral"]) >= 60
    assert np.mean(right["happy"]) >= happy
    assert np.mean(right["neutral"]) >= neutral
