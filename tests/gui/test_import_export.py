"""Import CK+-style and flat folders, export .pts / LJSON / COCO keypoints, and read everything back."""

from __future__ import annotations

import json
import shutil

import cv2
from PySide6.QtCore import Qt
import numpy as np
import pytest

from engine.shapes.coco import read_coco
from engine.shapes.shapes_io import read_landmarks, write_landmarks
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
    n = ws.export(tmp_path / "out", "pts").n_written
    assert n == len(expected)
    for person, expr in expected:  # 68 in, 68 out: the derived points 68–77 were never confirmed
        truth = read_landmarks(src / person / f"{expr}.pts")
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
    (flat / "notes_whatever.pts").write_text("1 2\n")  # no expression id, no photo: not a 300-W face; said
    (flat / "erin_happy-moderate.pts").write_text("version: 1\nn_points: 3\n{\n1 2\n")  # broken: skipped, said
    (flat / "_neutral.pts").write_text("1 2\n3 4\n")  # no person id: skipped, said
    ws = Workspace.open(dataset_dir)
    assert ws.import_folder(flat) == [("carol", "sad-extreme"), ("dave", "neutral")]
    assert len(ws.import_problems) == 3 and any("erin_happy-moderate.pts" in p for p in ws.import_problems)
    assert any("notes_whatever.pts" in p for p in ws.import_problems)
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
    n = ws.export(tmp_path / "coco", "coco").n_written
    assert n == 2  # einstein/neutral (10 points) and bob/neutral (68 + 10 derived)
    data = json.loads((tmp_path / "coco" / "keypoints.json").read_text())
    cat = data["categories"][0]
    assert cat["keypoints"] == list(face78.names)
    assert [1, 2] in cat["skeleton"] and [60, 49] in cat["skeleton"]  # jaw edge; outer lip closed (1-based)
    # photos named relative to the COCO file's folder (where COCO loaders look), not to the dataset
    images = {(tmp_path / "coco" / im["file_name"]).resolve(): im for im in data["images"]}
    photo = (dataset_dir / "einstein" / "neutral.jpg").resolve()
    h, w = cv2.imread(str(photo)).shape[:2]
    assert (images[photo]["width"], images[photo]["height"]) == (w, h)
    ann = next(a for a in data["annotations"] if images[photo]["id"] == a["image_id"])
    kp = np.array(ann["keypoints"]).reshape(-1, 3)
    np.testing.assert_allclose(kp[:10, :2], einstein_shape[:10], atol=1e-9)
    assert list(kp[:10, 2]) == [2, 2, 1, 2, 2, 2, 2, 2, 2, 2] and (kp[10:] == 0).all()
    assert ann["num_keypoints"] == 10
    lo, hi = einstein_shape[:10].min(0), einstein_shape[:10].max(0)
    np.testing.assert_allclose(ann["bbox"], [lo[0], lo[1], *(hi - lo)])
    items = {(tmp_path / "coco" / it.file_name).resolve(): it for it in read_coco(tmp_path / "coco" / "keypoints.json")}
    back = items[(dataset_dir / "bob" / "neutral.png").resolve()]
    np.testing.assert_allclose(back.shape, einstein_shape, atol=1e-9)
    assert back.visible[:68].all() and not back.visible[68:].any()  # derived, unconfirmed: v = 1


def _visible_progress(window):
    from PySide6.QtWidgets import QProgressDialog

    return [d for d in window.findChildren(QProgressDialog) if d.isVisible()]


