"""Shape-model explorer: sliders for the first PDM modes (±3σ) morph the mean shape, showing what the model learned."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QColor, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import (QGridLayout, QLabel, QPushButton, QSizePolicy, QSlider, QVBoxLayout,
                               QWidget)

from engine.constants import PDM_CLAMP_SIGMAS
from engine.errors import MienError
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.scheme import LandmarkScheme
from gui.layout import lay_out_with_panel

#: Slider ticks per standard deviation (the slider runs over ±PDM_CLAMP_SIGMAS σ).
TICKS_PER_SIGMA = 10
DEFAULT_MODES = 6


class ShapeView(QWidget):
    """Draws one shape in the PDM's model frame (centred, unit norm), scaled to the widget with a fixed scale."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(260, 260)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self._shape: np.ndarray | None = None
        self._extent = 1.0
        self._contours: list[tuple[list[int], bool]] = []

    def set_frame(self, extent: float, contours: list[tuple[list[int], bool]]) -> None:
        """Half-size of the drawing region in model units and the polylines to draw (index lists, closed?)."""
        self._extent = float(extent) or 1.0
        self._contours = contours
        self.update()

    def set_shape(self, shape: np.ndarray) -> None:
        """Show ``shape`` (model frame)."""
        self._shape = np.asarray(shape, dtype=float)
        self.update()

    def _to_widget(self, shape: np.ndarray) -> list[QPointF]:
        side = min(self.width(), self.height())
        scale = 0.5 * side / self._extent
        cx, cy = self.width() / 2, self.height() / 2
        return [QPointF(cx + scale * x, cy + scale * y) for x, y in shape]

    def paintEvent(self, event) -> None:  # noqa: N802 (Qt override)
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), QColor(30, 32, 36))
        if self._shape is None:
            p.setPen(QColor(200, 200, 200))
            p.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter, "no shape model loaded")
            return
        pts = self._to_widget(self._shape)
        p.setPen(QPen(QColor(120, 200, 255), 2))
        for idx, closed in self._contours:
            path = QPainterPath(pts[idx[0]])
            for k in idx[1:]:
                path.lineTo(pts[k])
            if closed:
                path.closeSubpath()
            p.drawPath(path)
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(QColor(255, 210, 90))
        for q in pts:
            p.drawEllipse(q, 3.0, 3.0)


class ShapeExplorerView(QWidget):
    """Sliders for the first ``n_modes`` PDM modes, each over ±3√λ_j, driving ``pdm.instance(b)``."""

    shapeChanged = Signal(object)  # the shape in the model frame

    def __init__(self, pdm: PointDistributionModel | None = None, scheme: LandmarkScheme | None = None,
                 parent: QWidget | None = None, *, n_modes: int = DEFAULT_MODES, title: str = "") -> None:
        super().__init__(parent)
        self._max_modes = n_modes
        self.pdm: PointDistributionModel | None = None
        self.scheme = scheme
        self.canvas = ShapeView(self)
        self.title = QLabel(title, self)
        self.title.setWordWrap(True)
        self.sliders: list[QSlider] = []
        self._value_labels: list[QLabel] = []
        self._mode_labels: list[QLabel] = []
        self._grid = QGridLayout()
        self.reset_button = QPushButton("Reset to mean", self)
        self.reset_button.clicked.connect(self.reset)
        side = QVBoxLayout()
        side.addWidget(self.title)
        side.addLayout(self._grid)
        side.addWidget(self.reset_button)
        side.addStretch(1)
        lay_out_with_panel(self, self.canvas, side, width=300, fixed=False)
        if pdm is not None:
            self.set_model(pdm, scheme, title=title)

    def set_model_loader(self, loader) -> None:
        """``loader() -> (pdm, scheme, title)`` is called the first time the view is shown without a model."""
        self._loader = loader

    def showEvent(self, event) -> None:  # noqa: N802 (Qt override)
        super().showEvent(event)
        self.prepare_screenshot()

    def prepare_screenshot(self) -> None:
        """Load the model through the loader if none is shown yet."""
        loader, self._loader = getattr(self, "_loader", None), None
        if self.pdm is None and loader is not None:
            try:
                pdm, scheme, title = loader()
            except MienError as exc:
                self.title.setText(f"no shape model: {exc}")
                return
            self.set_model(pdm, scheme, title=title)

    def set_model(self, pdm: PointDistributionModel, scheme: LandmarkScheme | None = None, *, title: str = "") -> None:
        """Explore ``pdm``; ``scheme`` (same point count) gives the contours to draw."""
        self.pdm = pdm
        if scheme is not None:
            self.scheme = scheme
        if title:
            self.title.setText(title)
        for w in self.sliders + self._value_labels + self._mode_labels:
            self._grid.removeWidget(w)
            w.deleteLater()
        self.sliders, self._value_labels, self._mode_labels = [], [], []
        n = min(self._max_modes, pdm.n_modes)
        total = float(pdm.eigenvalues.sum()) or 1.0
        lim = PDM_CLAMP_SIGMAS * TICKS_PER_SIGMA
        for j in range(n):
            share = 100.0 * float(pdm.eigenvalues[j]) / total
            name = QLabel(f"mode {j + 1} ({share:.0f}%)", self)
            s = QSlider(Qt.Orientation.Horizontal, self)
            s.setRange(-int(lim), int(lim))
            s.setPageStep(TICKS_PER_SIGMA)
            s.setTickInterval(TICKS_PER_SIGMA)
            s.setTickPosition(QSlider.TickPosition.TicksBelow)
            s.setToolTip(f"b{j + 1} in units of σ = √λ{j + 1} (±{PDM_CLAMP_SIGMAS:g}σ)")
            val = QLabel("+0.0σ", self)
            val.setMinimumWidth(48)
            s.valueChanged.connect(self._update_shape)
            self._grid.addWidget(name, j, 0)
            self._grid.addWidget(s, j, 1)
            self._grid.addWidget(val, j, 2)
            self.sliders.append(s)
            self._value_labels.append(val)
            self._mode_labels.append(name)
        contours = []
        sch = self.scheme if self.scheme is not None and self.scheme.n_points == pdm.n_points else None
        if sch is not None:
            contours = [(list(c.indices), c.closed) for c in sch.contours if len(c.indices) > 1]
        # A fixed drawing frame: the mean's half-extent with room for the ±3σ morphs.
        self.canvas.set_frame(1.6 * float(np.abs(pdm.mean).max()), contours)
        self._update_shape()

    def sigmas(self) -> np.ndarray:
        """The slider positions in σ units, one per shown mode."""
        return np.array([s.value() / TICKS_PER_SIGMA for s in self.sliders], dtype=float)

    def parameters(self) -> np.ndarray:
        """The full parameter vector ``b`` (modes without a slider stay at 0)."""
        return self.pdm.params_at(self.sigmas())

    def shape(self) -> np.ndarray:
        """The shape shown, in the model frame: ``pdm.instance(b)``."""
        return self.pdm.instance(self.parameters())

    def reset(self) -> None:
        """All sliders back to 0 (the mean shape)."""
        for s in self.sliders:
            s.blockSignals(True)
            s.setValue(0)
            s.blockSignals(False)
        self._update_shape()

    def _update_shape(self) -> None:
        if self.pdm is None:
            return
        for s, lab in zip(self.sliders, self._value_labels):
            lab.setText(f"{s.value() / TICKS_PER_SIGMA:+.1f}σ")
        shape = self.shape()
        self.canvas.set_shape(shape)
        self.shapeChanged.emit(shape)
