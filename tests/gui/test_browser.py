"""The dataset browser: grid states, adding people and photos (drag and drop), opening a cell."""

from __future__ import annotations

import warnings

import numpy as np
from PySide6.QtCore import QMimeData, QPointF, Qt, QUrl
from PySide6.QtGui import QDragEnterEvent, QDragMoveEvent, QDropEvent
from PySide6.QtWidgets import QApplication

from engine.constants import EXPRESSIONS


def cell(window, person, expr):
    return window.browser.grid.item(window.browser.people().index(person), EXPRESSIONS.index(expr))


def test_grid_shows_people_expressions_and_states(window):
    b = window.browser
    assert b.people() == ["bob", "einstein"]
    assert b.grid.columnCount() == 13
    assert cell(window, "einstein", "neutral").text() == "unlabelled"
    assert cell(window, "einstein", "sad-moderate").text() == "no image"
    assert cell(window, "bob", "neutral").text() == "68/78\n10 to confirm"  # 68-point file: 68–77 derived
    assert not cell(window, "einstein", "neutral").icon().isNull()  # thumbnail


def test_editing_updates_the_cell_state(qtbot, window, einstein_shape):
    window.open_image("einstein", "neutral")
    for i in range(5):
        window.labelling.doc.place_current(tuple(einstein_shape[i]))
    window.flush()
    assert cell(window, "einstein", "neutral").text() == "5/78"
    window.open_image("bob", "neutral")
    window.labelling.accept_suggestions()
    window.flush()
    assert cell(window, "bob", "neutral").text().startswith("✓")


def test_add_person_and_drop_a_photo_on_a_cell(qtbot, window, dataset_dir):
    assert window.add_person("zoe") == "zoe"
    assert window.add_person("../x") is None  # refused with a message, nothing created
    assert not (dataset_dir.parent / "x").exists()
    grid = window.browser.grid
    row, col = window.browser.people().index("zoe"), EXPRESSIONS.index("surprise-moderate")
    grid.scrollTo(grid.model().index(row, col))
    rect = grid.visualRect(grid.model().index(row, col))
    md = QMimeData()
    md.setUrls([QUrl.fromLocalFile(str(dataset_dir / "einstein" / f)) for f in ("neutral.jpg", "happy-moderate.png")])
    a, b, m = Qt.DropAction.CopyAction, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier
    with warnings.catch_warnings():  # Qt 6 marks the QPoint constructors deprecated; they are what a drag sends
        warnings.simplefilter("ignore", DeprecationWarning)
        enter = QDragEnterEvent(rect.center(), a, md, b, m)
        move = QDragMoveEvent(rect.center(), a, md, b, m)
    for ev in (enter, move):
        QApplication.sendEvent(grid.viewport(), ev)
        assert ev.isAccepted()
    QApplication.sendEvent(grid.viewport(), QDropEvent(QPointF(rect.center()), a, md, b, m))
    # Two files dropped on one cell fill it and the next one, in file-name order.
    assert (dataset_dir / "zoe" / "surprise-moderate.png").exists()
    assert (dataset_dir / "zoe" / "surprise-extreme.jpg").exists()
    assert cell(window, "zoe", "surprise-extreme").text() == "unlabelled"
    assert window.open_image("zoe", "surprise-extreme")
    assert window.current_view_name() == "Label"


def test_double_click_opens_the_cell(qtbot, window):
    grid = window.browser.grid
    row, col = window.browser.people().index("einstein"), EXPRESSIONS.index("happy-moderate")
    rect = grid.visualRect(grid.model().index(row, col))
    qtbot.mouseClick(grid.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())  # a real double-click
    qtbot.mouseDClick(grid.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())
    assert window.labelling.key == ("einstein", "happy-moderate")
    assert window.labelling.image.shape == (240, 200, 3)


def test_next_image_walks_the_cells_with_photos(window):
    window.next_image()
    first = window.labelling.key
    seen = [first]
    for _ in range(3):
        window.next_image()
        seen.append(window.labelling.key)
    assert seen == [("bob", "neutral"), ("einstein", "neutral"), ("einstein", "happy-moderate"), ("bob", "neutral")]
    window.previous_image()
    assert window.labelling.key == ("einstein", "happy-moderate")
    assert np.isnan(window.labelling.doc.points).all()


def test_add_photo_dialog_defaults_to_the_selected_cell(qtbot, window, dataset_dir):
    from gui.dialogs import AddPhotoDialog

    window.browser.select_cell("einstein", "fear-extreme")
    dlg = AddPhotoDialog(window.workspace.people(), *window.browser.current_cell())
    qtbot.addWidget(dlg)
    dlg.file.setText(str(dataset_dir / "bob" / "neutral.png"))
    person, expr, path = dlg.values()
    assert (person, expr) == ("einstein", "fear-extreme")
    assert window.add_image(person, expr, path) == dataset_dir / "einstein" / "fear-extreme.png"
    assert window.add_image("einstein", "fear-extreme", dataset_dir / "nope.png") is None  # refused, said why
    assert "no such file" in window.statusBar().currentMessage()


def test_an_empty_dataset_says_how_to_begin(qtbot, tmp_path):
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "new", create=True)
    heading = w.browser.heading.text()
    assert "Add person" in heading and "Import labels" in heading
    w.add_person("p1")
    assert "1 person," in w.browser.heading.text() and "Add person" not in w.browser.heading.text()