def test_import_and_export_run_off_the_gui_thread_with_progress(qtbot, window, tmp_path, ckplus, monkeypatch):
    """Walkthrough #7: exporting 423 cells blocked the window for 4–8 s without progress, and so did importing."""
    import threading

    from PySide6.QtWidgets import QFileDialog

    import gui.workspace as workspace

    writers = []
    for name in ("atomic_write_bytes", "write_landmarks"):  # what import and export write with
        real = getattr(workspace, name)
        monkeypatch.setattr(workspace, name, lambda *a, _real=real, **k: (writers.append(threading.current_thread()),
                                                                           _real(*a, **k))[1])
    src = tmp_path / "ck"
    for person in sorted(p.name for p in ckplus.iterdir() if p.is_dir())[:2]:
        shutil.copytree(ckplus / person, src / person)
    chosen = []
    monkeypatch.setattr(QFileDialog, "getExistingDirectory",
                        lambda parent, title, start="": (chosen.append((title, start)), str(folder))[1])
    folder = src
    window.actions_by_name["import_folder"].trigger()  # File ▸ Import labels…
    assert _visible_progress(window)  # the action returned at once, the dialog shows the progress
    qtbot.waitUntil(lambda: "Imported" in window.statusBar().currentMessage(), timeout=60_000)
    n = len(list(src.rglob("*.pts")))
    assert f"Imported {n} labelled cells" in window.statusBar().currentMessage()
    assert writers and threading.main_thread() not in writers
    assert len(window.browser.people()) == 4
    writers.clear()
    folder = tmp_path / "out"
    window.actions_by_name["export_ljson"].trigger()  # File ▸ Export LJSON…
    assert _visible_progress(window)
    qtbot.waitUntil(lambda: "Exported" in window.statusBar().currentMessage(), timeout=60_000)
    assert len(writers) == n + 1 and threading.main_thread() not in writers  # + bob/neutral
    assert len(list(folder.rglob("*.ljson"))) == n + 1
    # #9: the dialogs start in the dataset's folder and name the format as it is spelt
    # (issue 22 #8: an export starts beside the dataset, then where the last export went)
    assert [start for _, start in chosen] == [str(window.workspace.root), str(window.workspace.root.parent)]
    assert chosen[1][0] == "Export LJSON files into a folder"


def test_export_says_which_cells_it_left_out(qtbot, window, tmp_path, einstein_shape, monkeypatch):
    """Walkthrough #9: "Exported 3 cell(s)" did not say that 420 cells were skipped, nor why."""
    from PySide6.QtWidgets import QFileDialog

    doc = window.workspace.document("einstein", "neutral")
    for i in range(5):
        doc.place_current(tuple(einstein_shape[i]))
    window.workspace.record("einstein", "neutral")
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", lambda *a, **k: str(tmp_path / "pts"))
    window.actions_by_name["export_pts"].trigger()
    qtbot.waitUntil(lambda: "Exported" in window.statusBar().currentMessage(), timeout=30_000)
    message = window.statusBar().currentMessage()
    # bob/neutral's 68 points + 10 derived ones are all positioned; einstein/neutral has 5 of 78
    assert message.startswith("Exported 1 cell as .pts files to") and "skipped 1 cell with points to place" in message
    assert "(.pts cannot hold missing points" in message


def _tree(root):
    """Every file and folder under ``root`` with its size and modification time."""
    return {str(p.relative_to(root)): (p.is_dir(), p.stat().st_size if p.is_file() else 0, p.stat().st_mtime_ns)
            for p in root.rglob("*")}


