"""QUndoStack commands wrapping the document's diffs; undo/redo switch to the image a diff belongs to."""

from __future__ import annotations

from typing import Callable

from PySide6.QtGui import QUndoCommand

from gui.document import Diff

Applier = Callable[[tuple[str, str], Diff, bool], None]
"""``apply(key, diff, reverse)``: open cell ``key`` if needed and apply (or undo) ``diff`` there."""


class DiffCommand(QUndoCommand):
    """One recorded edit of one cell; the edit is already applied when pushed."""

    def __init__(self, key: tuple[str, str], diff: Diff, apply: Applier) -> None:
        super().__init__(f"{diff.label} ({key[0]}/{key[1]})")
        self.key, self.diff, self._apply = key, diff, apply
        self._pushed = True

    def redo(self) -> None:  # noqa: D102 (Qt)
        if self._pushed:  # QUndoStack.push calls redo(); the document has done the edit already
            self._pushed = False
            return
        self._apply(self.key, self.diff, False)

    def undo(self) -> None:  # noqa: D102
        self._apply(self.key, self.diff, True)

    def id(self) -> int:  # noqa: D102 (Qt: commands with the same id may merge)
        return MERGEABLE

    def mergeWith(self, other: QUndoCommand) -> bool:  # noqa: N802, D102 (Qt)
        """Successive nudges of the same points of the same cell become one step (the document decides)."""
        if not isinstance(other, DiffCommand) or other.key != self.key:
            return False
        merged = self.diff.merged(other.diff)
        if merged is None:
            return False
        self.diff = merged
        return True


#: QUndoCommand id of diff commands: QUndoStack offers each new one to the previous for merging.
MERGEABLE = 1
