import json

import numpy as np
import pytest

from engine.constants import EXPRESSIONS
from engine.shapes.dataset import Dataset
from engine.errors import DatasetError
from engine.shapes.shapes_io import write_landmarks
from tests.faces import face68


def write_person(root, person, expressions, rng):
    for e in expressions:
        write_landmarks(root / person / f"{e}.pts", face68(rng))


def test_scan_lists_people_and_problems(tmp_path, rng):
    write_person(tmp_path, "A", ["neutral", "happy-extreme"], rng)
    write_person(tmp_path, "B", ["neutral", "grumpy"], rng)
    ds = Dataset.open(tmp_path)
    assert ds.people == ["A", "B"]
    assert ds.expressions_of("A") == ["neutral", "happy-extreme"]
    assert any("grumpy" in p for p in ds.problems)
    tensor, observed, people = ds.shape_tensor()
    assert tensor.shape == (2, 13, 78, 2)
    assert observed.sum() == 3 and np.isnan(tensor[~observed]).all()


def test_dataset_json_path_outside_is_refused(tmp_path):
    (tmp_path / "dataset.json").write_text(json.dumps(
        {"entries": [{"person": "A", "expression": "neutral", "landmarks": "../../etc/passwd"}]}))
    with pytest.raises(DatasetError, match="outside"):
        Dataset.open(tmp_path)


def test_incomplete_dataset_not_trainable(tmp_path, rng):
    write_person(tmp_path, "A", ["neutral"], rng)
    with pytest.raises(DatasetError, match="at least 2"):
        Dataset.open(tmp_path).check_trainable()
    write_person(tmp_path, "B", ["neutral"], rng)
    with pytest.raises(DatasetError, match="only neutral shapes"):
        Dataset.open(tmp_path).check_trainable()
    write_person(tmp_path, "C", ["happy-extreme"], rng)  # any subset with neutral and one more expression trains
    ds = Dataset.open(tmp_path)
    ds.check_trainable()
    assert ds.present_expressions() == ["neutral", "happy-extreme"]
    write_person(tmp_path, "B", ["happy-extreme"], rng)
    for p in ("A", "B"):
        (tmp_path / p / "neutral.pts").unlink()
    with pytest.raises(DatasetError, match="no neutral shapes"):
        Dataset.open(tmp_path).check_trainable()


def test_ckplus_layout(ckplus):
    ds = Dataset.open(ckplus)
    assert len(ds.people) == 52
    assert len(ds.expressions_of("S011")) == len(EXPRESSIONS)
    assert sum(1 for _ in ds.samples) == 420
    ds.check_trainable()


def test_people_with_photos_only_are_left_out_of_training(tmp_path, rng):
    """A person folder holding a photo and no landmarks (not labelled yet) made training fail with NaN in the HOSVD."""
    write_person(tmp_path, "A", ["neutral"], rng)
    (tmp_path / "B").mkdir()
    (tmp_path / "B" / "neutral.jpg").write_bytes(b"")
    ds = Dataset.open(tmp_path)
    assert ds.people == ["A", "B"] and ds.labelled_people == ["A"]
    tensor, observed, people = ds.shape_tensor()
    assert people == ["A"] and tensor.shape[0] == 1 and observed.all(axis=1).tolist() == [False]
    with pytest.raises(DatasetError, match="1 person with landmarks"):
        ds.check_trainable()
