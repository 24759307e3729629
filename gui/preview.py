"""Live synthesis previews off the GUI thread: slider values in, paint-ready frames out, latest request wins.

Three layers, each testable on its own:

* :class:`LatestWins` — Qt-free: one background thread renders the most recent request; requests that arrive while
  it is busy replace each other (drag events are coalesced), so a drag never queues up stale work.
* :class:`SynthesisPreview` — Qt-free apart from wrapping the result in a ``QImage``: slider state
  (:class:`PreviewParams`) → :class:`engine.synthesis.SynthesisSession` (fast warp path) → :class:`PreviewFrame`.
  It is the exact code path the GUI paints and ``mien bench preview`` times.
* :class:`PreviewWorker` — the Qt face of :class:`LatestWins`: ``submit()`` from the GUI thread, ``frameReady``
  delivered back on the GUI thread (queued signal), so the GUI never waits for a warp.
"""

from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QImage

from engine.constants import BASE_EXPRESSIONS, MAX_STRENGTH, NEUTRAL
from engine.imageio import to_bgr8


class LatestWins:
    """Render requests on one background thread; a new request replaces any request still waiting."""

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
    """Qt wrapper of :class:`LatestWins`: results arrive on the GUI thread through ``frameReady``/``failed``."""

    frameReady = Signal(int, object, object)  # sequence number, request, result
    failed = Signal(int, object, str)  # sequence number, request, one-line message

    def __init__(self, render: Callable[[Any], Any], parent: QObject | None = None, *, name: str = "preview") -> None:
        super().__init__(parent)
        self._core = LatestWins(render, self._done, self._error, name=name)

    def submit(self, request: Any) -> int:
        """Render ``request`` soon, off the GUI thread; returns its sequence number."""
        return self._core.submit(request)

    @property
    def latest(self) -> int:
        """Sequence number of the last submitted request."""
        return self._core.latest

    @property
    def stats(self) -> tuple[int, int]:
        """(frames rendered, requests dropped by coalescing)."""
        return self._core.n_rendered, self._core.n_dropped

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until the worker has nothing left to do (signals may still be queued for the GUI thread)."""
        return self._core.wait_idle(timeout)

    def close(self) -> None:
        """Stop the background thread."""
        self._core.close()

    def _done(self, seq: int, request: Any, result: Any) -> None:
        self.frameReady.emit(seq, request, result)

    def _error(self, seq: int, request: Any, exc: BaseException) -> None:
        self.failed.emit(seq, request, str(exc) or type(exc).__name__)


def qimage_from_array(image: np.ndarray) -> QImage:
    """A paint-ready ``QImage`` sharing an 8-bit BGR copy of ``image`` (keep the array alive while it is used)."""
    bgr = np.ascontiguousarray(to_bgr8(image))
    h, w = bgr.shape[:2]
    qimg = QImage(bgr.data, w, h, bgr.strides[0], QImage.Format.Format_BGR888)
    qimg._mien_buffer = bgr  # the QImage does not own its pixels: tie the buffer's lifetime to it
    return qimg


@dataclass(frozen=True)
class PreviewParams:
    """The synthesis controls: per-expression strengths, master strength, source expression, mode and kernel."""

    strengths: Mapping[str, float] = field(default_factory=dict)
    master: float = 1.0
    source: str = NEUTRAL
    mode: str = "transfer"
    kernel: str = "tps"

    def targets(self) -> dict[str, float]:
        """The blend passed to the engine: each non-zero strength times the master, capped at MAX_STRENGTH."""
        out = {}
        for name in BASE_EXPRESSIONS:
            s = float(self.strengths.get(name, 0.0)) * float(self.master)
            if s > 0:
                out[name] = min(s, MAX_STRENGTH)
        return out

    def scaled(self, t: float) -> "PreviewParams":
        """The same controls with the master strength multiplied by ``t`` (animation frames)."""
        return PreviewParams(dict(self.strengths), self.master * t, self.source, self.mode, self.kernel)


@dataclass(frozen=True)
class PreviewFrame:
    """One rendered preview: the engine result, the paint-ready image and how long it took."""

    params: PreviewParams
    result: Any  # engine.synthesis.SynthesisResult
    qimage: QImage
    seconds: float

    @property
    def foldover(self) -> bool:
        """Whether the warp folds over somewhere (the preview is then unreliable there)."""
        return bool(self.result.warp.foldover)


class SynthesisPreview:
    """Slider state → preview frame for one photo and shape; keeps one engine session per (source, mode, kernel)."""

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: Any = None) -> None:
        from engine.expression import load_default_expression_model

        self.image = image
        self.shape = np.asarray(shape, dtype=float)
        self.model = model if model is not None else load_default_expression_model()
        self._sessions: dict[tuple[str, str, str], Any] = {}
        self._lock = threading.Lock()

    def session(self, params: PreviewParams):
        """The cached :class:`engine.synthesis.SynthesisSession` for these controls."""
        from engine.synthesis import SynthesisSession

        key = (params.source, params.mode, params.kernel)
        with self._lock:
            s = self._sessions.get(key)
            if s is None:
                s = SynthesisSession(self.image, self.shape, self.model, source=params.source, mode=params.mode,
                                     kernel=params.kernel)
                self._sessions[key] = s
            return s

    def render(self, params: PreviewParams, *, exact: bool = False) -> PreviewFrame:
        """Render the preview for ``params`` (fast warp path unless ``exact``), ready to paint."""
        t0 = time.perf_counter()
        result = self.session(params).render(params.targets(), exact=exact)
        qimg = qimage_from_array(result.image)
        return PreviewFrame(params, result, qimg, time.perf_counter() - t0)
