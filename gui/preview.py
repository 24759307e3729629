"""Live synthesis previews off the GUI thread: slider values in, paint-ready frames out, latest request wins.

Three layers, each testable on its own:

* :class:`LatestWins` — Qt-free: one background thread renders the most recent request; requests that arrive while
  it is busy replace each other (drag events are coalesced), so a drag never queues up stale work.
* :class:`SynthesisPreview` — Qt-free apart from wrapping the result in a ``QImage``: slider state
  (:class:`PreviewParams`) → :class:`engine.synthesis.SynthesisSession` (fast warp path) → :class:`PreviewFrame`.
  It is the exact code path the GUI paints and ``mien bench preview`` times.
* :class:`PreviewWorker` — the Qt face of :class:`LatestWins`: ``submit()`` from the GUI thread, ``frameReady``
  delivered back on the GUI thread (queued signal), so the GUI never waits for a warp.

:class:`PhotoView` paints the frames (photo scaled to fit, overlays in image pixels) for the synthesis view and the
fit inspector.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from PySide6.QtCore import QObject, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QImage, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QHBoxLayout, QLayout, QSizePolicy, QWidget

from engine.constants import BASE_EXPRESSIONS, MAX_STRENGTH, NEUTRAL
from engine.imageio import to_bgr8

#: Engine sessions kept per photo (one per source/mode/kernel combination in use), least recently used dropped.
MAX_SESSIONS = 4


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
        self.delivered = 0  # sequence number of the last result delivered on the GUI thread
        self.frameReady.connect(self._delivered)
        self.failed.connect(self._delivered)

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

    def wait_delivered(self, timeout_ms: int = 10000) -> bool:
        """Process GUI events until the result of the latest request has been delivered (tests, screenshots,
        benchmarks); False on timeout."""
        from PySide6.QtCore import QElapsedTimer
        from PySide6.QtWidgets import QApplication

        timer = QElapsedTimer()
        timer.start()
        while self.delivered < self.latest:
            if timer.elapsed() > timeout_ms:
                return False
            self._core.wait_idle(0.02)
            QApplication.processEvents()
        return True

    def close(self) -> None:
        """Stop the background thread."""
        self._core.close()

    def _delivered(self, seq: int, *rest) -> None:
        self.delivered = max(self.delivered, seq)

    def _done(self, seq: int, request: Any, result: Any) -> None:
        try:
            self.frameReady.emit(seq, request, result)
        except RuntimeError:  # the widget (and this QObject) was deleted while the job ran: nobody to tell
            self._core.close()

    def _error(self, seq: int, request: Any, exc: BaseException) -> None:
        try:
            self.failed.emit(seq, request, str(exc) or type(exc).__name__)
        except RuntimeError:
            self._core.close()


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
        """The blend passed to the engine: every base expression's strength times the master, capped at
        MAX_STRENGTH (zeros included: they add nothing to the blend, and all zeros is the neutral face)."""
        return {name: min(float(self.strengths.get(name, 0.0)) * float(self.master), MAX_STRENGTH)
                for name in BASE_EXPRESSIONS}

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
    """Slider state → preview frame for one photo and shape; keeps the engine sessions of the last
    :data:`MAX_SESSIONS` (source, mode, kernel) combinations used."""

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: Any = None) -> None:
        from engine.expression import load_default_expression_model

        self.image = image
        self.shape = np.asarray(shape, dtype=float)
        self.model = model if model is not None else load_default_expression_model()
        self._sessions: OrderedDict[tuple[str, str, str], Any] = OrderedDict()  # most recently used last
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
                while len(self._sessions) > MAX_SESSIONS:  # each holds a warp grid (tens of MB at 12 MP)
                    self._sessions.popitem(last=False)
            self._sessions.move_to_end(key)
            return s

    def render(self, params: PreviewParams, *, exact: bool = False) -> PreviewFrame:
        """Render the preview for ``params`` (fast warp path unless ``exact``), ready to paint."""
        t0 = time.perf_counter()
        result = self.session(params).render(params.targets(), exact=exact)
        qimg = qimage_from_array(result.image)
        return PreviewFrame(params, result, qimg, time.perf_counter() - t0)


# -- the widget that paints frames ------------------------------------------------------------------------------------



def face_rect(points: np.ndarray, image_shape: tuple[int, ...], margin: float = 0.6) -> tuple[float, float, float, float]:
    """Bounding box of ``points`` grown by ``margin`` of its size on each side, clipped to the image (zoom)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = margin * (hi - lo)
    lo = np.maximum(lo - pad, 0)
    hi = np.minimum(hi + pad, [image_shape[1], image_shape[0]])
    return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


@dataclass
class Overlay:
    """Something drawn over the photo in image pixel coordinates: points, polylines and/or a box."""

    points: np.ndarray | None = None  # (n, 2)
    colours: list[QColor] | None = None  # one per point (else ``colour``)
    colour: QColor = field(default_factory=lambda: QColor(255, 210, 60))
    radius: float = 3.0  # screen pixels
    polylines: list[np.ndarray] = field(default_factory=list)  # each (m, 2)
    line_colour: QColor = field(default_factory=lambda: QColor(80, 200, 255, 200))
    line_width: float = 1.5  # screen pixels
    box: tuple[float, float, float, float] | None = None  # x, y, w, h
    visible: bool = True


def lay_out_with_panel(owner: QWidget, canvas: QWidget, side: QLayout, *, width: int, fixed: bool = True) -> None:
    """Give ``owner`` the views' common layout: ``canvas`` stretching on the left, ``side`` in a panel on the right."""
    panel = QWidget(owner)
    panel.setLayout(side)
    if fixed:
        panel.setFixedWidth(width)
    else:
        panel.setMinimumWidth(width)
    layout = QHBoxLayout(owner)
    layout.addWidget(canvas, 1)
    layout.addWidget(panel)


