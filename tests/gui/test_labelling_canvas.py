"""Drive the real labelling canvas with mouse and keys; check the document, the undo stack and the files."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QProxyStyle, QStyle

from gui.document import PointState


def click(qtbot, canvas, xy, modifier=Qt.KeyboardModifier.NoModifier):
    """Click the canvas viewport at scene point ``xy``."""
    qtbot.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, modifier, canvas.viewport_pos(xy))


def send_mouse(canvas, kind, xy, buttons=Qt.MouseButton.LeftButton):
    """Send a press/move/release event at scene point ``xy`` (qtbot.mouseMove does not carry buttons)."""
    pos = QPointF(canvas.viewport_pos(xy))
    button = Qt.MouseButton.NoButton if kind == QMouseEvent.Type.MouseMove else Qt.MouseButton.LeftButton
    ev = QMouseEvent(kind, pos, canvas.viewport().mapToGlobal(pos), button, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(canvas.viewport(), ev)


def test_clicks_place_points_in_order_and_advance(qtbot, window):
    assert window.open_image("einstein", "neutral")
    view = window.labelling
    canvas, doc = view.canvas, view.doc
    targets = [(100.0, 200.0), (110.5, 260.25), (300.0, 150.0)]
    for xy in targets:
        click(qtbot, canvas, xy)
    # A click lands on a whole viewport pixel: the placed point is within one screen pixel of the target.
    tol = 1.0 / canvas.zoom + 1e-6
    np.testing.assert_allclose(doc.points[:3], targets, atol=tol)
    assert doc.states[:3] == (PointState.PLACED,) * 3
    assert doc.current == 3
    assert window.undo_stack.count() == 3


def test_drag_moves_a_point_as_one_undo_step(qtbot, window):
    window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    click(qtbot, canvas, (120.0, 150.0))
    start = doc.points[0].copy()
    n_before = window.undo_stack.count()
    send_mouse(canvas, QMouseEvent.Type.MouseButtonPress, tuple(start))
    for k in range(1, 6):
        send_mouse(canvas, QMouseEvent.Type.MouseMove, (start[0] + 8 * k, start[1] + 4 * k))
    send_mouse(canvas, QMouseEvent.Type.MouseButtonRelease, (start[0] + 40, start[1] + 20),
               Qt.MouseButton.NoButton)
    assert window.undo_stack.count() == n_before + 1  # five moves, one step
    tol = 1.0 / canvas.zoom + 1e-6
    np.testing.assert_allclose(doc.points[0], start + [40, 20], atol=2 * tol)
    assert doc.current == 1  # dragging did not place anything
    window.undo()
    np.testing.assert_allclose(doc.points[0], start)
    window.redo()
    np.testing.assert_allclose(doc.points[0], start + [40, 20], atol=2 * tol)


def test_undo_redo_across_image_switches_and_points_survive_switching(qtbot, window):
    window.open_image("einstein", "neutral")
    canvas = window.labelling.canvas
    click(qtbot, canvas, (100.0, 100.0))
    click(qtbot, canvas, (150.0, 100.0))
    first = window.labelling.doc.points[:2].copy()
    window.open_image("einstein", "happy-moderate")
    click(qtbot, window.labelling.canvas, (50.0, 60.0))
    assert window.labelling.key == ("einstein", "happy-moderate")
    window.open_image("einstein", "neutral")  # switch back: nothing dropped or reset
    np.testing.assert_allclose(window.labelling.doc.points[:2], first)
    window.undo()  # undoes the edit of the other image and shows it
    assert window.labelling.key == ("einstein", "happy-moderate")
    assert window.labelling.doc.state(0) == PointState.MISSING
    window.undo()
    assert window.labelling.key == ("einstein", "neutral")
    assert window.labelling.doc.state(1) == PointState.MISSING
    assert window.labelling.doc.state(0) == PointState.PLACED
    window.redo()
    np.testing.assert_allclose(window.labelling.doc.points[1], first[1])


def test_keys_skip_occlude_nudge_delete(qtbot, window):
    window.open_image("einstein", "neutral")
    view = window.labelling
    canvas, doc = view.canvas, view.doc
    canvas.setFocus()
    qtbot.keyClick(canvas, Qt.Key.Key_S)  # skip point 0
    assert doc.state(0) == PointState.SKIPPED and doc.current == 1
    click(qtbot, canvas, (200.0, 200.0))  # point 1
    p1 = doc.points[1].copy()
    click(qtbot, canvas, tuple(p1))  # clicking a marker selects it (does not place)
    assert doc.selection == {1} and doc.current == 2
    qtbot.keyClick(canvas, Qt.Key.Key_Right)
    qtbot.keyClick(canvas, Qt.Key.Key_Down, Qt.KeyboardModifier.ShiftModifier)
    np.testing.assert_allclose(doc.points[1], p1 + [1, 10])
    qtbot.keyClick(canvas, Qt.Key.Key_O)
    assert doc.state(1) == PointState.OCCLUDED
    qtbot.keyClick(canvas, Qt.Key.Key_Delete)
    assert doc.state(1) == PointState.MISSING and doc.current == 1
    for _ in range(3):  # delete, occlude, and the two nudges (successive nudges are one step)
        window.undo()
    np.testing.assert_allclose(doc.points[1], p1)


def test_derived_and_mirror_suggestions_then_accept(qtbot, window, face78, einstein_shape):
    from engine.shapes.procrustes import SimilarityTransform

    # An exactly symmetric face: Einstein averaged with his mirror image, then tilted 10° and shifted.
    sym = (einstein_shape + face78.mirror_shape(einstein_shape, width=400.0)) / 2
    truth = SimilarityTransform(1.1, np.deg2rad(10.0), (15.0, -8.0))(sym)
    window.open_image("einstein", "neutral")
    doc = window.labelling.doc
    mirror = np.array(face78.mirror)
    axis = [i for i in range(68) if mirror[i] == i]
    one_side = [i for i in range(68) if mirror[i] != i and einstein_shape[i, 0] < einstein_shape[mirror[i], 0]]
    for i in axis + one_side:
        doc.place(i, tuple(truth[i]))
    window.labelling.suggest_mirror()
    other_side = sorted(mirror[one_side])
    assert [i for i in range(68) if doc.state(i) == PointState.SUGGESTED] == other_side
    np.testing.assert_allclose(doc.points[other_side], truth[other_side], atol=1e-6)
    window.labelling.suggest_derived()
    assert all(doc.state(i) == PointState.SUGGESTED for i in range(68, 78))
    derived, _ = face78.derive_from(truth[:68], "ibug68")
    np.testing.assert_allclose(doc.points[68:], derived[68:], atol=1e-6)
    qtbot.keyClick(window.labelling.canvas, Qt.Key.Key_Return)
    assert doc.is_complete and not doc.has_unconfirmed
    window.undo()  # accepting is one step
    assert doc.count(PointState.SUGGESTED) == len(other_side) + 10


def test_wheel_zoom_keeps_the_point_under_the_cursor(qtbot, window):
    window.open_image("einstein", "neutral")
    canvas = window.labelling.canvas
    z0 = canvas.zoom
    at = canvas.viewport_pos((200.0, 180.0))
    from PySide6.QtGui import QWheelEvent
    ev = QWheelEvent(QPointF(at), QPointF(canvas.viewport().mapToGlobal(at)), QPoint(0, 0), QPoint(0, 240),
                     Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase, False)
    QApplication.sendEvent(canvas.viewport(), ev)
    assert canvas.zoom > z0 * 1.3
    back = canvas.mapToScene(at)
    assert abs(back.x() - 200.0) < 2 / canvas.zoom + 1 and abs(back.y() - 180.0) < 2 / canvas.zoom + 1
    canvas.fit_to_window()
    assert abs(canvas.zoom - z0) < 1e-6


def test_auto_fit_from_three_clicked_points_with_the_default_asm(qtbot, window, einstein_shape):
    import pytest
    from engine.fitting.asm import default_model_path

    if not default_model_path().exists():
        pytest.skip("no bundled ASM model")
    window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    anchors = [36, 45, 33]  # outer eye corners and the nose base: the photo also shows a second face
    for i in anchors:
        doc.set_current(i)
        click(qtbot, canvas, tuple(einstein_shape[i]))
    n_steps = window.undo_stack.count()
    window.labelling.auto_fit()
    assert window.labelling.wait_for_auto_fit()  # the fit runs off the GUI thread
    assert window.undo_stack.count() == n_steps + 1  # the whole fit is one undoable step
    free = [i for i in range(78) if i not in anchors]
    assert all(doc.state(i) == PointState.SUGGESTED for i in free)
    eye = np.linalg.norm(einstein_shape[45] - einstein_shape[36])
    nme = np.linalg.norm(doc.points[free] - einstein_shape[free], axis=1).mean() / eye
    assert nme < 0.10, nme  # measured 0.061
    window.undo()
    assert doc.count(PointState.SUGGESTED) == 0


def test_auto_fit_without_a_model_says_so(qtbot, window):
    from engine.errors import MienError

    def no_model():
        raise MienError("no ASM model")

    window.labelling.asm_provider = no_model
    window.open_image("einstein", "neutral")
    window.labelling.auto_fit()
    assert "no ASM model" in window.statusBar().currentMessage()
    assert window.undo_stack.count() == 0


def test_quick_successive_clicks_each_place_a_point(qtbot, window):
    window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    qtbot.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, pos=canvas.viewport_pos((100.0, 100.0)))
    qtbot.mouseDClick(canvas.viewport(), Qt.MouseButton.LeftButton, pos=canvas.viewport_pos((160.0, 100.0)))
    assert doc.n_done >= 2 and doc.state(1) == PointState.PLACED


def zoomed_in(window):
    """Open Einstein zoomed ×3; return the canvas, document, viewport centre and the scene point there."""
    window.open_image("einstein", "neutral")
    canvas = window.labelling.canvas
    canvas.zoom_by(3.0)
    centre = canvas.viewport().rect().center()
    return canvas, window.labelling.doc, centre, canvas.mapToScene(centre)


def test_middle_drag_pans_without_editing(qtbot, window):
    canvas, doc, centre, before = zoomed_in(window)
    mid = Qt.MouseButton.MiddleButton
    for kind, pos, button, buttons in ((QMouseEvent.Type.MouseButtonPress, centre, mid, mid),
                                       (QMouseEvent.Type.MouseMove, centre + QPoint(-60, -30), Qt.MouseButton.NoButton, mid),
                                       (QMouseEvent.Type.MouseButtonRelease, centre + QPoint(-60, -30), mid,
                                        Qt.MouseButton.NoButton)):
        p = QPointF(pos)
        QApplication.sendEvent(canvas.viewport(), QMouseEvent(kind, p, canvas.viewport().mapToGlobal(p), button,
                                                              buttons, Qt.KeyboardModifier.NoModifier))
    after = canvas.mapToScene(centre)
    assert abs((after.x() - before.x()) * canvas.zoom - 60) <= 2 and abs((after.y() - before.y()) * canvas.zoom - 30) <= 2
    assert doc.n_done == 0 and window.undo_stack.count() == 0


def test_box_selection_in_edit_mode_and_labels_toggle(qtbot, window):
    window.open_image("einstein", "neutral")
    view = window.labelling
    canvas, doc = view.canvas, view.doc
    for xy in ((100.0, 100.0), (140.0, 120.0), (400.0, 400.0)):
        click(qtbot, canvas, xy)
    qtbot.keyClick(canvas, Qt.Key.Key_E)
    send_mouse(canvas, QMouseEvent.Type.MouseButtonPress, (80.0, 80.0))
    send_mouse(canvas, QMouseEvent.Type.MouseMove, (200.0, 200.0))
    send_mouse(canvas, QMouseEvent.Type.MouseButtonRelease, (200.0, 200.0), Qt.MouseButton.NoButton)
    assert doc.selection == {0, 1} and doc.n_done == 3  # edit mode: the press on empty canvas placed nothing
    click(qtbot, canvas, (300.0, 100.0))
    assert doc.selection == set() and doc.n_done == 3
    marker = canvas._markers[0]
    assert marker.label.isVisible()
    qtbot.keyClick(canvas, Qt.Key.Key_L)
    assert not marker.label.isVisible()


def test_space_drag_pans(qtbot, window):
    canvas, doc, centre, before = zoomed_in(window)
    qtbot.keyPress(canvas, Qt.Key.Key_Space)
    send_mouse(canvas, QMouseEvent.Type.MouseButtonPress, (before.x(), before.y()))
    send_mouse(canvas, QMouseEvent.Type.MouseMove, (before.x() + 20 / canvas.zoom, before.y()))
    send_mouse(canvas, QMouseEvent.Type.MouseButtonRelease, (before.x() + 20 / canvas.zoom, before.y()),
               Qt.MouseButton.NoButton)
    qtbot.keyRelease(canvas, Qt.Key.Key_Space)
    after = canvas.mapToScene(centre)
    assert abs((before.x() - after.x()) * canvas.zoom - 20) <= 2
    assert doc.n_done == 0  # the press panned instead of placing


def test_clicking_the_template_chooses_the_next_point(qtbot, window):
    window.open_image("einstein", "neutral")
    panel, doc = window.labelling.template, window.labelling.doc
    panel.grab()  # paints it
    target = panel._screen[48]  # outer lip, right corner, where the diagram drew it
    qtbot.mouseClick(panel, Qt.MouseButton.LeftButton, pos=QPoint(round(target[0]), round(target[1])))
    assert doc.current == 48
    click(qtbot, window.labelling.canvas, (250.0, 300.0))
    assert doc.state(48) == PointState.PLACED and doc.current == 49


def test_a_ring_shows_where_the_next_point_probably_goes(qtbot, window, einstein_shape):
    window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    assert canvas.ghost is None  # nothing to align the template on yet
    for i in (36, 45, 33):
        doc.set_current(i)
        click(qtbot, canvas, tuple(einstein_shape[i]))
    doc.set_current(39)
    eye = np.linalg.norm(einstein_shape[45] - einstein_shape[36])
    assert np.linalg.norm(np.array(canvas.ghost) - einstein_shape[39]) < 0.3 * eye
    doc.set_current(8)  # the chin is further from the anchors: a looser guess, but on the face
    assert np.linalg.norm(np.array(canvas.ghost) - einstein_shape[8]) < 0.6 * eye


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
    shown = [m.label.isVisible() for m in view.canvas._markers]  # (those with room beside their marker)
    assert sum(shown) > len(shown) / 2
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert view.canvas.labels_visible is False and not button.isChecked()
    assert not any(m.label.isVisible() for m in view.canvas._markers)
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)
    assert view.canvas.labels_visible is True and button.isChecked()
    assert [m.label.isVisible() for m in view.canvas._markers] == shown


# -- walkthrough defects (issue 13) ----------------------------------------------------------------------------


class _SingleClickStyle(QProxyStyle):
    """A style that activates items on a single click, as KDE and some platform themes do."""

    def styleHint(self, hint, option=None, widget=None, data=None):  # noqa: N802 (Qt)
        if hint == QStyle.StyleHint.SH_ItemView_ActivateItemOnSingleClick:
            return 1
        return super().styleHint(hint, option, widget, data)


def test_the_second_click_of_the_double_click_that_opened_a_cell_places_no_point(qtbot, window, dataset_dir):
    """Walkthrough #1: the double-click's second click landed on the canvas and placed a stray point."""
    from engine.constants import EXPRESSIONS

    window.add_image("einstein", "angry-moderate", dataset_dir / "einstein" / "neutral.jpg")  # a cell mid-grid
    grid = window.browser.grid
    style = _SingleClickStyle()
    grid.setStyle(style)
    index = grid.model().index(window.browser.people().index("einstein"), EXPRESSIONS.index("angry-moderate"))
    grid.scrollTo(index)
    at = grid.visualRect(index).center()
    qtbot.mouseClick(grid.viewport(), Qt.MouseButton.LeftButton, pos=at)  # the first click opens the cell ...
    assert window.labelling.key == ("einstein", "angry-moderate") and window.current_view_name() == "Label"
    canvas, doc = window.labelling.canvas, window.labelling.doc
    there = canvas.viewport().mapFromGlobal(grid.viewport().mapToGlobal(at))
    assert canvas._pixmap.boundingRect().contains(canvas.mapToScene(there))  # ... and the photo is under the mouse
    qtbot.mousePress(canvas.viewport(), Qt.MouseButton.LeftButton, pos=there)  # the second click of the double
    qtbot.mouseRelease(canvas.viewport(), Qt.MouseButton.LeftButton, pos=there)
    assert doc.n_done == 0 and window.undo_stack.count() == 0
    # A click after the pointer moved onto the face places the point, and the status bar says which.
    qtbot.mouseMove(canvas.viewport(), there + QPoint(30, 10))
    qtbot.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, pos=there + QPoint(30, 10))
    assert doc.state(0) == PointState.PLACED and window.undo_stack.count() == 1
    assert "placed jaw 00" in window.statusBar().currentMessage()  # one spelling of point names (issue 22 #8)


