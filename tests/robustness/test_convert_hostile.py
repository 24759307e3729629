"""``mien convert`` on hostile annotation files (issue 23's format classes): each ends in a correct result or one
line, in bounded work, memory and stderr. Every test failed on the code before the fix (d032b5e) but two cases it
already handled, kept as guards: an empty image name, and a COCO file without ``images``."""

from __future__ import annotations

import json
import tracemalloc
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.cli import main
from engine.shapes.annotations import read_annotations, read_file
from engine.shapes.imglab import parse_imglab
from engine.shapes.shapes_io import read_landmarks, write_landmarks
from tests.faces import face68


def run(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_line_error(rc: int, err: str, *says: str) -> str:
    """The single ``error:`` line of a refused run (exit 2, no traceback), which says each of ``says``."""
    assert rc == 2, err
    assert "Traceback" not in err and "Error(" not in err, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    for s in says:
        assert s in lines[0], lines[0]
    return lines[0]


def coco_doc(shapes, file_names, names=None) -> dict:
    """A COCO keypoints document, one annotation per shape (all v = 2), images by file name."""
    ids = {f: k + 1 for k, f in enumerate(dict.fromkeys(file_names))}
    n = len(shapes[0])
    return {"images": [{"id": i, "file_name": f, "width": 900, "height": 900} for f, i in ids.items()],
            "annotations": [{"id": k + 1, "image_id": ids[f], "category_id": 1, "iscrowd": 0,
                             "keypoints": [v for x, y in s for v in (float(x), float(y), 2)], "num_keypoints": n}
                            for k, (s, f) in enumerate(zip(shapes, file_names))],
            "categories": [{"id": 1, "name": "face", "keypoints": list(names or map(str, range(n)))}]}


# -- 5: COCO -> COCO with a scheme change --------------------------------------------------------------------------

@pytest.mark.parametrize("first, then", [("ibug68", "face78"), ("face78", "ibug68"), ("face78", "face22"),
                                         ("ibug68", "face22")])
def test_coco_to_coco_with_a_scheme_change(tmp_path, rng, capsys, first, then):
    truth = face68(rng)
    write_landmarks(tmp_path / "a.pts", truth)
    cv2.imwrite(str(tmp_path / "a.jpg"), np.zeros((900, 900, 3), np.uint8))
    src = tmp_path / "a.json"
    doc = coco_doc([truth], ["a.jpg"])
    src.write_text(json.dumps(doc))
    mid = tmp_path / "mid.json"
    rc, _, err = run(capsys, "convert", src, mid, "--scheme", first, "--format", "coco")
    assert rc == 0, err
    out = tmp_path / "out.json"
    rc, _, err = run(capsys, "convert", mid, out, "--scheme", then, "--format", "coco")
    assert rc == 0, err
    got = json.loads(out.read_text())
    names = got["categories"][0]["keypoints"]
    kp = np.array(got["annotations"][0]["keypoints"], float).reshape(-1, 3)
    assert len(names) == len(kp) == {"ibug68": 68, "face78": 78, "face22": 22}[then]
    where = {n: i for i, n in enumerate(names)}
    np.testing.assert_allclose(kp[where["jaw_00"], :2], truth[0], atol=1e-6)  # a point every scheme has, exact
    np.testing.assert_allclose(kp[where["nose_tip"], :2], truth[30], atol=1e-6)


# -- 6: a file_name or imagePath of "." or "/" into a folder -------------------------------------------------------

@pytest.mark.parametrize("bad", [".", "/", "", "..", "./"])
def test_an_empty_or_root_image_name_still_gives_a_file_inside_the_folder(tmp_path, rng, capsys, bad):
    src = tmp_path / "in.json"
    src.write_text(json.dumps(coco_doc([face68(rng), face68(rng)], [bad, "b.jpg"])))
    out = tmp_path / "out"
    rc, _, err = run(capsys, "convert", src, out, "--format", "ljson")
    assert rc == 0, err
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert len(files) == 2 and "b.ljson" in files, files
    labelme = tmp_path / "lm.json"
    labelme.write_text(json.dumps({"version": "5.5.0", "flags": {}, "imagePath": bad, "imageData": None,
                                   "imageHeight": None, "imageWidth": None,
                                   "shapes": [{"label": str(i), "points": [[float(x), float(y)]], "group_id": None,
                                               "shape_type": "point", "flags": {}} for i, (x, y) in
                                              enumerate(face68(rng))]}))
    rc, _, err = run(capsys, "convert", labelme, tmp_path / "out2", "--format", "pts")
    assert rc == 0, err
    assert [p.name for p in (tmp_path / "out2").iterdir()] == ["lm.pts"]


# -- 7: absurd or non-finite coordinates ---------------------------------------------------------------------------

@pytest.mark.parametrize("out", ["x.xml", "x.json", "x.csv", "folder"])
def test_coordinates_of_1e308_are_refused_in_one_line(tmp_path, rng, capsys, out):
    pts = face68(rng)
    pts[5] = [1e308, -1e308]
    src = tmp_path / "far.pts"
    src.write_text("version: 1\nn_points: 68\n{\n" + "\n".join(f"{x!r} {y!r}" for x, y in pts) + "\n}\n")
    args = ["--format", "coco"] if out == "x.json" else ["--format", "labelme"] if out == "folder" else []
    rc, _, err = run(capsys, "convert", src, tmp_path / out, *args)
    one_line_error(rc, err, "far.pts", "coordinate")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.pts"]
    # the same face inside a COCO file beside a good one: that annotation is skipped and said, the other written
    doc = coco_doc([face68(rng), face68(rng)], ["a.jpg", "b.jpg"])
    doc["annotations"][0]["keypoints"][3] = 1e308
    (tmp_path / "two.json").write_text(json.dumps(doc))
    for name in ("a.jpg", "b.jpg"):
        cv2.imwrite(str(tmp_path / name), np.zeros((900, 900, 3), np.uint8))
    rc, _, err = run(capsys, "convert", tmp_path / "two.json", tmp_path / "two.xml")
    assert rc == 0, err
    assert "annotation 1" in err and "coordinate" in err
    text = (tmp_path / "two.xml").read_text()
    assert "inf" not in text.lower() and text.count("<box") == 1


# -- 10: nested <image> elements -----------------------------------------------------------------------------------

def nested_imglab(levels: int) -> str:
    box = "<box top='1' left='1' width='5' height='5'><part name='00' x='1' y='2'/><part name='01' x='3' y='4'/></box>"
    return ("<dataset><images>" + "".join(f"<image file='{k}.jpg'>{box}" for k in range(levels)) +
            "</image>" * levels + "</images></dataset>")


def test_nested_images_count_each_box_once(tmp_path):
    got = parse_imglab(nested_imglab(300), "nested.xml")
    assert got.found == 300  # one box per <image>; before, a box counted once per enclosing image (45,150)
    assert len(got.faces) == 300 and sorted(f.image for f in got.faces) == sorted(f"{k}.jpg" for k in range(300))


@pytest.mark.timeout(60)
def test_deeply_nested_images_are_linear(tmp_path):
    # 100,000 levels (2.4 MB): 5·10⁹ box visits before (200,000 took past 120 s); a single pass now
    got = parse_imglab(nested_imglab(100_000), "deep.xml")
    assert got.found == 100_000 and len(got.faces) == 100_000


# -- 11: same-named images into one folder ---------------------------------------------------------------------------

@pytest.mark.timeout(120)
def test_thirty_thousand_faces_of_one_image_name_are_numbered_in_linear_time(tmp_path, monkeypatch):
    from engine.shapes import annotations

    written = {}
    monkeypatch.setattr("engine.files.atomic.atomic_write_text", lambda p, t: written.__setitem__(Path(p), t))
    five = np.array([[10.0, 10.0], [30.0, 10.0], [20.0, 20.0], [12.0, 30.0], [28.0, 30.0]])
    recs = [annotations.FaceRecord(five + k % 7, f"in.json: annotation {k}", None, "same.jpg") for k in range(30_000)]
    paths = annotations.convert(recs, tmp_path / "out", fmt="csv", folder=True)  # 30,000: past 120 s before
    assert len(paths) == len(set(paths)) == 30_000
    names = {p.name for p in paths}
    assert {"same.csv", "same~2.csv", "same~30000.csv"} <= names


# -- 14: huge files of empty annotations ---------------------------------------------------------------------------

def test_half_a_million_empty_coco_annotations_summarise_their_skips(tmp_path, capsys):
    src = tmp_path / "empty.json"
    src.write_text('{"images": [], "categories": [], "annotations": [' + ",".join(["{}"] * 500_000) + "]}")
    rc, _, err = run(capsys, "convert", src, tmp_path / "x.xml")
    one_line_error(rc, err, "no landmarks")
    assert len(err.splitlines()) < 20, err[:2000]  # before: 500,000 "skipped" lines
    assert "500000" in err.replace(",", "") and "more" in err


def test_a_coco_file_of_millions_of_objects_is_refused_before_it_is_parsed(tmp_path, capsys):
    src = tmp_path / "huge.json"
    src.write_text('{"images": [], "categories": [], "annotations": [' + ",".join(["{}"] * 3_000_000) + "]}")
    tracemalloc.start()
    try:
        rc, _, err = run(capsys, "convert", src, tmp_path / "x.xml")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_line_error(rc, err, "huge.json", "objects")
    assert peak < 100e6, peak  # the 9 MB text, not 3 million dicts (before: 3.6 GB for 16 M)


def test_an_xml_of_many_empty_boxes_is_streamed_and_summarised(tmp_path, capsys):
    src = tmp_path / "boxes.xml"
    src.write_text("<dataset><images><image file='a.jpg'>" + "<box top='1' left='1' width='2' height='2'/>" * 300_000
                   + "</image></images></dataset>")
    tracemalloc.start()
    try:
        rc, _, err = run(capsys, "convert", src, tmp_path / "x.json")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    one_line_error(rc, err, "no landmarks")
    assert len(err.splitlines()) < 20, err[:2000]
    assert "300000" in err.replace(",", "")
    assert peak < 100e6, peak  # before: the whole tree and 300,000 messages


# -- 18: encodings, CSV quoting, labelme imagePath in subfolders ----------------------------------------------------

def test_imglab_xml_declares_the_encoding_it_is_written_in(tmp_path, rng, capsys):
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "café.jpg"), np.zeros((900, 900, 3), np.uint8))
    write_landmarks(tmp_path / "in" / "café.pts", face68(rng))
    rc, _, err = run(capsys, "convert", tmp_path / "in", tmp_path / "out" / "faces.xml")
    assert rc == 0, err
    doc = ET.parse(tmp_path / "out" / "faces.xml")  # a standard parser, honouring the declaration
    assert [im.get("file") for im in doc.getroot().iter("image")] == ["../in/café.jpg"]
    assert read_file(tmp_path / "out" / "faces.xml").records[0].image == "../in/café.jpg"