class PhotoView(QWidget):
    """Paints a ``QImage`` scaled to fit (aspect kept) with named overlays; reports mouse events in image pixels."""

    pressed = Signal(float, float)  # image x, y
    dragged = Signal(float, float)
    released = Signal(float, float)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMouseTracking(False)
        self._image: QImage | None = None
        self._focus: tuple[float, float, float, float] | None = None  # image region to fit (zoom), None = all
        self.overlays: dict[str, Overlay] = {}
        self.message = ""  # drawn in the top-left corner (e.g. "before")

    def set_image(self, image: QImage | None) -> None:
        """Show ``image`` (keep the QImage alive: it may share a numpy buffer)."""
        self._image = image
        self.update()

    def image(self) -> QImage | None:
        """The image shown."""
        return self._image

    def set_focus_rect(self, rect: tuple[float, float, float, float] | None) -> None:
        """Zoom so the image region ``(x, y, w, h)`` fills the widget (None: the whole image)."""
        self._focus = None if rect is None else tuple(float(v) for v in rect)
        self.update()

    def set_overlay(self, name: str, overlay: Overlay | None) -> None:
        """Add, replace (or with None remove) the overlay called ``name``."""
        if overlay is None:
            self.overlays.pop(name, None)
        else:
            self.overlays[name] = overlay
        self.update()

    def _frame(self) -> tuple[float, float, float]:
        """(scale, x offset, y offset) mapping image pixels to widget pixels."""
        if self._image is None or self._image.isNull():
            return 1.0, 0.0, 0.0
        x0, y0, iw, ih = self._focus or (0.0, 0.0, float(self._image.width()), float(self._image.height()))
        s = min(self.width() / iw, self.height() / ih)
        return s, (self.width() - s * iw) / 2 - s * x0, (self.height() - s * ih) / 2 - s * y0

    def image_to_widget(self, x: float, y: float) -> QPointF:
        """Widget position of image pixel (x, y)."""
        s, ox, oy = self._frame()
        return QPointF(ox + s * x, oy + s * y)

    def widget_to_image(self, pos: QPointF) -> tuple[float, float]:
        """Image pixel under widget position ``pos``."""
        s, ox, oy = self._frame()
        return (pos.x() - ox) / s, (pos.y() - oy) / s

    def pixels_per_screen_pixel(self) -> float:
        """Image pixels per widget pixel (for pick radii given in screen pixels)."""
        return 1.0 / self._frame()[0]

    def mousePressEvent(self, event) -> None:  # noqa: N802 (Qt override)
        if event.button() == Qt.MouseButton.LeftButton:
            self.pressed.emit(*self.widget_to_image(event.position()))

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        if event.buttons() & Qt.MouseButton.LeftButton:
            self.dragged.emit(*self.widget_to_image(event.position()))

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if event.button() == Qt.MouseButton.LeftButton:
            self.released.emit(*self.widget_to_image(event.position()))

    def paintEvent(self, event) -> None:  # noqa: N802
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(24, 26, 30))
        if self._image is None or self._image.isNull():
            p.setPen(QColor(190, 190, 190))
            p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, self.message or "no photo")
            return
        s, ox, oy = self._frame()
        p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform)
        # Only the visible part of the image is scaled: map the widget rectangle back to image pixels.
        x0, y0 = max(0.0, -ox / s), max(0.0, -oy / s)
        x1 = min(float(self._image.width()), (self.width() - ox) / s)
        y1 = min(float(self._image.height()), (self.height() - oy) / s)
        if x1 > x0 and y1 > y0:
            p.drawImage(QRectF(ox + s * x0, oy + s * y0, s * (x1 - x0), s * (y1 - y0)), self._image,
                        QRectF(x0, y0, x1 - x0, y1 - y0))
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        for ov in self.overlays.values():
            if ov.visible:
                self._paint_overlay(p, ov, s, ox, oy)
        if self.message:
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QColor(0, 0, 0, 160))
            r = p.fontMetrics().boundingRect(self.message).adjusted(-8, -4, 8, 4)
            r.moveTopLeft(self.rect().topLeft() + QPointF(10, 10).toPoint())
            p.drawRoundedRect(r, 4, 4)
            p.setPen(QColor(255, 255, 255))
            p.drawText(r, Qt.AlignmentFlag.AlignCenter, self.message)

    @staticmethod
    def _paint_overlay(p: QPainter, ov: Overlay, s: float, ox: float, oy: float) -> None:
        def q(x, y) -> QPointF:
            return QPointF(ox + s * x, oy + s * y)

        if ov.box is not None:
            x, y, w, h = ov.box
            p.setPen(QPen(QColor(255, 255, 255, 210), 1.5, Qt.PenStyle.DashLine))
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawRect(QRectF(q(x, y), q(x + w, y + h)))
        if ov.polylines:
            p.setPen(QPen(ov.line_colour, ov.line_width))
            p.setBrush(Qt.BrushStyle.NoBrush)
            for line in ov.polylines:
                if len(line) < 2:
                    continue
                path = QPainterPath(q(*line[0]))
                for x, y in line[1:]:
                    path.lineTo(q(x, y))
                p.drawPath(path)
        if ov.points is not None:
            p.setPen(QPen(QColor(0, 0, 0, 180), 1.0))
            for k, (x, y) in enumerate(ov.points):
                p.setBrush(ov.colours[k] if ov.colours is not None else ov.colour)
                p.drawEllipse(q(x, y), ov.radius, ov.radius)
