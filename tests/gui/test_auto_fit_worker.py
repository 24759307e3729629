"""Auto-fit (ASM) runs off the GUI thread: the window keeps processing events, shows it is busy, the points land
as one undo step, and a result that arrives after the user switched photo is dropped."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from PySide6.QtCore import Qt, QTimer

from gui.document import PointState


@pytest.fixture
def slow_asm(window, monkeypatch):
    """The auto-fit held until the test releases it (so the test controls when the fit ends)."""
    from engine.fitting.asm import default_model_path
    from engine.fitting.asm_fitting import AsmFitter

    if not default_model_path().exists():
        pytest.skip("no bundled ASM model")
    release = threading.Event()
    started = threading.Event()
    original = AsmFitter.fit_from_points

    def held(self, *args, **kwargs):
        started.set()
        assert release.wait(30)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(AsmFitter, "fit_from_points", held)
    yield started, release
    release.set()


def test_window_stays_responsive_while_the_fit_runs_and_the_points_land(qtbot, window, einstein_shape):
    from engine.fitting.asm import default_model_path

    if not default_model_path().exists():
        pytest.skip("no bundled ASM model")
    window.open_image("einstein", "neutral")
    view, doc = window.labelling, window.labelling.doc
    ticks = []
    timer = QTimer(view)
    timer.timeout.connect(lambda: ticks.append(doc.count(PointState.SUGGESTED)))
    timer.start(1)
    n_steps = window.undo_stack.count()
    assert view.auto_fit() is not None
    # auto_fit returned before the fit finished: nothing landed yet and the view says it is busy.
    assert doc.count(PointState.SUGGESTED) == 0 and view.fitting
    assert view.cursor().shape() == Qt.CursorShape.BusyCursor
    assert not view.actions_by_name["auto_fit"].isEnabled() and "auto-fitting" in view.progress.text()
    qtbot.waitUntil(lambda: doc.count(PointState.SUGGESTED) == doc.n_points, timeout=30000)
    timer.stop()
    assert ticks.count(0) >= 2, ticks  # the event loop ran the timer while the fit was running
    assert window.undo_stack.count() == n_steps + 1  # the whole fit is one undoable step
    assert not view.fitting and view.actions_by_name["auto_fit"].isEnabled()
    assert view.cursor().shape() != Qt.CursorShape.BusyCursor and "auto-fitting" not in view.progress.text()
    eye = np.linalg.norm(einstein_shape[45] - einstein_shape[36])
    nme = np.linalg.norm(np.array(doc.points) - einstein_shape, axis=1).mean() / eye
    assert nme < 0.25, nme  # the fit from the detector lands on the face (the photo shows a second face too)
    window.undo()
    assert doc.count(PointState.SUGGESTED) == 0


def test_a_fit_that_ends_after_the_photo_changed_is_dropped(qtbot, window, slow_asm):
    started, release = slow_asm
    window.open_image("einstein", "neutral")
    view = window.labelling
    first = view.doc
    assert view.auto_fit() is not None
    assert started.wait(10)
    assert window.open_image("bob", "neutral")
    second = view.doc
    assert second is not first and not view.fitting and view.actions_by_name["auto_fit"].isEnabled()
    n_steps, points, states = window.undo_stack.count(), np.array(second.points), second.states
    release.set()
    assert view.wait_for_auto_fit()
    assert first.count(PointState.SUGGESTED) == 0  # the old photo got nothing either
    np.testing.assert_array_equal(second.points, points)
    assert second.states == states
    assert window.undo_stack.count() == n_steps
    assert "photo changed" in window.statusBar().currentMessage()


def test_a_second_click_while_fitting_starts_nothing(qtbot, window, slow_asm):
    started, release = slow_asm
    window.open_image("einstein", "neutral")
    view = window.labelling
    assert view.auto_fit() is not None
    assert view.auto_fit() is None and "already running" in window.statusBar().currentMessage()
    release.set()
    qtbot.waitUntil(lambda: view.doc.count(PointState.SUGGESTED) == view.doc.n_points, timeout=30000)
    assert view.fit_worker.stats[0] == 1  # one fit ran


def test_a_failing_fit_is_reported_and_ends_the_busy_state(qtbot, window, monkeypatch):
    from engine.fitting.asm_fitting import AsmFitter
    from engine.errors import FitError

    def broken(self, *args, **kwargs):
        raise FitError("no face found")

    monkeypatch.setattr(AsmFitter, "fit_from_points", broken)
    window.open_image("einstein", "neutral")
    view = window.labelling
    assert view.auto_fit() is not None
    qtbot.waitUntil(lambda: not view.fitting, timeout=10000)
    assert "Auto-fit: no face found" in window.statusBar().currentMessage()
    assert view.doc.count(PointState.SUGGESTED) == 0 and window.undo_stack.count() == 0


def test_a_screenshot_waits_for_the_running_fit(qtbot, window, slow_asm):
    started, release = slow_asm
    window.open_image("einstein", "neutral")
    view = window.labelling
    assert view.auto_fit() is not None
    release.set()
    window.prepare_screenshot()
    assert not view.fitting and view.doc.count(PointState.SUGGESTED) == view.doc.n_points
