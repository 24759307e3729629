"""The dataset browser: people × the 13 expressions, a thumbnail and a labelling state per cell.

Double-click (or Enter) opens a cell for labelling; dropping an image file on a cell adds it as that cell's photo
(several files fill the row from that cell on, in file-name order).
The view reads cell states from the workspace and asks the main window to change anything (signals).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QPointF, QRect, QSize, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QIcon, QImageIOHandler, QImageReader, QPixmap
from PySide6.QtWidgets import (QAbstractItemView, QHeaderView, QLabel, QStyle, QStyledItemDelegate,
                               QStyleOptionViewItem, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from engine.constants import EXPRESSIONS
from engine.shapes.dataset import IMAGE_EXTENSIONS
from gui.workspace import CellState, Workspace
from gui.worker import PreviewWorker

THUMB = QSize(80, 60)
ROW_HEIGHT = THUMB.height() + 44  # thumbnail over two lines of state text
#: Narrowest column (px), whatever the font; wider where the header's font needs it for a title line.
MIN_COLUMN = 84
CELL_COLOURS = {
    CellState.NO_IMAGE: QColor(236, 236, 236),
    CellState.UNLABELLED: QColor(255, 255, 255),
    CellState.PARTIAL: QColor(255, 243, 196),
    CellState.UNCONFIRMED: QColor(255, 222, 180),
    CellState.LABELLED: QColor(206, 240, 206),
}


def cell_text(state: CellState, n_done: int, n_points: int, n_suggested: int = 0, has_image: bool = True,
              n_skipped: int = 0) -> str:
    """The short state text of a cell (two lines at most)."""
    text = {
        CellState.NO_IMAGE: "no image",
        CellState.UNLABELLED: "unlabelled",
        CellState.PARTIAL: f"{n_done}/{n_points}",
        CellState.UNCONFIRMED: f"{n_done}/{n_points}\n{n_suggested} to confirm",
        CellState.LABELLED: f"✓ {n_points}/{n_points}",
    }[state]
    if state == CellState.PARTIAL and n_skipped:
        text += f"\n{n_skipped} skipped"
    elif state == CellState.PARTIAL and n_suggested:
        text += f"\n+{n_suggested} suggested"
    if not has_image and state not in (CellState.NO_IMAGE, CellState.UNLABELLED):
        text += " · no image"
    return text


def _detect_faces(request) -> list:
    """Worker thread: find the faces of these cells' photos (cached by the workspace); returns the cells."""
    ws, cells = request
    for person, expression in cells:
        ws.face_box(person, expression)
    return cells


class _CellDelegate(QStyledItemDelegate):
    """Draws a cell's thumbnail centred above its state text."""

    def initStyleOption(self, option, index) -> None:  # noqa: N802 (Qt)
        super().initStyleOption(option, index)
        option.decorationPosition = QStyleOptionViewItem.Position.Top
        option.decorationAlignment = Qt.AlignmentFlag.AlignHCenter
        option.displayAlignment = Qt.AlignmentFlag.AlignHCenter | (
            Qt.AlignmentFlag.AlignVCenter if option.icon.isNull() else Qt.AlignmentFlag.AlignTop)


def column_title(expression: str) -> str:
    """Two-line header: ``happy`` over ``moderate``."""
    return expression.replace("-", "\n")


