"""Small dialogs of the dataset browser: adding a photo to a person × expression cell."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import (QComboBox, QDialog, QDialogButtonBox, QFileDialog, QFormLayout, QHBoxLayout, QLineEdit,
                               QPushButton, QWidget)

from engine.constants import EXPRESSIONS
from engine.dataset import IMAGE_EXTENSIONS

IMAGE_FILTER = "Images (" + " ".join(f"*{e}" for e in IMAGE_EXTENSIONS) + ")"


class AddPhotoDialog(QDialog):
    """Choose a photo file and the person and expression it shows."""

    def __init__(self, people: list[str], person: str | None = None, expression: str | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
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
        path, _ = QFileDialog.getOpenFileName(self, "Choose a photo", "", IMAGE_FILTER)
        if path:
            self.file.setText(path)

    def values(self) -> tuple[str, str, Path]:
        """Person, expression and photo path as chosen."""
        return self.person.currentText().strip(), self.expression.currentText(), Path(self.file.text().strip())