def test_a_skipped_point_leaves_the_cell_incomplete_everywhere(qtbot, window, einstein_shape, dataset_dir):
    """Walkthrough #2: a skipped point counted as done (78/78, a ✓, "1 of 13 cells fully labelled") while no .pts was
    written. One truth now: a skipped point has no position, so the cell is incomplete until it is placed."""
    window.open_image("einstein", "neutral")
    view, doc = window.labelling, window.labelling.doc
    for i in range(8):
        doc.place(i, tuple(einstein_shape[i]))
    qtbot.keyClick(view.canvas, Qt.Key.Key_S)  # skip point 8 (the chin)
    for i in range(9, 78):
        doc.place(i, tuple(einstein_shape[i]))
    window.flush()
    assert doc.state(8) == PointState.SKIPPED
    assert "78/78" not in view.progress.text() and "incomplete" in view.progress.text()
    cell = window.browser.grid.item(window.browser.people().index("einstein"), 0)
    assert not cell.text().startswith("✓") and "skipped" in cell.text()
    assert "0 of 26 cells fully labelled" in window.browser.heading.text()
    assert not (dataset_dir / "einstein" / "neutral.pts").exists()  # training would not see it: say so
    # Placing it as occluded (a guessed position) completes the cell: written, labelled, counted.
    panel = view.template
    panel.grab()  # paints the diagram
    x, y = panel._screen[8]
    qtbot.mouseClick(panel, Qt.MouseButton.LeftButton, pos=QPoint(round(x), round(y)))  # back to the skipped point
    assert doc.current == 8
    qtbot.keyClick(view.canvas, Qt.Key.Key_O)
    view.canvas.zoom_by(4.0, view.canvas.viewport_pos(tuple(einstein_shape[8])))  # the jaw points are close
    qtbot.mouseClick(view.canvas.viewport(), Qt.MouseButton.LeftButton, pos=view.canvas.viewport_pos(
        tuple(einstein_shape[8])))
    window.flush()
    assert doc.state(8) == PointState.OCCLUDED and "78/78" in view.progress.text()
    assert (dataset_dir / "einstein" / "neutral.pts").exists()
    assert window.browser.grid.item(window.browser.people().index("einstein"), 0).text().startswith("✓")
    assert "1 of 26 cells fully labelled" in window.browser.heading.text()


