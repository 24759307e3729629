"""The labelling canvas: a QGraphicsView of the photo with the document's landmarks on top.

Wheel zooms at the cursor, middle button or Space+drag pans, ``fit_to_window`` shows the whole photo. In place mode
a click places the document's current point; in any mode a press on a marker selects it and a drag moves the
selection (one undo step per drag). Markers ignore the view transform, so they keep their screen size and stay sharp
at any zoom and on HiDPI screens. The canvas draws the document and forwards gestures to it; it owns no landmarks.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QImage, QPainter, QPainterPath, QPen, QPixmap
from PySide6.QtWidgets import (QGraphicsEllipseItem, QGraphicsItem, QGraphicsPathItem, QGraphicsRectItem,
                               QGraphicsScene, QGraphicsSimpleTextItem, QGraphicsView, QApplication)

from gui import style
from gui.document import POSITIONED, LandmarkDocument, Mode, PointState
from gui.hit_test import drag_delta, pick_point, points_in_rect

MIN_ZOOM, MAX_ZOOM = 0.02, 40.0
#: The framing "the whole photo" (the other framings are scene rectangles).
FIT_WINDOW = object()


def qimage_from_bgr(image: np.ndarray) -> QImage:
    """A QImage copy of an 8-bit BGR array (H, W, 3)."""
    h, w = image.shape[:2]
    buf = np.ascontiguousarray(image)
    return QImage(buf.data, w, h, buf.strides[0], QImage.Format.Format_BGR888).copy()


class MarkerItem(QGraphicsEllipseItem):
    """One landmark marker: a dot of constant screen size with its point number beside it."""

    def __init__(self, index: int) -> None:
        r = style.MARKER_RADIUS_PX
        super().__init__(-r, -r, 2 * r, 2 * r)
        self.index = index
        self.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations)
        self.setZValue(10)
        self.label = QGraphicsSimpleTextItem(str(index), self)
        self.label.setBrush(QBrush(style.LABEL_COLOUR))
        self.label.setPos(6, -16)

    def show_state(self, state: PointState, selected: bool) -> None:
        """Colour and outline for a point state; selected markers get a bigger yellow ring."""
        colour = style.STATE_COLOURS[state]
        r = style.SELECTED_RADIUS_PX if selected else style.MARKER_RADIUS_PX
        self.setRect(-r, -r, 2 * r, 2 * r)
        pen = QPen(style.SELECTED_COLOUR if selected else Qt.GlobalColor.black, 2.0 if selected else 1.0)
        if state == PointState.SUGGESTED:
            pen = QPen(colour, 2.0, Qt.PenStyle.DotLine) if not selected else pen
            self.setBrush(QBrush(colour.darker(160)))
        elif state == PointState.OCCLUDED:
            self.setBrush(QBrush(colour, Qt.BrushStyle.Dense4Pattern))
        else:
            self.setBrush(QBrush(colour))
        self.setPen(pen)


class LabelCanvasView(QGraphicsView):
    """Shows one photo and its landmark document; turns mouse gestures into document edits."""

    placed = Signal(int)  # a click placed this point
    ignored = Signal(str)  # a press was not taken as a placement, and why

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setScene(QGraphicsScene(self))
        self.setRenderHints(QPainter.RenderHint.Antialiasing | QPainter.RenderHint.SmoothPixmapTransform)
        self.setTransformationAnchor(QGraphicsView.ViewportAnchor.AnchorUnderMouse)
        self.setResizeAnchor(QGraphicsView.ViewportAnchor.AnchorViewCenter)
        self.setBackgroundBrush(style.CANVAS_BACKGROUND)
        self.setMouseTracking(True)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)  # pan with Space/middle-drag
        self.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self._pixmap = self.scene().addPixmap(QPixmap())
        self._pixmap.setTransformationMode(Qt.TransformationMode.SmoothTransformation)
        self._contours: list[QGraphicsPathItem] = []
        self._markers: list[MarkerItem] = []
        self._band = QGraphicsRectItem()
        self._band.setPen(QPen(style.SELECTED_COLOUR, 1, Qt.PenStyle.DashLine))
        self._band.setVisible(False)
        self.scene().addItem(self._band)
        self._ghost = QGraphicsEllipseItem(-9, -9, 18, 18)  # where the next point probably goes
        self._ghost.setFlag(QGraphicsItem.GraphicsItemFlag.ItemIgnoresTransformations)
        self._ghost.setPen(QPen(style.CURRENT_COLOUR, 2.0, Qt.PenStyle.DashLine))
        self._ghost.setZValue(20)
        self._ghost.setVisible(False)
        self.scene().addItem(self._ghost)
        self.doc: LandmarkDocument | None = None
        self.labels_visible = True
        self._press_scene: QPointF | None = None
        self._pan_from: QPointF | None = None
        self._space = False
        self._framing: QRectF | object | None = FIT_WINDOW  # re-applied on resize until the user zooms or pans
        self._stale_gesture: QPointF | None = None  # global position where the gesture that opened the photo ended
        self._swallowing = False  # the press (and its double-click and release) being ignored

    # -- content -------------------------------------------------------------------------------------------------
    def set_content(self, doc: LandmarkDocument | None, image: QImage | None) -> None:
        """Show ``image`` with ``doc``'s landmarks (None clears the canvas)."""
        if self.doc is not None:
            self.doc.remove_observer(self._on_change)
        for item in self._markers + self._contours:
            self.scene().removeItem(item)
        self._markers, self._contours = [], []
        self.doc = doc
        self._stale_gesture, self._swallowing = None, False
        self._pixmap.setPixmap(QPixmap.fromImage(image) if image is not None else QPixmap())
        rect = self._pixmap.boundingRect()
        self.scene().setSceneRect(rect.adjusted(-rect.width() * 0.5, -rect.height() * 0.5,
                                                rect.width() * 0.5, rect.height() * 0.5))
        if doc is not None:
            pen = QPen(style.CONTOUR_COLOUR, style.CONTOUR_WIDTH_PX)
            pen.setCosmetic(True)
            for _ in doc.scheme.contours:
                item = self.scene().addPath(QPainterPath(), pen)
                item.setZValue(5)
                self._contours.append(item)
            for i in range(doc.n_points):
                m = MarkerItem(i)
                self.scene().addItem(m)
                self._markers.append(m)
            doc.add_observer(self._on_change)
            self._refresh()
        self.fit_to_window()  # the labelling view frames the face once it knows it

    def _on_change(self, what: str) -> None:
        if what in ("points", "selection"):
            self._refresh()

    def _refresh(self) -> None:
        doc = self.doc
        pts, states, sel = doc.points, doc.states, doc.selection
        for i, m in enumerate(self._markers):
            positioned = states[i] in POSITIONED
            m.setVisible(positioned)
            if positioned:
                m.setPos(float(pts[i, 0]), float(pts[i, 1]))
                m.show_state(states[i], i in sel)
                m.label.setVisible(self.labels_visible)
        for c, item in zip(doc.scheme.contours, self._contours):
            idx = list(c.indices) + ([c.indices[0]] if c.closed and len(c.indices) > 2 else [])
            path = QPainterPath()
            pen_down = False
            for i in idx:
                if states[i] in POSITIONED:
                    p = QPointF(float(pts[i, 0]), float(pts[i, 1]))
                    path.lineTo(p) if pen_down else path.moveTo(p)
                    pen_down = True
                else:
                    pen_down = False
            item.setPath(path)

    def set_ghost(self, xy: tuple[float, float] | None) -> None:
        """Show a dashed ring where the next point is expected (None hides it)."""
        self._ghost.setVisible(xy is not None)
        if xy is not None:
            self._ghost.setPos(float(xy[0]), float(xy[1]))

    @property
    def ghost(self) -> tuple[float, float] | None:
        """Position of the expected-next-point ring, if shown."""
        return (self._ghost.pos().x(), self._ghost.pos().y()) if self._ghost.isVisible() else None

    def set_labels_visible(self, visible: bool) -> None:
        """Show or hide point numbers."""
        self.labels_visible = visible
        if self.doc is not None:
            self._refresh()

    # -- zoom and pan --------------------------------------------------------------------------------------------
    @property
    def zoom(self) -> float:
        """Screen pixels per image pixel."""
        return float(self.transform().m11())

    def fit_to_window(self) -> None:
        """Scale so the whole photo is visible, centred (kept so when the view is resized)."""
        self._framing = FIT_WINDOW
        self._apply_framing()

    def fit_to_points(self, points: np.ndarray | None = None, margin: float = 0.35) -> None:
        """Zoom onto ``points`` (default: the positioned landmarks) with ``margin`` × their size around, kept so when
        the view is resized; the whole photo if there are fewer than two."""
        if points is None:
            doc = self.doc
            points = None if doc is None else np.array(doc.points)[[s in POSITIONED for s in doc.states]]
        pts = None if points is None else np.asarray(points, dtype=float).reshape(-1, 2)
        if pts is not None:
            pts = pts[np.isfinite(pts).all(axis=1)]
        if pts is None or len(pts) < 2:
            self.fit_to_window()
            return
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = max(float((hi - lo).max()) * margin, 20.0)
        self._framing = QRectF(lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad)
        self._apply_framing()

    def show_points(self, points: np.ndarray, fill: float = 0.35) -> None:
        """Make sure ``points`` are in view and readable: the view stays as it is when they all are and span at
        least ``fill`` of it (no re-zoom for nothing), else it zooms onto them."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) < 2:
            return
        visible = self.mapToScene(self.viewport().rect()).boundingRect()
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        inside = visible.contains(QPointF(*lo)) and visible.contains(QPointF(*hi))
        span = max((hi[0] - lo[0]) / max(visible.width(), 1e-9), (hi[1] - lo[1]) / max(visible.height(), 1e-9))
        if not (inside and span >= fill):
            self.fit_to_points(pts)

    def _apply_framing(self) -> None:
        framing = self._framing
        if framing is FIT_WINDOW:
            framing = self._pixmap.boundingRect()
        if framing is None or framing.isEmpty():
            return
        self.fitInView(framing, Qt.AspectRatioMode.KeepAspectRatio)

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

    def wheelEvent(self, event) -> None:  # noqa: N802 (Qt)
        self.zoom_by(1.0015 ** event.angleDelta().y(), event.position().toPoint())
        event.accept()

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        self._apply_framing()  # a photo opened before the window was laid out was framed for a tiny view

    def keyPressEvent(self, event) -> None:  # noqa: N802
        if event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self._space = True
            self.viewport().setCursor(Qt.CursorShape.OpenHandCursor)
            return
        super().keyPressEvent(event)

    def keyReleaseEvent(self, event) -> None:  # noqa: N802
        if event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self._space = False
            self.viewport().unsetCursor()
            return
        super().keyReleaseEvent(event)

    # -- gestures ------------------------------------------------------------------------------------------------
    def ignore_press_at(self, global_pos: QPointF | None) -> None:
        """The gesture that opened this photo (a double-click in the dataset grid) ended at ``global_pos``: a press
        there before the pointer moves away is the rest of that gesture, not a placement."""
        self._stale_gesture = None if global_pos is None else QPointF(global_pos)

    def _stale(self, event) -> bool:
        """Whether ``event`` is at the opening gesture's position (the pointer has not moved away since)."""
        if self._stale_gesture is None:
            return False
        if (event.globalPosition() - self._stale_gesture).manhattanLength() <= QApplication.startDragDistance():
            return True
        self._stale_gesture = None  # the pointer moved on: every press from now on is the user's
        return False

    def _scene_xy(self, event) -> tuple[float, float]:
        p = self.mapToScene(event.position().toPoint())
        return float(p.x()), float(p.y())

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if self._swallowing or self._stale(event):
            self._swallowing = True  # until its release: the double-click event that follows is ignored too
            self.ignored.emit("That click ended the double-click that opened this photo: nothing placed. "
                              "Click again to place.")
            return
        doc = self.doc
        button = event.button()
        if button == Qt.MouseButton.MiddleButton or (button == Qt.MouseButton.LeftButton and self._space):
            self._pan_from = event.position()
            self.viewport().setCursor(Qt.CursorShape.ClosedHandCursor)
            return
        if doc is None or button != Qt.MouseButton.LeftButton:
            return super().mousePressEvent(event)
        xy = self._scene_xy(event)
        shift = bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier)
        hit = pick_point(doc.points, xy, scale=self.zoom)
        if hit is not None:
            if hit not in doc.selection:
                doc.select([hit], add=shift)
            doc.begin_drag(doc.selection)
            self._press_scene = QPointF(*xy)
        elif doc.mode == Mode.PLACE and doc.current is not None and self._pixmap.boundingRect().contains(QPointF(*xy)):
            doc.select([])
            placed = doc.current
            if doc.place_current(xy) is not None:
                self.placed.emit(placed)
        else:
            if not shift:
                doc.select([])
            self._press_scene = QPointF(*xy)
            self._band.setRect(QRectF(self._press_scene, self._press_scene))
            self._band.setVisible(True)

    def mouseDoubleClickEvent(self, event) -> None:  # noqa: N802
        self.mousePressEvent(event)  # fast labelling: a second click in quick succession is just another click

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        self._stale(event)
        if self._pan_from is not None:
            d = event.position() - self._pan_from
            self._pan_from = event.position()
            self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - int(d.x()))
            self.verticalScrollBar().setValue(self.verticalScrollBar().value() - int(d.y()))
            self._framing = None
            return
        if self._press_scene is None or self.doc is None:
            return super().mouseMoveEvent(event)
        xy = self._scene_xy(event)
        start = (self._press_scene.x(), self._press_scene.y())
        if self.doc.dragging:
            self.doc.drag_to(drag_delta(start, xy))
        elif self._band.isVisible():
            self._band.setRect(QRectF(self._press_scene, QPointF(*xy)).normalized())

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if self._swallowing:
            self._swallowing, self._stale_gesture = False, None
            return
        if self._pan_from is not None:
            self._pan_from = None
            self.viewport().setCursor(Qt.CursorShape.OpenHandCursor) if self._space else self.viewport().unsetCursor()
            return
        doc = self.doc
        if doc is not None and doc.dragging:
            doc.end_drag()
        elif doc is not None and self._band.isVisible():
            r = self._band.rect()
            shift = bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier)
            doc.select(points_in_rect(doc.points, (r.left(), r.top()), (r.right(), r.bottom())), add=shift)
        self._band.setVisible(False)
        self._press_scene = None

    # -- test and screenshot helpers -----------------------------------------------------------------------------
    def viewport_pos(self, xy: tuple[float, float]):
        """Viewport pixel position of scene point ``xy`` (for driving the canvas with real mouse events)."""
        return self.mapFromScene(QPointF(*xy))
