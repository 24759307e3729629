"""Live synthesis view: a strength slider per base expression of the model, master strength, source, mode, kernel.

The view observes a :class:`~gui.synthesis_state.SynthesisState` (subject, controls, applied result) and changes it
only through its methods: a slider move sets a strength in the state, the state says its controls changed, the view
submits them to a :class:`~gui.worker.PreviewWorker` (warp off the GUI thread, latest request wins) and the frame
that comes back is applied to the state, which the view then paints (:class:`~gui.photo_view.PhotoView`). When the
warp holds the movement back (a blend that would fold), the view says how much of the asked movement it shows and
can draw the asked landmarks beside the applied ones. Hold Space (or the "Before" button) to see the original photo.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PySide6.QtCore import QEvent, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QMessageBox, QPushButton, QSlider, QVBoxLayout, QWidget)

from engine.constants import MAX_STRENGTH, NEUTRAL, SYNTHESIS_MODES
from engine.errors import MienError
from engine.expressions.regions import MAX_REGION_STRENGTH, REGIONS
from gui.layout import lay_out_with_panel
from gui.photo_view import Overlay, PhotoView, face_rect, qimage_from_array
from gui.synthesis_preview import PreviewFrame, SynthesisPreview, SynthesisRequest
from engine.workflows.workflow import AUTO_MIN_CONFIDENCE
from gui.synthesis_state import AUTO, SynthesisEvent, SynthesisParams, SynthesisState, source_expressions
from gui.worker import PreviewWorker

#: Slider ticks per unit of strength (sliders are integers).
TICKS = 100
GRID_LINES = 12  # deformation grid: lines across the face box each way
GRID_SAMPLES = 40  # points per grid line
APPLIED = QColor(255, 210, 60)  # landmarks the frame shows
ASKED = QColor(255, 255, 255, 190)  # landmarks the model asked for, where the frame shows less
EXPORT_TITLES = {"image": "Exporting the image", "landmarks": "Exporting the landmarks",
                 "animation": "Exporting the animation"}


def _kernel_names() -> tuple[str, ...]:
    from engine.warping.rbf import KERNELS

    return tuple(KERNELS)


def _render(request: SynthesisRequest) -> PreviewFrame:
    """Worker thread: one preview frame."""
    return request.render()


class SynthesisView(QWidget):
    """The photo with its live preview and the synthesis controls, over a :class:`SynthesisState`."""

    frameShown = Signal(object)  # the PreviewFrame just painted

    def __init__(self, parent: QWidget | None = None, *, model: Any = None,
                 state: SynthesisState | None = None) -> None:
        super().__init__(parent)
        self.state = state if state is not None else SynthesisState(model, preview_factory=SynthesisPreview)
        self.asm_provider = None  # () -> ASM for photos without landmarks (the main window's); None: the bundled one
        self.start_dir = ""  # where Open photo… starts before a photo is open (the main window's dataset)
        self.worker = PreviewWorker(_render, self, name="synthesis-preview")
        self.worker.frameReady.connect(self._on_frame)
        self.worker.failed.connect(self._on_failed)
        self._original = None  # QImage of the photo
        self._grid_warper = None  # ((id(image), kernel), engine Warper) for the deformation-grid overlay
        self._before = False
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)

        self.canvas = PhotoView(self)
        self.canvas.setFocusProxy(self)
        self.canvas.message = "open a photo with landmarks (or fit them in the Inspector)"

        # -- controls ---------------------------------------------------------------------------------------------
        self.open_button = QPushButton("Open photo…", self)
        self.open_button.setToolTip("a photo; its landmarks from NAME.pts beside it, else an ASM fit")
        self.source_box = QComboBox(self)
        self.source_box.addItems(list(source_expressions(self.state.model)))
        self.source_box.setToolTip("the expression the photo shows")
        self.mode_box = QComboBox(self)
        self.mode_box.addItems(list(SYNTHESIS_MODES))
        self.mode_box.setToolTip("transfer: move the face by the model's expression change; paper: Yu & Li's rebuild")
        self.kernel_box = QComboBox(self)
        self.kernel_box.addItems(list(_kernel_names()))
        self.kernel_box.setToolTip("radial basis function of the warp")
        self.recognised_label = QLabel("", self)
        self.recognised_label.setVisible(False)  # only when a photo's expression was recognised
        source_row = QHBoxLayout()
        source_row.setContentsMargins(0, 0, 0, 0)
        source_row.addWidget(self.source_box, 1)
        source_row.addWidget(self.recognised_label)  # beside the choice: the panel has no height to spare
        form = QFormLayout()
        form.addRow("Photo shows", source_row)
        form.addRow("Mode", self.mode_box)
        form.addRow("Kernel", self.kernel_box)

        self.sliders: dict[str, QSlider] = {}
        self._value_labels: dict[str, QLabel] = {}
        self._slider_grid = QGridLayout()
        self._name_labels: dict[str, QLabel] = {}
        self.master = self._slider("master")
        self.master.setToolTip("multiplies every strength (capped at the maximum strength)")
        self.master.valueChanged.connect(lambda v: self.state.update(master=v / TICKS))
        self._build_sliders()
        self.strengths_box = QGroupBox("Strengths (0 neutral · 0.5 moderate · 1 extreme · 1.5)", self)
        self.strengths_box.setLayout(self._slider_grid)

        # -- an expression copied from another face, on top of the blend ----------------------------------------
        self.copy_button = QPushButton("Copy expression from photo…", self)
        self.copy_button.setToolTip("a photo (its landmarks from NAME.pts beside it, else an ASM fit) or a landmark "
                                    "file: the expression it shows, measured from its own estimated neutral face, "
                                    "given to this face")
        self.like_remove = QPushButton("Remove", self)
        self.like_remove.setToolTip("stop copying the expression")
        self.like_label = QLabel("none", self)
        self.like_label.setWordWrap(True)
        self.like_slider = self._slider("like")
        self._name_labels["like"].setText("strength")
        self.like_slider.setToolTip("strength of the copied expression: 1 as the reference shows it")
        self.like_slider.valueChanged.connect(lambda v: self.state.set_like_strength(v / TICKS))
        like_grid = QGridLayout()
        like_grid.addWidget(self.copy_button, 0, 0, 1, 2)
        like_grid.addWidget(self.like_remove, 0, 2)
        like_grid.addWidget(self.like_label, 1, 0, 1, 3)
        like_grid.addWidget(self._name_labels["like"], 2, 0)
        like_grid.addWidget(self.like_slider, 2, 1)
        like_grid.addWidget(self._value_labels["like"], 2, 2)
        like_grid.setColumnStretch(1, 1)
        self.like_box = QGroupBox("Copied expression", self)
        self.like_box.setLayout(like_grid)

        # -- a factor per face region on top of the expression ----------------------------------------------------
        self.region_sliders: dict[str, QSlider] = {}
        self._region_values: dict[str, QLabel] = {}
        region_grid = QGridLayout()
        for k, name in enumerate(REGIONS):
            r = QSlider(Qt.Orientation.Horizontal, self)
            r.setObjectName(f"region-{name}")
            r.setRange(0, int(MAX_REGION_STRENGTH * TICKS))
            r.setSingleStep(5)
            r.setPageStep(TICKS // 4)
            r.setValue(TICKS)
            r.setToolTip(f"{name}: the movement × this factor (0 holds the region still, 1 as the expression "
                         "says, 2 doubles it), blended smoothly into the neighbouring regions")
            r.valueChanged.connect(lambda v, n=name: self.state.set_regions({n: v / TICKS}))
            value = self._region_values[name] = QLabel("1.00", self)
            value.setMinimumWidth(30)
            row, col = divmod(k, 2)
            region_grid.addWidget(QLabel(name, self), row, 3 * col)
            region_grid.addWidget(r, row, 3 * col + 1)
            region_grid.addWidget(value, row, 3 * col + 2)
            self.region_sliders[name] = r
        self.regions_box = QGroupBox("Regions (× movement: 0 still · 1 as is · 2)", self)
        self.regions_box.setLayout(region_grid)

        self.zoom_box = QCheckBox("Zoom to face", self)
        self.zoom_box.setChecked(True)
        self.landmarks_box = QCheckBox("Landmarks", self)
        self.landmarks_box.setToolTip("the landmarks the frame shows; where it shows less than asked, the asked "
                                      "ones as white rings")
        self.grid_box = QCheckBox("Deformation grid", self)
        self.before_button = QPushButton("Before (hold Space)", self)
        self.reset_button = QPushButton("Reset strengths", self)
        self.reset_button.setToolTip("every strength to 0 (the copied expression's too), master and regions to 1")
        self.applied_label = QLabel("", self)
        self.applied_label.setWordWrap(True)
        self.applied_label.setStyleSheet("color: #b00020; font-weight: bold;")
        self.status = QLabel("", self)
        self.status.setStyleSheet("color: #555;")
        self.status.setWordWrap(True)
        self.export_image_button = QPushButton("Export image…", self)
        self.export_landmarks_button = QPushButton("Export landmarks…", self)
        self.export_animation_button = QPushButton("Export animation…", self)
        overlays = QHBoxLayout()
        overlays.addWidget(self.zoom_box)
        overlays.addWidget(self.landmarks_box)
        overlays.addWidget(self.grid_box)
        exports = QGridLayout()
        exports.addWidget(self.export_image_button, 0, 0)
        exports.addWidget(self.export_landmarks_button, 0, 1)
        exports.addWidget(self.export_animation_button, 1, 0, 1, 2)

        side = QVBoxLayout()
        side.addWidget(self.open_button)
        side.addLayout(form)
        side.addWidget(self.strengths_box)
        side.addWidget(self.like_box)
        side.addWidget(self.regions_box)
        side.addLayout(overlays)
        buttons = QHBoxLayout()
        buttons.addWidget(self.before_button)
        buttons.addWidget(self.reset_button)
        side.addLayout(buttons)
        side.addWidget(self.applied_label)
        side.addStretch(1)
        side.addLayout(exports)
        side.addWidget(self.status)
        lay_out_with_panel(self, self.canvas, side, width=380, scroll=True)

        self.source_box.currentTextChanged.connect(lambda t: self.state.update(source=t))
        self.mode_box.currentTextChanged.connect(lambda t: self.state.update(mode=t))
        self.kernel_box.currentTextChanged.connect(lambda t: self.state.update(kernel=t))
        self.zoom_box.toggled.connect(self._update_zoom)
        self.canvas.viewChanged.connect(self._on_view_changed)
        self.landmarks_box.toggled.connect(self._update_overlays)
        self.landmarks_box.toggled.connect(lambda: self.applied_label.setText(self.applied_text()))
        self.grid_box.toggled.connect(self._update_overlays)
        self.before_button.pressed.connect(lambda: self.set_before(True))
        self.before_button.released.connect(lambda: self.set_before(False))
        self.reset_button.clicked.connect(self.reset_strengths)
        self.open_button.clicked.connect(self._open_dialog)
        self.copy_button.clicked.connect(self.copy_expression_dialog)
        self.like_remove.clicked.connect(lambda: self.state.set_like(None))
        self.export_image_button.clicked.connect(self._export_image_dialog)
        self.export_landmarks_button.clicked.connect(self._export_landmarks_dialog)
        self.export_animation_button.clicked.connect(self._export_animation_dialog)
        self.state.add_observer(self._on_state)
        self._sync_controls()
        self._set_enabled(False)
        for w in self.findChildren(QWidget):  # Space means "before" wherever the focus is (not "press this button")
            w.installEventFilter(self)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt override)
        if event.type() in (QEvent.Type.KeyPress, QEvent.Type.KeyRelease) and event.key() == Qt.Key.Key_Space:
            if not event.isAutoRepeat():
                self.set_before(event.type() == QEvent.Type.KeyPress)
            return True
        return super().eventFilter(obj, event)

    # -- the sliders (one per base expression the model offers) -----------------------------------------------
    def _slider(self, name: str) -> QSlider:
        s = QSlider(Qt.Orientation.Horizontal, self)
        s.setObjectName(f"strength-{name}")
        s.setRange(0, int(MAX_STRENGTH * TICKS))
        s.setSingleStep(5)
        s.setPageStep(TICKS // 4)
        s.setTickInterval(TICKS // 2)
        s.setTickPosition(QSlider.TickPosition.TicksBelow)
        self._value_labels[name] = label = QLabel("", self)
        label.setMinimumWidth(36)
        self._name_labels[name] = QLabel(name, self)
        return s

    def _build_sliders(self) -> None:
        """One row per expression on offer (rebuilt when the model changes), the master strength last."""
        for name in list(self.sliders):
            for w in (self.sliders.pop(name), self._value_labels.pop(name), self._name_labels.pop(name)):
                self._slider_grid.removeWidget(w)
                w.deleteLater()
        for row, name in enumerate(self.state.expressions):
            s = self.sliders[name] = self._slider(name)
            s.valueChanged.connect(lambda v, n=name: self.state.set_strengths({n: v / TICKS}))
            s.installEventFilter(self)
            self._slider_grid.addWidget(self._name_labels[name], row, 0)
            self._slider_grid.addWidget(s, row, 1)
            self._slider_grid.addWidget(self._value_labels[name], row, 2)
        row = len(self.state.expressions)
        for col, w in enumerate((self._name_labels["master"], self.master, self._value_labels["master"])):
            self._slider_grid.addWidget(w, row, col)

    def _offer_sources(self) -> None:
        """The "Photo shows" choices: the expressions of the model in use."""
        model = self.state.preview.model if self.state.preview is not None else self.state.model
        self.source_box.blockSignals(True)
        self.source_box.clear()
        self.source_box.addItems(list(source_expressions(model)))
        self.source_box.blockSignals(False)

    def _sync_controls(self) -> None:
        """Show the state's controls (signals blocked: the widgets follow the state, they do not edit it here)."""
        p = self.state.params
        for name, s in self.sliders.items():
            value = float(p.strengths.get(name, 0.0))
            s.blockSignals(True)
            s.setValue(int(round(value * TICKS)))
            s.blockSignals(False)
            self._value_labels[name].setText(f"{value:.2f}")
        self.master.blockSignals(True)
        self.master.setValue(int(round(p.master * TICKS)))
        self.master.blockSignals(False)
        self._value_labels["master"].setText(f"{p.master:.2f}")
        for box, text in ((self.source_box, p.source), (self.mode_box, p.mode), (self.kernel_box, p.kernel)):
            box.blockSignals(True)
            box.setCurrentText(text)
            box.blockSignals(False)
        for name, r in self.region_sliders.items():
            value = float(p.regions.get(name, 1.0))
            r.blockSignals(True)
            r.setValue(int(round(value * TICKS)))
            r.blockSignals(False)
            self._region_values[name].setText(f"{value:.2f}")
        self.like_slider.blockSignals(True)
        self.like_slider.setValue(int(round(p.like_strength * TICKS)) if p.like is not None else 0)
        self.like_slider.blockSignals(False)
        self._value_labels["like"].setText(f"{p.like_strength:.2f}" if p.like is not None else "")
        self.like_label.setText(self.like_text())
        self._enable_copy()

    def like_text(self) -> str:
        """What the copied-expression box says: the reference and the expression it was taken to show."""
        like = self.state.params.like
        if like is None:
            return "none: copy the expression of another photo or landmark file"
        found = like.recognition
        how = "" if found is None else (f", recognised {found.confidence:.0%}" if found.expression == like.source
                                        else f", unsure {found.confidence:.0%}")
        return f"{like.name or 'reference'}: {like.source}{how}, measured from its own neutral face"

    def _enable_copy(self) -> None:
        """The copy controls follow the photo (copying needs one) and the reference (its slider needs one); the
        region sliders follow the regions the model's scheme has."""
        on = self.state.subject is not None
        has_like = self.state.params.like is not None
        self.copy_button.setEnabled(on)
        self.like_remove.setEnabled(on and has_like)
        self.like_slider.setEnabled(on and has_like)
        offered = self.state.regions if on else ()
        for name, r in self.region_sliders.items():
            r.setEnabled(name in offered)

    def _set_enabled(self, on: bool) -> None:
        for w in (*self.sliders.values(), self.master, self.source_box, self.mode_box, self.kernel_box,
                  self.before_button, self.export_image_button, self.export_landmarks_button,
                  self.export_animation_button):
            w.setEnabled(on)
        self._enable_copy()

    # -- the state's events ---------------------------------------------------------------------------------
    def _on_state(self, event: SynthesisEvent) -> None:
        if event is SynthesisEvent.EXPRESSIONS:
            self._build_sliders()
            self._offer_sources()
            self._set_enabled(self.state.subject is not None)
            self._sync_controls()
        elif event is SynthesisEvent.SUBJECT:
            self._show_subject()
        elif event is SynthesisEvent.PARAMS:
            self._sync_controls()
            self.request_preview()
        elif event is SynthesisEvent.RESULT:
            self._show_frame(self.state.frame)
        elif event is SynthesisEvent.FAILED:
            self.status.setText(f"preview failed: {self.state.error}")

    def _show_subject(self) -> None:
        self.worker.restart()  # whatever is in flight belongs to the previous photo (or model)
        r = self.state.recognition
        if r is None:
            self.recognised_label.setText("")
        else:
            unsure = self.state.params.source != r.expression
            self.recognised_label.setText(f"{'unsure' if unsure else 'recognised'} {r.confidence:.0%}")
            if hasattr(r, "taken"):  # read from the face's pixels and landmarks together: it says why
                why = r.taken()[1]
                self.recognised_label.setToolTip(
                    f"{r.expression} (strength {r.strength:.2f}) read from the face (appearance "
                    f"{r.appearance_base}, landmarks {r.shape.expression}): {why}. "
                    "Pick another expression above if it is wrong.")
            else:
                self.recognised_label.setToolTip(
                    f"{r.expression} (strength {r.strength:.2f}) recognised from the landmarks with confidence "
                    f"{r.confidence:.0%}" + (f"; below {AUTO_MIN_CONFIDENCE:.0%}, so the photo is taken as neutral"
                                             if unsure else "") + ". Pick another expression above if it is wrong.")
        self.recognised_label.setVisible(r is not None)
        self._original = qimage_from_array(self.image)
        self._grid_warper = None
        self.canvas.message = ""
        self.canvas.set_image(self._original)
        self.applied_label.setText("")
        self._update_zoom()
        self._update_overlays()
        self._sync_controls()
        self._set_enabled(True)
        self.request_preview()

    # -- subject (delegated to the state) -------------------------------------------------------------------
    @property
    def preview(self) -> SynthesisPreview | None:
        """The engine of the open photo (None without one)."""
        return self.state.preview

    @property
    def frame(self) -> PreviewFrame | None:
        """The applied frame: what the canvas shows when Before is not held."""
        return self.state.frame

    @property
    def image(self) -> np.ndarray | None:
        """The photo."""
        return None if self.state.subject is None else self.state.subject.image

    @property
    def shape(self) -> np.ndarray | None:
        """The photo's landmarks."""
        return None if self.state.subject is None else self.state.subject.shape

    def set_subject(self, image: np.ndarray, shape: np.ndarray, *, source: str = NEUTRAL, name: str = "",
                    folder: str | Path | None = None) -> None:
        """Synthesise on ``image`` whose face has landmarks ``shape`` showing expression ``source`` (``name`` and
        ``folder``: the photo's file name and folder, for exports and file dialogs)."""
        self.state.set_subject(image, shape, source=source, name=name, folder=folder)

    def open_photo(self, photo: str | Path, landmarks: str | Path | None = None, *, source: str = AUTO) -> None:
        """Open a photo with its landmarks: ``landmarks``, else a ``.pts`` beside it, else an ASM fit; the
        expression it shows is recognised (pre-selected, with its confidence) unless ``source`` names one."""
        from engine.files.imageio import read_image
        from engine.shapes.scheme import load_scheme
        from engine.shapes.shapes_io import load_shape

        photo = Path(photo)
        image = read_image(photo)
        scheme = load_scheme(self._scheme_name())
        lm = Path(landmarks) if landmarks else photo.with_suffix(".pts")
        if landmarks or lm.exists():
            shape, _ = load_shape(lm, scheme)
        else:
            from engine.fitting.asm_fitting import fit_face

            shape = fit_face(image, self.asm_provider() if self.asm_provider is not None else None).shape
        self.set_subject(image, shape, source=source, name=photo.name, folder=photo.parent)

    def set_model(self, model: Any) -> None:
        """Synthesise with expression ``model`` from now on (e.g. one trained from the dataset); an open photo
        is shown again with it (MienError, and the model in use kept, if it cannot synthesise on it)."""
        self.state.set_model(model)

    def _scheme_name(self) -> str:
        if self.state.model is not None:
            return self.state.model.scheme
        from engine.constants import DEFAULT_SCHEME

        return DEFAULT_SCHEME

    # -- controls (delegated to the state) ------------------------------------------------------------------
    def params(self) -> SynthesisParams:
        """The controls' current state."""
        return self.state.params

    def set_strengths(self, strengths: Mapping[str, float], master: float | None = None) -> None:
        """Set strengths (and the master strength); the sliders follow."""
        self.state.set_strengths(strengths, master)

    def reset_strengths(self) -> None:
        """All expression sliders (the copied expression's too) to 0, master and the region factors to 1."""
        self.state.reset_strengths()

    def request_preview(self) -> None:
        """Ask the worker for a frame of the current controls (returns at once), rendered at the resolution the
        canvas shows: only the visible part of the photo, never finer than the photo itself."""
        if self.state.preview is not None:
            self.worker.submit(SynthesisRequest(self.state.preview, self.state.params, self.preview_view()))

    def preview_view(self):
        """The :class:`engine.warping.synthesis.View` the canvas shows (None: the whole photo at full resolution)."""
        from engine.warping.synthesis import View

        if self.image is None or self.canvas.width() < 2 or self.canvas.height() < 2:
            return None
        h, w = self.image.shape[:2]
        region, s = self.canvas.visible_region((w, h))
        if s >= 1.0 and region == (0, 0, w, h):
            return None
        return View(region, min(s, 1.0))

    def _on_view_changed(self) -> None:
        """The canvas shows another part or scale: a frame for it (only when the current one does not fit)."""
        if self.state.preview is None or self.frame is None:
            return
        if self.preview_view() != self.frame.result.view:
            self.request_preview()

    def wait_for_preview(self, timeout_ms: int = 30000) -> PreviewFrame | None:
        """Process events until the frame for the latest request is shown (tests, screenshots)."""
        self.worker.wait_delivered(timeout_ms)
        return self.frame

    def prepare_screenshot(self) -> None:
        """Main-window hook before a screenshot: show the latest frame."""
        self.wait_for_preview()

    # -- frames -----------------------------------------------------------------------------------------------
    def _on_frame(self, seq: int, request: SynthesisRequest, frame: PreviewFrame) -> None:
        self.state.apply(frame)

    def _on_failed(self, seq: int, request: SynthesisRequest, message: str) -> None:
        self.state.fail(message)

    def _paint_frame(self, frame: PreviewFrame) -> None:
        """Put the frame on the canvas (a view is a part of the photo at the resolution shown)."""
        v = frame.result.view
        if v is None:
            self.canvas.set_image(frame.qimage)
        else:
            h, w = self.image.shape[:2]
            self.canvas.set_image(frame.qimage, v.region, (w, h))

    def _show_frame(self, frame: PreviewFrame) -> None:
        if not self._before:
            self._paint_frame(frame)
        self.applied_label.setText(self.applied_text())
        self.status.setText(f"preview {1000 * frame.seconds:.1f} ms")
        self._update_overlays()
        self.frameShown.emit(frame)

    def applied_text(self) -> str:
        """What the frame shows when it is not what was asked (empty when it is)."""
        frame, move = self.state.frame, self.state.movement()
        if frame is None or move is None:
            return ""
        lines = []
        if frame.foldover:
            lines.append(f"⚠ The warp shown folds over (min Jacobian {frame.result.warp.final_min_jacobian:.2f}). "
                         "Lower the strengths or try another kernel.")
        if move.damping < 1:
            lines.append(f"Shown damped to {100 * move.damping:.0f}% of the asked movement: the largest landmark "
                         f"move is {move.applied_px:.1f} px of {move.asked_px:.1f} px asked (more strength may "
                         "show less).")
        elif move.differs:
            from engine.shapes.scheme import load_scheme

            names = load_scheme(self.preview.model.scheme).names if self.preview is not None else ()
            where = f" ({names[move.worst]})" if move.worst < len(names) else ""
            regions = ", ".join(f"{k} {100 * v:.0f}%" for k, v in move.short_regions()[:3])
            lines.append(f"Shown differs from the asked blend by up to {move.deviation_px:.1f} px{where}"
                         + (f"; delivered: {regions}" if regions else "") + ".")
        if move.differs and self.landmarks_box.isChecked():
            lines.append("White dots: the asked landmarks.")
        return "\n".join(lines)

    def set_before(self, on: bool) -> None:
        """Show the original photo (True) or the synthesised preview (False)."""
        self._before = bool(on)
        if self._original is None:
            return
        if self._before or self.frame is None:
            self.canvas.set_image(self._original)
        else:
            self._paint_frame(self.frame)
        self.canvas.message = "before" if self._before else ""
        self._update_overlays()

    def keyPressEvent(self, event) -> None:  # noqa: N802 (Qt override)
        if event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self.set_before(True)
            return
        super().keyPressEvent(event)

    def keyReleaseEvent(self, event) -> None:  # noqa: N802
        if event.key() == Qt.Key.Key_Space and not event.isAutoRepeat():
            self.set_before(False)
            return
        super().keyReleaseEvent(event)

    def _update_overlays(self) -> None:
        if self.shape is None:
            return
        before = self._before or self.frame is None
        shown = self.shape if before else self._applied_target()
        landmarks = asked = None
        if self.landmarks_box.isChecked():
            landmarks = Overlay(points=shown, radius=2.5, colour=APPLIED)
            move = None if before else self.state.movement()
            if move is not None and move.differs:  # where the frame shows less: the asked points, joined to it
                req = np.asarray(self.frame.result.requested_shape)
                asked = Overlay(points=req, radius=2.0, colour=ASKED,
                                polylines=[np.array([a, b]) for a, b in zip(shown, req)], line_colour=ASKED,
                                line_width=1.0)
        self.canvas.set_overlay("landmarks", None)  # drawn in insertion order: the applied points over the asked
        self.canvas.set_overlay("asked", asked)
        self.canvas.set_overlay("landmarks", landmarks)
        grid = None
        if self.grid_box.isChecked() and self.frame is not None:
            grid = Overlay(polylines=self._grid_lines(None if before else self._applied_target()),
                           line_colour=QColor(80, 220, 255, 170), line_width=1.0)
        self.canvas.set_overlay("grid", grid)

    def _update_zoom(self) -> None:
        if self.shape is None or not self.zoom_box.isChecked():
            self.canvas.set_focus_rect(None)
            return
        self.canvas.set_focus_rect(face_rect(self.shape, self.image.shape))

    def _applied_target(self) -> np.ndarray:
        """The target the shown frame's warp really applied (what the photo shows)."""
        return self.frame.result.target_shape

    def _grid_lines(self, target: np.ndarray | None) -> list[np.ndarray]:
        """A regular grid over the face, carried to where the warp moves it (``target`` None: undeformed)."""
        lo = self.shape.min(axis=0)
        hi = self.shape.max(axis=0)
        pad = 0.25 * (hi - lo)
        lo, hi = lo - pad, hi + pad
        xs = np.linspace(lo[0], hi[0], GRID_LINES)
        ys = np.linspace(lo[1], hi[1], GRID_LINES)
        ts = np.linspace(0.0, 1.0, GRID_SAMPLES)
        lines = [np.column_stack([np.full_like(ts, x), lo[1] + ts * (hi[1] - lo[1])]) for x in xs]
        lines += [np.column_stack([lo[0] + ts * (hi[0] - lo[0]), np.full_like(ts, y)]) for y in ys]
        if target is None:
            return lines
        # The engine's forward map source → target (the warp's own anchors, kernel scale and frame): rebuilding it
        # here with one face ring instead of the warp's rings drew the grid up to 3 px off on a 12 px smile.
        kernel = self.frame.params.kernel
        if self._grid_warper is None or self._grid_warper[0] != (id(self.image), kernel):
            from engine.warping.warp import Warper

            self._grid_warper = ((id(self.image), kernel), Warper(self.image, self.shape, kernel=kernel,
                                                                  precompute=False))
        flat = self._grid_warper[1].forward(target)(np.concatenate(lines))
        return list(flat.reshape(len(lines), GRID_SAMPLES, 2))

    # -- export -----------------------------------------------------------------------------------------------
    def export_image(self, path: str | Path, *, dialog: bool = False):
        """Write the full-resolution result of the current controls (exact warp); returns the engine result. With
        ``dialog``, it renders off the GUI thread under a progress dialog (and still returns when written)."""
        return self._export("image", path, dialog)

    def export_landmarks(self, path: str | Path, *, dialog: bool = False) -> np.ndarray:
        """Write the landmarks of the exported image (.pts / .ljson / .csv): the target its exact warp applies."""
        return self._export("landmarks", path, dialog)

    def export_animation(self, path: str | Path, n_frames: int = 24, fps: float = 12, *, dialog: bool = True) -> int:
        """Write the source → target animation (GIF/MP4), off the GUI thread under a progress dialog unless
        ``dialog`` is False; returns the number of frames."""
        return self._export("animation", path, dialog, n_frames=n_frames, fps=fps)

    def _export_job(self, kind: str, path: str | Path, n_frames: int = 24, fps: float = 12):
        """``job(progress)`` writing ``kind`` to ``path`` for the current controls. It works on a snapshot (photo,
        shape, controls, model, its own engine session), so it is safe on a worker thread while previews run."""
        from gui.export import export_animation, export_image, export_landmarks, render_final

        if self.preview is None:
            raise MienError("nothing to export: open a photo first")
        image, shape, params, model = self.image, self.shape, self.params(), self.preview.model

        def job(progress=None):
            if kind == "image":
                return export_image(path, image, shape, params, model)
            if kind == "landmarks":
                from engine.shapes.scheme import load_scheme

                # The target the exact warp really applies, so the landmarks match the exported image.
                target = render_final(image, shape, params, model).target_shape
                export_landmarks(path, target, load_scheme(model.scheme))
                return target
            return export_animation(path, SynthesisPreview(image, shape, model), params, n_frames=n_frames, fps=fps,
                                    progress=progress)

        return job

    def _export(self, kind: str, path: str | Path, dialog: bool, **options):
        job = self._export_job(kind, path, **options)
        if not dialog:
            return job()
        from gui.tasks import TaskCancelled, run_task

        task = run_task(self, EXPORT_TITLES[kind], job)
        task.wait_done()
        if task.error == "cancelled":
            raise TaskCancelled(f"{EXPORT_TITLES[kind]}: cancelled; nothing written")
        if task.error:
            raise MienError(task.error)
        return task.result

    def _start_dir(self) -> str:
        """Where file dialogs start: the open photo's folder (else the current one)."""
        subject = self.state.subject
        return str(subject.folder) if subject is not None and subject.folder is not None else self.start_dir

    # -- copying an expression from another face ------------------------------------------------------------
    def copy_expression_from(self, path: str | Path, *, wait: bool = False):
        """Copy the expression of a photo (its landmarks beside it, else an ASM fit) or landmark file onto the open
        photo at strength 1: read off the GUI thread under a progress dialog; the state gets it when read (a
        failure is said in the box and the status line). Returns the task (``wait``: once it has ended)."""
        from engine.expressions.targets import Reference
        from gui.tasks import run_task

        if self.state.subject is None:
            raise MienError("open a photo first: the expression is copied onto it")
        path = Path(path)
        model = self.state.reference_model()
        asm = self.asm_provider() if self.asm_provider is not None else None

        def job(progress):
            progress(0, 1, f"reading {path.name}")
            return Reference.from_file(model, path, asm=asm)

        def done(reference) -> None:
            if self.state.reference_model() is not model:  # another model arrived meanwhile: read it again
                self.status.setText(f"{path.name}: the expression model changed meanwhile; copy it again")
                return
            self.state.set_like(reference, 1.0)
            self.status.setText(f"copying the expression of {path.name}")

        def failed(message: str) -> None:
            if message != "cancelled":
                self.like_label.setText(f"{path.name}: {message}")
            self.status.setText(f"could not copy the expression of {path.name}: {message}")

        self._copy_task = run_task(self, "Reading the reference face", job, done, failed)
        if wait:
            self._copy_task.wait_done()
        return self._copy_task

    def copy_expression_dialog(self) -> None:
        """"Copy expression from photo…": pick the reference (a photo or a landmark file)."""
        if self.state.subject is None:
            self.status.setText("open a photo first: the expression is copied onto it")
            return
        path, _ = QFileDialog.getOpenFileName(
            self, "Copy expression from photo", self._start_dir(),
            "Photos and landmarks (*.png *.jpg *.jpeg *.bmp *.tif *.tiff *.webp *.pts *.ljson *.csv);;All files (*)")
        if path:
            self.copy_expression_from(path)

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", self._start_dir(),
                                              "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff)")
        if not path:
            return
        try:
            self.open_photo(path)  # a new photo: its expression recognised again
        except MienError as exc:
            QMessageBox.warning(self, "Open photo", str(exc))

    def default_export_name(self, suffix: str) -> str:
        """A file name saying what is exported, e.g. ``astronaut-happy0.80-surprise0.40.png``."""
        subject = self.state.subject
        stem = Path(subject.name if subject is not None else "").stem or "face"
        p = self.params()
        parts = [f"{n}{s:.2f}" for n, s in p.targets().items() if s > 0]
        if p.like is not None and p.request().like_strength > 0:
            parts.append(f"like-{Path(p.like.name).stem or 'reference'}{p.request().like_strength:.2f}")
        parts += [f"{r}{v:.2f}" for r, v in sorted(p.regions.items())]
        blend = "-".join(parts) or "unchanged"
        return f"{stem}-{blend}{suffix}"

    def _export_dialog(self, kind: str, filters: str, suffix: str) -> None:
        from gui.tasks import run_task

        title = EXPORT_TITLES[kind]
        start = Path(self._start_dir()) / self.default_export_name(suffix) if self._start_dir() else \
            Path(self.default_export_name(suffix))
        path, _ = QFileDialog.getSaveFileName(self, title, str(start), filters)
        if path and not Path(path).suffix:
            path += suffix  # a name typed without an extension gets the default format, not an error
        if not path:
            return
        try:
            job = self._export_job(kind, path)
        except MienError as exc:
            QMessageBox.warning(self, title, str(exc))
            return
        self._task = run_task(self, title, job, lambda _result: self.status.setText(f"wrote {path}"),
                              lambda message: self._export_failed(title, message))

    def _export_failed(self, title: str, message: str) -> None:
        if message == "cancelled":
            self.status.setText(f"{title}: cancelled, nothing written")
        else:
            self.status.setText(f"{title}: {message}")
            QMessageBox.warning(self, title, message)

    def _export_image_dialog(self) -> None:
        self._export_dialog("image", "Images (*.png *.jpg *.jpeg)", ".png")

    def _export_landmarks_dialog(self) -> None:
        self._export_dialog("landmarks", "Landmarks (*.pts *.ljson *.csv)", ".pts")

    def _export_animation_dialog(self) -> None:
        self._export_dialog("animation", "Animation (*.gif *.webm *.mp4)", ".gif")

    def shutdown(self) -> None:
        """Stop the background previews (the window is closing)."""
        self.worker.close()

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(event)
