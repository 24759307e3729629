"""Helpers shared by GUI tests: widgets opened and shown the way the tests need them."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent, QWheelEvent
from PySide6.QtWidgets import QApplication

import resources

#: The bundled astronaut photo (no landmarks beside it).
ASTRONAUT = resources.path("samples", "astronaut.png")


def open_inspector(qtbot, photo: Path, size: tuple[int, int], asm=None):
    """An InspectorView shown at ``size`` with ``photo`` opened and its first fit finished."""
    from gui.inspector_view import InspectorView

    v = InspectorView(asm=asm)
    qtbot.addWidget(v)
    v.resize(*size)
    v.show()
    qtbot.waitExposed(v)
    v.open_photo(photo)
    assert v.wait_for_fit() is not None, v.status.text()
    return v


def open_window(qtbot, dataset: Path, *, create: bool = False):
    """A quiet MainWindow (no message boxes) on ``dataset``, shown at 1200×800."""
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.resize(1200, 800)
    w.open_dataset(dataset, create=create)
    w.show()
    qtbot.waitExposed(w)
    return w


def drag(qtbot, widget, start: QPoint, end: QPoint, button=Qt.MouseButton.LeftButton) -> None:
    """A real drag on ``widget`` (a view's viewport): press, two moves with ``button`` held, release."""
    qtbot.mousePress(widget, button, pos=start)
    for t in (0.5, 1.0):
        p = QPointF(start + (end - start) * t)
        QApplication.sendEvent(widget, QMouseEvent(QEvent.Type.MouseMove, p, widget.mapToGlobal(p),
                                                   Qt.MouseButton.NoButton, button, Qt.KeyboardModifier.NoModifier))
    qtbot.mouseRelease(widget, button, pos=end)


def wheel(widget, at: QPoint, notches: float) -> None:
    """A real wheel turn of ``notches`` 15° notches (positive: away from the user, zoom in) on ``widget`` at ``at``."""
    ev = QWheelEvent(QPointF(at), QPointF(widget.mapToGlobal(at)), QPoint(0, 0), QPoint(0, int(120 * notches)),
                     Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase, False)
    QApplication.sendEvent(widget, ev)
