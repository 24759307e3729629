"""The template panel: the scheme drawn on a canonical mean face, the next point highlighted and named.

The mean shape comes from the bundled ASM's PDM when that model exists, else from the shipped template
``resources/models/<scheme>-template.json`` (the mean of the CK+ neutral shapes). Clicking a point of the diagram
makes it the one to place next.
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QFont, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget

import resources
from gui import style
from gui.names import point_name
from gui.document import LandmarkDocument, PointState
from gui.hit_test import pick_point


#: Schemes with a shipped template file; other schemes borrow theirs through the schemes' derivation rules.
TEMPLATE_SCHEMES = ("face78",)


def _shipped_template(scheme_name: str) -> np.ndarray | None:
    path = resources.path("models", f"{scheme_name}-template.json")
    try:
        return np.asarray(json.loads(path.read_text(encoding="utf-8"))["mean"], dtype=float)
    except (OSError, KeyError, ValueError, TypeError):
        return None


def _borrowed_template(scheme_name: str) -> np.ndarray | None:
    """A shipped template carried into ``scheme_name`` by the engine's derivation rules (e.g. face78 → iBUG-68)."""
    from engine.errors import MienError
    from engine.shapes.scheme import load_scheme

    try:
        target = load_scheme(scheme_name)
        for name in TEMPLATE_SCHEMES:
            mean, source = _shipped_template(name), load_scheme(name)
            if mean is None:
                continue
            if scheme_name in source.derivations:  # the template holds the target's points: project them out
                return source.project_to(mean, scheme_name)
            for via in target.derivations:  # the target derives from the template's scheme, or from one it holds
                base = mean if via == name else source.project_to(mean, via) if via in source.derivations else None
                if base is not None:
                    return target.coerce(base)[0]
    except MienError:
        return None
    return None


@lru_cache(maxsize=8)
def template_shape(scheme_name: str) -> np.ndarray | None:
    """A canonical mean shape for drawing ``scheme_name`` (unit box), or None if none can be found."""
    mean = _shipped_template(scheme_name)
    if mean is None:
        mean = _borrowed_template(scheme_name)
    if mean is not None:
        return mean
    try:  # the ASM's own mean, when the ASM of this scheme is bundled
        from engine.fitting.asm import load_default_asm

        asm = load_default_asm()
        if asm.scheme == scheme_name:
            mean = np.asarray(asm.pdm.mean, dtype=float).reshape(-1, 2)
            return (mean - mean.min(axis=0)) / (mean.max(axis=0) - mean.min(axis=0)).max()
    except Exception:  # noqa: BLE001 - no model, or an engine still under construction: no diagram
        return None
    return None


pretty_name = point_name  # (the name this module gave it first)


class TemplatePanel(QWidget):
    """Draws the scheme diagram with each point's state; emits ``point_clicked(index)``."""

    point_clicked = Signal(int)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setMinimumSize(260, 300)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Expanding)
        self.doc: LandmarkDocument | None = None
        self._mean: np.ndarray | None = None
        self._screen: np.ndarray | None = None

    def set_document(self, doc: LandmarkDocument | None) -> None:
        """Follow ``doc`` (None shows an empty panel with a hint)."""
        if self.doc is not None:
            self.doc.remove_observer(self._on_change)
        self.doc = doc
        self._mean = None if doc is None else template_shape(doc.scheme.name)
        if doc is not None:
            doc.add_observer(self._on_change)
        self.update()

    def _on_change(self, _what: str) -> None:
        self.update()

    def _layout(self) -> tuple[QRectF, QRectF]:
        """The title band at the top and the square area of the diagram."""
        w, h = self.width(), self.height()
        title = QRectF(8, 4, w - 16, 52)
        side = max(10.0, min(w - 24.0, h - title.bottom() - 16.0))
        diagram = QRectF((w - side) / 2, title.bottom() + 8, side, side)
        return title, diagram

    def paintEvent(self, _event) -> None:  # noqa: N802 (Qt)
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), style.CANVAS_BACKGROUND.lighter(115))
        title, diagram = self._layout()
        doc = self.doc
        font = QFont(self.font())
        font.setPointSizeF(font.pointSizeF() * 1.15)
        font.setBold(True)
        p.setFont(font)
        p.setPen(style.LABEL_COLOUR)
        if doc is None:
            p.drawText(title, Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop | Qt.TextFlag.TextWordWrap,
                       "Open a photo from the Dataset tab\n(double-click a cell)")
            return
        cur = doc.current
        if cur is None:
            n_skipped = doc.count(PointState.SKIPPED)
            if doc.has_unconfirmed:
                head = "Accept suggested points (Enter)"
            elif n_skipped:
                head = f"{n_skipped} skipped (incomplete): click {'it' if n_skipped == 1 else 'one'} here to place it"
            else:
                head = "All points placed"
        else:
            head = f"Next: {cur} · {pretty_name(doc.scheme.names[cur])}" + ("  (occluded)" if doc.occlude_next else "")
        p.setPen(style.CURRENT_COLOUR.lighter(140) if cur is not None else style.STATE_COLOURS[PointState.PLACED])
        p.drawText(title, Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop | Qt.TextFlag.TextWordWrap, head)
        if self._mean is None:
            self._screen = None
            return
        pts = self._mean * diagram.width() + np.array([diagram.left(), diagram.top()])
        self._screen = pts
        pen = QPen(style.STATE_COLOURS[PointState.MISSING], 1.2)
        p.setPen(pen)
        for c in doc.scheme.contours:
            idx = list(c.indices) + ([c.indices[0]] if c.closed and len(c.indices) > 2 else [])
            path = QPainterPath(QPointF(*pts[idx[0]]))
            for i in idx[1:]:
                path.lineTo(QPointF(*pts[i]))
            p.drawPath(path)
        states = doc.states
        for i, (x, y) in enumerate(pts):
            r = 3.5
            p.setPen(QPen(Qt.GlobalColor.black, 0.8))
            p.setBrush(QBrush(style.STATE_COLOURS[states[i]]))
            p.drawEllipse(QPointF(x, y), r, r)
        if cur is not None:
            x, y = pts[cur]
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.setPen(QPen(style.CURRENT_COLOUR, 3.0))
            p.drawEllipse(QPointF(x, y), 9.0, 9.0)
        p.end()

    def mousePressEvent(self, event) -> None:  # noqa: N802
        if self.doc is None or self._screen is None:
            return
        pos = event.position()
        hit = pick_point(self._screen, (pos.x(), pos.y()), scale=1.0, radius_px=8.0)
        if hit is not None:
            self.doc.set_current(hit)
            self.point_clicked.emit(hit)
