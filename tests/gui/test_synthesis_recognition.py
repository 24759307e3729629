"""The synthesis view pre-selects the expression recognised on an opened photo and shows its confidence; the user
can still pick another one."""

from __future__ import annotations

import shutil

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFileDialog

import resources
from engine.expressions.expression import load_default_expression_model
from engine.expressions.source import resolve_source
from engine.shapes.shapes_io import read_landmarks
from gui.synthesis_view import SynthesisView


@pytest.fixture
def view(qtbot):
    v = SynthesisView()
    qtbot.addWidget(v)
    v.resize(1100, 700)
    v.show()
    yield v
    v.close()


def test_open_photo_preselects_the_recognised_expression(view, qtbot, tmp_path, monkeypatch):
    photo = tmp_path / "einstein.jpg"
    shutil.copy(resources.path("samples", "einstein.jpg"), photo)
    shutil.copy(resources.path("samples", "einstein.pts"), tmp_path / "einstein.pts")
    source, expected = resolve_source("auto", read_landmarks(photo.with_suffix(".pts")),
                                      load_default_expression_model())
    assert source == expected.expression != "neutral"  # sure enough, and not the old default
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(photo), "")))
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)  # the real button, a stubbed file dialog
    view.wait_for_preview()
    assert view.source_box.currentText() == expected.expression
    assert view.state.params.source == expected.expression
    assert view.recognised_label.isVisible()
    assert view.recognised_label.text() == f"recognised {expected.confidence:.0%}"
    assert expected.expression in view.recognised_label.toolTip()
    view.grab().save(str(tmp_path / "recognised.png"))

    view.source_box.setFocus()
    qtbot.keyClicks(view.source_box, "neutral")  # the user overrides it from the keyboard
    assert view.state.params.source == "neutral"
    assert expected.expression in view.recognised_label.toolTip()  # what was recognised stays at hand


def test_a_named_source_is_not_recognised(view):
    view.open_photo(resources.path("samples", "einstein.jpg"), resources.path("samples", "einstein.pts"),
                    source="sad-moderate")
    assert view.source_box.currentText() == "sad-moderate" and not view.recognised_label.isVisible()
    assert view.state.recognition is None
