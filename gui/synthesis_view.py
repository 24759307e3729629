"""Live synthesis view: strength sliders per base expression, master strength, source, mode, kernel; preview follows.

Every control change submits the current :class:`~gui.preview.PreviewParams` to a :class:`~gui.preview.PreviewWorker`
(warp off the GUI thread, latest request wins); frames come back on the GUI thread and are painted by a
:class:`~gui.preview.PhotoView`. Hold Space (or the "Before" button) to see the original photo.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PySide6.QtCore import QEvent, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QMessageBox, QPushButton, QSlider, QVBoxLayout, QWidget)

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, MAX_STRENGTH, NEUTRAL, SYNTHESIS_MODES
from engine.errors import MienError
from gui.preview import (Overlay, PhotoView, PreviewFrame, PreviewParams, PreviewWorker, SynthesisPreview, face_rect,
                         lay_out_with_panel, qimage_from_array)

VIEW_NAME = "Synthesis"
#: Slider ticks per unit of strength (sliders are integers).
TICKS = 100
GRID_LINES = 12  # deformation grid: lines across the face box each way
GRID_SAMPLES = 40  # points per grid line



def _kernel_names() -> tuple[str, ...]:
    from engine.rbf import KERNELS

    return tuple(KERNELS)


class SynthesisView(QWidget):
    """The photo with its live preview and the synthesis controls."""

    frameShown = Signal(object)  # the PreviewFrame just painted

    def __init__(self, parent: QWidget | None = None, *, model: Any = None) -> None:
        super().__init__(parent)
        self._model = model
        self.asm_provider = None  # () -> ASM for photos without landmarks (the main window's); None: the bundled one
        self.preview: SynthesisPreview | None = None
        self.worker: PreviewWorker | None = None
        self.frame: PreviewFrame | None = None
        self.image: np.ndarray | None = None
        self.shape: np.ndarray | None = None
        self._original = None  # QImage of the photo
        self._grid_warper = None  # ((id(image), kernel), engine Warper) for the deformation-grid overlay
        self._subject_name = ""  # file name of the photo shown
        self._before = False
        self._shown_seq = 0
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)

        self.canvas = PhotoView(self)
        self.canvas.setFocusProxy(self)
        self.canvas.message = "open a photo with landmarks (or fit them in the Inspector)"

        # -- controls ---------------------------------------------------------------------------------------------
        self.open_button = QPushButton("Open photo…", self)
        self.open_button.setToolTip("a photo; its landmarks from NAME.pts beside it, else an ASM fit")
        self.source_box = QComboBox(self)
        self.source_box.addItems(list(EXPRESSIONS))
        self.source_box.setToolTip("the expression the photo shows")
        self.mode_box = QComboBox(self)
        self.mode_box.addItems(list(SYNTHESIS_MODES))
        self.mode_box.setToolTip("transfer: move the face by the model's expression change; paper: Yu & Li's rebuild")
        self.kernel_box = QComboBox(self)
        self.kernel_box.addItems(list(_kernel_names()))
        self.kernel_box.setToolTip("radial basis function of the warp")
        form = QFormLayout()
        form.addRow("Photo shows", self.source_box)
        form.addRow("Mode", self.mode_box)
        form.addRow("Kernel", self.kernel_box)

        self.sliders: dict[str, QSlider] = {}
        self._value_labels: dict[str, QLabel] = {}
        grid = QGridLayout()
        for row, name in enumerate(BASE_EXPRESSIONS):
            self.sliders[name] = self._slider(grid, row, name, 0)
        self.master = self._slider(grid, len(BASE_EXPRESSIONS), "master", TICKS)
        self.master.setToolTip("multiplies every strength (capped at the maximum strength)")
        strengths = QGroupBox("Strengths (0 neutral · 0.5 moderate · 1 extreme · 1.5)", self)
        strengths.setLayout(grid)

        self.zoom_box = QCheckBox("Zoom to face", self)
        self.zoom_box.setChecked(True)
        self.landmarks_box = QCheckBox("Landmarks", self)
        self.grid_box = QCheckBox("Deformation grid", self)
        self.before_button = QPushButton("Before (hold Space)", self)
        self.reset_button = QPushButton("Reset strengths", self)
        self.foldover_label = QLabel("", self)
        self.foldover_label.setWordWrap(True)
        self.foldover_label.setStyleSheet("color: #b00020; font-weight: bold;")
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
        side.addWidget(strengths)
        side.addLayout(overlays)
        buttons = QHBoxLayout()
        buttons.addWidget(self.before_button)
        buttons.addWidget(self.reset_button)
        side.addLayout(buttons)
        side.addWidget(self.foldover_label)
        side.addStretch(1)
        side.addLayout(exports)
        side.addWidget(self.status)
        lay_out_with_panel(self, self.canvas, side, width=380)

        for box in (self.source_box, self.mode_box, self.kernel_box):
            box.currentIndexChanged.connect(self.request_preview)
        self.zoom_box.toggled.connect(self._update_zoom)
        self.landmarks_box.toggled.connect(self._update_overlays)
        self.grid_box.toggled.connect(self._update_overlays)
        self.before_button.pressed.connect(lambda: self.set_before(True))
        self.before_button.released.connect(lambda: self.set_before(False))
        self.reset_button.clicked.connect(self.reset_strengths)
        self.open_button.clicked.connect(self._open_dialog)
        self.export_image_button.clicked.connect(self._export_image_dialog)
        self.export_landmarks_button.clicked.connect(self._export_landmarks_dialog)
        self.export_animation_button.clicked.connect(self._export_animation_dialog)
        self._set_enabled(False)
        for w in self.findChildren(QWidget):  # Space means "before" wherever the focus is (not "press this button")
            w.installEventFilter(self)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt override)
        if event.type() in (QEvent.Type.KeyPress, QEvent.Type.KeyRelease) and event.key() == Qt.Key.Key_Space:
            if not event.isAutoRepeat():
                self.set_before(event.type() == QEvent.Type.KeyPress)
            return True
        return super().eventFilter(obj, event)

    def _slider(self, grid: QGridLayout, row: int, name: str, value: int) -> QSlider:
        s = QSlider(Qt.Orientation.Horizontal, self)
        s.setRange(0, int(MAX_STRENGTH * TICKS))
        s.setSingleStep(5)
        s.setPageStep(TICKS // 4)
        s.setTickInterval(TICKS // 2)
        s.setTickPosition(QSlider.TickPosition.TicksBelow)
        s.setValue(value)
        label = QLabel(f"{value / TICKS:.2f}", self)
        label.setMinimumWidth(36)
        s.valueChanged.connect(lambda v, lab=label: lab.setText(f"{v / TICKS:.2f}"))
        s.valueChanged.connect(self.request_preview)
        grid.addWidget(QLabel(name, self), row, 0)
        grid.addWidget(s, row, 1)
        grid.addWidget(label, row, 2)
        self._value_labels[name] = label
        return s

    def _set_enabled(self, on: bool) -> None:
        for w in (*self.sliders.values(), self.master, self.source_box, self.mode_box, self.kernel_box,
                  self.before_button, self.export_image_button, self.export_landmarks_button,
                  self.export_animation_button):
            w.setEnabled(on)

    # -- subject ----------------------------------------------------------------------------------------------
    def set_subject(self, image: np.ndarray, shape: np.ndarray, *, source: str = NEUTRAL, name: str = "") -> None:
        """Synthesise on ``image`` whose face has landmarks ``shape`` showing expression ``source``."""
        preview = SynthesisPreview(image, shape, self._model)
        preview.session(PreviewParams(source=source, mode=self.mode_box.currentText(),
                                      kernel=self.kernel_box.currentText()))  # validates now, not on the worker
        if self.worker is not None:
            self.worker.close()
        # A new worker numbers its frames from 1 again: keeping the old count dropped every frame of a second
        # photo until its count caught up (the view went on showing the unwarped photo while sliders moved).
        self._shown_seq = 0
        self.preview, self.image, self.shape = preview, image, preview.shape
        self.worker = PreviewWorker(preview.render, self, name="synthesis-preview")
        self.worker.frameReady.connect(self._on_frame)
        self.worker.failed.connect(self._on_failed)
        self._original = qimage_from_array(image)
        self._subject_name = name
        self.frame = None
        self._grid_warper = None
        self.canvas.message = ""
        self.canvas.set_image(self._original)
        self._update_zoom()
        self.source_box.blockSignals(True)
        self.source_box.setCurrentText(source)
        self.source_box.blockSignals(False)
        self._set_enabled(True)
        self.request_preview()

    def open_photo(self, photo: str | Path, landmarks: str | Path | None = None, *, source: str = NEUTRAL) -> None:
        """Open a photo with its landmarks: ``landmarks``, else a ``.pts`` beside it, else an ASM fit."""
        from engine.imageio import read_image
        from engine.scheme import load_scheme
        from engine.shapes_io import load_shape

        photo = Path(photo)
        image = read_image(photo)
        scheme = load_scheme(self._scheme_name())
        lm = Path(landmarks) if landmarks else photo.with_suffix(".pts")
        if landmarks or lm.exists():
            shape, _ = load_shape(lm, scheme)
        else:
            from engine.asm_fitting import fit_face

            shape = fit_face(image, self.asm_provider() if self.asm_provider is not None else None).shape
        self.set_subject(image, shape, source=source, name=photo.name)

    def set_model(self, model: Any) -> None:
        """Synthesise with expression ``model`` from now on (e.g. one trained from the dataset); an open photo
        is shown again with it."""
        previous, self._model = self._model, model
        if self.image is not None:
            try:
                self.set_subject(self.image, self.shape, source=self.source_box.currentText(),
                                 name=self._subject_name)
            except MienError:
                self._model = previous  # keep synthesising with the model that works on this photo
                raise

    def _scheme_name(self) -> str:
        if self._model is not None:
            return self._model.scheme
        from engine.constants import DEFAULT_SCHEME

        return DEFAULT_SCHEME

    # -- controls ---------------------------------------------------------------------------------------------
    def params(self) -> PreviewParams:
        """The controls' current state."""
        return PreviewParams({n: s.value() / TICKS for n, s in self.sliders.items()}, self.master.value() / TICKS,
                             self.source_box.currentText(), self.mode_box.currentText(), self.kernel_box.currentText())

    def set_strengths(self, strengths: Mapping[str, float], master: float | None = None) -> None:
        """Move the sliders (as a user would; one preview request per moved slider, coalesced by the worker)."""
        for name, s in strengths.items():
            if name not in self.sliders:
                raise MienError(f"unknown expression {name!r}; expected one of: {', '.join(BASE_EXPRESSIONS)}")
            self.sliders[name].setValue(int(round(float(s) * TICKS)))
        if master is not None:
            self.master.setValue(int(round(float(master) * TICKS)))

    def reset_strengths(self) -> None:
        """All expression sliders to 0, master to 1."""
        self.set_strengths({n: 0.0 for n in self.sliders}, master=1.0)

    def request_preview(self) -> None:
        """Ask the worker for a frame of the current controls (returns at once)."""
        if self.worker is not None:
            self.worker.submit(self.params())

    def wait_for_preview(self, timeout_ms: int = 10000) -> PreviewFrame | None:
        """Process events until the frame for the latest request is shown (tests, screenshots)."""
        if self.worker is not None:
            self.worker.wait_delivered(timeout_ms)
        return self.frame

    def prepare_screenshot(self) -> None:
        """Main-window hook before a screenshot: show the latest frame."""
        self.wait_for_preview()

    # -- frames -----------------------------------------------------------------------------------------------
    def _on_frame(self, seq: int, params: PreviewParams, frame: PreviewFrame) -> None:
        if seq < self._shown_seq or self.sender() not in (None, self.worker):  # late frame of a previous photo
            return
        self._shown_seq = seq
        self.frame = frame
        if not self._before:
            self.canvas.set_image(frame.qimage)
        w = frame.result.warp
        # Say when the face shown is not the blend asked for: the warp damps a folding target towards the source.
        damped = f"shown damped to {100 * w.damping:.0f}% of its movement" if w.damping < 1 else ""
        if frame.foldover:
            self.foldover_label.setText(f"⚠ This blend folds the warp over ({100 * w.foldover_fraction:.1f}% of the "
                                        f"face, min Jacobian {w.min_jacobian:.2f})" + (f"; {damped}" if damped else "")
                                        + ". Lower the strengths or try another kernel.")
        elif damped:
            self.foldover_label.setText(f"⚠ {damped[0].upper()}{damped[1:]} to keep the warp from folding.")
        else:
            self.foldover_label.setText("")
        self.status.setText(f"preview {1000 * frame.seconds:.1f} ms")
        self._update_overlays()
        self.frameShown.emit(frame)

    def _on_failed(self, seq: int, params: PreviewParams, message: str) -> None:
        if self.sender() not in (None, self.worker):
            return
        self._shown_seq = max(self._shown_seq, seq)
        self.status.setText(f"preview failed: {message}")

    def set_before(self, on: bool) -> None:
        """Show the original photo (True) or the synthesised preview (False)."""
        self._before = bool(on)
        if self._original is None:
            return
        if self._before or self.frame is None:
            self.canvas.set_image(self._original)
        else:
            self.canvas.set_image(self.frame.qimage)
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
        self.canvas.set_overlay("landmarks", Overlay(points=shown, radius=2.5, colour=QColor(255, 210, 60))
                                if self.landmarks_box.isChecked() else None)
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
        """The target the shown frame's warp really applied (damped towards the source if it would fold)."""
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
        kernel = self.params().kernel
        if self._grid_warper is None or self._grid_warper[0] != (id(self.image), kernel):
            from engine.warp import Warper

            self._grid_warper = ((id(self.image), kernel), Warper(self.image, self.shape, kernel=kernel,
                                                                  precompute=False))
        flat = self._grid_warper[1].forward(target)(np.concatenate(lines))
        return list(flat.reshape(len(lines), GRID_SAMPLES, 2))

    # -- export -----------------------------------------------------------------------------------------------
    def export_image(self, path: str | Path):
        """Write the full-resolution result of the current controls (exact warp)."""
        from gui.export import export_image

        return export_image(path, self.image, self.shape, self.params(), self.preview.model)

    def export_landmarks(self, path: str | Path) -> np.ndarray:
        """Write the landmarks of the exported image (.pts / .ljson / .csv): the target its exact warp applies."""
        from engine.scheme import load_scheme
        from gui.export import export_landmarks

        # The target the exact warp really applies (damped towards the source where the blend would fold), so the
        # landmarks match the exported image: the raw target was up to 20 px off it on happy + surprise at 1.5.
        params = self.params()
        target = self.preview.session(params).render(params.targets(), exact=True).target_shape
        export_landmarks(path, target, load_scheme(self.preview.model.scheme))
        return target

    def export_animation(self, path: str | Path, n_frames: int = 24, fps: float = 12, *, dialog: bool = True) -> int:
        """Write the source → target animation (GIF/MP4), with a progress dialog unless ``dialog`` is False."""
        from gui.export import export_animation, run_with_progress

        def job(progress=None):
            return export_animation(path, self.preview, self.params(), n_frames=n_frames, fps=fps, progress=progress)

        return run_with_progress(self, "Exporting animation", job) if dialog else job()

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", "", "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff)")
        if not path:
            return
        try:
            self.open_photo(path, source=self.source_box.currentText())
        except MienError as exc:
            QMessageBox.warning(self, "Open photo", str(exc))

    def default_export_name(self, suffix: str) -> str:
        """A file name saying what is exported, e.g. ``astronaut-happy0.80-surprise0.40.png``."""
        stem = Path(self._subject_name).stem or "face"
        blend = "-".join(f"{n}{s:.2f}" for n, s in self.params().targets().items() if s > 0) or "unchanged"
        return f"{stem}-{blend}{suffix}"

    def _export_dialog(self, title: str, filters: str, action, suffix: str) -> None:
        path, _ = QFileDialog.getSaveFileName(self, title, self.default_export_name(suffix), filters)
        if path and not Path(path).suffix:
            path += suffix  # a name typed without an extension gets the default format, not an error
        if not path:
            return
        try:
            action(path)
        except MienError as exc:
            QMessageBox.warning(self, title, str(exc))
        else:
            self.status.setText(f"wrote {path}")

    def _export_image_dialog(self) -> None:
        self._export_dialog("Export image", "Images (*.png *.jpg *.jpeg)", self.export_image, ".png")

    def _export_landmarks_dialog(self) -> None:
        self._export_dialog("Export landmarks", "Landmarks (*.pts *.ljson *.csv)", self.export_landmarks, ".pts")

    def _export_animation_dialog(self) -> None:
        self._export_dialog("Export animation", "Animation (*.gif *.mp4)", self.export_animation, ".gif")

    def closeEvent(self, event) -> None:  # noqa: N802
        if self.worker is not None:
            self.worker.close()
        super().closeEvent(event)


