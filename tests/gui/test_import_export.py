"""Import CK+-style and flat folders, export .pts / LJSON / COCO keypoints, and read everything back."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np

from engine.coco import read_coco
from engine.shapes_io import read_landmarks, write_landmarks
from gui.document import PointState
from gui.workspace import CellState, Workspace


def test_import_ckplus_tree_then_export_pts_round_trip(tmp_path, ckplus, face78):
    src = tmp_path / "ck"
    for person in sorted(p.name for p in ckplus.iterdir() if p.is_dir())[:3]:
        shutil.copytree(ckplus / person, src / person)
    ws = Workspace.open(tmp_path / "ds", create=True)
    done = ws.import_folder(src)
    expected = sorted((f.parent.name, f.stem) for f in src.rglob("*.pts"))
    assert done == expected
    person, expr = expected[0]
    assert ws.status(person, expr).state == CellState.UNCONFIRMED  # 68 points: 68–77 derived, unconfirmed
    assert ws.import_folder(src) == []  # importing again leaves labelled cells alone
    n = ws.export(tmp_path / "out", "pts")
    assert n == len(expected)
    for person, expr in expected:
        truth = face78.coerce(read_landmarks(src / person / f"{expr}.pts"))[0]
        np.testing.assert_allclose(read_landmarks(tmp_path / "out" / person / f"{expr}.pts"), truth, atol=1e-4)


def test_flat_folder_import_with_images_and_ljson_export_keeps_missing_points(tmp_path, dataset_dir,
                                                                              einstein_shape, face78):
    flat = tmp_path / "flat"
    flat.mkdir()
    partial = einstein_shape.copy()
    partial[[3, 40, 70]] = np.nan
    write_landmarks(flat / "carol_sad-extreme.ljson", partial, face78)
    shutil.copyfile(dataset_dir / "bob" / "neutral.png", flat / "carol_sad-extreme.png")
    write_landmarks(flat / "dave_neutral.pts", einstein_shape[:68])
    (flat / "notes_whatever.pts").write_text("1 2\n")  # no expression id: ignored
    (flat / "erin_happy-moderate.pts").write_text("version: 1\nn_points: 3\n{\n1 2\n")  # broken: skipped, said
    (flat / "_neutral.pts").write_text("1 2\n3 4\n")  # no person id: skipped, said
    ws = Workspace.open(dataset_dir)
    assert ws.import_folder(flat) == [("carol", "sad-extreme"), ("dave", "neutral")]
    assert len(ws.import_problems) == 2 and any("erin_happy-moderate.pts" in p for p in ws.import_problems)
    assert ws.image_path("carol", "sad-extreme").name == "sad-extreme.png"
    doc = ws.document("carol", "sad-extreme")
    assert [i for i, s in enumerate(doc.states) if s == PointState.MISSING] == [3, 40, 70]
    assert ws.status("carol", "sad-extreme").state == CellState.PARTIAL
    ws.export(tmp_path / "lj", "ljson")
    back = read_landmarks(tmp_path / "lj" / "carol" / "sad-extreme.ljson")
    np.testing.assert_allclose(back, partial, atol=1e-9)
    data = json.loads((tmp_path / "lj" / "carol" / "sad-extreme.ljson").read_text())  # LJSON v3, as menpo writes
    assert data["groups"]["face78"]["landmarks"]["points"][3] == [None, None]


def test_coco_export_matches_the_documents(tmp_path, dataset_dir, einstein_shape, face78):
    ws = Workspace.open(dataset_dir)
    doc = ws.document("einstein", "neutral")
    for i in range(10):
        doc.place_current(tuple(einstein_shape[i]))
    doc.toggle_occluded([2])
    ws.record("einstein", "neutral")
    ws.flush()
    n = ws.export(tmp_path / "coco", "coco")
    assert n == 2  # einstein/neutral (10 points) and bob/neutral (68 + 10 derived)
    data = json.loads((tmp_path / "coco" / "keypoints.json").read_text())
    cat = data["categories"][0]
    assert cat["keypoints"] == list(face78.names)
    assert [1, 2] in cat["skeleton"] and [60, 49] in cat["skeleton"]  # jaw edge; outer lip closed (1-based)
    images = {im["file_name"]: im for im in data["images"]}
    h, w = cv2.imread(str(dataset_dir / "einstein" / "neutral.jpg")).shape[:2]
    assert (images["einstein/neutral.jpg"]["width"], images["einstein/neutral.jpg"]["height"]) == (w, h)
    ann = next(a for a in data["annotations"] if images["einstein/neutral.jpg"]["id"] == a["image_id"])
    kp = np.array(ann["keypoints"]).reshape(-1, 3)
    np.testing.assert_allclose(kp[:10, :2], einstein_shape[:10], atol=1e-9)
    assert list(kp[:10, 2]) == [2, 2, 1, 2, 2, 2, 2, 2, 2, 2] and (kp[10:] == 0).all()
    assert ann["num_keypoints"] == 10
    lo, hi = einstein_shape[:10].min(0), einstein_shape[:10].max(0)
    np.testing.assert_allclose(ann["bbox"], [lo[0], lo[1], *(hi - lo)])
    items = {it.file_name: it for it in read_coco(tmp_path / "coco" / "keypoints.json")}
    back = items["bob/neutral.png"]
    np.testing.assert_allclose(back.shape, einstein_shape, atol=1e-9)
    assert back.visible.all()
