"""``mien convert``: folders and files through every format, the input's scheme kept unless asked, COCO to the file
named with unconfirmed derived points v = 1, a report of what was found, read and skipped, nothing half-written."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from engine.shapes.annotations import read_annotations
from engine.cli import main
from engine.constants import EXPRESSIONS
from engine.shapes.shapes_io import read_landmarks, write_landmarks
from tests.faces import face68


@pytest.fixture
def w300(tmp_path, rng):
    """A flat 300-W folder: NAME.jpg + NAME.pts (68 points, 1 decimal), three faces."""
    root = tmp_path / "w300"
    root.mkdir()
    shapes = {}
    for name in ("alice_01", "bob", "carol"):
        shapes[name] = face68(rng).round(1)
        write_landmarks(root / f"{name}.pts", shapes[name])
        cv2.imwrite(str(root / f"{name}.jpg"), np.zeros((1030, 820, 3), np.uint8))
    return root, shapes


def test_300w_folder_to_coco_and_back(w300, tmp_path, capsys):
    root, shapes = w300
    out = tmp_path / "faces.json"
    assert main(["convert", str(root), str(out), "--scheme", "face78"]) == 0
    err = capsys.readouterr().err
    assert "found 3 annotation(s), read 3, skipped 0" in err
    doc = json.loads(out.read_text())  # the file named, not a folder
    # photos named relative to the written file's folder, as COCO loaders join them to an image root
    assert [im["file_name"] for im in doc["images"]] == [f"{root.name}/{n}" for n in ("alice_01.jpg", "bob.jpg",
                                                                                       "carol.jpg")]
    assert all((out.parent / im["file_name"]).is_file() for im in doc["images"])
    assert {(im["width"], im["height"]) for im in doc["images"]} == {(820, 1030)}  # read from the photos
    kp = np.array(doc["annotations"][1]["keypoints"]).reshape(-1, 3)
    assert (kp[:68, 2] == 2).all() and (kp[68:, 2] == 1).all()  # face78's derived points: unconfirmed, v = 1
    np.testing.assert_allclose(kp[:68, :2], shapes["bob"])
    back = tmp_path / "back"
    assert main(["convert", str(out), str(back), "--scheme", "ibug68"]) == 0
    for name, shape in shapes.items():  # one file per face, laid out as the photos the COCO file names
        np.testing.assert_allclose(read_landmarks(back / root.name / f"{name}.pts"), shape, atol=1e-3)


def test_dataset_tree_through_labelme_csv_ljson_and_imglab_keeps_the_input_scheme(tmp_path, rng):
    src = tmp_path / "ds"
    truth = {}
    for person in ("p1", "p2"):
        for e in EXPRESSIONS[:3]:
            truth[(person, e)] = face68(rng).round(0)
            write_landmarks(src / person / f"{e}.pts", truth[(person, e)])
    last = src
    for fmt in ("labelme", "csv", "ljson"):
        out = tmp_path / fmt
        assert main(["convert", str(last), str(out), "--format", fmt]) == 0
        report = read_annotations(out)
        assert len(report.records) == 6 and report.skipped == []
        for r in report.records:
            assert r.points.shape == (68, 2)  # no --scheme: the input's 68 points, not face78's 78
            np.testing.assert_allclose(r.points, truth[r.key], atol=1e-3, err_msg=f"{fmt} {r.key}")
        last = out
    assert main(["convert", str(last), str(tmp_path / "all.xml")]) == 0  # dlib imglab: whole pixels
    faces = read_annotations(tmp_path / "all.xml").records
    # dlib numbers parts in sorted name order: zero-padded numbers sort as the points do
    assert len(faces) == 6 and faces[0].names[:3] == ("00", "01", "02") and list(faces[0].names) == \
        sorted(faces[0].names)


def test_what_cannot_be_read_is_skipped_and_said(tmp_path, rng, capsys):
    root = tmp_path / "mixed"
    write_landmarks(root / "good.pts", face68(rng))
    (root / "broken.pts").write_text("version: 1\nn_points: 3\n{\n1 2\n")
    (root / "notes.json").write_text('{"hello": 1}')
    (root / ".mien").mkdir()
    (root / ".mien" / "hidden.pts").write_text("1 2\n")  # hidden folders are not read
    assert main(["convert", str(root), str(tmp_path / "out.ljson")]) == 0
    err = capsys.readouterr().err
    assert "found 3 annotation(s), read 1, skipped 2" in err
    assert "broken.pts" in err and "notes.json" in err and "neither LJSON" in err
    assert read_landmarks(tmp_path / "out.ljson").shape == (68, 2)


def test_refusals_write_nothing(w300, tmp_path, capsys):
    root, _ = w300
    cases = [(["convert", str(root), str(tmp_path / "one.pts")], "3 faces do not fit one pts file"),
             (["convert", str(tmp_path / "nope"), str(tmp_path / "x.json")], "no such file or folder"),
             (["convert", str(root), str(tmp_path / "x.json"), "--scheme", "nope"], "unknown landmark scheme"),
             (["convert", str(root), str(tmp_path / "folder"), "--format", "coco"], "give OUT as a file")]
    for args, says in cases:
        assert main(args) == 2
        assert says in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w300"]
    write_landmarks(root / "dave.ljson", np.r_[face68(np.random.default_rng(1))[:67], [[np.nan, np.nan]]])
    assert main(["convert", str(root), str(tmp_path / "pts")]) == 2  # .pts cannot hold the missing point
    assert "missing points, which .pts cannot hold" in capsys.readouterr().err
    assert not (tmp_path / "pts").exists() or not any((tmp_path / "pts").iterdir())


# -- issue 21: points placed by their names or numbers without --scheme; photos; skipping incomplete faces --------

def _labelme_doc(points, labels, image="a.jpg") -> dict:
    return {"version": "5.5.0", "flags": {}, "imagePath": image, "imageData": None, "imageHeight": None,
            "imageWidth": None, "shapes": [{"label": lab, "points": [[float(x) + 0.5, float(y) + 0.5]],
                                            "group_id": None, "shape_type": "point", "flags": {}}
                                           for lab, (x, y) in zip(labels, points)]}


@pytest.mark.parametrize("labels", ["numbers", "ibug names", "1-based"])
def test_shuffled_labelme_converts_to_the_ordered_pts_without_a_scheme(tmp_path, rng, labels):
    from engine.shapes.scheme import load_scheme

    truth = face68(rng)
    names = {"numbers": [str(i) for i in range(68)], "ibug names": list(load_scheme("ibug68").names),
             "1-based": [str(i + 1) for i in range(68)]}[labels]
    order = rng.permutation(68)
    (tmp_path / "a.json").write_text(json.dumps(_labelme_doc(truth[order], [names[i] for i in order])))
    assert main(["convert", str(tmp_path / "a.json"), str(tmp_path / "a.pts")]) == 0
    np.testing.assert_allclose(read_landmarks(tmp_path / "a.pts"), truth, atol=1e-4)  # before: 127–131 px off


def test_a_dlib_file_resaved_in_sorted_part_order_converts_to_the_ordered_pts(tmp_path, rng):
    truth = face68(rng).round()
    parts = sorted(range(68), key=str)  # dlib re-saves parts named 0 … 67 in string order: 0, 1, 10, 11 …
    box = "".join(f"<part name='{i}' x='{int(truth[i, 0])}' y='{int(truth[i, 1])}'/>" for i in parts)
    (tmp_path / "d.xml").write_text(f"<dataset><images><image file='a.jpg'><box top='1' left='1' width='9' "
                                    f"height='9'>{box}</box></image></images></dataset>")
    assert main(["convert", str(tmp_path / "d.xml"), str(tmp_path / "out")]) == 0
    np.testing.assert_allclose(read_landmarks(tmp_path / "out" / "a.pts"), truth, atol=1e-4)  # before: 160 px


def test_shuffled_csv_keeps_its_index_through_csv_and_into_pts(tmp_path, rng):
    truth = face68(rng)
    order = rng.permutation(68)
    (tmp_path / "s.csv").write_text("index,name,x,y\n" + "".join(f"{i},,{truth[i, 0]:.4f},{truth[i, 1]:.4f}\n"
                                                                  for i in order))
    assert main(["convert", str(tmp_path / "s.csv"), str(tmp_path / "t.csv")]) == 0
    assert main(["convert", str(tmp_path / "t.csv"), str(tmp_path / "t.pts")]) == 0
    np.testing.assert_allclose(read_landmarks(tmp_path / "t.pts"), truth, atol=1e-4)  # before: 121 px


def test_unnamed_points_are_said_to_be_in_file_order_and_a_missing_photo_is_said(tmp_path, rng, capsys):
    write_landmarks(tmp_path / "lone.pts", face68(rng))
    assert main(["convert", str(tmp_path / "lone.pts"), str(tmp_path / "lone.xml")]) == 0
    err = capsys.readouterr().err
    assert "points in file order" in err and "read as ibug68" in err
    assert "no photo found" in err and "lone" in err  # before: file='lone' and not a word


def test_skip_incomplete_writes_the_other_faces(w300, tmp_path, capsys):
    root, shapes = w300
    write_landmarks(root / "dave.ljson", np.r_[face68(np.random.default_rng(1))[:67], [[np.nan, np.nan]]])
    assert main(["convert", str(root), str(tmp_path / "pts"), "--skip-incomplete"]) == 0
    err = capsys.readouterr().err
    assert "skipped 1 face(s) with missing points" in err and "dave.ljson" in err
    assert sorted(p.name for p in (tmp_path / "pts").iterdir()) == sorted(f"{n}.pts" for n in shapes)


def test_coco_to_coco_keeps_the_skeleton_and_the_images_without_faces(tmp_path, capsys):
    five = [[10.0, 10.0], [30.0, 10.0], [20.0, 20.0], [12.0, 30.0], [28.0, 30.0]]
    names = ["p1", "p2", "p3", "p4", "p5"]  # an annotator's own labels: no bundled scheme
    doc = {"images": [{"id": 7, "file_name": "a.jpg", "width": 50, "height": 40},
                      {"id": 8, "file_name": "empty.jpg", "width": 60, "height": 30}],
           "annotations": [{"id": 1, "image_id": 7, "category_id": 3, "iscrowd": 0,
                            "keypoints": [v for x, y in five for v in (x, y, 2)], "num_keypoints": 5}],
           "categories": [{"id": 3, "name": "face", "keypoints": names, "skeleton": [[1, 2], [2, 3], [4, 5]]}]}
    (tmp_path / "in.json").write_text(json.dumps(doc))
    out = tmp_path / "sub" / "out.json"
    assert main(["convert", str(tmp_path / "in.json"), str(out), "--format", "coco"]) == 0, capsys.readouterr().err
    got = json.loads(out.read_text())
    assert sorted(im["file_name"] for im in got["images"]) == ["../a.jpg", "../empty.jpg"]  # before: empty dropped
    assert {(im["width"], im["height"]) for im in got["images"]} == {(50, 40), (60, 30)}
    cat = got["categories"][0]
    assert cat["keypoints"] == names
    assert sorted(map(sorted, cat["skeleton"])) == [[1, 2], [2, 3], [4, 5]]  # before: []
    np.testing.assert_allclose(np.array(got["annotations"][0]["keypoints"]).reshape(-1, 3)[:, :2], five)
