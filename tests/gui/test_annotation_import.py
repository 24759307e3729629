"""The window's import and export menus over the engine's readers and writers: a 300-W folder, a CVAT COCO file
(with a box-only annotation), COCO export into the file the user names, 68-point labels exported as 68 points."""

from __future__ import annotations

import json
import shutil

import numpy as np
from PySide6.QtWidgets import QFileDialog

import resources
from engine.shapes.shapes_io import read_landmarks
from tests.gui.widgets import open_window

EINSTEIN_JPG = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


def _w300(folder):
    """A flat 300-W folder: two photos with 68 points beside them, and a stray .pts with no photo."""
    folder.mkdir()
    for name in ("einstein_a", "einstein_b"):
        shutil.copyfile(EINSTEIN_JPG, folder / f"{name}.jpg")
        shutil.copyfile(EINSTEIN_PTS, folder / f"{name}.pts")
    (folder / "notes.pts").write_text("1 2\n3 4\n")
    return folder


def test_300w_folder_imports_from_the_file_menu(qtbot, tmp_path, monkeypatch):
    src = _w300(tmp_path / "w300")
    w = open_window(qtbot, tmp_path / "ds", create=True)
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", staticmethod(lambda *a, **k: str(src)))
    w.actions_by_name["import_folder"].trigger()  # File ▸ Import labels…
    assert w.wait_for_tasks()  # the import runs off the GUI thread
    ws = w.workspace
    assert ws.people() == ["einstein_a", "einstein_b"]  # imported 0 files before: NAME.pts is not <person>_<expr>
    for person in ws.people():
        assert ws.image_path(person, "neutral").name == "neutral.jpg"
        assert ws.landmark_path(person, "neutral") is not None
    message = w.statusBar().currentMessage()
    assert "Imported 2 labelled cells" in message and "found 3 annotation(s), read 3, skipped 1" in message
    assert "notes.pts" in message and "no photo beside it" in message
    assert w.browser.grid.rowCount() == 2
    w.browser.grab().save(str(tmp_path / "browser-300w.png"))


CVAT = {
    "categories": [{"id": 1, "name": "face", "supercategory": "", "keypoints": [str(i + 1) for i in range(68)],
                    "skeleton": []},
                   {"id": 2, "name": "hat", "supercategory": "", "keypoints": [], "skeleton": []}],
    "images": [{"id": 1, "width": 817, "height": 1024, "file_name": "alice_happy-extreme.jpg"}],
    "annotations": [{"id": 2, "image_id": 1, "category_id": 2, "bbox": [1.0, 2.0, 30.0, 40.0], "area": 1200.0,
                     "iscrowd": 0, "segmentation": []}],
}


def test_a_cvat_coco_file_imports_its_skeletons_and_counts_the_box(qtbot, tmp_path, monkeypatch):
    src = tmp_path / "cvat"
    src.mkdir()
    shutil.copyfile(EINSTEIN_JPG, src / "alice_happy-extreme.jpg")
    pts = read_landmarks(EINSTEIN_PTS)
    doc = json.loads(json.dumps(CVAT))
    doc["annotations"].insert(0, {"id": 1, "image_id": 1, "category_id": 1, "iscrowd": 0, "num_keypoints": 68,
                                  "keypoints": [v for x, y in pts for v in (float(x), float(y), 2)]})
    (src / "person_keypoints_default.json").write_text(json.dumps(doc))
    w = open_window(qtbot, tmp_path / "ds", create=True)
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        staticmethod(lambda *a, **k: (str(src / "person_keypoints_default.json"), "")))
    w.actions_by_name["import_file"].trigger()  # File ▸ Import annotation file…
    assert w.wait_for_tasks()
    ws = w.workspace
    assert ws.people() == ["alice"] and ws.image_path("alice", "happy-extreme") is not None
    np.testing.assert_allclose(np.array(ws.document("alice", "happy-extreme").points)[:68], pts, atol=1e-6)
    message = w.statusBar().currentMessage()
    assert "found 2 annotation(s), read 1, skipped 1" in message and "bbox without keypoints" in message


