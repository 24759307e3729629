"""Annotators' formats: fixtures written by hand in each tool's published format, round trips through every format,
names placed by name, and what a read skips and says."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.shapes.annotations import FaceRecord, read_annotations, read_file, to_scheme
from engine.shapes.coco import CocoItem, write_coco
from engine.errors import ParseError, SchemeError
from engine.shapes.imglab import ImglabFace, write_imglab
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.shapes_io import read_landmarks, write_landmarks

#: A five-point face: outer eye corners, nose tip, mouth corners (the subject's right is on the image's left).
FIVE = LandmarkScheme.from_dict({
    "format": "mien-scheme", "format_version": 1, "name": "five",
    "names": ["right_eye_outer_corner", "left_eye_outer_corner", "nose_tip", "mouth_right_corner",
              "mouth_left_corner"],
    "contours": [{"name": "eyes", "indices": [0, 1]}, {"name": "mouth", "indices": [3, 4]}],
    "mirror": [1, 0, 2, 4, 3], "normalisation": [0, 1], "stable": [0, 1, 2],
    "layout": {"above": [["right_eye_outer_corner", "nose_tip"], ["nose_tip", "mouth_left_corner"]]},
})
#: The face every fixture below describes, in Mien's convention (0-based pixel centres).
TRUTH = np.array([[30.0, 40.0], [70.0, 40.0], [50.0, 60.0], [36.0, 80.0], [64.0, 80.0]])

# labelme 5.5: one point shape per landmark, labelled by name, in any order; a rectangle beside them; coordinates
# from the image's top-left corner (a pixel centre is at .5).
LABELME = """{
  "version": "5.5.0", "flags": {},
  "shapes": [
    {"label": "nose_tip", "points": [[50.5, 60.5]], "group_id": null, "description": "", "shape_type": "point",
     "flags": {}, "mask": null},
    {"label": "face", "points": [[20.0, 30.0], [80.0, 90.0]], "group_id": null, "description": "",
     "shape_type": "rectangle", "flags": {}, "mask": null},
    {"label": "mouth_left_corner", "points": [[64.5, 80.5]], "group_id": null, "description": "",
     "shape_type": "point", "flags": {}, "mask": null},
    {"label": "right_eye_outer_corner", "points": [[30.5, 40.5]], "group_id": null, "description": "",
     "shape_type": "point", "flags": {}, "mask": null},
    {"label": "left_eye_outer_corner", "points": [[70.5, 40.5]], "group_id": null, "description": "",
     "shape_type": "point", "flags": {}, "mask": null},
    {"label": "mouth_right_corner", "points": [[36.5, 80.5]], "group_id": null, "description": "",
     "shape_type": "point", "flags": {}, "mask": null}
  ],
  "imagePath": "face.jpg", "imageData": null, "imageHeight": 120, "imageWidth": 100
}"""

# menpo 0.11 export_landmark_file(pointcloud, 'face.ljson'): version 3, one group "LJSON", points [y, x].
LJSON3 = """{
    "groups": {
        "LJSON": {
            "labels": [],
            "landmarks": {
                "points": [[40.0, 30.0], [40.0, 70.0], [60.0, 50.0], [80.0, 36.0], [80.0, 64.0]]
            }
        }
    },
    "version": 3
}"""

# CVAT "COCO Keypoints 1.0" export: a skeleton category with named keypoints, and a box of another label beside it;
# the mouth's left corner is "outside" (v = 0), the nose occluded (v = 1).
CVAT_COCO = """{
  "licenses": [{"name": "", "id": 0, "url": ""}],
  "info": {"contributor": "", "date_created": "", "description": "", "url": "", "version": "", "year": ""},
  "categories": [
    {"id": 1, "name": "face", "supercategory": "",
     "keypoints": ["right_eye_outer_corner", "left_eye_outer_corner", "nose_tip", "mouth_right_corner",
                   "mouth_left_corner"],
     "skeleton": [[1, 2], [4, 5]]},
    {"id": 2, "name": "hat", "supercategory": "", "keypoints": [], "skeleton": []}
  ],
  "images": [{"id": 1, "width": 100, "height": 120, "file_name": "face.jpg", "license": 0, "flickr_url": "",
              "coco_url": "", "date_captured": 0}],
  "annotations": [
    {"id": 1, "image_id": 1, "category_id": 1, "segmentation": [], "area": 1600.0, "bbox": [30.0, 40.0, 40.0, 40.0],
     "iscrowd": 0, "attributes": {"occluded": false},
     "keypoints": [30.0, 40.0, 2, 70.0, 40.0, 2, 50.0, 60.0, 1, 36.0, 80.0, 2, 0, 0, 0], "num_keypoints": 4},
    {"id": 2, "image_id": 1, "category_id": 2, "segmentation": [], "area": 200.0, "bbox": [10.0, 5.0, 20.0, 10.0],
     "iscrowd": 0, "attributes": {"occluded": false}}
  ]
}"""

# dlib imglab (dlib/tools/imglab): parts named by number; an ignored box and a box without parts beside the face.
IMGLAB = """<?xml version='1.0' encoding='ISO-8859-1'?>
<?xml-stylesheet type='text/xsl' href='image_metadata_stylesheet.xsl'?>
<dataset>
<name>five-point faces</name>
<comment>hand-written</comment>
<images>
  <image file='face.jpg'>
    <box top='30' left='20' width='60' height='60'>
      <part name='00' x='30' y='40'/>
      <part name='01' x='70' y='40'/>
      <part name='02' x='50' y='60'/>
      <part name='03' x='36' y='80'/>
      <part name='04' x='64' y='80'/>
    </box>
    <box top='0' left='0' width='10' height='10' ignore='1'/>
    <box top='90' left='0' width='10' height='10'/>
  </image>