def test_a_cancelled_import_is_rolled_back(qtbot, window, helen_test, monkeypatch, tmp_path):
    """Walkthrough (issue 22 #4): cancelling an import of helen-test after 0.4 s kept 98 people (196 files) and
    said only "Import cancelled."; Cancel, pressed on the real progress dialog mid-import, must leave the dataset
    exactly as it was, and say so."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QFileDialog, QPushButton

    from gui.tasks import TaskDialog

    from engine.shapes.dataset import labelled_images

    src = tmp_path / "helen"
    src.mkdir()
    for item in labelled_images(helen_test)[:80]:  # a flat 300-W folder: NAME.jpg + NAME.pts
        shutil.copyfile(item.image, src / item.image.name)
        shutil.copyfile(item.landmarks, src / item.landmarks.name)
    root = window.workspace.root
    before, people = _tree(root), window.browser.people()
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", staticmethod(lambda *a, **k: str(src)))
    pressed = []

    def watch() -> None:
        tasks = [t for t in getattr(window, "_tasks", []) if isinstance(t, TaskDialog) and t.running]
        if tasks and tasks[0].value() >= 40 and not pressed:  # 40 faces in: people and photos written
            pressed.append(len([p for p in root.iterdir() if p.is_dir()]))
            qtbot.mouseClick(tasks[0].findChild(QPushButton), Qt.MouseButton.LeftButton)
        elif not pressed:
            QTimer.singleShot(2, watch)

    QTimer.singleShot(0, watch)
    window.actions_by_name["import_folder"].trigger()  # File ▸ Import labels…
    assert window.wait_for_tasks()
    assert pressed and pressed[0] > len(people)  # the import had written people when Cancel was pressed
    assert _tree(root) == before and window.browser.people() == people
    assert window.statusBar().currentMessage() == "Import cancelled: nothing was kept, the dataset is as it was before."
    window.grab().save(str(tmp_path / "import-cancelled.png"))
    window.flush()
    assert _tree(root) == before


def test_right_after_an_import_the_grid_shows_whole_ids_and_titles(qtbot, window, helen_test, tmp_path):
    """Walkthrough (issue 22 #8): right after an import the grid briefly showed "neutr" over "neutral" and cut-off
    person ids: the headers were sized a frame after the rows came. Measured the moment the import says it is
    done."""
    from engine.shapes.dataset import labelled_images

    src = tmp_path / "helen"
    src.mkdir()
    for item in labelled_images(helen_test)[:12]:
        shutil.copyfile(item.image, src / item.image.name)
        shutil.copyfile(item.landmarks, src / item.landmarks.name)
    grid, seen = window.browser.grid, []

    def measure(message: str) -> None:
        if message.startswith("Imported"):
            v, h = grid.verticalHeader(), grid.horizontalHeader()
            widest = max(v.fontMetrics().horizontalAdvance(p) for p in window.browser.people())
            titles = [max(h.fontMetrics().horizontalAdvance(line) for line in
                          grid.horizontalHeaderItem(c).text().split("\n")) for c in range(grid.columnCount())]
            seen.append((v.width(), widest, [h.sectionSize(c) - t for c, t in enumerate(titles)]))

    window.statusBar().messageChanged.connect(measure)
    assert window.import_folder(src) == 12
    assert seen, "no 'Imported' message"
    width, widest, room = seen[0]
    assert width >= widest and min(room) >= 0, seen[0]


@pytest.mark.parametrize("points", [9, 15])
def test_after_an_import_no_header_is_narrower_than_its_text_in_a_large_font(qtbot, tmp_path, helen_test, points):
    """Walkthrough (issue 22 #8), with a real font: in a desktop font larger than the default the stretched columns
    stopped at a fixed 84 px, narrower than "moderate" / "surprise" (the "neutr" over "neutral" look), and the
    titles' two lines need their height. Every header section is at least its text (QFontMetrics of the header's
    own font) wide, rows' ids whole, the header two lines tall, right when the import says it is done."""
    import os

    from PySide6.QtGui import QFont
    from PySide6.QtWidgets import QApplication

    from engine.shapes.dataset import labelled_images
    from gui.main_window import MainWindow

    app = QApplication.instance()
    old_font = app.font()
    font = QFont(old_font)
    font.setPointSize(points)
    app.setFont(font)
    try:
        src = tmp_path / "helen"
        src.mkdir()
        for item in labelled_images(helen_test)[:6]:
            shutil.copyfile(item.image, src / item.image.name)
            shutil.copyfile(item.landmarks, src / item.landmarks.name)
        w = MainWindow()
        w.quiet = True
        qtbot.addWidget(w)
        w.resize(1000, 700)
        w.open_dataset(tmp_path / "ds", create=True)
        w.show()
        qtbot.waitExposed(w)
        grid, seen = w.browser.grid, []

        def measure(message: str) -> None:
            if message.startswith("Imported"):
                h, v = grid.horizontalHeader(), grid.verticalHeader()
                fm = h.fontMetrics()
                assert fm.height() > 0 and h.font().pointSize() == points
                lines = [grid.horizontalHeaderItem(c).text().split("\n") for c in range(grid.columnCount())]
                room = [h.sectionSize(c) - max(fm.horizontalAdvance(t) for t in ls) for c, ls in enumerate(lines)]
                ids = max(v.fontMetrics().horizontalAdvance(p) for p in w.browser.people())
                seen.append((min(room), v.width() - ids, h.height() - 2 * fm.lineSpacing()))
                w.grab().save(str(tmp_path / "grid.png"))

        w.statusBar().messageChanged.connect(measure)
        assert w.import_folder(src) == 6
        assert seen, "no 'Imported' message"
        assert min(seen[0]) >= 0, seen[0]
        os.makedirs("/tmp/gui3", exist_ok=True)
        shutil.copyfile(tmp_path / "grid.png", f"/tmp/gui3/grid-after-import-{points}pt.png")
        w.close()
    finally:
        app.setFont(old_font)


def test_on_a_screen_too_small_for_the_grid_no_title_is_cut(qtbot, tmp_path, dataset_dir):
    """The grid as a small screen shows it (the window manager keeps the window narrower than its layout asks): in
    a 15 pt header font the 13 stretched columns stopped at a fixed 84 px, less than "moderate" needs, so titles
    were clipped ("neutr"); now no column is narrower than its widest title line, and the grid scrolls instead."""
    from PySide6.QtGui import QFont

    from gui.browser_view import DatasetBrowserView

    b = DatasetBrowserView()
    qtbot.addWidget(b)
    font = QFont(b.font())
    font.setPointSize(15)
    b.grid.horizontalHeader().setFont(font)
    b.grid.verticalHeader().setFont(font)
    b.resize(640, 480)
    b.show()
    qtbot.waitExposed(b)
    b.set_workspace(Workspace.open(dataset_dir))
    h, v = b.grid.horizontalHeader(), b.grid.verticalHeader()
    fm = h.fontMetrics()
    for c in range(b.grid.columnCount()):
        lines = b.grid.horizontalHeaderItem(c).text().split("\n")
        assert h.sectionSize(c) >= max(fm.horizontalAdvance(t) for t in lines), (c, lines, h.sectionSize(c))
    assert v.width() >= max(v.fontMetrics().horizontalAdvance(p) for p in b.people())
    assert h.height() >= 2 * fm.lineSpacing()
    assert b.grid.horizontalScrollBar().maximum() > 0  # the rest is a scroll away, not squeezed
    import os

    os.makedirs("/tmp/gui3", exist_ok=True)
    b.grab().save("/tmp/gui3/grid-small-screen-15pt.png")


def test_the_dataset_view_fits_a_half_screen_window_with_every_line_whole(qtbot, tmp_path, dataset_dir):
    """The legend was one unwrapped line 979 px wide, so the view could not be narrower than that (a window tiled to
    half of a 1920 px screen is 960): it wraps now, and at 640 px the heading and the legend get the height their
    wrapped text needs (nothing clipped at the top or bottom)."""
    from gui.browser_view import DatasetBrowserView

    b = DatasetBrowserView()
    qtbot.addWidget(b)
    b.resize(640, 480)
    b.show()
    qtbot.waitExposed(b)
    b.set_workspace(Workspace.open(dataset_dir))
    qtbot.wait(50)
    assert b.minimumSizeHint().width() <= 640, b.minimumSizeHint()
    assert b.width() == 640
    for label in (b.heading, b.legend):
        assert label.height() >= label.heightForWidth(label.width()), (label.text()[:40], label.height())
    assert b.legend.heightForWidth(b.legend.width()) > b.legend.fontMetrics().lineSpacing()  # it did wrap
    b.grab().save(str(tmp_path / "dataset-view-640.png"))