def test_browser_heading_counts_a_cell_labelled_in_this_session(astronaut_window):
    w = astronaut_window
    assert "0 of 13 cells fully labelled" in w.browser.heading.text()
    w.labelling.auto_fit()
    assert w.labelling.wait_for_auto_fit()  # the fit runs off the GUI thread
    w.labelling.accept_suggestions()
    w.flush()  # autosave
    assert "1 of 13 cells fully labelled" in w.browser.heading.text()
    w.undo()  # back to suggestions only
    w.flush()
    assert "0 of 13 cells fully labelled" in w.browser.heading.text()


def test_a_partly_labelled_cells_thumbnail_shows_the_face(qtbot, window, einstein_shape, dataset_dir):
    """Walkthrough #11: a cell with a few points got a thumbnail cropped to those points: a thin sliver."""
    from engine.fitting.detect import detect_face
    from engine.files.imageio import read_image
    from gui.browser_view import THUMB

    window.open_image("einstein", "neutral")
    canvas = window.labelling.canvas
    for i in range(3):  # three points down the jaw: a box a few pixels wide
        qtbot.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, pos=canvas.viewport_pos(tuple(einstein_shape[i])))
    with qtbot.waitSignal(window.browser.faces_found, timeout=30_000):  # the face is found off the GUI thread
        window.flush()
    pm = cell(window, "einstein", "neutral").icon().pixmap(THUMB)
    assert pm.width() >= 0.6 * pm.height() and pm.height() >= 0.9 * THUMB.height(), (pm.width(), pm.height())
    x, y, w, h = window.workspace.status("einstein", "neutral").box  # the crop holds the detector's face
    fx, fy, fw, fh = detect_face(read_image(dataset_dir / "einstein" / "neutral.jpg")).box
    assert x <= fx + 1 and y <= fy + 1 and x + w >= fx + fw - 1 and y + h >= fy + fh - 1


def test_an_invalid_person_id_keeps_the_box_open_with_what_was_typed(qtbot, window):
    """Walkthrough #9: an invalid person id closed the input box, so the user typed it all again."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QLabel, QLineEdit

    seen = {}

    def type_into_the_box() -> None:
        box = QApplication.activeModalWidget()
        edit = box.findChild(QLineEdit)
        qtbot.keyClicks(edit, "zoe smith")
        qtbot.keyClick(edit, Qt.Key.Key_Return)
        seen.update(open=box.isVisible(), text=edit.text(), says=" ".join(lab.text() for lab in box.findChildren(QLabel)))
        if box.isVisible():  # correct it in place: the space becomes an underscore
            qtbot.keyClick(edit, Qt.Key.Key_Home)
            for _ in range(3):
                qtbot.keyClick(edit, Qt.Key.Key_Right)
            qtbot.keyClick(edit, Qt.Key.Key_Delete)
            qtbot.keyClicks(edit, "_")
            qtbot.keyClick(edit, Qt.Key.Key_Return)
        if box.isVisible():
            box.reject()  # never leave a modal box behind

    QTimer.singleShot(0, type_into_the_box)
    window.actions_by_name["add_person"].trigger()  # Dataset ▸ Add person…
    assert seen["open"] and seen["text"] == "zoe smith" and "letters, digits" in seen["says"]
    assert "zoe_smith" in window.browser.people()


def test_messages_say_it_once_and_do_not_outlive_their_dataset(qtbot, window, tmp_path, monkeypatch):
    """Walkthrough #9: "Add photo…." had a double period; status messages survived switching datasets; the
    dataset dialogs started in the process's working directory."""
    grid = window.browser.grid
    index = grid.model().index(window.browser.people().index("einstein"), EXPRESSIONS.index("sad-moderate"))
    qtbot.mouseClick(grid.viewport(), Qt.MouseButton.LeftButton, pos=grid.visualRect(index).center())  # a double-
    qtbot.mouseDClick(grid.viewport(), Qt.MouseButton.LeftButton, pos=grid.visualRect(index).center())  # click
    message = window.statusBar().currentMessage()
    assert "no photo yet" in message and "…." not in message and message.endswith("Add photo…")
    import gui.file_dialogs

    other, starts = tmp_path / "other", []
    monkeypatch.setattr(gui.file_dialogs, "ask_new_folder",  # (the real dialog: tests/gui/test_file_dialogs.py)
                        lambda parent, title, start="": (starts.append(start), other)[1])
    window.actions_by_name["new_dataset"].trigger()  # File ▸ New dataset…
    assert window.workspace.root == other and "no photo yet" not in window.statusBar().currentMessage()
    assert starts == [str(window.browser.workspace.root.parent)]  # beside the dataset that was open


def test_the_heading_and_the_train_dialog_count_the_same_photos(qtbot, window, monkeypatch):
    """Walkthrough (issue 22 #8): the heading said "0 of 169 cells labelled" while the Train dialog said "11
    labelled photos": the heading also counts the photos with landmarks, as training (and its dialog) does."""
    from PySide6.QtWidgets import QMessageBox

    ws = window.workspace
    truth = sum(1 for p in ws.people() for e in EXPRESSIONS
                if ws.image_path(p, e) is not None and ws.landmark_path(p, e) is not None)
    assert truth == 1  # bob/neutral: 68 points, the derived ones unconfirmed
    heading = window.browser.heading.text()
    assert "0 of 26 cells fully labelled, 1 photo with landmarks" in heading
    asked = []
    monkeypatch.setattr(QMessageBox, "exec", lambda box: asked.append(box.text()) or 0)
    assert window.train_models_dialog() is None  # no button clicked: cancelled
    assert "only 1 photo with landmarks" in asked[0]