class _DropGridView(QTableWidget):
    """The table, accepting image files dropped on a cell."""

    dropped = Signal(int, int, list)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setAcceptDrops(True)
        self.viewport().setAcceptDrops(True)
        self.setDragDropMode(QAbstractItemView.DragDropMode.DropOnly)
        self.gesture_at: QPointF | None = None  # global position of the mouse event being handled (or None)

    def _with_gesture(self, event, handler) -> None:
        """Run ``handler(event)`` with :attr:`gesture_at` set: a cell it opens knows where the mouse was."""
        self.gesture_at = event.globalPosition()
        try:
            handler(event)
        finally:
            self.gesture_at = None

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802 (Qt: single-click activation happens here)
        self._with_gesture(event, super().mouseReleaseEvent)

    def mouseDoubleClickEvent(self, event) -> None:  # noqa: N802
        self._with_gesture(event, super().mouseDoubleClickEvent)

    @staticmethod
    def _image_urls(event) -> list[str]:
        md = event.mimeData()
        if not md.hasUrls():
            return []
        return [u.toLocalFile() for u in md.urls() if Path(u.toLocalFile()).suffix.lower() in IMAGE_EXTENSIONS]

    def dragEnterEvent(self, event) -> None:  # noqa: N802 (Qt)
        event.acceptProposedAction() if self._image_urls(event) else event.ignore()

    def dragMoveEvent(self, event) -> None:  # noqa: N802
        ok = self._image_urls(event) and self.indexAt(event.position().toPoint()).isValid()
        event.acceptProposedAction() if ok else event.ignore()

    def dropEvent(self, event) -> None:  # noqa: N802
        files = self._image_urls(event)
        index = self.indexAt(event.position().toPoint())
        if files and index.isValid():
            self.dropped.emit(index.row(), index.column(), sorted(files))
            event.acceptProposedAction()


