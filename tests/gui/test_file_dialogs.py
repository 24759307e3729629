"""File dialogs (issue 22 #8): New dataset takes a typed new folder name, the detail columns are not elided, and
export dialogs start where the last export went."""

from __future__ import annotations

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QApplication, QDialogButtonBox, QFileDialog, QLineEdit, QTreeView

from tests.gui.widgets import open_window


def _when_dialog(act) -> None:
    """Run ``act(dialog)`` on the first visible QFileDialog, as soon as it is shown."""
    def poll() -> None:
        dialogs = [w for w in QApplication.topLevelWidgets() if isinstance(w, QFileDialog) and w.isVisible()]
        if dialogs:
            act(dialogs[0])
        else:
            QTimer.singleShot(10, poll)

    QTimer.singleShot(0, poll)


def test_new_dataset_takes_a_typed_new_folder_name(qtbot, tmp_path):
    """Walkthrough: typing a new folder's name in New dataset's dialog answered "Directory not found"."""
    w = open_window(qtbot, tmp_path / "first", create=True)

    def type_name(dialog: QFileDialog) -> None:
        dialog.setDirectory(str(tmp_path))
        edit = dialog.findChild(QLineEdit, "fileNameEdit")
        edit.setFocus()
        qtbot.keyClicks(edit, "my-faces")
        create = dialog.findChild(QDialogButtonBox).button(QDialogButtonBox.StandardButton.Save) or \
            dialog.findChild(QDialogButtonBox).buttons()[0]
        assert create.text().replace("&", "") == "Create"
        qtbot.mouseClick(create, Qt.MouseButton.LeftButton)

    _when_dialog(type_name)
    w.actions_by_name["new_dataset"].trigger()  # File ▸ New dataset…
    assert w.workspace.root == tmp_path / "my-faces" and (tmp_path / "my-faces").is_dir()


def test_file_dialog_columns_fit_their_contents(qtbot, tmp_path):
    """Walkthrough: file dialogs cut their Type and Date columns ("GIF…age", "24 12 2…6 21:31"): Qt restores the
    column widths an earlier dialog left in its settings, however narrow."""
    from PySide6.QtCore import QStandardPaths

    w = open_window(qtbot, tmp_path / "ds", create=True)
    for name in ("a-long-animation-name.gif", "b.png", "c.pts"):
        (tmp_path / name).write_bytes(b"x" * 5000)
    widths = []

    def measure(dialog: QFileDialog, tries: list = [0]) -> None:  # noqa: B006 (a counter across the retries)
        view = dialog.findChild(QTreeView, "treeView")
        tries[0] += 1
        if view.model().rowCount(view.rootIndex()) < 4 and tries[0] < 300:  # the folder is still being listed
            QTimer.singleShot(10, lambda: measure(dialog))
            return
        QApplication.processEvents()
        header = view.header()
        widths.extend((header.sectionSize(c), view.sizeHintForColumn(c), header.sectionSizeHint(c))
                      for c in range(1, header.count()) if not header.isSectionHidden(c))
        dialog.grab().save(str(tmp_path / "file-dialog.png"))
        dialog.reject()

    QStandardPaths.setTestModeEnabled(True)  # the test's own Qt settings, not the user's
    try:
        first = QFileDialog(w, "Export", str(tmp_path))
        first.setOption(QFileDialog.Option.DontUseNativeDialog)
        first.show()
        header = first.findChild(QTreeView, "treeView").header()
        for c in range(1, header.count()):
            header.resizeSection(c, 30)  # the narrow widths an earlier dialog leaves behind
        first.close()
        first.deleteLater()
        QApplication.processEvents()
        _when_dialog(measure)
        QFileDialog.getSaveFileName(w, "Export", str(tmp_path / "x.gif"), "All (*)")
    finally:
        QStandardPaths.setTestModeEnabled(False)
    assert len(widths) == 3
    assert all(size >= max(content, title) for size, content, title in widths), widths


def test_exports_start_where_the_last_export_went(qtbot, window, tmp_path, monkeypatch):
    """Walkthrough: export dialogs started in the dataset folder (COCO: ``keypoints.json`` inside it) or the photo's
    folder, not where the user exported last."""
    import resources

    asked = []
    out = tmp_path / "exports"
    out.mkdir()
    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(
        lambda parent, title, start="", filters="": (asked.append(start), (str(out / "faces.json"), ""))[1]))
    monkeypatch.setattr(QFileDialog, "getExistingDirectory", staticmethod(
        lambda parent, title, start="": (asked.append(start), str(out / "lj"))[1]))
    window.actions_by_name["export_coco"].trigger()
    assert window.wait_for_tasks() and (out / "faces.json").is_file()
    window.actions_by_name["export_ljson"].trigger()
    assert window.wait_for_tasks()
    root = window.workspace.root
    assert asked[0] == str(root.parent / f"{root.name}-keypoints.json")  # beside the dataset, named after it
    assert asked[1] == str(out)  # where the COCO file went
    view = window.synthesis  # the synthesis view's exports follow the same folder
    view.open_photo(resources.path("samples", "einstein.jpg"), resources.path("samples", "einstein.pts"),
                    source="neutral")
    view.wait_for_preview()
    monkeypatch.setattr(QFileDialog, "getSaveFileName", staticmethod(
        lambda parent, title, start="", filters="": (asked.append(start), ("", ""))[1]))
    qtbot.mouseClick(view.export_image_button, Qt.MouseButton.LeftButton)
    assert asked[2].startswith(str(out / "lj" / "einstein-"))
