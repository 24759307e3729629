"""The views' common layout: a canvas stretching on the left, a side panel of controls on the right."""

from __future__ import annotations

from PySide6.QtWidgets import QHBoxLayout, QLayout, QWidget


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