class DatasetBrowserView(QWidget):
    """The people × expressions grid of a workspace."""

    open_cell = Signal(str, str)
    image_dropped = Signal(str, str, str)  # person, expression, file
    faces_found = Signal(list)  # cells whose thumbnails were re-cropped to the face the detector found

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.workspace: Workspace | None = None
        self._thumbs: dict[tuple, QIcon] = {}
        self._people: list[str] = []
        self._labelled: set[tuple[str, str]] = set()  # cells whose state is LABELLED (for the heading's count)
        #: global mouse position of the click that opened the last cell (None: opened from the keyboard)
        self.opened_at: QPointF | None = None
        self._face_worker: PreviewWorker | None = None  # finds faces for thumbnails (started when first needed)
        self.heading = QLabel("No dataset open: File ▸ Open dataset… (Ctrl+O) or New dataset… (Ctrl+N)", self)
        self.heading.setStyleSheet("font-size: 12pt; padding: 4px;")
        self.heading.setWordWrap(True)  # a long dataset path wraps instead of widening the whole window
        self.grid = _DropGridView(self)
        self.grid.setColumnCount(len(EXPRESSIONS))
        self.grid.setHorizontalHeaderLabels([column_title(e) for e in EXPRESSIONS])
        self.grid.setIconSize(THUMB)
        self.grid.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.grid.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.grid.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.grid.horizontalHeader().setMinimumSectionSize(MIN_COLUMN)
        self.grid.verticalHeader().setDefaultSectionSize(ROW_HEIGHT)
        self.grid.setItemDelegate(_CellDelegate(self.grid))
        self.grid.setWordWrap(True)
        self.grid.cellDoubleClicked.connect(self._activated)
        self.grid.cellActivated.connect(self._activated)
        self.grid.dropped.connect(self._dropped)
        self.legend = QLabel(self)
        self.legend.setTextFormat(Qt.TextFormat.RichText)
        self.legend.setWordWrap(True)  # one line of it was 979 px: a half-screen window on a 1920 px screen cuts it
        self.legend.setText(" &nbsp; ".join(
            f"<span style='color:{CELL_COLOURS[s].darker(112).name()}; font-size:15pt'>■</span> {s.value}"
            for s in CellState) + " &nbsp;·&nbsp; double-click a cell to label it; drop a photo on a cell "
            "to add it")
        lay = QVBoxLayout(self)
        lay.addWidget(self.heading)
        lay.addWidget(self.grid, 1)
        lay.addWidget(self.legend)

    def set_workspace(self, ws: Workspace | None) -> None:
        """Show ``ws``'s grid."""
        self.workspace = ws
        self._thumbs.clear()
        if self._face_worker is not None:
            self._face_worker.restart()  # faces of the previous dataset are not this one's
        self.refresh()

    def _find_faces(self) -> None:
        """Detect, off the GUI thread, the faces that partly labelled cells' thumbnails are cropped to."""
        ws = self.workspace
        if ws is None or not ws.faces_to_find:
            return
        if self._face_worker is None:
            self._face_worker = PreviewWorker(_detect_faces, self, name="thumbnail-faces")
            self._face_worker.frameReady.connect(self._faces_found)
        self._face_worker.submit((ws, sorted(ws.faces_to_find)))

    def _faces_found(self, seq: int, request, cells: list) -> None:
        if request[0] is not self.workspace:
            return
        for person, expression in cells:
            self.refresh_key(person, expression)
        self.faces_found.emit(cells)

    def shutdown(self) -> None:
        """Stop finding faces (the window is closing)."""
        if self._face_worker is not None:
            self._face_worker.restart()  # a result still queued for the GUI thread is dropped
            self._face_worker.close()

    def wait_for_faces(self, timeout_ms: int = 30000) -> bool:
        """Process events until the faces asked for are found and their cells redrawn (tests, screenshots)."""
        return self._face_worker is None or self._face_worker.wait_delivered(timeout_ms)

    def people(self) -> list[str]:
        """The rows, top to bottom."""
        return list(self._people)

    def refresh(self) -> None:
        """Re-read every cell's state and thumbnail."""
        ws = self.workspace
        self._people = [] if ws is None else ws.people()
        people = self.people()
        self.grid.setRowCount(len(people))
        self.grid.setVerticalHeaderLabels(people)
        if ws is None:
            return
        self._labelled = set()
        for r in range(len(people)):
            for c in range(len(EXPRESSIONS)):
                self.refresh_cell(r, c)
        self._fit_headers()
        self.grid.updateGeometries()  # the headers sized for the new rows now, not a frame later ("neutr", cut ids)
        self._update_heading()
        self._find_faces()

    def _fit_headers(self) -> None:
        """No header narrower than its text in the header's own font: every column at least as wide as its widest
        title line ("moderate", "surprise") and the two lines tall, the row header as wide as the longest person
        id. The stretched columns otherwise shrank to a fixed 84 px however large the font ("neutr" over
        "neutral", cut ids)."""
        h, v = self.grid.horizontalHeader(), self.grid.verticalHeader()
        fm = h.fontMetrics()
        margin = 2 * (h.style().pixelMetric(QStyle.PixelMetric.PM_HeaderMargin, None, h) + 4)
        widest = max(fm.horizontalAdvance(line) for e in EXPRESSIONS for line in column_title(e).split("\n"))
        h.setMinimumSectionSize(max(MIN_COLUMN, widest + margin))
        h.setMinimumHeight(2 * fm.lineSpacing() + margin // 2)
        ids = [v.fontMetrics().horizontalAdvance(p) for p in self._people]
        v.setMinimumWidth(max(ids) + margin if ids else 0)

    def _update_heading(self) -> None:
        ws, people, n_labelled = self.workspace, self.people(), len(self._labelled)
        if not people:  # an empty grid gave no clue how to begin (drops need a row to land on)
            self.heading.setText(f"{ws.dataset.name} — {ws.root}   ·   empty: start with Dataset ▸ Add person… "
                                 f"(Ctrl+P) or File ▸ Import labels… (Ctrl+I)   ·   scheme {ws.scheme.name}")
            return
        who = "1 person" if len(people) == 1 else f"{len(people)} people"
        n_photos = ws.photos_with_landmarks()
        with_landmarks = "1 photo" if n_photos == 1 else f"{n_photos} photos"
        self.heading.setText(f"{ws.dataset.name} — {ws.root}   ·   {who}, {n_labelled} of "
                             f"{len(people) * len(EXPRESSIONS)} cells fully labelled, {with_landmarks} with landmarks "
                             f"(training uses these)   ·   scheme {ws.scheme.name}")

    def refresh_cell(self, row: int, col: int) -> None:
        """Re-read one cell."""
        ws = self.workspace
        person, expr = self._people[row], EXPRESSIONS[col]
        st = ws.status(person, expr)
        (self._labelled.add if st.state == CellState.LABELLED else self._labelled.discard)((person, expr))
        item = self.grid.item(row, col)
        if item is None:
            item = QTableWidgetItem()
            self.grid.setItem(row, col, item)
        item.setText(cell_text(st.state, st.n_done, st.n_points, st.n_suggested, st.has_image, st.n_skipped))
        item.setBackground(QBrush(CELL_COLOURS[st.state]))
        item.setForeground(QBrush(QColor(30, 30, 30)))
        item.setToolTip(f"{person} / {expr}: {st.state.value}" + (
            f" ({st.n_skipped} skipped: no position, so training leaves this photo out)" if st.n_skipped else ""))
        item.setIcon(self._thumbnail(ws.image_path(person, expr), st.box))

    def refresh_key(self, person: str, expression: str) -> None:
        """Re-read the cell of ``person`` × ``expression``."""
        people = self.people()
        if person in people:
            self.refresh_cell(people.index(person), EXPRESSIONS.index(expression))
            self._update_heading()  # the "n of m cells labelled" count stayed at its value when the grid was built
            self._find_faces()

    def _thumbnail(self, path: Path | None, box: tuple[float, float, float, float] | None = None) -> QIcon:
        """The photo scaled into THUMB, cropped around the landmarks (``box``) when the cell has some."""
        try:
            stamp = None if path is None else path.stat().st_mtime_ns
        except OSError:  # the photo went away behind our back: no thumbnail, no traceback
            stamp = None
        if stamp is None:
            return QIcon()
        key = (str(path), stamp, box)
        if key not in self._thumbs:
            reader = QImageReader(str(path))
            reader.setAutoTransform(True)
            size = reader.size()
            if box is not None and reader.transformation() == QImageIOHandler.Transformation.TransformationNone:
                x, y, w, h = box
                pad = 0.25 * max(w, h)
                crop = QRect(int(x - pad), int(y - pad), int(w + 2 * pad), int(h + 2 * pad)).intersected(
                    QRect(0, 0, size.width(), size.height()))
                if crop.width() > 4 and crop.height() > 4:
                    reader.setClipRect(crop)
                    size = crop.size()
            if size.isValid():
                reader.setScaledSize(size.scaled(THUMB, Qt.AspectRatioMode.KeepAspectRatio))
            self._thumbs[key] = QIcon(QPixmap.fromImage(reader.read()))
        return self._thumbs[key]

    def current_cell(self) -> tuple[str, str] | None:
        """The selected cell's person and expression."""
        idx = self.grid.currentIndex()
        people = self.people()
        if not idx.isValid() or idx.row() >= len(people):
            return None
        return people[idx.row()], EXPRESSIONS[idx.column()]

    def select_cell(self, person: str, expression: str) -> None:
        """Select the cell of ``person`` × ``expression``."""
        people = self.people()
        if person in people:
            self.grid.setCurrentCell(people.index(person), EXPRESSIONS.index(expression))

    def _activated(self, row: int, col: int) -> None:
        self.opened_at = self.grid.gesture_at  # where the mouse gesture that opens it is (None: the keyboard)
        self.open_cell.emit(self.people()[row], EXPRESSIONS[col])

    def _dropped(self, row: int, col: int, paths: list) -> None:
        """Several photos dropped at once fill the row's cells from the drop cell on, in file-name order."""
        for k, path in enumerate(paths[: len(EXPRESSIONS) - col]):
            self.image_dropped.emit(self.people()[row], EXPRESSIONS[col + k], path)
