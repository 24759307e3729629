"""Copying the expression of another face onto the synthesis view's photo: the reference read off the GUI thread.

A reference is a photo (its landmarks beside it, else an ASM fit) or a landmark file; the engine
(:meth:`engine.expressions.targets.Reference.from_file`) splits it into its own estimated neutral face and the
expression it shows, with the expression model in use, and the state copies that expression at a strength.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtWidgets import QFileDialog

from engine.errors import MienError

#: What "Copy expression from photo…" offers.
REFERENCE_FILTER = ("Photos and landmarks (*.png *.jpg *.jpeg *.bmp *.tif *.tiff *.webp *.pts *.ljson *.csv);;"
                    "All files (*)")


def copy_expression_from(view: Any, path: str | Path, *, wait: bool = False):
    """Copy the expression of a photo or landmark file onto ``view``'s photo at strength 1: read off the GUI thread
    under a progress dialog; the state gets it when read (a failure is said in the box and the status line).
    Returns the task (``wait``: once it has ended)."""
    from engine.expressions.targets import Reference
    from gui.tasks import run_task

    if view.state.subject is None:
        raise MienError("open a photo first: the expression is copied onto it")
    path = Path(path)
    model = view.state.reference_model()
    asm = view.asm_provider() if view.asm_provider is not None else None

    def job(progress):
        progress(0, 1, f"reading {path.name}")
        return Reference.from_file(model, path, asm=asm)

    def done(reference) -> None:
        if view.state.reference_model() is not model:  # another model arrived meanwhile: read it again
            view.status.setText(f"{path.name}: the expression model changed meanwhile; copy it again")
            return
        view.state.set_like(reference, 1.0)
        view.status.setText(f"copying the expression of {path.name}")

    def failed(message: str) -> None:
        if message != "cancelled":
            view.like_label.setText(f"{path.name}: {message}")
        view.status.setText(f"could not copy the expression of {path.name}: {message}")

    view._copy_task = run_task(view, "Reading the reference face", job, done, failed)
    if wait:
        view._copy_task.wait_done()
    return view._copy_task


def copy_expression_dialog(view: Any, start_dir: str) -> None:
    """"Copy expression from photo…": pick the reference (a photo or a landmark file) and copy it."""
    if view.state.subject is None:
        view.status.setText("open a photo first: the expression is copied onto it")
        return
    path, _ = QFileDialog.getOpenFileName(view, "Copy expression from photo", start_dir, REFERENCE_FILTER)
    if path:
        copy_expression_from(view, path)
