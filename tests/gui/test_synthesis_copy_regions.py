"""The synthesis view's region sliders and "Copy expression from photo…", driven through real widgets, and the
exported animation starting from the photo as it is."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFileDialog

import resources
from engine.errors import MienError
from engine.expressions.expression import load_default_expression_model
from engine.files.imageio import read_image
from engine.expressions.regions import region_points
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks, write_landmarks
from engine.warping.synthesis import SynthesisSession
from engine.expressions.targets import Reference, Request, Targets
from gui.synthesis_preview import SynthesisPreview
from gui.synthesis_state import SynthesisParams, SynthesisState
from gui.synthesis_view import TICKS, SynthesisView

EINSTEIN = resources.path("samples", "einstein.jpg")
SIZE = (410, 512)


@pytest.fixture(scope="module")
def model():
    return load_default_expression_model()


@pytest.fixture(scope="module")
def scheme():
    return load_scheme("face78")


@pytest.fixture
def photo():
    grey = cv2.resize(read_image(EINSTEIN), SIZE, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


@pytest.fixture
def shape(einstein_shape):
    return einstein_shape * [SIZE[0] / 817, SIZE[1] / 1024]


@pytest.fixture
def surprised_ref(tmp_path, model, scheme, shape, photo):
    """A reference landmark file: Einstein again, his landmarks moved to surprise by the model and drawn 1.5×
    larger (the copy must not care where the face lies in its photo). No photo beside it: Einstein's photo shows his
    neutral face, and a reference photo's pixels are read too (``--from auto`` fuses appearance and shape), so it
    would be taken as neutral."""
    ref = model.target_shape(shape, "neutral", {"surprise": 1.0}) * 1.5
    write_landmarks(tmp_path / "ref.pts", ref, scheme)
    return tmp_path / "ref.pts"


@pytest.fixture
def view(qtbot, model, photo, shape):
    v = SynthesisView(model=model)
    qtbot.addWidget(v)
    v.resize(1150, 760)
    v.show()
    v.set_subject(photo, shape, source="neutral", name="einstein.jpg")
    v.wait_for_preview()
    yield v
    v.close()


def engine_target(model, photo, shape, params: SynthesisParams) -> np.ndarray:
    """The target shape the engine asks for, built here without the GUI's caches."""
    session = SynthesisSession(photo, shape, model, source=params.source, mode=params.mode, kernel=params.kernel)
    return Targets(model, session.shape, params.source, params.mode).shape_for(params.request())


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def moves(frame, idx) -> float:
    r = frame.result
    return float(np.linalg.norm(np.asarray(r.requested_shape)[idx] - r.source_shape[idx], axis=1).mean())


def test_region_sliders_scale_each_regions_movement(qtbot, view, model, photo, shape, scheme, tmp_path):
    pts = region_points(scheme)
    view.sliders["surprise"].setValue(100)
    free = view.wait_for_preview()
    assert moves(free, pts["mouth"]) > 2 and moves(free, pts["brows"]) > 1  # px: surprise opens, raises
    mouth = view.region_sliders["mouth"]
    mouth.setFocus()
    for _ in range(4):  # PageDown × 4: 1.00 → 0.00, the keys a user presses
        qtbot.keyClick(mouth, Qt.Key.Key_PageDown)
    view.region_sliders["brows"].setValue(int(1.5 * TICKS))
    held = view.wait_for_preview()
    assert view.state.params.regions == {"mouth": 0.0, "brows": 1.5}
    assert held.params.regions == {"mouth": 0.0, "brows": 1.5}
    assert view.controls._region_values["mouth"].text() == "0.00"
    assert moves(held, pts["mouth"]) < 0.05 * moves(free, pts["mouth"])  # the mouth holds …
    assert moves(held, pts["brows"]) == pytest.approx(1.5 * moves(free, pts["brows"]), rel=0.08)  # brows × 1.5
    np.testing.assert_allclose(held.result.requested_shape, engine_target(model, photo, shape, held.params))
    # blended at the border: the nose's base (in no region, beside the held mouth) keeps part of its movement
    nose = np.array(scheme.groups["nose_base"])
    assert 0.2 * moves(free, nose) < moves(held, nose) < 0.98 * moves(free, nose)
    view.grab().save(str(tmp_path / "regions.png"))
    view.reset_button.click()  # everything back: no factor left
    view.wait_for_preview()
    assert view.state.params.regions == {} and mouth.value() == TICKS