def test_csv_names_with_commas_and_quotes_survive_a_round_trip(tmp_path, capsys):
    names = ["left,eye", 'say "cheese"', "nose", "chin", "ear"]
    pts = [[10.0, 10.0], [30.0, 10.0], [20.0, 20.0], [20.0, 40.0], [40.0, 20.0]]
    labelme = {"version": "5.5.0", "flags": {}, "imagePath": "", "imageData": None, "imageHeight": None,
               "imageWidth": None, "shapes": [{"label": n, "points": [p], "group_id": None, "shape_type": "point",
                                               "flags": {}} for n, p in zip(names, pts)]}
    (tmp_path / "f.json").write_text(json.dumps(labelme))
    rc, _, err = run(capsys, "convert", tmp_path / "f.json", tmp_path / "f.csv")
    assert rc == 0, err
    back = read_file(tmp_path / "f.csv").records[0]
    assert list(back.names) == names
    np.testing.assert_allclose(back.points, np.array(pts) - 0.5)


def test_labelme_in_a_subfolder_names_its_photo_relative_to_its_own_folder(tmp_path, rng, capsys):
    src = tmp_path / "in" / "sub"
    src.mkdir(parents=True)
    cv2.imwrite(str(src / "a.jpg"), np.zeros((900, 900, 3), np.uint8))
    write_landmarks(src / "a.pts", face68(rng))
    rc, _, err = run(capsys, "convert", tmp_path / "in", tmp_path / "out", "--format", "labelme")
    assert rc == 0, err
    (written,) = (tmp_path / "out").rglob("*.json")
    doc = json.loads(written.read_text())
    assert (written.parent / doc["imagePath"]).resolve() == (src / "a.jpg").resolve(), doc["imagePath"]
    assert (doc["imageWidth"], doc["imageHeight"]) == (900, 900)


# -- 19: COCO errors in words, not Python reprs ---------------------------------------------------------------------

@pytest.mark.parametrize("mutate, says", [
    (lambda d: d["annotations"][0].__setitem__("keypoints", list(range(203))), "203"),
    (lambda d: d.pop("images"), "images"),
    (lambda d: d["annotations"][0].__setitem__("keypoints", "x"), "keypoints"),
    (lambda d: d["annotations"][0].pop("image_id"), "image_id"),
    (lambda d: d["images"][0].pop("file_name"), "file_name"),
    (lambda d: d["images"].__setitem__(0, 7), "image"),
])
def test_coco_errors_are_words_not_reprs(tmp_path, rng, capsys, mutate, says):
    doc = coco_doc([face68(rng)], ["a.jpg"])
    mutate(doc)
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    rc, _, err = run(capsys, "convert", tmp_path / "bad.json", tmp_path / "x.pts")
    line = one_line_error(rc, err, "bad.json", says)
    assert "KeyError" not in line and "TypeError" not in line and "reshape" not in line, line
