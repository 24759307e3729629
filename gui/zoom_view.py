"""Zoom and pan of a picture, for every canvas that shows a photo (labelling, inspector, synthesis): one
implementation.

:class:`ZoomPanView` is a ``QGraphicsView`` whose scene is the picture in its own pixel coordinates. The wheel zooms
at the cursor (the point under it stays put), the middle button pans (and, where the canvas says so, Space + drag
or a plain left drag), :meth:`~ZoomPanView.fit_to_window` shows the whole picture and :meth:`~ZoomPanView.fit_to_rect`
/ :meth:`~ZoomPanView.fit_to_points` a part of it — a *framing* that is kept when the view is resized, until the
user zooms or pans — and :meth:`~ZoomPanView.set_zoom` sets a scale (1: 100 %, one screen pixel per picture pixel).
``viewChanged`` says when the part shown or its scale changed.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QPainter
from PySide6.QtWidgets import QGraphicsScene, QGraphicsView

MIN_ZOOM, MAX_ZOOM = 0.02, 40.0
#: From this zoom on, pixels are drawn as blocks (nearest neighbour), so what is seen is what the picture holds.
PIXEL_ZOOM = 2.0
#: Where a picture's first pixel starts in scene coordinates. The scene's coordinates are the engine's: 0-based
#: pixel *centres*, pixel (i, j) covering [i − ½, i + ½] × [j − ½, j + ½]; drawn from 0, every landmark sat on its
#: pixel's top-left corner (half a pixel up-left: 20 screen px at the highest zoom) and clicks landed half a pixel
#: down-right of the pixel clicked.
PIXEL_ORIGIN = -0.5


def picture_rect(width: float, height: float) -> QRectF:
    """The scene rectangle a ``width`` × ``height`` picture covers (its pixels' outer edges)."""
    return QRectF(PIXEL_ORIGIN, PIXEL_ORIGIN, float(width), float(height))
#: The framing "the whole picture" (the other framings are scene rectangles).
FIT_WINDOW = object()
#: Wheel zoom per 1/8° of wheel rotation (a 15° notch, 120 units: × 1.20).
WHEEL_BASE = 1.0015


class ZoomPanView(QGraphicsView):
    """A picture view that zooms and pans; subclasses say where the picture is (:meth:`content_rect`).

    ``space_pans``: Space held + left drag pans (the labelling canvas; the synthesis view keeps Space for
    "before"); ``left_pans``: a plain left drag pans (a canvas with nothing else to drag).
    """

    viewChanged = Signal()  # the part of the picture shown, or its scale, changed

    def __init__(self, parent=None, *, space_pans: bool = True, left_pans: bool = False) -> None:
        super().__init__(parent)
        self.setScene(QGraphicsScene(self))
        self.setRenderHints(QPainter.RenderHint.Antialiasing | QPainter.RenderHint.SmoothPixmapTransform)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        self.setResizeAnchor(QGraphicsView.ViewportAnchor.AnchorViewCenter)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)  # pan by dragging instead
        self.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.space_pans = space_pans
        self.left_pans = left_pans
        self._pan_from: QPointF | None = None
        self._space = False
        self._framing: QRectF | object | None = FIT_WINDOW  # re-applied on resize until the user zooms or pans
        self.horizontalScrollBar().valueChanged.connect(self.viewChanged)
        self.verticalScrollBar().valueChanged.connect(self.viewChanged)

    # -- the picture -----------------------------------------------------------------------------------------------
    def content_rect(self) -> QRectF:
        """The picture's rectangle in scene (picture pixel) coordinates; empty without one."""
        return self.sceneRect()

    def set_content_rect(self, rect: QRectF) -> None:
        """The picture now covers ``rect``: the scene reaches half its size beyond each side (room to pan)."""
        self.scene().setSceneRect(rect.adjusted(-rect.width() * 0.5, -rect.height() * 0.5,
                                                rect.width() * 0.5, rect.height() * 0.5))

    def visible_rect(self) -> QRectF:
        """The part of the scene the viewport shows (picture pixels)."""
        return self.mapToScene(self.viewport().rect()).boundingRect()

    # -- zoom and pan --------------------------------------------------------------------------------------------
    @property
    def zoom(self) -> float:
        """Screen pixels per picture pixel."""
        return float(self.transform().m11())

    @property
    def framed(self) -> bool:
        """Whether the view keeps a framing (the whole picture or a part) rather than where the user took it."""
        return self._framing is not None

    def fit_to_window(self) -> None:
        """Scale so the whole picture is visible, centred (kept so when the view is resized)."""
        self._framing = FIT_WINDOW
        self._apply_framing()

    def fit_to_rect(self, rect: QRectF | tuple[float, float, float, float]) -> None:
        """Zoom so the picture region ``rect`` (a QRectF or ``(x, y, w, h)``) fills the view, centred (kept so
        when the view is resized)."""
        self._framing = rect if isinstance(rect, QRectF) else QRectF(*(float(v) for v in rect))
        self._apply_framing()

    def fit_to_points(self, points: np.ndarray, margin: float = 0.35, min_pad: float = 20.0) -> None:
        """Zoom onto ``points`` with ``margin`` × their size around (at least ``min_pad`` picture pixels), kept so
        when the view is resized; the whole picture if fewer than two of them are finite."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) < 2:
            self.fit_to_window()
            return
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = max(float((hi - lo).max()) * margin, min_pad)
        self.fit_to_rect(QRectF(lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad))

    def show_points(self, points: np.ndarray, fill: float = 0.35) -> None:
        """Make sure ``points`` are in view and readable: the view stays as it is when they all are and span at
        least ``fill`` of it (no re-zoom for nothing), else it zooms onto them."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) < 2:
            return
        visible = self.visible_rect()
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        inside = visible.contains(QPointF(*lo)) and visible.contains(QPointF(*hi))
        span = max((hi[0] - lo[0]) / max(visible.width(), 1e-9), (hi[1] - lo[1]) / max(visible.height(), 1e-9))
        if not (inside and span >= fill):
            self.fit_to_points(pts)

    def _apply_framing(self) -> None:
        framing = self._framing
        if framing is FIT_WINDOW:
            framing = self.content_rect()
        if framing is None or framing.isEmpty():
            return
        self.fitInView(framing, Qt.AspectRatioMode.KeepAspectRatio)
        self.viewChanged.emit()

    def set_zoom(self, level: float, anchor: QPoint | None = None) -> None:
        """Zoom to ``level`` screen pixels per picture pixel (1: 100 %) keeping the picture point under viewport
        position ``anchor`` (default: the centre) in place."""
        self.zoom_by(level / self.zoom, anchor)

    def zoom_by(self, factor: float, anchor: QPoint | None = None) -> None:
        """Zoom by ``factor`` (clamped) keeping the scene point under viewport position ``anchor`` in place."""
        target = min(max(self.zoom * factor, MIN_ZOOM), MAX_ZOOM)
        f = target / self.zoom
        if abs(f - 1.0) < 1e-9:
            return
        anchor = anchor if anchor is not None else self.viewport().rect().center()
        fixed = self.mapToScene(anchor)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.NoAnchor)
        self.scale(f, f)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        moved = self.mapFromScene(fixed) - anchor
        self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() + moved.x())
        self.verticalScrollBar().setValue(self.verticalScrollBar().value() + moved.y())
        self._framing = None
        self.viewChanged.emit()

    def pan_by(self, dx: float, dy: float) -> None:
        """Move the picture by (dx, dy) screen pixels (as a drag does)."""
        self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - int(round(dx)))
        self.verticalScrollBar().setValue(self.verticalScrollBar().value() - int(round(dy)))
        self._framing = None

    def wheelEvent(self, event) -> None:  # noqa: N802 (Qt)
        self.zoom_by(WHEEL_BASE ** event.angleDelta().y(), event.position().toPoint())
        event.accept()

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        self._apply_framing()  # a picture shown before the window was laid out was framed for a tiny view
        self.viewChanged.emit()

    def showEvent(self, event) -> None:  # noqa: N802
        super().showEvent(event)
        self._apply_framing()  # a hidden view's viewport has no real size yet: framed now
        self.viewChanged.emit()

    # -- panning gestures (subclasses call these first from their mouse handlers) --------------------------------
    def pan_press(self, event) -> bool:
        """Start panning if ``event`` is a pan press (middle button; left with Space held or ``left_pans``)."""
        button = event.button()
        left = button == Qt.MouseButton.LeftButton
        if button == Qt.MouseButton.MiddleButton or (left and ((self._space and self.space_pans) or self.left_pans)):
            self._pan_from = event.position()
            self.viewport().setCursor(Qt.CursorShape.ClosedHandCursor)
            return True
        return False

    def pan_move(self, event) -> bool:
        """Pan along with the mouse while a pan drag is on; True if it was."""
        if self._pan_from is None:
            return False
        d = event.position() - self._pan_from
        self._pan_from = event.position()
        self.pan_by(d.x(), d.y())
        return True

    def pan_release(self, event) -> bool:
        """End a pan drag; True if one was on."""
        if self._pan_from is None:
            return False
        self._pan_from = None
        if self._space and self.space_pans:
            self.viewport().setCursor(Qt.CursorShape.OpenHandCursor)
        else:
            self.viewport().unsetCursor()
        return True

    def keyPressEvent(self, event) -> None:  # noqa: N802
        if self.space_pans and event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self._space = True
            self.viewport().setCursor(Qt.CursorShape.OpenHandCursor)
            return
        super().keyPressEvent(event)

    def keyReleaseEvent(self, event) -> None:  # noqa: N802
        if self.space_pans and event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self._space = False
            self.viewport().unsetCursor()
            return
        super().keyReleaseEvent(event)

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if not self.pan_press(event):
            super().mousePressEvent(event)

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        if not self.pan_move(event):
            super().mouseMoveEvent(event)

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if not self.pan_release(event):
            super().mouseReleaseEvent(event)