def test_copy_expression_through_the_menu_with_the_dialog_stubbed(qtbot, monkeypatch, tmp_path, model, photo,
                                                                   shape, surprised_ref):
    from tests.gui.widgets import open_window

    w = open_window(qtbot, tmp_path / "ds", create=True)
    w.synthesis.set_subject(photo, shape, source="neutral", name="einstein.jpg")
    w.synthesis.wait_for_preview()
    asked = []
    monkeypatch.setattr(QFileDialog, "getOpenFileName",
                        staticmethod(lambda *a, **k: (asked.append(a[1]) or str(surprised_ref), "")))
    w.actions_by_name["copy_expression"].trigger()  # Synthesis ▸ Copy expression from photo…
    assert asked == ["Copy expression from photo"]
    assert w.current_view_name() == w.SYNTHESIS
    v = w.synthesis
    assert v._copy_task.wait_done()
    frame = v.wait_for_preview()
    like = v.state.params.like
    assert like is not None and like.name == "ref.pts" and like.source == "surprise-extreme"
    assert "ref.pts: surprise-extreme" in v.like_label.text() and v.like_slider.isEnabled()
    assert frame.params.like is like and frame.params.request().like_strength == 1.0
    # the photo takes the reference's surprise: the way the model's own surprise moves this very face (the
    # reference *is* this face surprised, drawn larger) and by about as much (the reference's neutral face is the
    # model's estimate, which does not undo its surprise exactly: measured 1.3× the movement, cosine 0.97)
    surprise = (model.target_shape(shape, "neutral", {"surprise": 1.0}) - shape).ravel()
    got = np.asarray(frame.result.requested_shape)
    copied = (got - shape).ravel()
    assert np.abs(copied).max() > 3
    assert cosine(copied, surprise) > 0.9
    assert 0.7 < np.linalg.norm(copied) / np.linalg.norm(surprise) < 1.5
    np.testing.assert_allclose(got, engine_target(model, photo, shape, frame.params))
    w.grab().save(str(tmp_path / "copied.png"))


