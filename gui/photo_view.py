"""The photo canvas of the inspector and synthesis views: a ``QImage`` that zooms and pans, overlays in image pixels.

:class:`PhotoView` paints the photo (or a synthesised frame, possibly of a part of the photo only) with named
:class:`Overlay` s (points, polylines, a box) and reports left-button presses, drags and releases in image pixel
coordinates. Zoom and pan are :class:`~gui.zoom_view.ZoomPanView`'s (the labelling canvas's too): the wheel zooms at
the cursor, the middle button pans, a framing (:meth:`PhotoView.set_focus_rect`, :func:`face_rect`) is kept as the
window resizes. A *base* picture (the original photo) can lie under a frame that covers only a part of the view,
and a *split* shows the base left of a draggable divider, the frame right of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QImage, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QFrame, QGraphicsView, QSizePolicy, QWidget

from engine.files.imageio import to_bgr8
from gui.zoom_view import PIXEL_ORIGIN, PIXEL_ZOOM, ZoomPanView, picture_rect

BACKGROUND = QColor(24, 26, 30)
#: How close to the split's divider (screen pixels) a press takes the divider.
DIVIDER_GRIP = 8


def qimage_from_array(image: np.ndarray) -> QImage:
    """A paint-ready ``QImage`` sharing an 8-bit BGR copy of ``image`` (keep the array alive while it is used)."""
    bgr = np.ascontiguousarray(to_bgr8(image))
    h, w = bgr.shape[:2]
    qimg = QImage(bgr.data, w, h, bgr.strides[0], QImage.Format.Format_BGR888)
    qimg._mien_buffer = bgr  # the QImage does not own its pixels: tie the buffer's lifetime to it
    return qimg


def face_rect(points: np.ndarray, image_shape: tuple[int, ...], margin: float = 0.6) -> tuple[float, float, float, float]:
    """Bounding box of ``points`` grown by ``margin`` of its size on each side, clipped to the image (zoom)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = margin * (hi - lo)
    lo = np.maximum(lo - pad, 0)
    hi = np.minimum(hi + pad, [image_shape[1], image_shape[0]])
    return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def frame_rect(points: np.ndarray, margin: float = 0.1, top: float = 0.0) -> tuple[float, float, float, float]:
    """Bounding box ``(x, y, w, h)`` of ``points`` grown by ``margin`` of its larger side all round and by ``top``
    of its height upwards (a face's landmarks stop at the brows: the forehead is above them); not clipped to the
    photo, so a framing keeps its aspect where the face is near an edge."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = hi - lo
    pad = margin * float(size.max())
    return (float(lo[0] - pad), float(lo[1] - pad - top * size[1]), float(size[0] + 2 * pad),
            float(size[1] + 2 * pad + top * size[1]))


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


class PhotoView(ZoomPanView):
    """Paints a ``QImage`` that zooms and pans, with named overlays; reports left-button mouse events in image
    pixels (``left_pans``: a left drag pans instead, for a view with nothing to drag)."""

    pressed = Signal(float, float)  # image x, y
    dragged = Signal(float, float)
    released = Signal(float, float)
    splitMoved = Signal(float)  # the split's divider, as a share of the view's width

    def __init__(self, parent: QWidget | None = None, *, left_pans: bool = False) -> None:
        super().__init__(parent, space_pans=False, left_pans=left_pans)
        self.setFrameShape(QFrame.Shape.NoFrame)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setBackgroundBrush(BACKGROUND)
        self.setViewportUpdateMode(QGraphicsView.ViewportUpdateMode.FullViewportUpdate)
        self._image: QImage | None = None
        self._region: tuple[int, int, int, int] | None = None  # the part of the picture the image shows
        self._full: tuple[int, int] | None = None  # (w, h) of the whole picture when the image is a part of it
        self._base: QImage | None = None  # the whole picture under a partial image, and left of a split
        self._split: float | None = None  # the divider's place (share of the view's width), None: no split
        self._divider_drag = False
        self.overlays: dict[str, Overlay] = {}
        self.message = ""  # drawn in the top-left corner (e.g. "before")

    # -- what is shown ---------------------------------------------------------------------------------------------
    def set_image(self, image: QImage | None, region: tuple[int, int, int, int] | None = None,
                  full_size: tuple[int, int] | None = None) -> None:
        """Show ``image`` (keep the QImage alive: it may share a numpy buffer). With ``region`` (x0, y0, x1, y1)
        it shows only that part of a ``full_size`` (w, h) picture, at whatever resolution it has (a preview
        rendered at the resolution the widget shows): geometry, overlays and mouse positions stay in the whole
        picture's pixels."""
        before = self.content_rect()
        self._image = image
        self._region = None if region is None else tuple(int(v) for v in region)
        self._full = None if region is None or full_size is None else (int(full_size[0]), int(full_size[1]))
        rect = self.content_rect()
        if rect != before and not rect.isEmpty():
            self.set_content_rect(rect)
            self._apply_framing()
        self.viewport().update()

    def set_base(self, image: QImage | None) -> None:
        """The whole picture drawn under a partial image (and left of a split's divider); None: none."""
        self._base = image
        self.viewport().update()

    def set_split(self, at: float | None) -> None:
        """Split the view at ``at`` (share of its width: the base left, the image right); None: no split."""
        self._split = None if at is None else min(max(float(at), 0.0), 1.0)
        self.viewport().update()

    @property
    def split(self) -> float | None:
        """Where the split's divider is (share of the view's width), None without a split."""
        return self._split

    def _size(self) -> tuple[float, float]:
        """(w, h) of the whole picture in its own pixels."""
        if self._full is not None:
            return float(self._full[0]), float(self._full[1])
        return float(self._image.width()), float(self._image.height())

    def content_rect(self) -> QRectF:
        """The whole picture's rectangle in its own pixels (empty without one)."""
        if self._image is None or self._image.isNull():
            return QRectF()
        return picture_rect(*self._size())

    def visible_region(self, full_size: tuple[int, int]) -> tuple[tuple[int, int, int, int], float]:
        """(the part (x0, y0, x1, y1) of a ``full_size`` picture the widget shows, widget pixels per picture pixel)
        — what a preview needs to render and at what resolution."""
        w, h = full_size
        r = self.visible_rect().translated(-PIXEL_ORIGIN, -PIXEL_ORIGIN)  # scene → pixel edges
        vx0, vy0 = max(0, math.floor(r.left())), max(0, math.floor(r.top()))
        vx1, vy1 = min(w, math.ceil(r.right())), min(h, math.ceil(r.bottom()))
        vx0, vy0 = min(vx0, w - 1), min(vy0, h - 1)
        return (vx0, vy0, max(vx1, vx0 + 1), max(vy1, vy0 + 1)), self.zoom

    def image(self) -> QImage | None:
        """The image shown."""
        return self._image

    def set_focus_rect(self, rect: tuple[float, float, float, float] | None) -> None:
        """Zoom so the image region ``(x, y, w, h)`` fills the widget (None: the whole image), kept so as the
        widget resizes until the user zooms or pans."""
        if rect is None:
            self.fit_to_window()
        else:
            self.fit_to_rect(rect)

    def set_overlay(self, name: str, overlay: Overlay | None) -> None:
        """Add, replace (or with None remove) the overlay called ``name``."""
        if overlay is None:
            self.overlays.pop(name, None)
        else:
            self.overlays[name] = overlay
        self.viewport().update()

    # -- coordinates -----------------------------------------------------------------------------------------------
    def _frame(self) -> tuple[float, float, float]:
        """(scale, x offset, y offset) mapping image pixels to widget (viewport) pixels."""
        t = self.viewportTransform()
        return t.m11(), t.dx(), t.dy()

    def image_to_widget(self, x: float, y: float) -> QPointF:
        """Widget (viewport) position of image pixel (x, y)."""
        s, ox, oy = self._frame()
        return QPointF(ox + s * x, oy + s * y)

    def widget_to_image(self, pos: QPointF) -> tuple[float, float]:
        """Image pixel under widget (viewport) position ``pos``."""
        s, ox, oy = self._frame()
        return (pos.x() - ox) / s, (pos.y() - oy) / s

    def pixels_per_screen_pixel(self) -> float:
        """Image pixels per widget pixel (for pick radii given in screen pixels)."""
        return 1.0 / self._frame()[0]

    # -- mouse ---------------------------------------------------------------------------------------------------
    def _on_divider(self, event) -> bool:
        return (self._split is not None and event.button() == Qt.MouseButton.LeftButton
                and abs(event.position().x() - self._split * self.viewport().width()) <= DIVIDER_GRIP)

    def mousePressEvent(self, event) -> None:  # noqa: N802 (Qt override)
        if self._on_divider(event):
            self._divider_drag = True
            self.viewport().setCursor(Qt.CursorShape.SplitHCursor)
        elif self.pan_press(event):
            return
        elif event.button() == Qt.MouseButton.LeftButton:
            self.pressed.emit(*self.widget_to_image(event.position()))

    def mouseMoveEvent(self, event) -> None:  # noqa: N802
        if self._divider_drag:
            self.set_split(event.position().x() / max(self.viewport().width(), 1))
            self.splitMoved.emit(self._split)
        elif self.pan_move(event):
            return
        elif event.buttons() & Qt.MouseButton.LeftButton:
            self.dragged.emit(*self.widget_to_image(event.position()))

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802
        if self._divider_drag and event.button() == Qt.MouseButton.LeftButton:
            self._divider_drag = False
            self.viewport().unsetCursor()
        elif self.pan_release(event):
            return
        elif event.button() == Qt.MouseButton.LeftButton:
            self.released.emit(*self.widget_to_image(event.position()))

    # -- painting (the picture in scene coordinates, overlays and labels in screen pixels) ----------------------
    def drawBackground(self, p: QPainter, rect: QRectF) -> None:  # noqa: N802 (Qt override)
        p.fillRect(rect, BACKGROUND)
        if self._image is None or self._image.isNull():
            return
        p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, self.zoom < PIXEL_ZOOM)
        if self._region is not None and self._base is not None:
            self._draw_whole(p, self._base, rect)  # under the part the frame covers (while a new one renders)
        if self._region is not None:  # a part of the picture, drawn where that part is
            rx0, ry0, rx1, ry1 = self._region
            p.drawImage(QRectF(rx0 + PIXEL_ORIGIN, ry0 + PIXEL_ORIGIN, rx1 - rx0, ry1 - ry0), self._image,
                        QRectF(0, 0, self._image.width(), self._image.height()))
        else:
            self._draw_whole(p, self._image, rect)
        if self._split is not None and self._base is not None:
            s, ox, _ = self._frame()
            x = (self._split * self.viewport().width() - ox) / s
            left = rect.intersected(QRectF(rect.left(), rect.top(), max(x - rect.left(), 0.0), rect.height()))
            if not left.isEmpty():
                p.fillRect(left, BACKGROUND)
                self._draw_whole(p, self._base, left)

    @staticmethod
    def _draw_whole(p: QPainter, image: QImage, rect: QRectF) -> None:
        """Draw the part of a whole-picture ``image`` inside the scene rectangle ``rect`` (only that part is
        scaled; pixel (i, j) centred on scene point (i, j))."""
        r = rect.translated(-PIXEL_ORIGIN, -PIXEL_ORIGIN)  # in pixel edges
        x0, y0 = max(0.0, r.left()), max(0.0, r.top())
        x1, y1 = min(float(image.width()), r.right()), min(float(image.height()), r.bottom())
        if x1 > x0 and y1 > y0:
            p.drawImage(QRectF(x0 + PIXEL_ORIGIN, y0 + PIXEL_ORIGIN, x1 - x0, y1 - y0), image,
                        QRectF(x0, y0, x1 - x0, y1 - y0))

    def drawForeground(self, p: QPainter, rect: QRectF) -> None:  # noqa: N802 (Qt override)
        p.save()
        p.resetTransform()  # screen pixels from here on
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        if self._image is None or self._image.isNull():
            p.setPen(QColor(190, 190, 190))
            p.drawText(self.viewport().rect(), Qt.AlignmentFlag.AlignCenter, self.message or "no photo")
            p.restore()
            return
        s, ox, oy = self._frame()
        for ov in self.overlays.values():
            self._paint_overlay(p, ov, s, ox, oy)
        if self._split is not None and self._base is not None:
            self._paint_divider(p)
        if self.message:
            self._paint_label(p, self.message, QPointF(10, 10))
        p.restore()

    def _paint_divider(self, p: QPainter) -> None:
        x = self._split * self.viewport().width()
        p.setPen(QPen(QColor(0, 0, 0, 150), 3.0))
        p.drawLine(QPointF(x, 0), QPointF(x, self.viewport().height()))
        p.setPen(QPen(QColor(255, 255, 255, 230), 1.0))
        p.drawLine(QPointF(x, 0), QPointF(x, self.viewport().height()))
        y = self.viewport().height() - 34
        self._paint_label(p, "before", QPointF(x - 8, y), right=True)
        self._paint_label(p, "after", QPointF(x + 8, y))

    def _paint_label(self, p: QPainter, text: str, at: QPointF, *, right: bool = False) -> None:
        """A small white-on-dark label with its top-left corner (``right``: top-right corner) at ``at``."""
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(QColor(0, 0, 0, 160))
        r = QRectF(p.fontMetrics().boundingRect(text)).adjusted(-8, -4, 8, 4)
        r.moveTopRight(at) if right else r.moveTopLeft(at)
        p.drawRoundedRect(r, 4, 4)
        p.setPen(QColor(255, 255, 255))
        p.drawText(r, Qt.AlignmentFlag.AlignCenter, text)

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