def test_successive_nudges_are_one_undo_step_and_a_nudge_without_selection_says_why(qtbot, window):
    """Walkthrough #10: every arrow press was its own undo step, and arrows with nothing selected did nothing
    without a word."""
    window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    click(qtbot, canvas, (200.0, 200.0))
    click(qtbot, canvas, (260.0, 200.0))
    start = doc.points[:2].copy()
    qtbot.keyClick(canvas, Qt.Key.Key_Right)  # nothing selected
    assert "select" in window.statusBar().currentMessage().lower()
    np.testing.assert_array_equal(doc.points[:2], start)
    click(qtbot, canvas, tuple(start[0]))  # select point 0
    n = window.undo_stack.count()
    for key in (Qt.Key.Key_Right, Qt.Key.Key_Right, Qt.Key.Key_Down):
        qtbot.keyClick(canvas, key)
    qtbot.keyClick(canvas, Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier)
    np.testing.assert_allclose(doc.points[0], start[0] + [-8, 1])
    assert window.undo_stack.count() == n + 1  # four presses, one step
    click(qtbot, canvas, tuple(doc.points[1]))  # another point: a new step
    qtbot.keyClick(canvas, Qt.Key.Key_Up)
    assert window.undo_stack.count() == n + 2
    window.undo()
    np.testing.assert_allclose(doc.points[1], start[1])
    window.undo()
    np.testing.assert_allclose(doc.points[0], start[0])
    np.testing.assert_allclose(doc.points[1], start[1])


