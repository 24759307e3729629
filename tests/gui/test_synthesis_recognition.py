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
    # the astronaut smiles: read from her face's pixels and landmarks together, as `mien synth --from auto` reads it
    from engine.files.imageio import read_image
    from engine.fitting.asm_fitting import fit_face
    from engine.shapes.shapes_io import write_landmarks

    photo = tmp_path / "astronaut.png"
    shutil.copy(resources.path("samples", "astronaut.png"), photo)
    image = read_image(photo)
    shape = fit_face(image).shape
    write_landmarks(photo.with_suffix(".pts"), shape)
    source, expected = resolve_source("auto", read_landmarks(photo.with_suffix(".pts")),
                                      load_default_expression_model(), image)
    assert source == expected.expression and expected.base == "happy"  # sure enough, and not the old default
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(photo), "")))
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)  # the real button, a stubbed file dialog
    view.wait_for_preview()
    assert view.source_box.currentText() == expected.expression
    assert view.state.params.source == expected.expression
    assert view.recognised_label.isVisible()
    assert view.recognised_label.text() == f"recognised {expected.confidence:.0%}"
    assert expected.expression in view.recognised_label.toolTip()
    assert "appearance happy" in view.recognised_label.toolTip()  # both readings are at hand
    view.grab().save(str(tmp_path / "recognised.png"))

    view.source_box.setFocus()
    qtbot.keyClicks(view.source_box, "neutral")  # the user overrides it from the keyboard
    assert view.state.params.source == "neutral"
    assert expected.expression in view.recognised_label.toolTip()  # what was recognised stays at hand


def test_a_neutral_face_opens_as_neutral(view, tmp_path):
    # Einstein's landmarks alone read as an expression; his face's appearance says neutral, and the GUI takes what
    # `mien synth --from auto` takes, saying why
    from engine.files.imageio import read_image

    photo = resources.path("samples", "einstein.jpg")
    shape = read_landmarks(resources.path("samples", "einstein.pts"))
    model = load_default_expression_model()
    source, expected = resolve_source("auto", shape, model, read_image(photo))
    assert source == "neutral"
    view.open_photo(photo, resources.path("samples", "einstein.pts"), source="auto")
    view.wait_for_preview()
    assert view.state.params.source == "neutral" and view.source_box.currentText() == "neutral"
    assert view.recognised_label.isVisible() and f"{expected.confidence:.0%}" in view.recognised_label.text()
    assert expected.taken()[1] in view.recognised_label.toolTip()


def test_a_named_source_is_not_recognised(view):
    view.open_photo(resources.path("samples", "einstein.jpg"), resources.path("samples", "einstein.pts"),
                    source="sad-moderate")
    assert view.source_box.currentText() == "sad-moderate" and not view.recognised_label.isVisible()
    assert view.state.recognition is None
