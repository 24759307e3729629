"""The off-thread preview worker: latest request wins, results come back on the GUI thread."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from engine.constants import BASE_EXPRESSIONS

from gui.photo_view import qimage_from_array
from gui.synthesis_state import SynthesisParams
from gui.worker import LatestWins, PreviewWorker


def test_requests_arriving_while_busy_are_coalesced_to_the_latest():
    gate = threading.Event()
    started = threading.Event()
    rendered = []

    def render(x):
        started.set()
        gate.wait(5)
        return x * 10

    done = []
    core = LatestWins(render, lambda seq, req, res: done.append((seq, req, res)))
    try:
        core.submit(1)
        assert started.wait(5)
        for v in (2, 3, 4, 5):  # a drag: many events while the first frame renders
            core.submit(v)
        gate.set()
        assert core.wait_idle(5)
        assert [d[1:] for d in done] == [(1, 10), (5, 50)]
        assert done[-1][0] == core.latest == 5
        assert (core.n_rendered, core.n_dropped) == (2, 3)
    finally:
        gate.set()
        core.close()


def test_a_failing_render_is_reported_and_the_worker_keeps_going():
    errors, done = [], []

    def render(x):
        if x < 0:
            raise ValueError("negative")
        return x

    core = LatestWins(render, lambda s, r, res: done.append(res), lambda s, r, e: errors.append(str(e)))
    try:
        core.submit(-1)
        assert core.wait_idle(5)
        core.submit(7)
        assert core.wait_idle(5)
        assert errors == ["negative"] and done == [7]
    finally:
        core.close()


def test_submit_after_close_raises():
    core = LatestWins(lambda x: x, lambda *a: None)
    core.close()
    with pytest.raises(RuntimeError):
        core.submit(1)


def test_qt_worker_delivers_frames_on_the_gui_thread(qtbot):
    worker_threads, slot_threads = [], []

    def render(x):
        worker_threads.append(threading.current_thread())
        return x + 1

    w = PreviewWorker(render)
    got = []
    w.frameReady.connect(lambda seq, req, res: (slot_threads.append(threading.current_thread()), got.append(res)))
    try:
        with qtbot.waitSignal(w.frameReady, timeout=5000):
            w.submit(41)
        assert got == [42]
        assert worker_threads[0] is not threading.main_thread()
        assert slot_threads == [threading.main_thread()]
    finally:
        w.close()


def test_qt_worker_reports_failures(qtbot):
    w = PreviewWorker(lambda x: 1 / x)
    try:
        with qtbot.waitSignal(w.failed, timeout=5000) as blocker:
            w.submit(0)
        assert "division" in blocker.args[2]
    finally:
        w.close()


def test_qimage_wraps_the_pixels_in_bgr_order():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    q = qimage_from_array(img)
    assert (q.width(), q.height()) == (7, 5)
    c = q.pixelColor(4, 2)
    assert (c.blue(), c.green(), c.red()) == tuple(int(v) for v in img[2, 4])
    grey = qimage_from_array(img[:, :, 0])
    assert grey.pixelColor(4, 2).red() == img[2, 4, 0]


def test_params_blend_targets_scaled_by_master_and_capped():
    zero = dict.fromkeys(BASE_EXPRESSIONS, 0.0)
    p = SynthesisParams({**zero, "happy": 0.8, "surprise": 1.2}, master=1.5)
    assert p.targets() == pytest.approx({**zero, "happy": 1.2, "surprise": 1.5})
    assert p.scaled(0.5).targets() == pytest.approx({**zero, "happy": 0.6, "surprise": 0.9})
    assert SynthesisParams({"happy": 1.0}, master=0.0).targets() == {"happy": 0.0}  # only the model's expressions


def test_deleting_the_worker_mid_render_stops_the_thread_quietly(qtbot, monkeypatch):
    import shiboken6

    crashes = []
    monkeypatch.setattr(threading, "excepthook", crashes.append)
    gate, started = threading.Event(), threading.Event()

    def render(x):
        started.set()
        gate.wait(5)
        return x

    w = PreviewWorker(render)
    core = w._core
    w.submit(1)
    assert started.wait(5)
    shiboken6.delete(w)  # the widget owning it went away while a frame was being rendered
    gate.set()
    core._thread.join(5)
    assert not core._thread.is_alive() and crashes == []


def test_restart_drops_every_result_in_flight_and_later_ones_arrive(qtbot):
    gate, started = threading.Event(), threading.Event()

    def render(x):
        if x == "slow":
            started.set()
            gate.wait(5)
        return x

    w = PreviewWorker(render)
    got = []
    w.frameReady.connect(lambda seq, req, res: got.append(res))
    try:
        w.submit("slow")
        assert started.wait(5)
        w.submit("old")  # waiting behind the slow one
        w.restart()  # another photo: neither result may be delivered
        assert not w.busy
        gate.set()
        assert w.wait_delivered(5000)
        assert got == [] and w.n_stale == 2  # both were rendered, neither delivered
        with qtbot.waitSignal(w.frameReady, timeout=5000):
            w.submit("new")
        assert got == ["new"] and not w.busy
    finally:
        gate.set()
        w.close()


def test_a_result_older_than_one_delivered_is_dropped(qtbot):
    w = PreviewWorker(lambda x: x)
    got = []
    w.frameReady.connect(lambda seq, req, res: got.append(seq))
    try:
        w._deliver(2, "b", "b", True)  # results reach the GUI thread out of order (a queued signal of an old job)
        w._deliver(1, "a", "a", True)
        assert got == [2] and w.n_stale == 1
    finally:
        w.close()