def _points_span(canvas, pts) -> float:
    """The share of the viewport the points' bounding box spans (the larger of width and height)."""
    lo, hi = canvas.viewport_pos(tuple(pts.min(axis=0))), canvas.viewport_pos(tuple(pts.max(axis=0)))
    vp = canvas.viewport().rect()
    return max((hi.x() - lo.x()) / vp.width(), (hi.y() - lo.y()) / vp.height())


def test_photos_open_framed_on_the_face_at_the_windows_size(qtbot, dataset_dir, einstein_shape, face78):
    """Walkthrough #5: ``--image P/E`` showed the photo about 40 px wide (framed before the window was laid out),
    and a photo with a few points zoomed onto those points."""
    from engine.shapes.shapes_io import write_landmarks
    from gui import cli
    from tests.gui.test_cli import parse

    write_landmarks(dataset_dir / "einstein" / "neutral.pts", einstein_shape, face78)
    w = cli.build_window(parse(str(dataset_dir), "--image", "einstein/neutral", "--size", "1600x1000"))
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    canvas = w.labelling.canvas
    assert canvas.viewport().width() > 800
    assert _points_span(canvas, einstein_shape) > 0.6  # the face fills the view
    # Two points placed (the outer eye corners): the view shows the face around them, not a close-up of two dots.
    doc = w.workspace.document("einstein", "happy-moderate")
    for i in (36, 45):
        doc.place(i, (60.0 + (i - 36) * 8.0, 100.0))
    w.open_image("einstein", "happy-moderate")
    visible = canvas.mapToScene(canvas.viewport().rect()).boundingRect()
    assert visible.contains(canvas._pixmap.boundingRect())  # the whole (200 × 240) photo is in view


