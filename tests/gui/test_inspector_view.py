"""The fit inspector: fit over a photo, replay of the history, fit vs manual, drag-to-correct with pinned refits."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QMessageBox

from engine.fitting.asm_fitting import AsmFitter
from engine.errors import ModelError
from engine.files.imageio import read_image, write_image
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape, read_landmarks
from gui.inspector_view import InspectorView
from tests.gui import widgets
from tests.gui.widgets import ASTRONAUT, open_inspector, wheel


@pytest.fixture(scope="module")
def asm():
    """The bundled ASM, or a small classic one trained on 40 HELEN faces (skips where neither exists)."""
    from engine.fitting.asm import load_default_asm
    from engine.fitting.asm_training import train_asm

    try:
        return load_default_asm()
    except ModelError:
        from engine.shapes.dataset import labelled_images
        from tests.conftest import shared_path

        items = labelled_images(shared_path("data", "faces", "helen-train"))[:40]
        return train_asm(items, refine=False, n_detect=20)


@pytest.fixture
def photo(helen_test, tmp_path):
    """A HELEN test face with its manual 68-point labelling beside it (copied to tmp)."""
    from engine.shapes.dataset import labelled_images

    item = labelled_images(helen_test)[0]
    dst = tmp_path / f"face{item.image.suffix}"
    shutil.copyfile(item.image, dst)
    shutil.copyfile(item.landmarks, tmp_path / "face.pts")
    return dst


@pytest.fixture
def view(qtbot, asm, photo):
    v = open_inspector(qtbot, photo, (1100, 720), asm)
    yield v
    v.close()


def widget_pos(view, x, y) -> QPoint:
    return view.canvas.image_to_widget(x, y).toPoint()


def drag(qtbot, canvas, start: QPoint, end: QPoint) -> None:
    """A real left-button drag on a PhotoView's viewport: press, two moves with the button held, release."""
    widgets.drag(qtbot, canvas.viewport(), start, end)


def test_fit_is_drawn_with_quality_colours_and_detection_box(view, tmp_path):
    fit = view.fit
    assert fit.shape.shape == (view.scheme.n_points, 2)
    ov = view.canvas.overlays["fit"]
    assert np.array_equal(ov.points, fit.shape) and len(ov.colours) == len(fit.shape)
    best, worst = int(np.argmin(fit.quality)), int(np.argmax(fit.quality))
    assert ov.colours[best].hueF() == pytest.approx(0.33, abs=0.01)  # green
    assert ov.colours[worst].hueF() == pytest.approx(0.0, abs=0.01)  # red
    assert view.canvas.overlays["detection"].box == fit.detection.box
    view.grab().save(str(tmp_path / "inspector.png"))


