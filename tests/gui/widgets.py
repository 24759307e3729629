"""Helpers shared by GUI tests: widgets opened and shown the way the tests need them."""

from __future__ import annotations

from pathlib import Path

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