def test_auto_fit_keeps_a_view_that_already_shows_the_face(qtbot, window, einstein_shape, face78, dataset_dir):
    """Walkthrough #5: Ctrl+F re-zoomed a view that already framed the face by about 6 %."""
    from engine.shapes.shapes_io import write_landmarks

    write_landmarks(dataset_dir / "einstein" / "neutral.pts", einstein_shape, face78)
    window.workspace.refresh()
    window.open_image("einstein", "neutral")
    view = window.labelling
    canvas, doc = view.canvas, view.doc
    doc.select(range(17))  # the jaw
    qtbot.keyClick(canvas, Qt.Key.Key_Delete)
    zoom, centre = canvas.zoom, canvas.mapToScene(canvas.viewport().rect().center())
    qtbot.keyClick(canvas, Qt.Key.Key_F, Qt.KeyboardModifier.ControlModifier)  # auto-fit the jaw
    assert view.wait_for_auto_fit()
    assert doc.count(PointState.SUGGESTED) == 17
    after = canvas.mapToScene(canvas.viewport().rect().center())
    assert canvas.zoom == zoom and (after.x(), after.y()) == (centre.x(), centre.y())


def test_point_numbers_never_cover_each_other_or_other_points(qtbot, window, einstein_shape, tmp_path):
    """Walkthrough (issue 22 #8): around the eyes the numbers piled up (37/70/38/68 over each other on Einstein).
    A number is drawn only where it covers no other number and no other marker; zoomed onto an eye, every number
    of that eye is there."""
    from PySide6.QtCore import QRectF

    window.open_image("einstein", "neutral")
    view = window.labelling
    doc, canvas = view.doc, view.canvas
    for i in range(78):
        doc.place(i, tuple(einstein_shape[i]))
    canvas.fit_to_points()

    def screen_rects():
        labels, markers = {}, {}
        for i, m in enumerate(canvas._markers):
            p = canvas.mapFromScene(m.pos())
            markers[i] = QRectF(p.x() - 4.5, p.y() - 4.5, 9, 9)  # style.MARKER_RADIUS_PX
            if m.label.isVisible():
                labels[i] = m.label.boundingRect().translated(QPointF(p) + m.label.pos())
        return labels, markers

    labels, markers = screen_rects()
    assert len(labels) > 40  # most numbers are shown at the zoom that frames the face
    for i, r in labels.items():
        assert not any(r.intersects(o) for j, o in labels.items() if j != i), i
        assert not any(r.intersects(o) for j, o in markers.items() if j != i), i
    canvas.grab().save(str(tmp_path / "numbers-face.png"))
    eye = [36, 37, 38, 39, 40, 41]
    canvas.fit_to_points(einstein_shape[eye], margin=1.0)  # zoomed onto the right eye
    labels, _ = screen_rects()
    assert set(eye) <= set(labels)
    canvas.grab().save(str(tmp_path / "numbers-eye.png"))


