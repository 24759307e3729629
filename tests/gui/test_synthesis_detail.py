"""The synthesis panel's skin-detail slider (0 … 3): dragged and keyed, it drives the preview (the engine's render
at that detail, of the same view) and the export (the exact render at that detail)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtWidgets import QStyle, QStyleOptionSlider

from engine.files.imageio import read_image
from engine.warping.synthesis import SynthesisSession
from gui.synthesis_view import TICKS, SynthesisView
from tests.conftest import shared_path
from tests.gui.widgets import drag

SHOTS = Path("/tmp/ratio")
FACE = "2975463532_1"


@pytest.fixture
def subject():
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    folder = shared_path("data", "faces", "helen-test")
    shape, _ = load_shape(folder / f"{FACE}.pts", load_scheme("face78"))
    return read_image(folder / f"{FACE}.jpg"), shape


@pytest.fixture
def view(qtbot, subject):
    v = SynthesisView()
    qtbot.addWidget(v)
    v.resize(1100, 760)
    v.show()
    v.set_subject(*subject, source="neutral")
    v.wait_for_preview()
    yield v
    v.close()


def _engine(subject, frame, detail, *, exact=False, view=None):
    image, shape = subject
    session = SynthesisSession(image, shape, source="neutral", detail=detail)
    return session.render(frame.params.targets(), exact=exact, view=view).image


def _handle(slider) -> QPoint:
    opt = QStyleOptionSlider()
    slider.initStyleOption(opt)
    return slider.style().subControlRect(QStyle.ComplexControl.CC_Slider, opt, QStyle.SubControl.SC_SliderHandle,
                                         slider).center()


def test_the_detail_slider_drives_preview_and_export(view, qtbot, subject, tmp_path):
    slider = view.detail_slider
    assert slider.isEnabled() and slider.value() == TICKS and slider.maximum() == 3 * TICKS
    view.sliders["angry"].setValue(TICKS)  # furrows between the brows, the nose's root
    at_one = view.wait_for_preview()
    assert at_one.params.detail == 1.0
    assert np.array_equal(at_one.result.image, _engine(subject, at_one, 1.0, view=at_one.result.view))
    # dragged to the right end: detail 3
    start = _handle(slider)
    drag(qtbot, slider, start, QPoint(slider.width() - 2, start.y()))
    at_max = view.wait_for_preview()
    assert at_max.params.detail == pytest.approx(3.0) and view.detail_value.text() == "3.00"
    assert np.array_equal(at_max.result.image, _engine(subject, at_max, 3.0, view=at_max.result.view))
    deeper = np.abs(at_max.result.image.astype(int) - at_one.result.image.astype(int)).max()
    assert deeper > 5  # the folds deepen
    SHOTS.mkdir(parents=True, exist_ok=True)
    view.grab().save(str(SHOTS / "detail-slider-3.png"))
    # keys: Home → 0 (the warp alone), then three Page Ups → 0.75
    slider.setFocus()
    qtbot.keyClick(slider, Qt.Key.Key_Home)
    at_zero = view.wait_for_preview()
    assert at_zero.params.detail == 0.0
    assert np.array_equal(at_zero.result.image, _engine(subject, at_zero, 0.0, view=at_zero.result.view))
    assert not np.array_equal(at_zero.result.image, at_one.result.image)
    view.grab().save(str(SHOTS / "detail-slider-0.png"))
    for _ in range(3):
        qtbot.keyClick(slider, Qt.Key.Key_PageUp)
    at_part = view.wait_for_preview()
    assert at_part.params.detail == pytest.approx(0.75)
    # the export renders at the slider's detail: the exact render at 0.75, not at the default 1
    out = tmp_path / "out.png"
    view.export_image(out)
    written = cv2.imread(str(out))
    assert np.array_equal(written, _engine(subject, at_part, 0.75, exact=True))
    assert not np.array_equal(written, _engine(subject, at_part, 1.0, exact=True))


def test_the_session_twin_shares_its_set_up(subject):
    """A detail change does not set the photo's session up again: the twin shares its analysis and warper, and
    renders what a session built at that detail renders."""
    image, shape = subject
    base = SynthesisSession(image, shape, source="neutral")
    twin = base.with_detail(2.0)
    assert twin is not base and twin._warper is base._warper and twin.skin is base.skin
    assert base.with_detail(1.0) is base and base.detail == 1.0
    fresh = SynthesisSession(image, shape, source="neutral", detail=2.0)
    for exact in (False, True):
        assert np.array_equal(twin.render({"angry": 1.0}, exact=exact).image,
                              fresh.render({"angry": 1.0}, exact=exact).image)
