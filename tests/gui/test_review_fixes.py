"""Fixes from a user's review of the GUI, each driven through the real widgets on the bundled astronaut photo."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QMessageBox

import resources
from tests.gui.widgets import open_inspector, open_window

ASTRONAUT = resources.path("samples", "astronaut.png")


def send(canvas, kind, xy, buttons=Qt.MouseButton.LeftButton):
    """A mouse event on a PhotoView at image point ``xy``."""
    pos = canvas.image_to_widget(*xy)
    button = Qt.MouseButton.NoButton if kind == QMouseEvent.Type.MouseMove else Qt.MouseButton.LeftButton
    ev = QMouseEvent(kind, pos, canvas.mapToGlobal(pos), button, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(canvas, ev)


@pytest.fixture
def inspector(qtbot, tmp_path):
    photo = tmp_path / "photos" / "astronaut.png"
    photo.parent.mkdir()
    shutil.copyfile(ASTRONAUT, photo)
    v = open_inspector(qtbot, photo, (1000, 700))
    yield v
    v.close()


def test_inspector_drag_while_replaying_says_how_to_correct(inspector):
    inspector.replay.setValue(0)
    before = inspector.shape.copy()
    start = np.asarray(inspector.shown_shape()[8])
    send(inspector.canvas, QMouseEvent.Type.MouseButtonPress, start)
    send(inspector.canvas, QMouseEvent.Type.MouseMove, start + (0, 10))
    send(inspector.canvas, QMouseEvent.Type.MouseButtonRelease, start + (0, 10), Qt.MouseButton.NoButton)
    assert inspector.pinned == {}  # a replayed step is not editable...
    np.testing.assert_array_equal(inspector.shape, before)
    assert "replay slider to the end" in inspector.status.text()  # ...and the user is told what to do


def test_inspector_accept_button_reports_a_failed_write(inspector, monkeypatch):
    warnings = []
    monkeypatch.setattr(QMessageBox, "warning", lambda *a: warnings.append(a[2]))
    monkeypatch.setattr(QMessageBox, "question", lambda *a: QMessageBox.StandardButton.Yes)
    target = inspector.photo.with_suffix(".pts")
    target.mkdir()  # something that cannot be replaced by a file stands where the labelling goes
    inspector.accept_button.click()  # used to raise out of the slot: a traceback and no word to the user
    assert "not written" in inspector.status.text()
    assert len(warnings) == 1 and "not written" in warnings[0]
    assert target.is_dir()


@pytest.fixture
def astronaut_window(qtbot, tmp_path):
    """A main window on a new dataset holding only the astronaut photo as ``astro/neutral``, opened for labelling."""
    w = open_window(qtbot, tmp_path / "ds", create=True)
    assert w.add_person("astro") == "astro"
    assert w.add_image("astro", "neutral", ASTRONAUT) is not None
    assert w.open_image("astro", "neutral")
    return w


def test_auto_fit_zooms_onto_the_suggested_face(astronaut_window):
    from gui.document import PointState

    view = astronaut_window.labelling
    view.fit_to_window()
    whole_photo_zoom = view.canvas.zoom
    view.auto_fit()
    assert view.wait_for_auto_fit()  # the fit runs off the GUI thread
    assert view.doc.count(PointState.SUGGESTED) == view.doc.n_points, astronaut_window.statusBar().currentMessage()
    # The face (about 90 px wide on this 512 px photo) now fills the view instead of a few screen pixels of it.
    assert view.canvas.zoom > 2 * whole_photo_zoom
    visible = view.canvas.mapToScene(view.canvas.viewport().rect()).boundingRect()
    pts = np.array(view.doc.points)
    assert visible.contains(*pts.min(axis=0)) and visible.contains(*pts.max(axis=0))


def test_point_numbers_button_shows_whether_numbers_are_shown(qtbot, astronaut_window):
    from PySide6.QtWidgets import QToolButton

    view = astronaut_window.labelling
    view.auto_fit()
    assert view.wait_for_auto_fit()  # the fit runs off the GUI thread
    button = next(b for b in view.findChildren(QToolButton) if b.defaultAction() is view.actions_by_name["toggle_labels"])
    assert button.isCheckable() and button.isChecked() == view.canvas.labels_visible is True
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert view.canvas.labels_visible is False and not button.isChecked()
    assert not any(m.label.isVisible() for m in view.canvas._markers)
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert view.canvas.labels_visible is True and button.isChecked()
    assert all(m.label.isVisible() for m in view.canvas._markers)


def test_training_an_asm_on_a_few_photos_warns_that_auto_fit_now_uses_it(qtbot, tmp_path):
    from engine.asm import load_default_asm
    from engine.imageio import read_image
    from engine.shapes_io import write_landmarks
    from gui.main_window import MainWindow

    src = tmp_path / "src"
    for person, photo in (("einstein", resources.path("samples", "einstein.jpg")), ("astro", ASTRONAUT)):
        (src / person).mkdir(parents=True)
        shutil.copyfile(photo, src / person / f"neutral{photo.suffix}")
    shutil.copyfile(resources.path("samples", "einstein.pts"), src / "einstein" / "neutral.pts")
    asm = load_default_asm()
    write_landmarks(src / "astro" / "neutral.pts", asm.fit(read_image(ASTRONAUT)).shape, asm.scheme)
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    assert w.import_folder(src) == 2
    dlg = w.train_models(jobs=("asm",), options={"asm": {"refine": False, "n_levels": 2, "mirror": False,
                                                         "n_detect": 2, "n_starts": 1}})
    assert dlg.wait(60_000)
    qtbot.waitUntil(lambda: dlg.outcome != "running", timeout=5000)
    assert "saved" in dlg.outcome and w.asm() is w.models["asm"]  # used at once, as asked...
    assert "only 2 labelled photos" in dlg.labelText() and "bundled model" in dlg.labelText()  # ...and told
    assert "Trained the ASM" in w.statusBar().currentMessage()


def test_an_empty_dataset_says_how_to_begin(qtbot, tmp_path):
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "new", create=True)
    heading = w.browser.heading.text()
    assert "Add person" in heading and "Import labels" in heading
    w.add_person("p1")
    assert "1 person," in w.browser.heading.text() and "Add person" not in w.browser.heading.text()


def test_inspector_and_shape_explorer_follow_the_dataset_asm(qtbot, tmp_path):
    from engine.asm import ActiveShapeModel, default_model_path
    from gui.main_window import MainWindow
    from gui.training import model_paths

    root = tmp_path / "ds"
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(root, create=True)
    trained = model_paths(root, "face78")["asm"]
    trained.parent.mkdir()
    shutil.copyfile(default_model_path(), trained)  # a dataset with a model trained earlier
    w.open_dataset(root)
    view, explorer = w.inspector, w.explorer
    assert view.asm is w.models["asm"]  # loaded with the dataset
    view.open_photo(ASTRONAUT)
    assert view.wait_for_fit() is not None
    retrained = ActiveShapeModel.load(trained)  # as if Train models had just finished
    w.models_changed.emit({"asm": retrained})
    assert view.asm is retrained and explorer.pdm is retrained.pdm
    assert view.wait_for_fit() is not None and view.shape is not None  # the open photo was fitted again
    assert "dataset's ASM" in explorer.title.text()


@pytest.mark.parametrize("kernel", ["tps", "wendland"])
def test_deformation_grid_is_the_warps_own_forward_map(qtbot, kernel):
    from engine.warp import Warper
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.kernel_box.setCurrentText(kernel)
    v.grid_box.setChecked(True)
    v.set_strengths({"happy": 1.0, "surprise": 0.8})
    assert v.wait_for_preview() is not None
    drawn = np.concatenate(v.canvas.overlays["grid"].polylines)
    flat = np.concatenate(v._grid_lines(None))
    truth = Warper(v.image, v.shape, kernel=kernel).forward(v._applied_target())(flat)
    np.testing.assert_allclose(drawn, truth, atol=1e-6)
    assert np.abs(truth - flat).max() > 5  # the grid really bends on this blend


def test_synthesis_follows_the_dataset_models(qtbot, tmp_path):
    from engine.asm import load_default_asm
    from engine.expression import ExpressionModel, default_model_path
    from gui.main_window import MainWindow

    class CountingASM:
        """The bundled ASM, counting its fits."""

        def __init__(self):
            self.asm, self.n_fits = load_default_asm(), 0

        def fit(self, *a, **k):
            self.n_fits += 1
            return self.asm.fit(*a, **k)

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    w.models["asm"] = spy = CountingASM()  # as if trained here
    view = w.synthesis
    view.open_photo(ASTRONAUT)  # no landmarks beside it: fitted with the dataset's ASM, not the bundled one
    assert spy.n_fits == 1
    view.set_strengths({"happy": 0.8})
    assert view.wait_for_preview() is not None
    retrained = ExpressionModel.load(default_model_path())
    w.models_changed.emit({"expression": retrained})  # Train models just finished
    assert view.preview.model is retrained
    frame = view.wait_for_preview()
    assert frame is not None and frame.params.strengths["happy"] == pytest.approx(0.8)  # same sliders, new model


def test_synthesis_previews_a_second_photo_at_once(qtbot):
    from engine.imageio import read_image
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    for k in range(1, 6):  # a few slider moves: the first photo's worker counts up to 6 frames
        v.set_strengths({"happy": k / 10})
        assert v.wait_for_preview() is not None
    einstein = resources.path("samples", "einstein.jpg")
    v.open_photo(einstein)
    frame = v.wait_for_preview()  # used to stay None (frames dropped) until the new worker's count caught up
    assert frame is not None and frame.result.image.shape[:2] == read_image(einstein).shape[:2]
    np.testing.assert_allclose(frame.result.source_shape, v.shape)
    assert v.canvas.image() is frame.qimage  # and it is what the user sees


def test_inspector_accepts_a_dataset_photo_into_its_cell_keeping_hand_placed_points(qtbot, astronaut_window):
    from PySide6.QtTest import QTest

    from gui.document import PointState
    from gui.main_window import MainWindow

    w = astronaut_window
    canvas = w.labelling.canvas
    hand = [(180.0, 104.0), (181.0, 115.0), (182.0, 126.0)]
    for xy in hand:
        QTest.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                         canvas.viewport_pos(xy))
    hand_pts = np.array(w.labelling.doc.points[:3])
    view = w.inspector
    view.open_photo(w.workspace.image_path("astro", "neutral"))
    assert view.wait_for_fit() is not None
    w.show_view("Inspector")
    view.accept_button.click()
    assert "accepted into astro/neutral" in view.status.text() and w.current_view_name() == "Inspector"
    doc = w.workspace.document("astro", "neutral")
    assert doc.states == (PointState.PLACED,) * doc.n_points
    np.testing.assert_allclose(np.array(doc.points)[:3], hand_pts)  # the hand-placed points were kept
    np.testing.assert_allclose(np.array(doc.points)[3:], view.shape[3:])
    doc.nudge((1.0, 0.0), [40])  # a later edit of the cell (autosave) must not drop the accepted fit
    w.flush()
    w2 = MainWindow()
    qtbot.addWidget(w2)
    w2.open_dataset(w.workspace.root)
    again = w2.workspace.document("astro", "neutral")
    assert again.n_done == again.n_points
    np.testing.assert_allclose(np.array(again.points)[3:40], view.shape[3:40], atol=1e-3)
    w.undo()
    w.undo()
    w.undo()  # nudge, accept, suggest: back to the three hand-placed points
    assert w.workspace.document("astro", "neutral").n_done == 3


def test_every_widget_class_is_named_view_panel_or_dialog():
    import importlib
    import inspect
    import pkgutil

    from PySide6.QtWidgets import QMainWindow, QWidget

    import gui

    bad = []
    for info in pkgutil.iter_modules(gui.__path__, "gui."):
        mod = importlib.import_module(info.name)
        for name, cls in inspect.getmembers(mod, inspect.isclass):
            if cls.__module__ != mod.__name__ or not issubclass(cls, QWidget) or issubclass(cls, QMainWindow):
                continue
            if not name.lstrip("_").endswith(("View", "Panel", "Dialog")):
                bad.append(f"{mod.__name__}.{name}")
    assert bad == []


def test_exported_landmarks_match_the_exported_image_when_the_warp_is_damped(qtbot, tmp_path):
    from engine.scheme import load_scheme
    from engine.shapes_io import load_shape
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.set_strengths({"happy": 1.5, "surprise": 1.5}, master=1.5)  # folds: the warp damps the target
    result = v.export_image(tmp_path / "out.png")
    assert result.warp.damping < 1
    v.export_landmarks(tmp_path / "out.pts")
    written, _ = load_shape(tmp_path / "out.pts", load_scheme("face78"))
    np.testing.assert_allclose(written, result.warp.target_shape, atol=1e-3)  # .pts keeps 3 decimals or so
    np.testing.assert_array_equal(result.target_shape, result.warp.target_shape)  # one meaning: the applied shape
    assert np.abs(result.requested_shape - result.target_shape).max() > 5  # the request is kept beside it


def test_fold_warning_says_the_preview_is_damped(qtbot):
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.set_strengths({"happy": 1.5, "surprise": 1.5})
    warp = v.wait_for_preview().result.warp
    assert warp.foldover and warp.damping < 1
    text = v.applied_label.text()
    assert "folds" in text and f"damped to {100 * warp.damping:.0f}%" in text  # what is shown is not the blend
    v.reset_strengths()
    v.wait_for_preview()
    assert v.applied_label.text() == ""


def test_export_buttons_propose_a_name_and_add_a_missing_extension(qtbot, tmp_path, monkeypatch):
    from PySide6.QtWidgets import QFileDialog

    from engine.imageio import read_image
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.set_strengths({"happy": 0.8, "surprise": 0.4})
    proposed = []

    def save_dialog(parent, title, name, filters):
        proposed.append(name)
        return str(tmp_path / "mine"), filters  # the user typed a name without an extension

    monkeypatch.setattr(QFileDialog, "getSaveFileName", save_dialog)
    v.export_image_button.click()
    assert proposed == [str(ASTRONAUT.parent / "astronaut-happy0.80-surprise0.40.png")]  # beside the photo
    qtbot.waitUntil(lambda: "wrote" in v.status.text(), timeout=30_000)  # written off the GUI thread
    assert read_image(tmp_path / "mine.png").shape == read_image(ASTRONAUT).shape  # written, as PNG
    v.export_landmarks_button.click()
    qtbot.waitUntil(lambda: (tmp_path / "mine.pts").exists(), timeout=30_000)
    assert proposed[-1].endswith(".pts")


def test_browser_heading_counts_a_cell_labelled_in_this_session(astronaut_window):
    w = astronaut_window
    assert "0 of 13 cells labelled" in w.browser.heading.text()
    w.labelling.auto_fit()
    assert w.labelling.wait_for_auto_fit()  # the fit runs off the GUI thread
    w.labelling.accept_suggestions()
    w.flush()  # autosave
    assert "1 of 13 cells labelled" in w.browser.heading.text()
    w.undo()  # back to suggestions only
    w.flush()
    assert "0 of 13 cells labelled" in w.browser.heading.text()
