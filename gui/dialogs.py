"""Small dialogs of the dataset browser: adding a person, adding a photo to a person × expression cell."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from PySide6.QtWidgets import (QComboBox, QDialog, QDialogButtonBox, QFileDialog, QFormLayout, QHBoxLayout, QLabel,
                               QLineEdit, QPushButton, QVBoxLayout, QWidget)

from engine.constants import EXPRESSIONS
from engine.shapes.dataset import IMAGE_EXTENSIONS
from engine.errors import MienError

IMAGE_FILTER = "Images (" + " ".join(f"*{e}" for e in IMAGE_EXTENSIONS) + ")"


class AddPhotoDialog(QDialog):
    """Choose a photo file and the person and expression it shows."""

    def __init__(self, people: list[str], person: str | None = None, expression: str | None = None,
                 parent: QWidget | None = None, *, start_dir: str = "") -> None:
        super().__init__(parent)
        self.start_dir = start_dir  # where Browse… starts
        self.setWindowTitle("Add photo")
        self.file = QLineEdit(self)
        browse = QPushButton("Browse…", self)
        browse.clicked.connect(self._browse)
        row = QHBoxLayout()
        row.addWidget(self.file, 1)
        row.addWidget(browse)
        self.person = QComboBox(self)
        self.person.setEditable(True)
        self.person.addItems(people)
        if person:
            self.person.setCurrentText(person)
        self.expression = QComboBox(self)
        self.expression.addItems(list(EXPRESSIONS))
        if expression in EXPRESSIONS:
            self.expression.setCurrentText(expression)
        form = QFormLayout(self)
        form.addRow("Photo", row)
        form.addRow("Person", self.person)
        form.addRow("Expression", self.expression)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel, self)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)
        self.setMinimumWidth(520)

    def _browse(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Choose a photo", self.start_dir, IMAGE_FILTER)
        if path:
            self.file.setText(path)

    def values(self) -> tuple[str, str, Path]:
        """Person, expression and photo path as chosen."""
        return self.person.currentText().strip(), self.expression.currentText(), Path(self.file.text().strip())


class PersonDialog(QDialog):
    """Ask for a new person id, checked as it is typed (``check(text)`` raises MienError saying why): OK waits for a
    valid id, so a wrong one is corrected in place instead of closing the box and being typed again."""

    def __init__(self, check: Callable[[str], str], parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Add person")
        self._check = check
        self.edit = QLineEdit(self)
        self.edit.setPlaceholderText("e.g. S010 or anna_k")
        self.error = QLabel("", self)
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #b00020;")
        self.error.setMinimumHeight(3 * self.error.fontMetrics().lineSpacing())  # room for the reason: no jumping
        self.buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel,
                                        self)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("Person id (letters, digits, _ . -):", self))
        lay.addWidget(self.edit)
        lay.addWidget(self.error)
        lay.addWidget(self.buttons)
        self.setMinimumWidth(420)
        self.edit.textChanged.connect(self._validate)
        self._validate("")

    def _validate(self, text: str) -> None:
        ok = False
        if text.strip():
            try:
                self._check(text)
            except MienError as exc:
                self.error.setText(str(exc))
            else:
                self.error.setText("")
                ok = True
        else:
            self.error.setText("")
        self.buttons.button(QDialogButtonBox.StandardButton.Ok).setEnabled(ok)

    def accept(self) -> None:  # noqa: D102 (Qt: Enter with an invalid id keeps the box open)
        if self.buttons.button(QDialogButtonBox.StandardButton.Ok).isEnabled():
            super().accept()
        else:
            self._validate(self.edit.text())
            if not self.error.text():
                self.error.setText("Type a person id first.")

    def value(self) -> str:
        """The id typed (valid once the dialog was accepted)."""
        return self.edit.text().strip()
