"""Fit inspector: the ASM fit over a photo, coloured by quality; replay of the search; fit vs manual; correction.

Open a photo: the face detection box, then the fit (each point coloured by its profile quality, green good → red
poor). The replay slider steps through ``FitResult.history`` level by level, iteration by iteration. Where a manual
labelling lies beside the photo (``NAME.pts``), the view shows fit vs manual: error vectors, per-point error and the
NME. Drag any point to correct it: on release the rest is re-fitted with every dragged point pinned (off the GUI
thread). "Accept" writes the shape beside the photo as its labelling (atomically).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PySide6.QtCore import QElapsedTimer, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QHBoxLayout, QLabel, QMessageBox, QPushButton,
                               QSlider, QVBoxLayout, QWidget)

from engine.errors import MienError
from gui.hit_test import pick_point
from gui.preview import Overlay, PhotoView, PreviewWorker, face_rect, lay_out_with_panel, qimage_from_array

VIEW_NAME = "Inspector"
EXPLORER_VIEW_NAME = "Shape model"
GOOD, POOR = QColor(40, 220, 90), QColor(240, 50, 40)
PINNED = QColor(255, 255, 255)
MANUAL = QColor(60, 200, 255)
ERROR_VECTOR = QColor(255, 90, 200, 190)  # fit point → manual point
CONTOUR = QColor(255, 255, 255, 110)


@dataclass(frozen=True)
class FitRequest:
    """One ASM fit to run off the GUI thread."""

    image: np.ndarray
    init: Any  # None (detect), a FaceDetection, a box or an initial shape
    pinned: Mapping[int, tuple[float, float]] | None


def _box(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float, float, float]:
    """The box ``(x, y, w, h)`` spanned by two corners."""
    return min(a[0], b[0]), min(a[1], b[1]), abs(a[0] - b[0]), abs(a[1] - b[1])


def quality_colours(quality: np.ndarray) -> list[QColor]:
    """A colour per point: green (best) → yellow → red (worst), by rank of the profile distance."""
    q = np.asarray(quality, dtype=float)
    rank = np.argsort(np.argsort(q)) / max(len(q) - 1, 1)
    return [QColor.fromHsvF(0.33 * (1.0 - float(r)), 0.9, 0.95) for r in rank]


_LEGEND_REST = ("; ○ white ring = pinned by you; <span style='color:#3cc8ff'>●</span> manual labelling, "
                "<span style='color:#ff5ac8'>—</span> fit → manual")
LEGEND_QUALITY = ("Points: <span style='color:#28dc5a'>●</span> best profile match … "
                  "<span style='color:#f03228'>●</span> worst" + _LEGEND_REST)
LEGEND_ERROR = ("Points: <span style='color:#28dc5a'>●</span> error ≤ 2 % … <span style='color:#f03228'>●</span> "
                "≥ 10 % of the eye-corner distance" + _LEGEND_REST)

#: Error-colour scale: green up to GOOD_NME of the normalising distance, red from POOR_NME on.
GOOD_NME, POOR_NME = 0.02, 0.10


def error_colours(errors: np.ndarray, normaliser: float) -> list[QColor]:
    """A colour per point by its error vs the manual labelling: green ≤ 2 % … red ≥ 10 % of the eye distance
    (grey where the manual point is missing)."""
    share = np.asarray(errors, dtype=float) / normaliser
    t = np.clip((share - GOOD_NME) / (POOR_NME - GOOD_NME), 0.0, 1.0)
    return [QColor(150, 150, 150) if np.isnan(v) else QColor.fromHsvF(0.33 * (1.0 - float(v)), 0.9, 0.95)
            for v in t]


class InspectorView(QWidget):
    """Inspect, replay and correct an ASM fit on one photo."""

    fitShown = Signal(object)  # the FitResult just shown
    synthesiseRequested = Signal(object, object, str)  # image, shape, photo name: "Synthesise with this fit"

    def __init__(self, parent: QWidget | None = None, *, asm: Any = None) -> None:
        super().__init__(parent)
        self._asm = asm
        self.photo: Path | None = None
        self.image: np.ndarray | None = None
        self.fit = None  # engine.asm.FitResult of the last (re)fit
        self.shape: np.ndarray | None = None  # shape shown / to accept (fit, possibly dragged)
        self.pinned: dict[int, tuple[float, float]] = {}
        #: ``(photo, shape) -> note | None``: takes an accepted fit when the photo is a cell of the open dataset
        self.dataset_sink = None
        self.manual: np.ndarray | None = None
        self.comparison = None  # engine.fit_compare.FitComparison
        self.detection = None
        self._drag: int | None = None
        self._box_start: tuple[float, float] | None = None  # dragging a face box (when nothing is fitted)
        self._shown_seq = 0
        self._restart_seq = 0  # fits requested before this one (another photo or box) are stale
        self.worker = PreviewWorker(self._run_fit, self, name="asm-fit")
        self.worker.frameReady.connect(self._on_fit)
        self.worker.failed.connect(self._on_failed)

        self.canvas = PhotoView(self)
        self.canvas.message = "open a photo to fit"
        self.canvas.pressed.connect(self._press)
        self.canvas.dragged.connect(self._move)
        self.canvas.released.connect(self._release)

        self.open_button = QPushButton("Open photo…", self)
        self.refit_button = QPushButton("Fit again", self)
        self.box_button = QPushButton("Draw face box", self)
        self.box_button.setCheckable(True)
        self.box_button.setToolTip("then drag a box around the face: the fit starts over from it")
        self.unpin_button = QPushButton("Unpin all", self)
        self.accept_button = QPushButton("Accept as labelling", self)
        self.synth_button = QPushButton("Synthesise with this fit", self)
        self.synth_button.setToolTip("open the photo and the shape shown here in the Synthesis view")
        self.replay = QSlider(Qt.Orientation.Horizontal, self)
        self.replay.setRange(0, 0)
        self.replay_label = QLabel("", self)
        self.manual_box = QCheckBox("Show manual labelling", self)
        self.manual_box.setChecked(True)
        self.error_colour_box = QCheckBox("Colour points by error vs manual", self)
        self.error_colour_box.setToolTip("instead of by profile quality: green ≤ 2 %, red ≥ 10 % of the "
                                         "outer-eye-corner distance")
        self.box_box = QCheckBox("Show detection box", self)
        self.box_box.setChecked(True)
        self.zoom_box = QCheckBox("Zoom to face", self)
        self.zoom_box.setChecked(True)
        self.info = QLabel("", self)
        self.info.setWordWrap(True)
        self.info.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.legend = QLabel(LEGEND_QUALITY, self)
        self.legend.setWordWrap(True)
        self.status = QLabel("", self)
        self.status.setStyleSheet("color: #555;")
        self.status.setWordWrap(True)

        side = QVBoxLayout()
        row0 = QHBoxLayout()
        row0.addWidget(self.open_button)
        row0.addWidget(self.box_button)
        side.addLayout(row0)
        side.addWidget(QLabel("Replay the search (level · iteration):", self))
        side.addWidget(self.replay)
        side.addWidget(self.replay_label)
        side.addWidget(self.manual_box)
        side.addWidget(self.error_colour_box)
        side.addWidget(self.box_box)
        side.addWidget(self.zoom_box)
        side.addWidget(self.legend)
        side.addWidget(self.info)
        side.addStretch(1)
        side.addWidget(QLabel("Drag a point to correct it; the rest re-fits around it.", self))
        row = QHBoxLayout()
        row.addWidget(self.refit_button)
        row.addWidget(self.unpin_button)
        side.addLayout(row)
        side.addWidget(self.accept_button)
        side.addWidget(self.synth_button)
        side.addWidget(self.status)
        lay_out_with_panel(self, self.canvas, side, width=340)

        self.open_button.clicked.connect(self._open_dialog)
        self.refit_button.clicked.connect(lambda: self.request_fit(self.shape, self.pinned))
        self.unpin_button.clicked.connect(self.unpin_all)
        self.accept_button.clicked.connect(self._accept_clicked)
        self.synth_button.clicked.connect(self.synthesise)
        self.replay.valueChanged.connect(self._redraw)
        self.manual_box.toggled.connect(self._redraw)
        self.error_colour_box.toggled.connect(self._redraw)
        self.box_box.toggled.connect(self._redraw)
        self.zoom_box.toggled.connect(self._zoom)
        self._set_enabled(False)

    def _set_enabled(self, on: bool) -> None:
        for w in (self.refit_button, self.unpin_button, self.accept_button, self.synth_button, self.replay):
            w.setEnabled(on)

    @property
    def asm(self):
        """The active shape model (the bundled default unless one was given)."""
        if self._asm is None:
            from engine.asm import load_default_asm

            self._asm = load_default_asm()
        return self._asm

    def set_asm(self, asm) -> None:
        """Use ``asm`` from now on (e.g. one trained from the dataset); an open photo is fitted again with it."""
        self._asm = asm
        if self.image is None or self.detection is None:
            return
        self.fit, self.shape, self.pinned = None, None, {}
        self._redraw()
        self._restart_seq = self.request_fit(self.detection, None)

    @property
    def scheme(self):
        """The ASM's landmark scheme."""
        from engine.scheme import load_scheme

        return load_scheme(self.asm.scheme)

    # -- opening and fitting -----------------------------------------------------------------------------------
    def open_photo(self, photo: str | Path, image: np.ndarray | None = None) -> None:
        """Show ``photo``, load a manual labelling beside it if any, detect the face and start the fit."""
        from engine.detect import detect_face
        from engine.imageio import read_image
        from engine.shapes_io import load_shape

        self._restart_seq = self.worker.latest + 1  # whatever is in flight belongs to the previous photo
        self.photo = Path(photo)
        self.image = read_image(self.photo) if image is None else image
        self.fit, self.shape, self.comparison, self.pinned = None, None, None, {}
        self.manual = None
        manual_path = self.photo.with_suffix(".pts")
        if manual_path.exists():
            try:
                self.manual, _ = load_shape(manual_path, self.scheme)
            except MienError as exc:
                self.status.setText(f"manual labelling ignored: {exc}")
        self.manual_box.setEnabled(self.manual is not None)
        self.error_colour_box.setEnabled(self.manual is not None)
        self.detection = detect_face(self.image)
        self.canvas.message = ""
        self.canvas.set_image(qimage_from_array(self.image))
        self._zoom()
        self._redraw()
        if self.detection is None:
            self.status.setText("No face found by the detector: drag a box around the face to fit.")
            self.canvas.message = "drag a box around the face"
            self.canvas.update()
            return
        self._restart_seq = self.request_fit(self.detection, None)

    def fit_in_box(self, box: tuple[float, float, float, float]) -> int:
        """Fit starting from a face box ``(x, y, w, h)`` (when the detector found none, or to start over)."""
        from engine.detect import FaceDetection

        self.detection = FaceDetection(tuple(float(v) for v in box))
        self.pinned = {}
        self.fit, self.shape = None, None
        self.canvas.message = ""
        self._redraw()
        self._restart_seq = self.request_fit(np.array(box, dtype=float), None)
        return self._restart_seq

    def request_fit(self, init: Any, pinned: Mapping[int, tuple[float, float]] | None) -> int:
        """Start an ASM fit off the GUI thread (latest request wins); returns its sequence number."""
        self.status.setText("fitting…")
        if isinstance(init, (np.ndarray, list, tuple)):
            init = np.array(init, dtype=float)  # a snapshot: the GUI keeps editing its own copy
        return self.worker.submit(FitRequest(self.image, init, dict(pinned) if pinned else None))

    def _run_fit(self, req: FitRequest):
        """Worker thread: the ASM fit and how long it took."""
        timer = QElapsedTimer()
        timer.start()
        from engine.asm_fitting import AsmFitter
        from engine.detect import FaceDetection

        fitter = AsmFitter(self.asm)
        if isinstance(req.init, FaceDetection):
            result = fitter.fit_from_detection(req.image, req.init)
        elif np.ndim(req.init) == 1:
            result = fitter.fit_from_bb(req.image, req.init)
        else:  # the current shape after a drag or Refit: only the last stage, the pinned points held
            result = fitter.refine(req.image, req.init, pinned=req.pinned)
        return result, timer.elapsed()

    def wait_for_fit(self, timeout_ms: int = 30000):
        """Process events until the latest requested fit is shown (tests, screenshots)."""
        self.worker.wait_delivered(timeout_ms)
        return self.fit

    def prepare_screenshot(self) -> None:
        """Main-window hook before a screenshot: show the finished fit."""
        if self.image is not None:
            self.wait_for_fit()

    def _on_fit(self, seq: int, req: FitRequest, payload) -> None:
        if seq < self._shown_seq or seq < self._restart_seq:
            return
        self._shown_seq = seq
        result, ms = payload
        first = self.fit is None
        self.fit = result
        self.shape = np.array(result.shape, dtype=float)
        if result.detection is not None:
            self.detection = result.detection
        self.replay.blockSignals(True)
        self.replay.setRange(0, len(result.history))
        self.replay.setValue(len(result.history))
        self.replay.blockSignals(False)
        self._set_enabled(True)
        pins = f", {len(req.pinned)} pinned" if req.pinned else ""
        self.status.setText(f"fit in {ms} ms{pins}")
        if first:  # zoom onto the first fit only: corrections must not move the view under the mouse
            self._zoom()
        self._redraw()
        self.fitShown.emit(result)

    def _on_failed(self, seq: int, req: FitRequest, message: str) -> None:
        if seq < self._restart_seq:
            return
        self._shown_seq = max(self._shown_seq, seq)
        self.status.setText(f"fit failed: {message}")

    def _compare(self, shape: np.ndarray | None, what: str) -> None:
        from engine.fit_compare import compare_fit

        self.comparison = None
        if self.manual is None or shape is None:
            self.info.setText("No manual labelling beside this photo." if shape is not None else "")
            return
        try:
            self.comparison = c = compare_fit(shape, self.manual, self.scheme)
        except MienError as exc:
            self.info.setText(f"cannot compare with the manual labelling: {exc}")
            return
        worst = int(np.nanargmax(c.errors))
        self.info.setText(f"<b>{what} vs manual labelling</b><br>NME {100 * c.nme:.2f}% (of the outer-eye-corner<br>"
                          f"distance, {c.normaliser:.0f} px)<br>mean error {c.mean_error:.1f} px<br>worst point: "
                          f"{self.scheme.names[worst]} ({c.errors[worst]:.1f} px)")

    # -- replay and drawing ----------------------------------------------------------------------------------
    def replay_step(self):
        """The history step the replay slider shows, or None at the final fit."""
        if self.fit is None or self.replay.value() >= len(self.fit.history):
            return None
        return self.fit.history[self.replay.value()]

    def shown_shape(self) -> np.ndarray | None:
        """The shape drawn now: a history step while replaying, else the (corrected) fit."""
        step = self.replay_step()
        return np.asarray(step.shape) if step is not None else self.shape

    def _redraw(self) -> None:
        c = self.canvas
        box = self.detection.box if (self.detection is not None and self.box_box.isChecked()) else None
        c.set_overlay("detection", Overlay(box=box) if box is not None else None)
        shape = self.shown_shape()
        if shape is None:
            for name in ("manual", "fit", "pinned"):
                c.set_overlay(name, None)
            self.replay_label.setText("")
            return
        step = self.replay_step()
        self._compare(shape, "Fit" if step is None else "This step")
        if step is not None:
            self.replay_label.setText(f"level {step.level} · iteration {step.iteration} · "
                                      f"{step.n_moved} points moved  ({self.replay.value() + 1}/"
                                      f"{len(self.fit.history)})")
            fit = Overlay(points=shape, colour=QColor(255, 200, 40), radius=3.0, polylines=self._contours(shape),
                          line_colour=CONTOUR)
        else:
            self.replay_label.setText(f"final fit ({len(self.fit.history)} steps)" if self.fit is not None else "")
            by_error = self.comparison is not None and self.error_colour_box.isChecked()
            self.legend.setText(LEGEND_ERROR if by_error else LEGEND_QUALITY)
            if by_error:
                colours = error_colours(self.comparison.errors, self.comparison.normaliser)
            else:
                colours = quality_colours(self.fit.quality) if self.fit is not None else None
            fit = Overlay(points=shape, colours=colours, radius=3.5, polylines=self._contours(shape),
                          line_colour=CONTOUR)
        manual = None
        if self.manual is not None and self.manual_box.isChecked():
            present = ~np.isnan(self.manual).any(axis=1)
            vectors = [np.array([shape[i], self.manual[i]]) for i in np.flatnonzero(present)]
            manual = Overlay(points=self.manual[present], colour=MANUAL, radius=2.0, polylines=vectors,
                             line_colour=ERROR_VECTOR, line_width=1.0)
        c.set_overlay("manual", manual)
        c.set_overlay("fit", fit)
        pins = np.array([shape[i] for i in self.pinned]) if self.pinned and step is None else None
        c.set_overlay("pinned", Overlay(points=pins, colour=QColor(255, 255, 255, 90), radius=7.0)
                      if pins is not None else None)

    def _zoom(self) -> None:
        """Zoom onto the face (the fit and the detection box) unless "Zoom to face" is off."""
        pts = []
        if self.shape is not None:
            pts.append(self.shape)
        if self.detection is not None:
            x, y, w, h = self.detection.box
            pts.append(np.array([[x, y], [x + w, y + h]]))
        if not pts or not self.zoom_box.isChecked() or self.image is None:
            self.canvas.set_focus_rect(None)
        else:
            self.canvas.set_focus_rect(face_rect(np.vstack(pts), self.image.shape, margin=0.35))

    def _contours(self, shape: np.ndarray) -> list[np.ndarray]:
        out = []
        for ct in self.scheme.contours:
            idx = list(ct.indices) + ([ct.indices[0]] if ct.closed and len(ct.indices) > 2 else [])
            if len(idx) > 1:
                out.append(shape[idx])
        return out

    # -- correcting -------------------------------------------------------------------------------------------
    def _press(self, x: float, y: float) -> None:
        if self.image is None:
            return
        if self.replay_step() is not None:
            self.status.setText("Replaying the search: move the replay slider to the end (final fit) to correct "
                                "points.")
            return
        if self.shape is None or self.box_button.isChecked():
            self._box_start = (x, y)
            return
        self._drag = pick_point(self.shape, (x, y), scale=1.0 / self.canvas.pixels_per_screen_pixel())

    def _move(self, x: float, y: float) -> None:
        if self._box_start is not None:
            self.canvas.set_overlay("detection", Overlay(box=_box(self._box_start, (x, y))))
            return
        if self._drag is None:
            return
        self.shape[self._drag] = (x, y)
        self._redraw()

    def _release(self, x: float, y: float) -> None:
        if self._box_start is not None:
            box, self._box_start = _box(self._box_start, (x, y)), None
            if min(box[2], box[3]) >= 8:
                self.box_button.setChecked(False)
                self.fit_in_box(box)
            else:
                self._redraw()
            return
        if self._drag is None:
            return
        i, self._drag = self._drag, None
        self.move_point(i, x, y)

    def move_point(self, index: int, x: float, y: float) -> int:
        """Pin point ``index`` at (x, y) and re-fit the rest around every pinned point (off the GUI thread)."""
        self.shape[index] = (x, y)
        self.pinned[int(index)] = (float(x), float(y))
        self._redraw()
        return self.request_fit(self.shape, self.pinned)

    def unpin_all(self) -> None:
        """Forget the corrections' pins (the shape stays as it is)."""
        self.pinned = {}
        self._redraw()

    def accept(self, path: str | Path | None = None, *, confirm: bool = True) -> Path:
        """Write the shown shape as the photo's labelling (``NAME.pts`` beside it unless ``path``), atomically."""
        from engine.shapes_io import write_landmarks

        if self.shape is None:
            raise MienError("nothing to accept: no fit yet")
        if path is None and self.dataset_sink is not None:
            note = self.dataset_sink(self.photo, self.shape.copy())
            if note is not None:  # a dataset cell: through its document (undo, autosave, nothing overwritten)
                self.status.setText(note)
                return self.photo.with_suffix(".pts")
        target = Path(path) if path is not None else self.photo.with_suffix(".pts")
        if confirm and target.exists():
            answer = QMessageBox.question(self, "Accept fit", f"{target.name} exists (a manual labelling?). "
                                          "Replace it with this fit?")
            if answer != QMessageBox.StandardButton.Yes:
                return target
        write_landmarks(target, self.shape, self.scheme)
        self.status.setText(f"wrote {target}")
        return target

    def _accept_clicked(self) -> None:
        try:
            self.accept()
        except (MienError, OSError) as exc:
            self.status.setText(f"not written: {exc}")
            QMessageBox.warning(self, "Accept as labelling", f"The fit was not written: {exc}")

    def synthesise(self) -> None:
        """Hand the photo and the (corrected) fit to the synthesis view (``synthesiseRequested``)."""
        if self.shape is not None:
            self.synthesiseRequested.emit(self.image, self.shape.copy(), self.photo.name if self.photo else "")

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", "", "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff)")
        if path:
            try:
                self.open_photo(path)
            except MienError as exc:
                QMessageBox.warning(self, "Open photo", str(exc))

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt override)
        self.worker.close()
        super().closeEvent(event)