def test_at_high_zoom_the_labelling_canvas_shows_crisp_pixels_centred_on_their_coordinates(qtbot, window):
    """Zoomed far in to place a point precisely: the photo's pixels are uniform blocks (smooth scaling blurred
    them into each other at every zoom), pixel (x, y)'s block is centred on scene point (x, y) — the engine's
    0-based pixel centres (it began there, so a click on a block's centre stored x + ½) — and a click on a block's
    centre places the point on that pixel's coordinates."""
    import os

    from engine.files.imageio import read_image
    from gui.zoom_view import MAX_ZOOM, PIXEL_ZOOM

    assert window.open_image("einstein", "neutral")
    canvas, doc = window.labelling.canvas, window.labelling.doc
    photo = read_image(window.workspace.image_path("einstein", "neutral"))
    rgb = np.repeat(photo[..., None], 3, axis=2) if photo.ndim == 2 else photo[..., ::-1]
    target = (412, 300)  # between Einstein's eyes
    for zoom in (PIXEL_ZOOM * 4, MAX_ZOOM):
        canvas.set_zoom(zoom, canvas.viewport_pos(target))
        canvas.centerOn(QPointF(*target))
        QApplication.processEvents()
        grab = canvas.viewport().grab().toImage()
        ok = n = 0
        for x in range(target[0] - 2, target[0] + 3):
            for y in range(target[1] - 2, target[1] + 3):
                for dx, dy in ((0, 0), (0.35, 0.35), (-0.35, -0.35), (0.35, -0.35), (-0.35, 0.35)):
                    p = canvas.viewport_pos((x + dx, y + dy))
                    if not canvas.viewport().rect().contains(p):
                        continue
                    c = grab.pixelColor(p)
                    n += 1
                    ok += (c.red(), c.green(), c.blue()) == tuple(int(v) for v in rgb[y, x])
        assert n >= 25 and ok == n, (zoom, ok, n)
    os.makedirs("/tmp/gui3", exist_ok=True)
    click(qtbot, canvas, target)
    np.testing.assert_allclose(doc.points[0], target, atol=1.0 / canvas.zoom + 1e-6)
    window.grab().save("/tmp/gui3/labelling-40x.png")
    canvas.set_zoom(PIXEL_ZOOM * 4, canvas.viewport_pos(target))
    QApplication.processEvents()
    window.grab().save("/tmp/gui3/labelling-8x.png")
