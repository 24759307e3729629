"""COCO keypoints writer/reader: hand-computed document for a tiny scheme, round trip, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.shapes.coco import CocoItem, coco_keypoints, read_coco, skeleton, write_coco
from engine.errors import ParseError, ShapeError
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.landmark_formats import format_ljson

TRIANGLE = LandmarkScheme.from_dict({
    "format": "mien-scheme", "format_version": 1, "name": "tri", "names": ["a", "b", "c", "d"],
    "contours": [{"name": "t", "indices": [0, 1, 2], "closed": True}, {"name": "s", "indices": [2, 3]}],
    "normalisation": [0, 1],
})


def test_hand_computed_document():
    shape = np.array([[1.0, 2.0], [5.0, 2.0], [np.nan, np.nan], [3.0, 8.0]])
    doc = coco_keypoints([CocoItem("p/x.png", 10, 20, shape, np.array([True, False, True, True]))], TRIANGLE)
    ann = doc["annotations"][0]
    assert ann["keypoints"] == [1.0, 2.0, 2, 5.0, 2.0, 1, 0.0, 0.0, 0, 3.0, 8.0, 2]
    assert ann["num_keypoints"] == 3
    assert ann["bbox"] == [1.0, 2.0, 4.0, 6.0] and ann["area"] == 24.0
    assert doc["images"] == [{"id": 1, "file_name": "p/x.png", "width": 10, "height": 20}]
    assert doc["categories"][0]["skeleton"] == [[1, 2], [2, 3], [3, 1], [3, 4]] == skeleton(TRIANGLE)


def test_round_trip(tmp_path, rng):
    items = []
    for k in range(3):
        shape = rng.uniform(0, 100, (4, 2))
        shape[k] = np.nan
        items.append(CocoItem(f"im{k}.jpg", 100, 120, shape, rng.random(4) > 0.5))
    write_coco(tmp_path / "k.json", items, TRIANGLE)
    back = read_coco(tmp_path / "k.json")
    for a, b in zip(items, back):
        assert b.file_name == a.file_name and (b.width, b.height) == (100, 120)
        np.testing.assert_array_equal(b.shape, a.shape)
        has = np.isfinite(a.shape).all(axis=1)
        np.testing.assert_array_equal(b.visible[has], a.visible[has])


@pytest.mark.parametrize("text", ["", "[]", '{"images": [], "annotations": [{"image_id": 3, "keypoints": [1, 2, 2]}]}',
                                  '{"images": [], "annotations": 5}', "{nope"])
def test_malformed_files_raise_parse_error(tmp_path, text):
    (tmp_path / "bad.json").write_text(text)
    with pytest.raises(ParseError, match="COCO"):
        read_coco(tmp_path / "bad.json")


def test_ljson_connectivity_is_the_same_edges_zero_based():
    shape = np.array([[1.0, 2.0], [5.0, 2.0], [4.0, 4.0], [3.0, 8.0]])
    doc = json.loads(format_ljson(shape, TRIANGLE))  # v3: one group, named after the scheme
    assert doc["version"] == 3 and list(doc["groups"]) == ["tri"]
    assert doc["groups"]["tri"]["landmarks"]["connectivity"] == [[0, 1], [1, 2], [2, 0], [2, 3]]
    assert json.loads(format_ljson(shape, TRIANGLE, version=2))["landmarks"]["connectivity"] == [[0, 1], [1, 2], [2, 0],
                                                                                                 [2, 3]]


def test_items_that_do_not_fit_the_scheme_raise_shape_errors():
    shape = np.zeros((4, 2)) + [[0, 0], [1, 0], [0, 1], [1, 1]]
    for item in (CocoItem("a.png", 10, 10, shape[:3]), CocoItem("a.png", 10, 10, shape, np.ones(3, bool)),
                 CocoItem("a.png", "wide", 10, shape)):
        with pytest.raises(ShapeError):
            coco_keypoints([item], TRIANGLE)