# -- `mien gui` plugin: --synth PHOTO --expression happy=0.8 [--landmarks FILE] -------------------------------------

def _blend(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        name, sep, value = part.strip().partition("=")
        try:
            strength = float(value) if sep else 1.0
        except ValueError:
            raise argparse.ArgumentTypeError(f"--expression {text!r}: {value!r} is not a number") from None
        if name not in BASE_EXPRESSIONS:
            raise argparse.ArgumentTypeError(
                f"--expression {text!r}: unknown {name!r}; expected one of: {', '.join(BASE_EXPRESSIONS)}")
        if not 0 <= strength <= MAX_STRENGTH:
            raise argparse.ArgumentTypeError(f"--expression {text!r}: strength outside 0 … {MAX_STRENGTH}")
        out[name] = strength
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``mien gui`` options of the synthesis view."""
    g = p.add_argument_group("synthesis view")
    g.add_argument("--synth", type=Path, metavar="PHOTO", help="open PHOTO in the synthesis view")
    g.add_argument("--landmarks", type=Path, metavar="FILE",
                   help="landmarks of the --synth photo (default: PHOTO.pts beside it, else an ASM fit)")
    g.add_argument("--expression", type=_blend, action="append", metavar="NAME=S[,NAME=S…]",
                   help="strengths to set, e.g. happy=0.8 or happy=0.6,surprise=0.4 (repeatable)")
    g.add_argument("--source", default=NEUTRAL, choices=EXPRESSIONS, metavar="EXPR",
                   help="expression the --synth photo shows (default neutral)")
    g.add_argument("--before", action="store_true", help="with --screenshot: show the original (before) photo")
    g.add_argument("--overlay", choices=("landmarks", "grid", "both"), help="overlays to switch on")
    g.add_argument("--expression-model", type=Path, metavar="FILE",
                   help="expression model to use (default: the bundled resources/models/expressions-face78.npz)")


def install(window, args: argparse.Namespace) -> SynthesisView:
    """Add the synthesis view to ``window`` and act on ``--synth``/``--expression``."""
    model = None
    if getattr(args, "expression_model", None):
        from engine.expression import ExpressionModel

        model = ExpressionModel.load(args.expression_model)
    view = SynthesisView(window, model=model)
    window.add_view(VIEW_NAME, view)
    view.asm_provider = window.asm  # photos without landmarks are fitted with the dataset's ASM, if trained
    if model is None:  # no --expression-model: follow the models the main window trains or loads with a dataset

        def use_models(models: dict) -> None:
            if "expression" in models and models["expression"] is not view._model:
                try:
                    view.set_model(models["expression"])
                except MienError as exc:
                    view.status.setText(f"the dataset's expression model does not fit this photo: {exc}")

        window.models_changed.connect(use_models)
        use_models(window.models)  # a dataset opened before this view was added
    if "Inspector" in window.view_names():  # the fit inspector hands its fits over
        def from_inspector(image, shape, name):
            try:
                view.set_subject(image, shape, name=name)
            except MienError as exc:
                view.status.setText(f"cannot synthesise on this fit: {exc}")
            window.show_view(VIEW_NAME)

        window.view("Inspector").synthesiseRequested.connect(from_inspector)
    if getattr(args, "synth", None):
        view.open_photo(args.synth, args.landmarks, source=args.source)
        for blend in args.expression or []:
            view.set_strengths(blend)
        if args.overlay in ("landmarks", "both"):
            view.landmarks_box.setChecked(True)
        if args.overlay in ("grid", "both"):
            view.grid_box.setChecked(True)
        view.wait_for_preview()
        if args.before:
            view.set_before(True)
        window.show_view(VIEW_NAME)
    return view
