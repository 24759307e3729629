"""Opening bad files in the GUI: a message box gives the reason (file and cause) and the window stays usable."""

from __future__ import annotations

import shutil
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFileDialog, QMessageBox

import resources

EINSTEIN_JPG = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


@pytest.fixture
def boxes(monkeypatch) -> list[tuple[str, str, str]]:
    """Every message box shown, as (kind, title, text); none is really opened."""
    shown: list[tuple[str, str, str]] = []
    for kind in ("warning", "critical", "information"):
        def record(parent, title, text, *args, _kind=kind, **kwargs):
            shown.append((_kind, title, text))
            return QMessageBox.StandardButton.Ok
        monkeypatch.setattr(QMessageBox, kind, staticmethod(record))
    return shown


@pytest.fixture
def bad_dataset(tmp_path) -> Path:
    """p0/neutral.jpg is text; p0/happy-extreme.png is fine but its labels are 40 points; p1/neutral.png is fine."""
    root = tmp_path / "ds"
    photo = cv2.resize(cv2.imread(str(EINSTEIN_JPG)), None, fx=0.3, fy=0.3)
    (root / "p0").mkdir(parents=True)
    (root / "p1").mkdir()
    (root / "p0" / "neutral.jpg").write_text("a shopping list, not a photo")
    cv2.imwrite(str(root / "p0" / "happy-extreme.png"), photo)
    (root / "p0" / "happy-extreme.pts").write_text("version: 1\nn_points: 40\n{\n" + "1 2\n" * 40 + "}\n")
    cv2.imwrite(str(root / "p1" / "neutral.png"), photo)
    return root


@pytest.fixture
def bad_window(qtbot, bad_dataset):
    """A main window, not quiet, on ``bad_dataset``."""
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = False  # message boxes on: that is what is under test (they are recorded, not shown)
    qtbot.addWidget(w)
    w.resize(1000, 700)
    w.show()
    qtbot.waitExposed(w)
    w.open_dataset(bad_dataset)
    return w


def test_bad_photo_and_bad_labels_show_the_reason_and_keep_the_window_usable(qtbot, bad_window, boxes, bad_dataset,
                                                                              tmp_path):
    assert bad_window.open_image("p0", "neutral") is False
    kind, title, text = boxes[-1]
    assert kind == "warning" and title == "Open photo"
    assert str(bad_dataset / "p0" / "neutral.jpg") in text and "not a readable image" in text
    assert bad_window.open_image("p0", "happy-extreme") is False
    kind, title, text = boxes[-1]
    assert kind == "warning" and "happy-extreme.pts" in text and "40 points" in text
    assert len(boxes) == 2
    # Still usable: a good cell opens in the labelling view with its photo.
    assert bad_window.open_image("p1", "neutral") is True
    assert bad_window.labelling.key == ("p1", "neutral")
    assert bad_window.current_view_name() == "Label"
    canvas, doc = bad_window.labelling.canvas, bad_window.labelling.doc
    qtbot.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                     canvas.viewport_pos((60.0, 80.0)))  # a real click places the first point
    np.testing.assert_allclose(doc.points[0], (60.0, 80.0), atol=1.0 / canvas.zoom + 1e-6)
    assert bad_window.undo_stack.count() == 1
    assert len(boxes) == 2
    bad_window.grab().save(str(tmp_path / "after-bad-files.png"))


@pytest.mark.parametrize("content,reason", [(b"", "empty file"), (b"GIF89a garbage", "not a readable image")])
def test_synthesis_view_open_photo_reports_bad_files(qtbot, boxes, monkeypatch, tmp_path, content, reason):
    from gui.synthesis_view import SynthesisView

    view = SynthesisView()
    qtbot.addWidget(view)
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(content)
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(bad), "")))
    view._open_dialog()
    assert [b[:2] for b in boxes] == [("warning", "Open photo")]
    assert str(bad) in boxes[0][2] and reason in boxes[0][2]
    assert view.image is None  # nothing half-opened
    # A good photo with its landmarks still opens afterwards, through the same dialog.
    good = tmp_path / "good.jpg"
    shutil.copyfile(EINSTEIN_JPG, good)
    shutil.copyfile(EINSTEIN_PTS, tmp_path / "good.pts")
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(good), "")))
    view._open_dialog()
    assert len(boxes) == 1
    assert view.image is not None and view.image.shape[:2] == (1024, 817)


def test_synthesis_view_reports_degenerate_landmarks(qtbot, boxes, monkeypatch, tmp_path):
    from gui.synthesis_view import SynthesisView

    view = SynthesisView()
    qtbot.addWidget(view)
    photo = tmp_path / "face.jpg"
    shutil.copyfile(EINSTEIN_JPG, photo)
    (tmp_path / "face.pts").write_text("version: 1\nn_points: 68\n{\n" + "50 50\n" * 68 + "}\n")
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(photo), "")))
    view._open_dialog()
    assert [b[:2] for b in boxes] == [("warning", "Open photo")]
    assert "face.pts" in boxes[0][2] and "coincide" in boxes[0][2]
    assert view.image is None


def test_inspector_open_photo_reports_bad_files(qtbot, boxes, monkeypatch, tmp_path):
    from gui.inspector_view import InspectorView

    view = InspectorView()
    qtbot.addWidget(view)
    bad = tmp_path / "bomb.png"  # a PNG declaring 30000 × 30000 pixels
    data = bytearray(cv2.imencode(".png", np.zeros((1, 1), np.uint8))[1].tobytes())
    ihdr = bytearray(data[12:29])
    ihdr[4:8] = (30000).to_bytes(4, "big")
    ihdr[8:12] = (30000).to_bytes(4, "big")
    data[12:29] = ihdr
    data[29:33] = zlib.crc32(bytes(ihdr)).to_bytes(4, "big")
    bad.write_bytes(bytes(data))
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(bad), "")))
    view._open_dialog()
    assert [b[:2] for b in boxes] == [("warning", "Open photo")]
    assert str(bad) in boxes[0][2] and "exceeds the limit" in boxes[0][2]
