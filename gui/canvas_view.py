"""The labelling canvas: a QGraphicsView of the photo with the document's landmarks on top.

Wheel zooms at the cursor, middle button or Space+drag pans, ``fit_to_window`` shows the whole photo. In place mode
a click places the document's current point; in any mode a press on a marker selects it and a drag moves the
selection (one undo step per drag). Markers ignore the view transform, so they keep their screen size and stay sharp
at any zoom and on HiDPI screens. The canvas draws the document and forwards gestures to it; it owns no landmarks.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QImage, QPainterPath, QPen, QPixmap
from PySide6.QtWidgets import (QApplication, QGraphicsEllipseItem, QGraphicsItem, QGraphicsPathItem,
                               QGraphicsRectItem, QGraphicsSimpleTextItem)

from gui import style
from gui.document import POSITIONED, LandmarkDocument, Mode, PointState
from gui.hit_test import drag_delta, pick_point, points_in_rect
from gui.zoom_view import PIXEL_ORIGIN, PIXEL_ZOOM, ZoomPanView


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


class LabelCanvasView(ZoomPanView):
    """Shows one photo and its landmark document; turns mouse gestures into document edits (zoom and pan:
    :class:`~gui.zoom_view.ZoomPanView`, Space + drag pans)."""

    placed = Signal(int)  # a click placed this point
    ignored = Signal(str)  # a press was not taken as a placement, and why

    def __init__(self, parent=None) -> None:
        super().__init__(parent, space_pans=True)
        self.setBackgroundBrush(style.CANVAS_BACKGROUND)
        self.setMouseTracking(True)
        self.viewChanged.connect(self._place_labels)  # at another zoom the numbers have more (or less) room
        self._pixmap = self.scene().addPixmap(QPixmap())
        self._pixmap.setOffset(PIXEL_ORIGIN, PIXEL_ORIGIN)  # pixel (i, j) centred on its landmark coordinates
        self._pixmap.setTransformationMode(Qt.TransformationMode.SmoothTransformation)
        self.viewChanged.connect(self._pixel_mode)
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
        self._stale_gesture: QPointF | None = None  # global position where the gesture that opened the photo ended
        self._swallowing = False  # the press (and its double-click and release) being ignored

    def _pixel_mode(self) -> None:
        """Smooth below :data:`~gui.zoom_view.PIXEL_ZOOM`, the picture's own pixels as blocks from there on."""
        mode = (Qt.TransformationMode.FastTransformation if self.zoom >= PIXEL_ZOOM
                else Qt.TransformationMode.SmoothTransformation)
        if self._pixmap.transformationMode() != mode:
            self._pixmap.setTransformationMode(mode)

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
        self.set_content_rect(self._pixmap.boundingRect())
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
        self._place_labels()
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

    def _place_labels(self) -> None:
        """Each shown marker's number where it covers no other number or marker (gui.label_layout); the selected
        points' first; a number with no free place waits until the user zooms in."""
        if getattr(self, "doc", None) is None:  # (the view moves while it is being built)
            return
        from gui.label_layout import place_labels

        shown = [m.isVisible() and self.labels_visible for m in self._markers]
        centres = np.full((len(self._markers), 2), np.nan)
        sizes = np.zeros((len(self._markers), 2))
        for i, m in enumerate(self._markers):
            if shown[i]:
                p = self.mapFromScene(m.pos())
                centres[i] = (p.x(), p.y())
            r = m.label.boundingRect()
            sizes[i] = (r.width(), r.height())
        sel = self.doc.selection
        order = sorted(range(len(self._markers)), key=lambda i: (i not in sel, i))
        for m, place in zip(self._markers, place_labels(centres, sizes, marker_radius=style.MARKER_RADIUS_PX + 1,
                                                        order=order)):
            if place is not None:
                m.label.setPos(*place)
            m.label.setVisible(place is not None)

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

    # -- zoom and pan (gui.zoom_view) -------------------------------------------------------------------------
    def content_rect(self) -> QRectF:
        """The photo's rectangle (scene coordinates are its pixels)."""
        return self._pixmap.boundingRect()

    def fit_to_points(self, points: np.ndarray | None = None, margin: float = 0.35, min_pad: float = 20.0) -> None:
        """Zoom onto ``points`` (default: the positioned landmarks) with ``margin`` × their size around, kept so when
        the view is resized; the whole photo if there are fewer than two."""
        if points is None:
            doc = self.doc
            points = np.empty((0, 2)) if doc is None else np.array(doc.points)[[s in POSITIONED for s in doc.states]]
        super().fit_to_points(points, margin, min_pad)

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
        if self.pan_press(event):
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
        if self.pan_move(event):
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
        if self.pan_release(event):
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
