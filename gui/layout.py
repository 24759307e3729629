"""The views' common layout: a canvas stretching on the left, a side panel of controls on the right."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFrame, QHBoxLayout, QLayout, QScrollArea, QStyle, QWidget


def lay_out_with_panel(owner: QWidget, canvas: QWidget, side: QLayout, *, width: int, fixed: bool = True,
                       scroll: bool = False) -> None:
    """Give ``owner`` the views' common layout: ``canvas`` stretching on the left, ``side`` in a panel on the right
    (``scroll``: the panel scrolls vertically where the window is shorter than its controls, so a long panel does
    not set the window's minimum height)."""
    panel = QWidget(owner)
    panel.setLayout(side)
    if fixed:
        panel.setFixedWidth(width)
    else:
        panel.setMinimumWidth(width)
    layout = QHBoxLayout(owner)
    layout.addWidget(canvas, 1)
    if not scroll:
        layout.addWidget(panel)
        return
    area = QScrollArea(owner)
    area.setObjectName("side-panel-scroll")
    area.setWidget(panel)
    area.setWidgetResizable(True)
    area.setFrameShape(QFrame.Shape.NoFrame)
    area.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
    bar = area.style().pixelMetric(QStyle.PixelMetric.PM_ScrollBarExtent)
    area.setFixedWidth(width + bar) if fixed else area.setMinimumWidth(width + bar)
    layout.addWidget(area)