def test_copy_button_strength_slider_and_remove(qtbot, monkeypatch, view, model, photo, shape, surprised_ref, tmp_path):
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(surprised_ref), "")))
    assert not view.like_slider.isEnabled() and not view.like_remove.isEnabled()
    qtbot.mouseClick(view.copy_button, Qt.MouseButton.LeftButton)
    assert view._copy_task.wait_done()
    full = view.wait_for_preview()
    view.like_slider.setValue(TICKS // 2)
    half = view.wait_for_preview()
    assert view.state.params.like_strength == 0.5 and view.controls._value_labels["like"].text() == "0.50"
    np.testing.assert_allclose(half.result.requested_shape, engine_target(model, photo, shape, half.params))
    d_full = (np.asarray(full.result.requested_shape) - shape).ravel()
    d_half = (np.asarray(half.result.requested_shape) - shape).ravel()
    # the same movement, less of it: not exactly half, as the PDM clamp holds back the full surprise (measured
    # 0.68; a copied smile, which the clamp leaves alone, halves exactly: tests/engine/test_synth_like_region.py)
    assert cosine(d_half, d_full) > 0.98
    assert 0.4 < np.linalg.norm(d_half) / np.linalg.norm(d_full) < 0.8
    view.sliders["happy"].setValue(50)  # a blend adds on top of the copy
    both = view.wait_for_preview()
    np.testing.assert_allclose(both.result.requested_shape, engine_target(model, photo, shape, both.params))
    # issue 22 #8: a separator between the reference's name and its strength ("like-astronaut1.00" read as a name)
    assert view.default_export_name(".png") == "einstein-happy0.50-like-ref-0.50.png"
    view.grab().save(str(tmp_path / "copy-half.png"))
    qtbot.mouseClick(view.like_remove, Qt.MouseButton.LeftButton)
    gone = view.wait_for_preview()
    assert view.state.params.like is None and not view.like_slider.isEnabled()
    happy = model.target_shape(shape, "neutral", {"happy": 0.5})
    np.testing.assert_allclose(gone.result.requested_shape, happy, atol=1e-9)  # the blend alone again


def test_a_reference_that_cannot_be_read_is_said_in_the_box(qtbot, view, tmp_path):
    bad = tmp_path / "bad.pts"
    bad.write_text("version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n")
    view.copy_expression_from(bad, wait=True)
    assert view.state.params.like is None
    assert "bad.pts" in view.like_label.text() and "could not copy" in view.status.text()
    clip = tmp_path / "clip.mp4"
    clip.write_bytes(b"\x00" * 64)
    view.copy_expression_from(clip, wait=True)  # a video is an animation's reference: said so, the way given
    assert view.state.params.like is None and "mien animate PHOTO --like clip.mp4" in view.status.text()


def test_the_exported_animation_starts_from_the_photo(qtbot, view, model, photo, shape, tmp_path):
    """Frame 0 is the photo as it is, even when it shows an expression (here taken as happy-moderate: the old
    export started from the neutral face, i.e. took the smile off first); the last frame is the target."""
    from gui.export import animation_frames

    view.source_box.setCurrentText("happy-moderate")
    view.sliders["surprise"].setValue(100)
    view.region_sliders["jaw"].setValue(int(0.5 * TICKS))
    view.wait_for_preview()
    params = view.state.params
    assert params.source == "happy-moderate" and params.regions == {"jaw": 0.5}
    frames = animation_frames(view.preview, params, 4)
    assert len(frames) == 4 and np.array_equal(frames[0], photo)
    last = view.preview.result(params).image
    assert np.array_equal(frames[-1], last)
    neutral = view.preview.result(params.replace(strengths={n: 0.0 for n in params.strengths})).image
    assert np.abs(neutral.astype(int) - photo).max() > 20  # taking the smile off is visible: frame 0 is not that
    out = tmp_path / "anim.gif"
    assert view.export_animation(out, n_frames=3, dialog=False) == 3
    from PIL import Image

    with Image.open(out) as gif:
        first = cv2.cvtColor(np.asarray(gif.convert("RGB")), cv2.COLOR_RGB2BGR)
    assert np.abs(first.astype(int) - photo).mean() < 1.0  # grey photo: the GIF's own grey levels


def test_state_regions_and_copies_without_qt(model, shape, photo):
    state = SynthesisState(model, preview_factory=SynthesisPreview)
    state.set_subject(photo, shape, source="neutral")
    assert state.regions == ("brows", "eyes", "mouth", "jaw")
    state.set_regions({"mouth": 0.25, "eyes": 1.0})
    assert state.params.regions == {"mouth": 0.25}  # 1 is no factor at all
    for bad, why in [({"nose": 1.0}, "unknown region"), ({"jaw": 2.5}, "outside")]:
        with pytest.raises(MienError, match=why):
            state.set_regions(bad)
    with pytest.raises(MienError, match="copy one from a photo first"):
        state.set_like_strength(0.5)
    ref = Reference.from_shape(model, model.target_shape(shape, "neutral", {"happy": 1.0}), name="h")
    state.set_like(ref, 0.8)
    state.set_strengths({}, master=1.5)
    request = state.params.request()
    assert request.like is ref and request.like_strength == pytest.approx(1.2) and request.regions == {"mouth": 0.25}
    state.set_strengths({}, master=2.0)  # capped like the expressions' strengths
    assert state.params.request().like_strength == 1.5
    assert isinstance(request, Request)
    state.set_model(model)  # a model (even the same one again) splits references anew: the copy is dropped
    assert state.params.like is None


def test_a_new_photo_drops_the_copy_and_keeps_the_request(qtbot, monkeypatch, view, model, surprised_ref, photo,
                                                          tmp_path):
    """Walkthrough (issue 22 #6): after copying the astronaut's expression onto Biden and opening the astronaut, the
    "Copied expression" box still named the astronaut, Remove enabled. What was taken from a face for this photo
    (the copy, the photo's own expression) goes with the photo; the request (strengths, master, region factors,
    mode, kernel) and the view's ways of showing (overlays, split, kind of framing) stay for the run."""
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(surprised_ref), "")))
    qtbot.mouseClick(view.copy_button, Qt.MouseButton.LeftButton)
    assert view._copy_task.wait_done() and view.state.params.like is not None and view.like_remove.isEnabled()
    view.sliders["happy"].setValue(40)
    view.master.setValue(120)
    view.region_sliders["mouth"].setValue(150)
    view.kernel_box.setCurrentText("wendland")
    qtbot.mouseClick(view.landmarks_box, Qt.MouseButton.LeftButton)
    qtbot.keyClick(view, Qt.Key.Key_M)
    qtbot.keyClick(view, Qt.Key.Key_S)
    view.wait_for_preview()
    ref_photo = surprised_ref.with_suffix(".png")  # the reference's photo beside its landmarks, opened next
    cv2.imwrite(str(ref_photo), cv2.resize(photo, None, fx=1.5, fy=1.5))
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (str(ref_photo), "")))
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)  # Open photo…: the reference itself
    frame = view.wait_for_preview()
    p = view.state.params
    assert p.like is None and frame.params.like is None and frame.result.requested_shape is not None
    assert "none" in view.like_label.text() and "ref" not in view.like_label.text()
    assert not view.like_remove.isEnabled() and not view.like_slider.isEnabled()
    assert view.state.subject.name == "ref.png" and view.recognised_label.isVisible()  # its own expression, anew
    assert (p.strengths["happy"], p.master, p.regions, p.kernel) == (0.4, 1.2, {"mouth": 1.5}, "wendland")
    assert view.landmarks_box.isChecked() and view.canvas.split == 0.5 and view.framing == "mouth"
    mouth = region_points(load_scheme("face78"))["mouth"]
    shown = view.canvas.visible_rect()
    assert all(shown.contains(*map(float, xy)) for xy in view.shape[mouth])  # the new photo's mouth, framed
    view.grab().save(str(tmp_path / "new-photo.png"))