def test_replay_slider_steps_through_the_history(view):
    h = view.fit.history
    assert len(h) >= 2 and view.replay.maximum() == len(h)
    for k in (0, len(h) // 2, len(h) - 1):
        view.replay.setValue(k)
        assert np.array_equal(view.canvas.overlays["fit"].points, h[k].shape)
        assert f"level {h[k].level} · iteration {h[k].iteration}" in view.replay_label.text()
    view.replay.setValue(len(h))
    assert np.array_equal(view.canvas.overlays["fit"].points, view.fit.shape)
    assert "final fit" in view.replay_label.text()


def test_fit_vs_manual_error_and_nme_by_hand(view, photo):
    scheme = load_scheme("face78")
    manual, _ = load_shape(photo.with_suffix(".pts"), scheme)
    err = np.sqrt(((view.fit.shape - manual) ** 2).sum(axis=1))
    iod = np.hypot(*(manual[36] - manual[45]))  # outer eye corners
    c = view.comparison
    assert np.allclose(c.errors, err) and c.nme == pytest.approx(err.mean() / iod)
    assert f"NME {100 * c.nme:.2f}%" in view.info.text()
    assert len(view.canvas.overlays["manual"].polylines) == scheme.n_points  # one error vector per point
    view.error_colour_box.setChecked(True)  # per-point error as colour: green ≤ 2 %, red ≥ 10 % of the eye distance
    colours = view.canvas.overlays["fit"].colours
    for k in range(scheme.n_points):
        share = err[k] / iod
        if share <= 0.02:
            assert colours[k].hueF() == pytest.approx(0.33, abs=0.01)
        elif share >= 0.10:
            assert colours[k].hueF() == pytest.approx(0.0, abs=0.01)
        else:
            assert 0.0 < colours[k].hueF() < 0.33


def test_dragging_a_point_pins_it_and_refits_the_rest(view, qtbot, asm):
    i = 8  # the chin
    before = view.fit.shape.copy()
    face_h = np.ptp(before[:, 1])
    target = before[i] + [0.0, 0.06 * face_h]  # pull the chin down
    start, end = widget_pos(view, *before[i]), widget_pos(view, *target)
    drop = np.array(view.canvas.widget_to_image(QPointF(end)))
    with qtbot.waitSignal(view.fitShown, timeout=30000):
        drag(qtbot, view.canvas, start, end)
    after = view.fit.shape
    assert view.pinned == {i: tuple(drop)}
    assert np.allclose(after[i], drop, atol=1e-9)  # the dragged point is exactly where it was dropped
    # The refit is the engine's own pinned fit from the corrected shape.
    init = before.copy()
    init[i] = drop
    expected = AsmFitter(asm).refine(read_image(view.photo), init, pinned={i: tuple(drop)})
    assert np.allclose(after, expected.shape)
    # The rest followed consistently: the neighbouring jaw points moved down with the chin, the shape stayed whole.
    jaw = [i - 2, i - 1, i + 1, i + 2]
    assert (after[jaw, 1] - before[jaw, 1]).mean() > 0
    others = np.delete(np.arange(len(after)), i)
    assert np.linalg.norm(after[others] - before[others], axis=1).max() < 0.5 * face_h


def test_the_canvas_zooms_at_the_wheel_and_pans_with_the_middle_button(view, qtbot):
    """Issue 22 #2: the inspector's photo zooms and pans like the labelling canvas (gui.zoom_view); a point dragged
    while zoomed lands where it is dropped."""
    canvas, i = view.canvas, 8
    at = widget_pos(view, *view.fit.shape[i])
    z0 = canvas.zoom
    vp = canvas.viewport()
    wheel(vp, at, 3)
    assert canvas.zoom == pytest.approx(z0 * 1.0015 ** 360)
    assert np.allclose(canvas.widget_to_image(QPointF(at)), view.fit.shape[i], atol=1.0 / canvas.zoom + 1e-6)
    start, end = QPoint(300, 300), QPoint(250, 340)
    grabbed = canvas.widget_to_image(QPointF(start))
    widgets.drag(qtbot, vp, start, end, Qt.MouseButton.MiddleButton)
    assert np.allclose(canvas.widget_to_image(QPointF(end)), grabbed, atol=1.0 / canvas.zoom + 1e-6)
    assert view.pinned == {}  # panning is no edit
    point = widget_pos(view, *view.fit.shape[i])
    drop_at = point + QPoint(0, 40)
    drop = np.array(canvas.widget_to_image(QPointF(drop_at)))
    with qtbot.waitSignal(view.fitShown, timeout=30000):
        drag(qtbot, canvas, point, drop_at)
    assert np.allclose(view.fit.shape[i], drop, atol=1e-9)


def test_accept_writes_the_labelling_atomically(view, photo):
    view.move_point(30, *(view.shape[30] + [2.0, 0.0]))
    view.wait_for_fit()
    out = view.accept(confirm=False)
    assert out == photo.with_suffix(".pts")
    assert np.allclose(read_landmarks(out), view.shape, atol=1e-4)
    assert sorted(p.name for p in photo.parent.iterdir()) == sorted([photo.name, "face.pts"])  # no temporaries


def test_no_face_found_asks_for_a_box_and_fits_in_it(qtbot, asm, photo, tmp_path):
    face = read_image(photo)
    h, w = face.shape[:2]
    ramp = np.linspace(60, 200, 3 * w, dtype=np.uint8)
    page = np.repeat(np.repeat(ramp[None, :, None], 2 * h, axis=0), 3, axis=2)  # a smooth ramp: no face
    path = tmp_path / "blank.png"
    write_image(path, page)
    v = InspectorView(asm=asm)
    qtbot.addWidget(v)
    v.resize(900, 600)
    v.show()
    v.open_photo(path)
    assert v.detection is None and v.fit is None and "box" in v.status.text()
    start, end = widget_pos(v, w, h // 2), widget_pos(v, 2 * w, h // 2 + h)
    corner = v.canvas.widget_to_image(QPointF(start))  # before the view zooms onto the fit
    with qtbot.waitSignal(v.fitShown, timeout=30000):
        drag(qtbot, v.canvas, start, end)
    x, y, bw, bh = v.canvas.overlays["detection"].box
    assert (x, y) == pytest.approx(corner) and bw == pytest.approx(w, rel=0.05)
    assert v.fit is not None and v.comparison is None  # no labelling beside this photo
    assert ((v.fit.shape >= [x - bw, y - bh]) & (v.fit.shape <= [x + 2 * bw, y + 2 * bh])).all()
    # "Draw face box" starts over from a new box even when a fit is shown
    v.box_button.setChecked(True)
    start2, end2 = widget_pos(v, x + 10, y + 10), widget_pos(v, x + 10 + 0.8 * bw, y + 10 + 0.8 * bh)
    corner2 = v.canvas.widget_to_image(QPointF(start2))
    with qtbot.waitSignal(v.fitShown, timeout=30000):
        drag(qtbot, v.canvas, start2, end2)
    assert v.canvas.overlays["detection"].box[:2] == pytest.approx(corner2) and not v.box_button.isChecked()
    v.close()


def send(canvas, kind, xy, buttons=Qt.MouseButton.LeftButton):
    """A mouse event on a PhotoView at image point ``xy``."""
    pos = canvas.image_to_widget(*xy)
    button = Qt.MouseButton.NoButton if kind == QMouseEvent.Type.MouseMove else Qt.MouseButton.LeftButton
    ev = QMouseEvent(kind, pos, canvas.mapToGlobal(pos), button, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(canvas.viewport(), ev)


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


def test_inspector_and_shape_explorer_follow_the_dataset_asm(qtbot, tmp_path):
    from engine.fitting.asm import ActiveShapeModel, default_model_path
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


def test_confidence_is_shown_and_the_box_button_shows_the_box_the_fit_expects(view, qtbot, tmp_path):
    from engine.fitting.asm import load_default_asm
    from gui.inspector_view import BOX_HINT

    if view.asm is not load_default_asm() or view.asm.confidence is None:
        pytest.skip("needs the bundled ASM with its confidence model")
    fit = view.fit
    assert f"Confidence {fit.confidence:.2f}" in view.confidence.text()
    assert fit.confidence >= 0.7 and view.confidence.styleSheet() == "color: #1e963c;"  # a good fit, shown green
    qtbot.mouseClick(view.box_button, Qt.MouseButton.LeftButton)
    assert BOX_HINT in view.status.text()
    guide = view.canvas.overlays["expected box"].polylines[0]
    (x0, y0), (x1, y1) = guide.min(axis=0), guide.max(axis=0)
    eyes = fit.shape[[68, 69]]
    assert (x0 < eyes[:, 0]).all() and (eyes[:, 0] < x1).all() and y0 < eyes[:, 1].min() and fit.shape[8, 1] < y1 + 10
    view.canvas.grab().save(str(tmp_path / "inspector-box-hint.png"))
    # Drawing exactly that box starts the fit over from it and lands where the fit was.
    with qtbot.waitSignal(view.fitShown, timeout=30000):
        drag(qtbot, view.canvas, widget_pos(view, x0, y0), widget_pos(view, x1, y1))
    assert view.fit.detection.detector == "user" and "box" in view.fit.start
    iod = np.linalg.norm(fit.shape[36] - fit.shape[45])
    assert np.linalg.norm(view.fit.shape - fit.shape, axis=1).mean() < 0.05 * iod
    assert view.canvas.overlays.get("expected box") is None  # the guide goes with the box mode


def test_a_pinned_refit_keeps_the_whole_search_and_accept_becomes_the_comparison(view, qtbot, monkeypatch):
    """Walkthrough #6: after a pinned refit the replay kept only the refit's steps (the first fit's history was
    lost), and after Accept the comparison still used the old labelling."""
    from PySide6.QtWidgets import QMessageBox

    first = view.fit.history
    i = 8
    start, end = widget_pos(view, *view.shape[i]), widget_pos(view, *(view.shape[i] + [0.0, 12.0]))
    with qtbot.waitSignal(view.fitShown, timeout=30000):
        drag(qtbot, view.canvas, start, end)
    refit = view.fit.history
    assert view.replay.maximum() == len(first) + len(refit)
    view.replay.setFocus()
    qtbot.keyClick(view.replay, Qt.Key.Key_Home)  # the very start of the search: the first fit's, not the refit's
    np.testing.assert_array_equal(view.canvas.overlays["fit"].points, first[0].shape)
    assert view.replay_label.text().startswith("fit · level")
    qtbot.keyClick(view.replay, Qt.Key.Key_End)
    assert "1 refit" in view.replay_label.text()
    assert view.comparison.nme > 0.005
    monkeypatch.setattr(QMessageBox, "question", lambda *a: QMessageBox.StandardButton.Yes)  # replace face.pts
    qtbot.mouseClick(view.accept_button, Qt.MouseButton.LeftButton)
    assert view.comparison.nme == 0.0 and "NME 0.00%" in view.info.text()  # compared with what was accepted


def test_the_replay_hint_goes_when_the_slider_is_back_at_the_end(inspector, qtbot):
    """Walkthrough (issue 22 #7): "move the replay slider to the end" stayed after the slider was back there."""
    from gui.inspector_view import REPLAY_HINT

    slider = inspector.replay
    slider.setFocus()
    qtbot.keyClick(slider, Qt.Key.Key_Home)  # the start of the search
    assert inspector.replay_step() is not None
    point = inspector.session.shown_shape()[8]
    send(inspector.canvas, QMouseEvent.Type.MouseButtonPress, point)
    send(inspector.canvas, QMouseEvent.Type.MouseButtonRelease, point, Qt.MouseButton.NoButton)
    assert inspector.status.text() == REPLAY_HINT
    qtbot.keyClick(slider, Qt.Key.Key_End)  # back at the final fit
    assert inspector.replay_step() is None and inspector.status.text() != REPLAY_HINT
    assert "drag a point" in inspector.status.text()


def test_the_confidence_line_says_how_the_fit_started_in_words(inspector):
    """Walkthrough: with the bundled model the inspector said "start: points" for a fit that started from the
    detector (its five points): the words must say what the engine's start was."""
    from gui.inspector_view import START_WORDS

    fit = inspector.fit
    text = inspector.confidence.text()
    start = fit.start.removeprefix("mirrored ")
    assert f"start: {fit.start}" not in text
    expected = START_WORDS[start] if start != "box" else "the face detector's box"
    assert f"started from {expected}" in text.replace("&#x27;", "'")
    assert ("mirrored photo" in text) == fit.start.startswith("mirrored ")


def test_a_model_without_confidence_says_why(qtbot, tmp_path, helen_train):
    """Walkthrough: an ASM trained in the app said only "this model has none"; a model trained on fewer faces than
    a confidence can be learnt from says so, and from how many on it learns one."""
    from engine.fitting.asm_training import MIN_CV_FACES
    from engine.fitting.asm_training import train_asm
    from engine.shapes.dataset import labelled_images

    items = labelled_images(helen_train)[:MIN_CV_FACES - 2]
    asm = train_asm(items, refine=False, n_levels=2, mirror=False, n_detect=6, n_starts=1)
    assert asm.confidence is None
    photo = tmp_path / "face.jpg"
    shutil.copyfile(labelled_images(helen_train)[20].image, photo)
    v = open_inspector(qtbot, photo, (1000, 700), asm)
    text = v.confidence.text()
    assert f"trained on {MIN_CV_FACES - 2} faces" in text and f"from {MIN_CV_FACES} on" in text
    QApplication.processEvents()  # the panel lays out the new text
    v.grab().save(str(tmp_path / "no-confidence.png"))
    v.close()