def test_coco_export_writes_the_file_named_and_68_point_labels_stay_68(qtbot, tmp_path, monkeypatch):
    src = _w300(tmp_path / "w300")
    w = open_window(qtbot, tmp_path / "ds", create=True)
    w.import_folder(src)
    target = tmp_path / "out" / "faces"  # no extension given in the dialog: .json is added
    (tmp_path / "out").mkdir()
    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(lambda *a, **k: (str(target), "")))
    w.actions_by_name["export_coco"].trigger()
    assert w.wait_for_tasks()  # the export runs off the GUI thread
    data = json.loads((tmp_path / "out" / "faces.json").read_text())
    kp = np.array(data["annotations"][0]["keypoints"]).reshape(-1, 3)
    assert kp.shape == (78, 3) and (kp[:68, 2] == 2).all() and (kp[68:, 2] == 1).all()  # derived: unconfirmed
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", staticmethod(lambda *a, **k: str(tmp_path / "pts")))
    w.actions_by_name["export_pts"].trigger()
    assert w.wait_for_tasks()
    out = read_landmarks(tmp_path / "pts" / "einstein_a" / "neutral.pts")
    np.testing.assert_allclose(out, read_landmarks(EINSTEIN_PTS), atol=1e-4)  # 68 in, 68 out (not 78)
    doc = w.workspace.document("einstein_b", "neutral")  # once a derived point is confirmed, all 78 go out
    doc.accept([70])
    w.workspace.record("einstein_b", "neutral")
    w.flush()
    w.actions_by_name["export_pts"].trigger()
    assert w.wait_for_tasks()
    assert read_landmarks(tmp_path / "pts" / "einstein_b" / "neutral.pts").shape == (78, 2)


def test_the_synthesis_view_offers_the_expressions_a_22_point_model_knows(qtbot, tmp_path, ckplus):
    """A model trained on neutral, smile and anger (AR22, its own point order): two sliders, three source choices,
    and the real slider moves the preview."""
    import cv2

    from engine.shapes.dataset import Dataset
    from engine.expressions.expression import ExpressionModel
    from engine.files.imageio import read_image
    from gui.synthesis_view import SynthesisView
    from tests.faces import write_ar22_dataset

    write_ar22_dataset(ckplus, tmp_path / "ar22")
    model = ExpressionModel.from_dataset(Dataset.open(tmp_path / "ar22"), regularisation=3.0)
    grey = cv2.resize(read_image(EINSTEIN_JPG), (410, 512), interpolation=cv2.INTER_AREA)
    shape = model.scheme.derive_from(read_landmarks(EINSTEIN_PTS), "ibug68")[0] * [410 / 817, 512 / 1024]
    v = SynthesisView(model=model)
    qtbot.addWidget(v)
    v.resize(1000, 640)
    v.show()
    v.set_subject(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), shape)
    v.wait_for_preview()
    assert list(v.sliders) == ["happy", "angry"]
    assert [v.source_box.itemText(i) for i in range(v.source_box.count())] == list(model.expressions)
    before = v.state.frame.result.image.copy()
    v.sliders["happy"].setValue(100)
    v.wait_for_preview()
    v.grab().save(str(tmp_path / "synthesis-ar22.png"))
    target = v.state.frame.result.target_shape
    mouth = [model.scheme.index(n) for n in ("mouth_right_corner", "mouth_left_corner")]
    assert np.linalg.norm(target[mouth] - shape[mouth], axis=1).min() > 1.0  # the corners move by pixels
    after = v.state.frame.result.image  # the preview (the view's region) moves the photo with them …
    assert after.shape == before.shape and (np.abs(after.astype(int) - before).max(axis=2) > 10).sum() > 50
    from engine.warping.synthesis import synthesize  # … and so does the final render (the exact warp)

    photo = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    final = synthesize(photo, shape, model, source="neutral", targets={"happy": 1.0})
    assert (np.abs(final.image.astype(int) - photo).max(axis=2) > 10).sum() > 100
    v.close()
