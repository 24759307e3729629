"""Colours and sizes of the labelling GUI, stated once (markers are sized in screen pixels, sharp on HiDPI)."""

from PySide6.QtGui import QColor

from gui.document import PointState

MARKER_RADIUS_PX = 4.5
SELECTED_RADIUS_PX = 7.0
CONTOUR_WIDTH_PX = 1.4

STATE_COLOURS = {
    PointState.PLACED: QColor(60, 220, 90),
    PointState.OCCLUDED: QColor(80, 170, 255),
    PointState.SUGGESTED: QColor(255, 160, 30),
    PointState.SKIPPED: QColor(230, 90, 90),
    PointState.MISSING: QColor(150, 150, 150),
}
SELECTED_COLOUR = QColor(255, 240, 60)
CURRENT_COLOUR = QColor(235, 40, 60)
CONTOUR_COLOUR = QColor(0, 255, 200, 150)
LABEL_COLOUR = QColor(255, 255, 255)
CANVAS_BACKGROUND = QColor(40, 40, 44)