# -- `mien gui` plugin: --inspect PHOTO ------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    """``mien gui`` options of the fit inspector."""
    g = p.add_argument_group("fit inspector")
    g.add_argument("--inspect", type=Path, metavar="PHOTO", help="open PHOTO in the fit inspector and fit it")
    g.add_argument("--replay", type=int, metavar="STEP", help="with --inspect: show history step STEP of the fit")
    g.add_argument("--asm", type=Path, metavar="FILE",
                   help="active shape model to use (default: the bundled resources/models/asm-face78.npz)")
    g.add_argument("--box", type=_box_arg, metavar="X,Y,W,H",
                   help="with --inspect: start the fit from this face box instead of the detector's")


def _box_arg(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--box {text!r} is not X,Y,W,H (pixels), e.g. 330,180,120,140") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"--box {text!r}: width and height must be positive")
    return x, y, w, h


def install(window, args: argparse.Namespace) -> InspectorView:
    """Add the inspector and the shape-model explorer to ``window``; act on ``--inspect``."""
    from gui.shape_explorer_view import ShapeExplorerView

    asm = None
    if getattr(args, "asm", None):
        from engine.asm import ActiveShapeModel

        asm = ActiveShapeModel.load(args.asm)
    view = InspectorView(window, asm=asm)
    window.add_view(VIEW_NAME, view)
    explorer = ShapeExplorerView(parent=window)
    explorer.set_model_loader(lambda: (view.asm.pdm, view.scheme,
                                       "The ASM's point distribution model: each slider moves one mode over ±3σ."))
    window.add_view(EXPLORER_VIEW_NAME, explorer)
    view.dataset_sink = lambda photo, shape: _accept_into_dataset(window, photo, shape)
    if asm is None:  # no --asm: follow the models the main window trains or loads with a dataset

        def use_models(models: dict) -> None:
            if "asm" in models and models["asm"] is not view._asm:
                view.set_asm(models["asm"])
                explorer.set_model(view.asm.pdm, view.scheme,
                                   title="The dataset's ASM (trained here): each slider moves one mode over ±3σ.")

        window.models_changed.connect(use_models)
        use_models(window.models)  # a dataset opened before this view was added
    if getattr(args, "inspect", None):
        view.open_photo(args.inspect)
        if args.box is not None:
            view.fit_in_box(args.box)
        view.wait_for_fit()
        if args.replay is not None and view.fit is not None:
            view.replay.setValue(args.replay)
        window.show_view(VIEW_NAME)
    return view


def _accept_into_dataset(window, photo: Path, shape: np.ndarray) -> str | None:
    """Put an accepted fit into the open dataset's cell showing ``photo`` (None if it is not one): its open points
    are filled and confirmed as undoable edits, the points already placed are kept. Writing the ``.pts`` behind
    the workspace's back was lost at the cell's next autosave."""
    from engine.constants import EXPRESSIONS
    from gui.document import OPEN

    ws = window.workspace
    if ws is None:
        return None
    photo = Path(photo).resolve()
    cell = next(((p, e) for p in ws.people() for e in EXPRESSIONS
                 if (ip := ws.image_path(p, e)) is not None and ip.resolve() == photo), None)
    if cell is None:
        return None
    back = window.current_view_name()
    if not window.open_image(*cell):
        return None
    doc = window.labelling.doc
    open_points = [i for i, st in enumerate(doc.states) if st in OPEN]
    doc.suggest(shape, "inspector fit")
    doc.accept(open_points)
    window.show_view(back)
    kept = doc.n_points - len(open_points)
    return (f"accepted into {cell[0]}/{cell[1]}: {len(open_points)} points from the fit"
            + (f", {kept} placed by hand kept" if kept else "") + " (Ctrl+Z undoes)")
