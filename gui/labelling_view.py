"""The labelling view: canvas, template panel and the labelling commands (skip, occlude, mirror, derive, auto-fit).

It shows one cell's :class:`~gui.document.LandmarkDocument` at a time; the main window owns the documents (through
the workspace), the undo stack and autosave. Messages go out through ``message`` (shown in the status bar): no modal
dialogs in the labelling loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QGridLayout, QLabel, QSizePolicy, QSplitter, QToolButton, QVBoxLayout, QWidget

from engine.errors import MienError
from engine.fitting.suggestions import derived_suggestions, initial_shape, mirror_suggestions
from gui import style
from gui.actions import ACTIONS, build_actions
from gui.canvas_view import LabelCanvasView, qimage_from_bgr
from gui.document import POSITIONED, LandmarkDocument, Mode, PointState
from gui.hit_test import nudge_delta
from gui.names import point_name
from gui.worker import PreviewWorker
from gui.template_panel import TemplatePanel, template_shape

#: Buttons of the side panel (action names), two per row.
PANEL_BUTTONS = ("skip_point", "toggle_occluded", "suggest_mirror", "suggest_derived", "accept_suggestions",
                 "auto_fit", "delete_points", "fit_to_window", "fit_to_points", "toggle_labels")

LEGEND = " &nbsp; ".join(
    f"<span style='white-space:nowrap'><span style='color:{style.STATE_COLOURS[state].name()}'>●</span>"
    f"&nbsp;{text}</span>"
    for state, text in ((PointState.PLACED, "placed"), (PointState.SUGGESTED, "suggested"),
                        (PointState.OCCLUDED, "occluded"), (PointState.SKIPPED, "skipped"),
                        (PointState.MISSING, "to&nbsp;do")))


@dataclass(frozen=True, eq=False)
class AutoFitRequest:
    """One auto-fit job for the worker thread: the model, the photo and the placed (pinned) points."""

    asm: Any
    image: np.ndarray
    pinned: dict[int, tuple[float, float]]


class LabellingView(QWidget):
    """Label one photo: guided placement on the canvas, with the template diagram beside it."""

    message = Signal(str)

    def __init__(self, parent=None, *, asm_provider: Callable[[], object] | None = None) -> None:
        super().__init__(parent)
        self.asm_provider = asm_provider
        self.canvas = LabelCanvasView(self)
        self.canvas.placed.connect(self._placed)
        self.canvas.ignored.connect(self.message.emit)
        self.template = TemplatePanel(self)
        self.title = QLabel("No photo open", self)
        self.title.setTextFormat(Qt.TextFormat.PlainText)
        self.title.setStyleSheet("font-size: 13pt; font-weight: bold; padding: 2px 4px;")
        self.progress = QLabel("", self)
        self.progress.setStyleSheet("padding: 2px 4px;")
        self.progress.setWordWrap(True)  # a long line must wrap, not widen the window
        self.hint = QLabel(self)
        self.hint.setWordWrap(True)
        self.hint.setText("Click places the next point · drag moves · arrows nudge (Shift ×10) · wheel zooms · "
                          "Space/middle-drag pans · S skip · O occluded · M mirror · D derived · Enter accepts")
        self.hint.setStyleSheet("color: #888; padding: 2px 4px;")
        legend = QLabel(LEGEND, self)
        legend.setTextFormat(Qt.TextFormat.RichText)
        legend.setWordWrap(True)
        self.actions_by_name = build_actions({"label": self, "window": self},
                                             tuple(s for s in ACTIONS if s.scope == "label"))
        # A toggle shows its state (checked = numbers shown): "Show point numbers" over visible numbers misled.
        self.actions_by_name["toggle_labels"].setCheckable(True)
        self.actions_by_name["toggle_labels"].setChecked(self.canvas.labels_visible)
        grid = QGridLayout()
        for k, name in enumerate(PANEL_BUTTONS):
            b = QToolButton(self)
            b.setDefaultAction(self.actions_by_name[name])
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            b.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
            grid.addWidget(b, k // 2, k % 2)
        side = QWidget(self)
        col = QVBoxLayout(side)
        col.setContentsMargins(4, 4, 4, 4)
        col.addWidget(self.template, 1)
        col.addWidget(legend)
        col.addLayout(grid)
        col.addWidget(self.hint)
        left = QWidget(self)
        lcol = QVBoxLayout(left)
        lcol.setContentsMargins(0, 0, 0, 0)
        top = QWidget(self)
        trow = QVBoxLayout(top)
        trow.setContentsMargins(0, 0, 0, 0)
        trow.setSpacing(0)
        trow.addWidget(self.title)
        trow.addWidget(self.progress)
        lcol.addWidget(top)
        lcol.addWidget(self.canvas, 1)
        split = QSplitter(Qt.Orientation.Horizontal, self)
        split.addWidget(left)
        split.addWidget(side)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 1)
        split.setSizes([900, 340])
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(split)
        self.doc: LandmarkDocument | None = None
        self.image: np.ndarray | None = None
        self.key: tuple[str, str] | None = None
        # Auto-fit runs off the GUI thread (the fit takes 0.2 s and more on big photos); the worker drops the
        # result of a fit started on another photo (restart() when the photo changes).
        self._fit_worker: PreviewWorker | None = None  # started on the first auto-fit
        self._update_progress()

    # -- content -------------------------------------------------------------------------------------------------
    def set_cell(self, key: tuple[str, str] | None, doc: LandmarkDocument | None, image: np.ndarray | None) -> None:
        """Show a cell's document on its photo (8-bit BGR array); None clears the view."""
        if self.doc is not None:
            self.doc.remove_observer(self._on_change)
        if self.fitting and doc is not self.doc:
            self._fit_worker.restart()
            self._end_fit()
            self.message.emit("Auto-fit dropped: the photo changed.")
        self.key, self.doc, self.image = key, doc, image
        if doc is not None and doc.scheme.derivations:
            doc.auto_suggest = lambda pts, scheme=doc.scheme: derived_suggestions(scheme, pts)
        self.canvas.set_content(doc, None if image is None else qimage_from_bgr(image))
        self.template.set_document(doc)
        if doc is not None:
            doc.add_observer(self._on_change)
        self.title.setText("No photo open" if key is None else f"{key[0]} / {key[1]}")
        self._update_progress()
        self._update_ghost()
        self.frame_face()
        self.canvas.setFocus()

    def frame_face(self) -> None:
        """Frame the face: the positioned points and, with three or more, the template aligned on them (so a few
        points frame the whole face, not themselves); the whole photo with fewer. Kept when the window resizes."""
        doc = self.doc
        if doc is None:
            self.canvas.fit_to_window()
            return
        positioned = np.array([s in POSITIONED for s in doc.states])
        pts = np.array(doc.points)[positioned]
        mean = template_shape(doc.scheme.name) if len(pts) >= 3 else None
        face = None if mean is None else initial_shape(mean, np.array(doc.points), positioned)
        if face is not None:
            self.canvas.fit_to_points(np.vstack([pts, face]), margin=0.2)
        elif len(pts) >= 3:
            self.canvas.fit_to_points(pts)
        else:
            self.canvas.fit_to_window()

    def _placed(self, index: int) -> None:
        doc = self.doc
        self.message.emit(f"placed {point_name(doc.scheme.names[index])} ({index}"
                          + (", occluded" if doc.state(index) == PointState.OCCLUDED else "") + ") · Ctrl+Z undoes")

    def _on_change(self, what: str) -> None:
        self._update_progress()
        if what in ("points", "current"):
            self._update_ghost()

    def _update_ghost(self) -> None:
        """Predict the next point from the template aligned on the placed ones (three or more)."""
        doc = self.doc
        mean = None if doc is None or doc.current is None else template_shape(doc.scheme.name)
        guess = None
        if mean is not None and not doc.dragging:
            placed = np.array([s in (PointState.PLACED, PointState.OCCLUDED) for s in doc.states])
            shape = initial_shape(mean, np.array(doc.points), placed)
            guess = None if shape is None else tuple(shape[doc.current])
        self.canvas.set_ghost(guess)

    def _update_progress(self) -> None:
        doc = self.doc
        if doc is None:
            self.progress.setText("Double-click a cell of the Dataset tab to label it.")
            return
        parts = [f"{doc.n_done}/{doc.n_points} placed"]
        for st in (PointState.SUGGESTED, PointState.OCCLUDED, PointState.SKIPPED):
            if doc.count(st):
                parts.append(f"{doc.count(st)} {st.value}")
        if doc.count(PointState.SKIPPED):  # one truth: no position, so no .pts and no training on this photo
            parts.append("incomplete: not trained on until the skipped points are placed (O: a guessed position)")
        parts.append("place mode" if doc.mode == Mode.PLACE else "edit mode")
        if self.fitting:
            parts.append("auto-fitting…")
        self.progress.setText(" · ".join(parts))

    def prepare_screenshot(self) -> None:
        """Frame the landmarks (or the photo) before a screenshot, once a running auto-fit has landed."""
        if self.fitting:
            self.wait_for_auto_fit()
        self.frame_face()

    def _need_doc(self) -> LandmarkDocument | None:
        if self.doc is None:
            self.message.emit("No photo open: double-click a cell in the Dataset tab.")
        return self.doc

    # -- commands (the label actions of gui.actions) -------------------------------------------------------------
    def skip_point(self) -> None:
        """Skip the current point."""
        if (doc := self._need_doc()) is not None and doc.skip_current() is None:
            self.message.emit("Nothing left to skip.")

    def toggle_occluded(self) -> None:
        """Mark the selection occluded (or the next placement)."""
        if (doc := self._need_doc()) is not None:
            doc.toggle_occluded()
            self.template.update()

    def delete_points(self) -> None:
        """Delete the selected points."""
        if (doc := self._need_doc()) is not None and doc.delete() is None:
            self.message.emit("Select points first (click, Shift+click or drag a box in edit mode).")

    def accept_suggestions(self) -> None:
        """Confirm the selected suggestions, or all of them when none is selected."""
        if (doc := self._need_doc()) is None:
            return
        sel = [i for i in doc.selection if doc.state(i) == PointState.SUGGESTED]
        if doc.accept(sel or None) is None:
            self.message.emit("No suggested points to accept.")

    def suggest_mirror(self) -> None:
        """Suggest the missing side by mirroring the placed side about the face's axis."""
        if (doc := self._need_doc()) is None:
            return
        try:
            pts = mirror_suggestions(doc.scheme, np.array(doc.points))
        except MienError as exc:
            self.message.emit(str(exc))
            return
        if doc.suggest(pts, "mirror") is None:
            self.message.emit("Mirror: no open point has a placed partner.")

    def suggest_derived(self) -> None:
        """Suggest the derived points from their neighbours."""
        if (doc := self._need_doc()) is None:
            return
        pts, mask = derived_suggestions(doc.scheme, np.array(doc.points))
        if doc.suggest(pts, "derive points", mask) is None:
            self.message.emit("Derived points need their neighbours placed first (eyes and brows).")

    def auto_fit(self) -> int | None:
        """Place every open point with the ASM, off the GUI thread: placed points are kept and pinned, the engine
        chooses the start (``AsmFitter.fit_from_points``: from the detected face and from the placed points, the one
        that agrees best with them). The points land as one undo
        step when the fit is done (:meth:`wait_for_auto_fit`); returns the request's number, None if not started."""
        if (doc := self._need_doc()) is None or self.image is None:
            return None
        if self.fitting:
            self.message.emit("Auto-fit is already running.")
            return None
        try:
            if self.asm_provider is None:
                raise MienError("no ASM model")
            asm = self.asm_provider()
        except MienError as exc:
            self.message.emit(f"Auto-fit: {exc}")
            return None
        placed = np.array([s in (PointState.PLACED, PointState.OCCLUDED) for s in doc.states])
        pinned = {int(i): (float(doc.points[i, 0]), float(doc.points[i, 1])) for i in np.flatnonzero(placed)}
        seq = self.fit_worker.submit(AutoFitRequest(asm, self.image, pinned))
        self.actions_by_name["auto_fit"].setEnabled(False)
        self.setCursor(Qt.CursorShape.BusyCursor)  # busy, yet the window takes clicks, pans and zooms meanwhile
        self._update_progress()
        self.message.emit("Auto-fit: fitting…")
        return seq

    @property
    def fit_worker(self) -> PreviewWorker:
        """The auto-fit's background worker (the same pattern as the inspector's refits)."""
        if self._fit_worker is None:
            self._fit_worker = PreviewWorker(self._run_fit, self, name="auto-fit")
            self._fit_worker.frameReady.connect(self._on_fit)
            self._fit_worker.failed.connect(self._on_fit_failed)
        return self._fit_worker

    @staticmethod
    def _run_fit(req: AutoFitRequest):
        """Worker thread: the ASM fit."""
        from engine.fitting.asm_fitting import AsmFitter

        return AsmFitter(req.asm).fit_from_points(req.image, req.pinned)

    def wait_for_auto_fit(self, timeout_ms: int = 30000) -> bool:
        """Process events until the latest auto-fit has been delivered (tests, scripts); False on timeout."""
        return self._fit_worker is None or self._fit_worker.wait_delivered(timeout_ms)

    @property
    def fitting(self) -> bool:
        """Whether an auto-fit for the shown photo is running."""
        return self._fit_worker is not None and self._fit_worker.busy

    def _end_fit(self) -> None:
        self.actions_by_name["auto_fit"].setEnabled(True)
        self.unsetCursor()
        self._update_progress()

    def _on_fit(self, seq: int, req: AutoFitRequest, result) -> None:
        self._end_fit()
        self.doc.suggest(np.asarray(result.shape), "auto-fit")
        # On a whole photo the 78 suggestions were a tiny, unreadable cluster; a view that shows them well stays.
        self.canvas.show_points(np.asarray(result.shape))
        self.message.emit("Auto-fit placed the open points as suggestions: correct them, then Enter accepts.")

    def _on_fit_failed(self, seq: int, req: AutoFitRequest, text: str) -> None:
        self._end_fit()
        self.message.emit(f"Auto-fit: {text}")

    def shutdown(self) -> None:
        """Stop the background auto-fit (the window is closing)."""
        if self._fit_worker is not None:
            self._fit_worker.close()

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt override)
        self.shutdown()
        super().closeEvent(event)

    def select_all(self) -> None:
        """Select every positioned point."""
        if (doc := self._need_doc()) is not None:
            doc.select([i for i, s in enumerate(doc.states) if s in POSITIONED])

    def step_current(self, step: int) -> None:
        """Move the point-to-place one step along the scheme."""
        if (doc := self._need_doc()) is not None:
            cur = doc.current if doc.current is not None else (-1 if step > 0 else 0)
            doc.set_current((cur + step) % doc.n_points)

    def place_mode(self) -> None:
        """Clicks place points."""
        if (doc := self._need_doc()) is not None:
            doc.set_mode(Mode.PLACE)

    def edit_mode(self) -> None:
        """Clicks select points."""
        if (doc := self._need_doc()) is not None:
            doc.set_mode(Mode.EDIT)

    def toggle_labels(self) -> None:
        """Show or hide point numbers."""
        self.canvas.set_labels_visible(not self.canvas.labels_visible)
        self.actions_by_name["toggle_labels"].setChecked(self.canvas.labels_visible)

    def fit_to_window(self) -> None:
        """Show the whole photo."""
        self.canvas.fit_to_window()

    def fit_to_points(self) -> None:
        """Zoom onto the placed landmarks."""
        self.canvas.fit_to_points()

    def nudge(self, direction: str, fast: bool) -> None:
        """Move the selection by 1 px (10 px when ``fast``); successive nudges of the same points are one undo step."""
        if (doc := self._need_doc()) is None:
            return
        if doc.nudge(nudge_delta(direction, fast)) is None:
            self.message.emit("Nothing to nudge: select points first (click one, Shift+click adds, or E and drag "
                              "a box).")