</images>
</dataset>
"""

# iBUG .pts (300-W, menpo): 1-based, so the first pixel's centre is (1, 1).
PTS = """version: 1
n_points: 5
{
31 41
71 41
51 61
37 81
65 81
}
"""

CSV = """index,name,x,y
0,right_eye_outer_corner,30.0,40.0
1,left_eye_outer_corner,70.0,40.0
2,nose_tip,50.0,60.0
3,mouth_right_corner,36.0,80.0
4,mouth_left_corner,64.0,80.0
"""


@pytest.mark.parametrize("name, text", [("face.json", LABELME), ("face.ljson", LJSON3), ("face.xml", IMGLAB),
                                        ("face.csv", CSV), ("cvat.json", CVAT_COCO), ("face.pts", PTS)])
def test_hand_written_fixtures_give_the_same_face(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    report = read_file(tmp_path / name)
    assert len(report.records) == 1
    shape, derived = to_scheme(report.records[0], FIVE, allow_missing=True)
    expect = TRUTH.copy()
    if name == "cvat.json":
        expect[4] = np.nan  # v = 0: no position
        assert report.records[0].occluded.tolist() == [False, False, True, False, False]
    np.testing.assert_allclose(shape, expect)
    assert not derived.any()


def test_what_is_skipped_is_counted_and_said(tmp_path):
    for name, text in (("face.json", LABELME), ("cvat.json", CVAT_COCO), ("face.xml", IMGLAB)):
        (tmp_path / name).write_text(text)
    labelme, coco, imglab = (read_file(tmp_path / n) for n in ("face.json", "cvat.json", "face.xml"))
    assert len(labelme.skipped) == 1 and "rectangle" in labelme.skipped[0]
    assert (coco.found, len(coco.records), len(coco.skipped)) == (2, 1, 1) and "bbox" in coco.skipped[0]
    assert (imglab.found, len(imglab.records)) == (3, 1)
    assert any("ignore" in s for s in imglab.skipped) and any("without parts" in s for s in imglab.skipped)
    whole = read_annotations(tmp_path)  # the folder: every file, the reports added up
    assert (whole.found, len(whole.records), len(whole.skipped)) == (6, 3, 4)
    assert whole.summary() == "found 6 annotation(s), read 3, skipped 4"


def test_round_trip_through_every_format(tmp_path):
    """Write the face (with a missing point where the format can say so) in each format, read it back."""
    partial = TRUTH.copy()
    partial[3] = np.nan
    for name, fmt in (("a.pts", None), ("a.ljson", None), ("a.csv", None), ("a.json", "labelme")):
        shape = TRUTH if name.endswith(".pts") else partial
        write_landmarks(tmp_path / name, shape, FIVE, fmt=fmt)
        back, _ = to_scheme(read_file(tmp_path / name).records[0], FIVE, allow_missing=True)
        np.testing.assert_allclose(back, shape, atol=1e-4, err_msg=name)
    write_coco(tmp_path / "c.json", [CocoItem("a.jpg", 100, 120, partial, np.array([1, 1, 0, 1, 1], bool))], FIVE)
    rec = read_file(tmp_path / "c.json").records[0]
    np.testing.assert_allclose(to_scheme(rec, FIVE, allow_missing=True)[0], partial)
    assert rec.occluded.tolist() == [False, False, True, False, False]
    write_imglab(tmp_path / "d.xml", [ImglabFace("a.jpg", None, FIVE.names, partial)])  # whole pixels, as dlib's
    np.testing.assert_allclose(to_scheme(read_file(tmp_path / "d.xml").records[0], FIVE, allow_missing=True)[0],
                               partial)


def test_names_place_points_and_unknown_names_are_refused():
    shuffled = FaceRecord(TRUTH[[2, 0, 4, 1, 3]], "x", ("nose_tip", "right_eye_outer_corner", "mouth_left_corner",
                                                         "left_eye_outer_corner", "mouth_right_corner"))
    np.testing.assert_allclose(to_scheme(shuffled, FIVE)[0], TRUTH)
    one_based = FaceRecord(TRUTH, "x", ("1", "2", "3", "4", "5"))  # numbers: 1-based when no 0 is among them
    np.testing.assert_allclose(to_scheme(one_based, FIVE)[0], TRUTH)
    with pytest.raises(SchemeError, match="'chin'"):
        to_scheme(FaceRecord(TRUTH, "x", FIVE.names[:4] + ("chin",)), FIVE)


def test_a_face_in_another_order_or_mirrored_is_refused_naming_points():
    swapped = TRUTH[[1, 0, 2, 3, 4]]  # the eyes' labels swapped
    with pytest.raises(SchemeError, match="right_eye_outer_corner"):
        to_scheme(FaceRecord(swapped, "x"), FIVE)
    mirrored = TRUTH[list(FIVE.mirror)]  # every left/right label swapped: reads as an upside-down face
    with pytest.raises(SchemeError, match="points out of place"):
        to_scheme(FaceRecord(mirrored, "x"), FIVE)
    turned = (TRUTH - 50) @ np.array([[0.0, -1.0], [1.0, 0.0]]) + 50  # the same face turned 90°: fine
    to_scheme(FaceRecord(turned, "x"), FIVE)


def test_bad_files_raise_parse_errors(tmp_path):
    cases = {"a.json": '{"shapes": [{"label": "x", "shape_type": "point", "points": [[1, 2], [3, 4]]}], '
                       '"imagePath": "a.jpg"}',
             "b.json": '{"version": 3, "groups": {}}',
             "c.json": '{"hello": 1}',
             "d.xml": "<dataset><images><image file='a.jpg'><box><part name='0' x='one' y='2'/></box></image>"
                      "</images></dataset>",
             "e.xml": "<!DOCTYPE x [<!ENTITY a 'b'>]><dataset/>",
             "f.ljson": '{"version": 2, "landmarks": {"points": [[1, 1e999999]]}}',
             "g.txt": "1 2"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ParseError):
            read_file(tmp_path / name)
    report = read_annotations(tmp_path)  # a folder scan skips them, saying why
    assert len(report.records) == 0 and len(report.skipped) == 6 and report.found == 6


def test_a_coco_file_of_many_faces_is_not_one_landmark_file(tmp_path):
    items = [CocoItem(f"{k}.jpg", 100, 120, TRUTH + k, None) for k in range(2)]
    write_coco(tmp_path / "c.json", items, FIVE)
    with pytest.raises(ParseError, match="2 faces"):
        read_landmarks(tmp_path / "c.json")
    assert json.loads((tmp_path / "c.json").read_text())["annotations"][1]["keypoints"][:3] == [31.0, 41.0, 2]


_JSON_KEYS = ["version", "groups", "landmarks", "points", "labels", "shapes", "label", "shape_type", "imagePath",
              "images", "annotations", "categories", "keypoints", "image_id", "id", "file_name", "category_id"]


def _json_values():
    from hypothesis import strategies as st

    leaf = st.none() | st.booleans() | st.floats() | st.integers() | st.sampled_from(["point", "x", "1"])
    return st.recursive(leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.sampled_from(_JSON_KEYS), c,
                                                                                   max_size=5), max_leaves=25)


def test_json_and_xml_readers_give_faces_or_their_own_error(tmp_path_factory):
    """Fuzzed LJSON / labelme / COCO-like JSON and imglab-like XML: faces, or a MienError, never anything else."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from engine.errors import MienError

    xml = st.lists(st.sampled_from(["<dataset>", "</dataset>", "<images>", "</images>", "<image file='a'>",
                                    "</image>", "<box>", "</box>", "<part name='0' x='1' y='2'/>",
                                    "<part name='1' x='a' y='2'/>", "<box ignore='1'/>"]), max_size=12).map("".join)

    @settings(max_examples=120, deadline=None)
    @given(st.one_of(_json_values().map(lambda v: ("a.json", json.dumps(v))), xml.map(lambda t: ("a.xml", t))))
    def check(case):
        name, text = case
        root = tmp_path_factory.mktemp("fuzz")
        (root / name).write_text(text)
        try:
            report = read_file(root / name)
        except MienError:
            return
        for r in report.records:
            assert r.points.ndim == 2 and r.points.shape[1] == 2
            try:
                to_scheme(r, FIVE, allow_missing=True)
            except MienError:
                pass

    check()
