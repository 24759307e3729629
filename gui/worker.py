"""Work off the GUI thread, latest request wins: previews, fits and auto-fits all run through one worker each.

* :class:`LatestWins` — Qt-free: one background thread runs the most recent request; requests that arrive while it
  is busy replace each other (drag events are coalesced), so a drag never queues up stale work.
* :class:`PreviewWorker` — its Qt face: ``submit()`` from the GUI thread, results delivered back on the GUI thread
  (``frameReady`` / ``failed``, queued signals), so the GUI never waits. The worker also keeps the stale-result
  bookkeeping the views used to keep each on their own: a result older than one already delivered is dropped, and
  :meth:`PreviewWorker.restart` (a new photo, a new start) drops every result still in flight.
"""

from __future__ import annotations

import threading
import traceback
from typing import Any, Callable

from PySide6.QtCore import QObject, Signal


class LatestWins:
    """Run requests on one background thread; a new request replaces any request still waiting."""

    def __init__(self, render: Callable[[Any], Any], on_done: Callable[[int, Any, Any], None],
                 on_error: Callable[[int, Any, BaseException], None] | None = None, *, name: str = "preview") -> None:
        self._render = render
        self._on_done = on_done
        self._on_error = on_error
        self._cond = threading.Condition()
        self._pending: tuple[int, Any] | None = None
        self._busy = False
        self._closed = False
        self._seq = 0
        self.n_rendered = 0
        self.n_dropped = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, request: Any) -> int:
        """Queue ``request`` (dropping any older one not yet started); returns its sequence number."""
        with self._cond:
            if self._closed:
                raise RuntimeError("preview worker is closed")
            self._seq += 1
            if self._pending is not None:
                self.n_dropped += 1
            self._pending = (self._seq, request)
            self._cond.notify_all()
            return self._seq

    @property
    def latest(self) -> int:
        """Sequence number of the last submitted request."""
        return self._seq

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until nothing is pending or running (tests, benchmarks, shutdown); False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending is None and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread after the job in progress (pending work is dropped)."""
        with self._cond:
            self._closed = True
            self._pending = None
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                seq, request = self._pending
                self._pending = None
                self._busy = True
            try:
                result = self._render(request)
            except BaseException as exc:  # reported, never kills the thread
                if self._on_error is not None:
                    self._on_error(seq, request, exc)
                else:
                    traceback.print_exc()
            else:
                self.n_rendered += 1
                self._on_done(seq, request, result)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()


class PreviewWorker(QObject):
    """Qt wrapper of :class:`LatestWins`: fresh results arrive on the GUI thread through ``frameReady``/``failed``.

    A result is *fresh* when it is newer than every result delivered so far and was requested after the last
    :meth:`restart`; stale ones are dropped here, so a slot never sees a late frame of a previous photo.
    """

    frameReady = Signal(int, object, object)  # sequence number, request, result
    failed = Signal(int, object, str)  # sequence number, request, one-line message
    _arrived = Signal(int, object, object, bool)  # from the thread: seq, request, result or message, ok

    def __init__(self, render: Callable[[Any], Any], parent: QObject | None = None, *, name: str = "preview") -> None:
        super().__init__(parent)
        self._core = LatestWins(render, self._done, self._error, name=name)
        self.delivered = 0  # sequence number of the last result delivered
        self._settled = 0  # the newest sequence number whose result reached the GUI thread (delivered or dropped)
        self._fresh_from = 1  # results of requests numbered below this are stale (see restart)
        self.n_stale = 0  # results dropped as stale
        self._arrived.connect(self._deliver)  # queued: this object lives in the GUI thread

    def submit(self, request: Any) -> int:
        """Run ``request`` soon, off the GUI thread; returns its sequence number."""
        return self._core.submit(request)

    def restart(self) -> None:
        """Drop the results of every request submitted so far (a new photo, a new start): they are never delivered."""
        self._fresh_from = self._core.latest + 1

    @property
    def latest(self) -> int:
        """Sequence number of the last submitted request."""
        return self._core.latest

    @property
    def busy(self) -> bool:
        """Whether a fresh request is still waiting for its result."""
        return self._settled < self.latest and self.latest >= self._fresh_from

    @property
    def stats(self) -> tuple[int, int]:
        """(results rendered, requests dropped by coalescing)."""
        return self._core.n_rendered, self._core.n_dropped

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until the thread has nothing left to do (signals may still be queued for the GUI thread)."""
        return self._core.wait_idle(timeout)

    def wait_delivered(self, timeout_ms: int = 30000) -> bool:
        """Process GUI events until the result of the latest request has reached the GUI thread (tests,
        screenshots, benchmarks); False on timeout."""
        from PySide6.QtCore import QElapsedTimer
        from PySide6.QtWidgets import QApplication

        timer = QElapsedTimer()
        timer.start()
        while self._settled < self.latest:
            if timer.elapsed() > timeout_ms or self.closed:  # closed: what is pending never comes
                return False
            self._core.wait_idle(0.02)
            QApplication.processEvents()
        return True

    def close(self) -> None:
        """Stop the background thread."""
        self._core.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called (nothing submitted is rendered any more)."""
        return self._core.closed

    def _deliver(self, seq: int, request: Any, payload: Any, ok: bool) -> None:
        self._settled = max(self._settled, seq)
        if seq < self._fresh_from or seq <= self.delivered:
            self.n_stale += 1
            return
        self.delivered = seq
        if ok:
            self.frameReady.emit(seq, request, payload)
        else:
            self.failed.emit(seq, request, payload)

    def _done(self, seq: int, request: Any, result: Any) -> None:
        try:
            self._arrived.emit(seq, request, result, True)
        except RuntimeError:  # the widget (and this QObject) was deleted while the job ran: nobody to tell
            self._core.close()

    def _error(self, seq: int, request: Any, exc: BaseException) -> None:
        try:
            self._arrived.emit(seq, request, str(exc) or type(exc).__name__, False)
        except RuntimeError:
            self._core.close()
