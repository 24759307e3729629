"""File dialogs that read well: columns wide enough for what they show, a new folder typed by name, the last
export folder remembered.

Qt's own (non-native) file dialog — the one ``mien gui`` gets on a desktop without a platform file dialog, and
offscreen — sizes its detail columns once, so types and dates come out elided ("GIF…age", "24 12 2…6 21:31").
:func:`install_column_fit` makes every such dialog of the application, the static ``QFileDialog.get…`` ones
included, fit its Size, Type and Date columns to their contents. :func:`ask_new_folder` asks for a folder that
need not exist yet (``getExistingDirectory`` answers a typed new name with "Directory not found"), and
:class:`ExportFolders` remembers where the user last exported to, for the next export dialog.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QEvent, QObject
from PySide6.QtWidgets import QApplication, QFileDialog, QHeaderView, QTreeView, QWidget

_installed: list[QObject] = []


class _ColumnFit(QObject):
    """Application event filter: a QFileDialog being shown gets its detail columns fitted to their contents."""

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt override)
        if event.type() == QEvent.Type.Show and isinstance(obj, QFileDialog):
            fit_columns(obj)
        return False


def fit_columns(dialog: QFileDialog) -> None:
    """The name column takes the room left; Size, Type and Date are as wide as their widest entry (re-measured as
    the dialog lists another folder); the dialog is wide enough for them."""
    view = dialog.findChild(QTreeView, "treeView")
    if view is None:
        return
    header = view.header()
    header.setStretchLastSection(False)
    header.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
    for col in range(1, header.count()):
        header.setSectionResizeMode(col, QHeaderView.ResizeMode.ResizeToContents)
    dialog.setMinimumWidth(max(dialog.minimumWidth(), 820))


def install_column_fit(app: QApplication | None = None) -> None:
    """Fit the columns of every Qt file dialog of ``app`` (default: the running application) from now on; once."""
    app = app or QApplication.instance()
    if app is None or _installed:
        return
    f = _ColumnFit(app)
    app.installEventFilter(f)
    _installed.append(f)


def ask_new_folder(parent: QWidget | None, title: str, start: str) -> Path | None:
    """A folder the user names in ``start`` (typed: it need not exist) or picks (an empty one); None if cancelled."""
    dialog = QFileDialog(parent, title, start)
    dialog.setAcceptMode(QFileDialog.AcceptMode.AcceptSave)
    dialog.setFileMode(QFileDialog.FileMode.AnyFile)
    dialog.setOption(QFileDialog.Option.DontConfirmOverwrite)
    dialog.setLabelText(QFileDialog.DialogLabel.FileName, "Folder:")
    dialog.setLabelText(QFileDialog.DialogLabel.Accept, "Create")
    dialog.setNameFilter("Folders (*)")
    if not dialog.exec() or not dialog.selectedFiles():
        return None
    return Path(dialog.selectedFiles()[0])


class ExportFolders:
    """Where the next export dialog starts: the folder last exported to during this run, else a fallback."""

    def __init__(self) -> None:
        self.last: Path | None = None

    def start(self, fallback: str | Path = "") -> str:
        """The folder to start in: the last export's, while it exists, else ``fallback``."""
        if self.last is not None and self.last.is_dir():
            return str(self.last)
        return str(fallback)

    def used(self, path: str | Path) -> None:
        """An export went to ``path`` (a file, or a folder for per-cell exports)."""
        p = Path(path)
        self.last = p if p.is_dir() else p.parent
