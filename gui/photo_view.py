"""The photo canvas of the inspector and synthesis views: a ``QImage`` scaled to fit, overlays in image pixels.

:class:`PhotoView` paints the photo (or a synthesised frame) with named :class:`Overlay` s (points, polylines, a
box) and reports mouse presses, drags and releases in image pixel coordinates; :func:`face_rect` gives the region to
zoom onto. The labelling canvas (``gui/canvas_view.py``) is a different widget: it edits a document.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QImage, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget

from engine.files.imageio import to_bgr8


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


class PhotoView(QWidget):
    """Paints a ``QImage`` scaled to fit (aspect kept) with named overlays; reports mouse events in image pixels."""

    pressed = Signal(float, float)  # image x, y
    dragged = Signal(float, float)
    released = Signal(float, float)
    viewChanged = Signal()  # the widget's size changed: what part of the picture it shows, at what scale

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMouseTracking(False)
        self._image: QImage | None = None
        self._region: tuple[int, int, int, int] | None = None  # the part of the picture the image shows
        self._full: tuple[int, int] | None = None  # (w, h) of the whole picture when the image is a part of it
        self._focus: tuple[float, float, float, float] | None = None  # image region to fit (zoom), None = all
        self.overlays: dict[str, Overlay] = {}
        self.message = ""  # drawn in the top-left corner (e.g. "before")

    def set_image(self, image: QImage | None, region: tuple[int, int, int, int] | None = None,
                  full_size: tuple[int, int] | None = None) -> None:
        """Show ``image`` (keep the QImage alive: it may share a numpy buffer). With ``region`` (x0, y0, x1, y1)
        it shows only that part of a ``full_size`` (w, h) picture, at whatever resolution it has (a preview
        rendered at the resolution the widget shows): geometry, overlays and mouse positions stay in the whole
        picture's pixels."""
        self._image = image
        self._region = None if region is None else tuple(int(v) for v in region)
        self._full = None if region is None or full_size is None else (int(full_size[0]), int(full_size[1]))
        self.update()

    def _size(self) -> tuple[float, float]:
        """(w, h) of the whole picture in its own pixels."""
        if self._full is not None:
            return float(self._full[0]), float(self._full[1])
        return float(self._image.width()), float(self._image.height())

    def visible_region(self, full_size: tuple[int, int]) -> tuple[tuple[int, int, int, int], float]:
        """(the part (x0, y0, x1, y1) of a ``full_size`` picture the widget shows, widget pixels per picture pixel)
        — what a preview needs to render and at what resolution."""
        w, h = full_size
        x0, y0, iw, ih = self._focus or (0.0, 0.0, float(w), float(h))
        s = min(self.width() / iw, self.height() / ih) if iw > 0 and ih > 0 else 1.0
        ox, oy = (self.width() - s * iw) / 2 - s * x0, (self.height() - s * ih) / 2 - s * y0
        vx0, vy0 = max(0, math.floor(-ox / s)), max(0, math.floor(-oy / s))
        vx1, vy1 = min(w, math.ceil((self.width() - ox) / s)), min(h, math.ceil((self.height() - oy) / s))
        return (vx0, vy0, max(vx1, vx0 + 1), max(vy1, vy0 + 1)), float(s)

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt override)
        super().resizeEvent(event)
        self.viewChanged.emit()

    def image(self) -> QImage | None:
        """The image shown."""
        return self._image

    def set_focus_rect(self, rect: tuple[float, float, float, float] | None) -> None:
        """Zoom so the image region ``(x, y, w, h)`` fills the widget (None: the whole image)."""
        self._focus = None if rect is None else tuple(float(v) for v in rect)
        self.update()
        self.viewChanged.emit()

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
        x0, y0, iw, ih = self._focus or (0.0, 0.0, *self._size())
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
        if self._region is not None:  # a part of the picture, drawn where that part is
            rx0, ry0, rx1, ry1 = self._region
            p.drawImage(QRectF(ox + s * rx0, oy + s * ry0, s * (rx1 - rx0), s * (ry1 - ry0)), self._image,
                        QRectF(0, 0, self._image.width(), self._image.height()))
        # Only the visible part of the image is scaled: map the widget rectangle back to image pixels.
        x0, y0 = max(0.0, -ox / s), max(0.0, -oy / s)
        x1 = min(float(self._image.width()), (self.width() - ox) / s)
        y1 = min(float(self._image.height()), (self.height() - oy) / s)
        if self._region is None and x1 > x0 and y1 > y0:
            p.drawImage(QRectF(ox + s * x0, oy + s * y0, s * (x1 - x0), s * (y1 - y0)), self._image,
                        QRectF(x0, y0, x1 - x0, y1 - y0))
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        for ov in self.overlays.values():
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
