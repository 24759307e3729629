"""Fit inspector: the ASM fit over a photo, coloured by quality; replay of the search; fit vs manual; correction.

Open a photo: the face detection box, then the fit (each point coloured by its profile quality, green good → red
poor). The replay slider steps through the history of every fit since the last fresh start (the first fit's levels
and iterations, then each pinned refit's). Where a manual labelling lies beside the photo (``NAME.pts``), the view
shows fit vs manual: error vectors, per-point error and the NME. Drag any point to correct it: on release the rest
is re-fitted with every dragged point pinned (off the GUI thread). "Accept" writes the shape beside the photo as its
labelling (atomically), and the comparison then uses it.

The view observes a :class:`~gui.fit_session.FitSession` (the state) and changes it only through its methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PySide6.QtCore import QElapsedTimer, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QFileDialog, QHBoxLayout, QLabel, QMessageBox, QPushButton,
                               QSlider, QVBoxLayout, QWidget)

from engine.errors import MienError
from gui.fit_session import FitEvent, FitSession, FitStart
from gui.hit_test import pick_point
from gui.layout import lay_out_with_panel
from gui.names import point_name
from gui.photo_view import Overlay, PhotoView, face_rect, qimage_from_array
from gui.worker import PreviewWorker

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
    start: FitStart = FitStart.REFIT  # a fresh start replaces the session's fits; a refit adds to them


EXPECTED_BOX = QColor(60, 220, 110, 220)
BOX_HINT = ("Drag a box around the face as the face detector frames it: from the eyebrows to the chin, cheek to "
            "cheek (not the forehead or the ears).")
REPLAY_HINT = "Replaying the search: move the replay slider to the end (final fit) to correct points."
#: Confidence (probability that the fit succeeded) at and above which the fit is shown as trusted; below
#: engine.fitting.asm_fitting.WARN_BELOW it is probably wrong.
TRUSTED = 0.7


#: The engine's starts (FitResult.start) in the user's words.
START_WORDS = {"points": "the face detector's five points (eyes, nose tip, mouth corners)",
               "box": "the face box", "eyes": "the detected eyes", "shape": "the corrected shape",
               "seeds": "the points you placed"}


def start_text(fit, how: FitStart | None = None) -> str:
    """How the kept fit started, in words: the engine's start (``fit.start``), the box named as the user's where
    the user drew it (``how``), "on the mirrored photo" where the mirrored fit won."""
    engine_start = str(getattr(fit, "start", ""))
    mirrored = engine_start.startswith("mirrored ")
    key = engine_start.removeprefix("mirrored ")
    words = START_WORDS.get(key, key)
    if key == "box":
        words = "the box you drew" if how is FitStart.BOX else "the face detector's box"
    return words + (", on the mirrored photo" if mirrored else "")


def confidence_text(fit, how: FitStart | None = None, asm=None) -> tuple[str, QColor]:
    """What the inspector says about a fit's confidence, and in which colour (green / amber / red); ``how``: how
    the session started the fit, ``asm``: the model (to say what its confidence rests on, or why it has none)."""
    if fit is None or not np.isfinite(getattr(fit, "confidence", float("nan"))):
        if fit is None:
            return "", QColor(90, 90, 90)
        from engine.fitting.asm_training import MIN_CV_FACES

        n = (getattr(asm, "info", None) or {}).get("n_images")
        why = (f"it was trained on {n} faces, and learns one from {MIN_CV_FACES} on (Train models)"
               if isinstance(n, int) and n < MIN_CV_FACES else "it was trained without one")
        return f"Confidence: none — this model has no confidence model: {why}.", QColor(90, 90, 90)
    text = (f"<b>Confidence {fit.confidence:.2f}</b> (expected error {100 * fit.predicted_nme:.1f} % of the "
            f"eye-corner distance; started from {start_text(fit, how)})")
    basis = support_text(asm)
    if basis:
        text += f"<br><small>{basis}</small>"
    if fit.warning is not None:
        return text + "<br>Probably wrong: draw a face box or drag a few points.", QColor(200, 30, 30)
    return text, QColor(30, 150, 60) if fit.confidence >= TRUSTED else QColor(200, 120, 0)


def support_text(asm) -> str:
    """What the model's confidence rests on, in words ("" without a confidence model): fits and faces, held out or
    cross-validated, and how well it ranks fits of faces it was learnt without (ρ and its 95 % interval)."""
    conf = getattr(asm, "confidence", None)
    if conf is None:
        return ""
    sup = conf.support
    if sup is None:  # a model file from before supports were recorded
        n = (getattr(asm, "info", None) or {}).get("n_calibration")
        return f"Confidence learnt on {n} held-out faces." if isinstance(n, int) else ""
    return "Confidence " + sup.describe().replace(" %", "&nbsp;%") + "."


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
    """Inspect, replay and correct an ASM fit on one photo, over a :class:`FitSession`."""

    fitShown = Signal(object)  # the FitResult just shown
    synthesiseRequested = Signal(object, object, str)  # image, shape, photo name: "Synthesise with this fit"

    def __init__(self, parent: QWidget | None = None, *, asm: Any = None, session: FitSession | None = None) -> None:
        super().__init__(parent)
        self._asm = asm
        self.session = session if session is not None else FitSession()
        #: ``(photo, shape) -> (note, labelling) | None``: takes an accepted fit when the photo is a cell of the open
        #: dataset (the main window's), returning what to say and the cell's labelling now
        self.dataset_sink = None
        self.start_dir = ""  # where Open photo… starts before a photo is open (the main window's dataset)
        self._drag: int | None = None
        self._box_start: tuple[float, float] | None = None  # dragging a face box (when nothing is fitted)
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
        self.confidence = QLabel("", self)  # how sure the fit is of itself (the model's confidence model)
        self.confidence.setWordWrap(True)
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
        side.addWidget(QLabel("Replay the search (fit · level · iteration):", self))
        side.addWidget(self.replay)
        side.addWidget(self.replay_label)
        side.addWidget(self.manual_box)
        side.addWidget(self.error_colour_box)
        side.addWidget(self.box_box)
        side.addWidget(self.zoom_box)
        side.addWidget(self.legend)
        side.addWidget(self.confidence)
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
        self.replay.valueChanged.connect(self._replay_moved)
        self.manual_box.toggled.connect(self._redraw)
        self.error_colour_box.toggled.connect(self._redraw)
        self.box_box.toggled.connect(self._redraw)
        self.box_button.toggled.connect(self._box_mode)
        self.zoom_box.toggled.connect(self._zoom)
        self.session.add_observer(self._on_session)
        self._set_enabled(False)

    def _set_enabled(self, on: bool) -> None:
        for w in (self.refit_button, self.unpin_button, self.accept_button, self.synth_button, self.replay):
            w.setEnabled(on)

    # -- the session (the state this view shows) ----------------------------------------------------------------
    @property
    def photo(self) -> Path | None:
        """The photo's path."""
        return self.session.photo

    @property
    def image(self) -> np.ndarray | None:
        """The photo."""
        return self.session.image

    @property
    def fit(self):
        """The latest fit (engine FitResult) or None."""
        return self.session.fit

    @property
    def shape(self) -> np.ndarray | None:
        """The shape shown / to accept: the latest fit with the user's corrections."""
        return self.session.shape

    @property
    def pinned(self) -> dict[int, tuple[float, float]]:
        """The points pinned by the user's corrections."""
        return self.session.pinned

    @property
    def manual(self) -> np.ndarray | None:
        """The manual labelling compared with."""
        return self.session.manual

    @property
    def comparison(self):
        """Fit (or replayed step) vs the manual labelling (engine FitComparison) or None."""
        return self.session.comparison

    @property
    def detection(self):
        """The face box the fits start from."""
        return self.session.detection

    def _on_session(self, event: FitEvent) -> None:
        if event is FitEvent.PHOTO:
            self._enable_manual()
            self.canvas.message = ""
            self.canvas.set_image(qimage_from_array(self.session.image))
            self._set_enabled(False)
            self._sync_replay()
            self._zoom()
        elif event is FitEvent.FIT:
            self._sync_replay()
            self._set_enabled(self.session.fit is not None)
        elif event is FitEvent.MANUAL:
            self._enable_manual()
        elif event is FitEvent.REPLAY:
            self._sync_replay()
            if self.replay_step() is None and self.status.text() == REPLAY_HINT:  # back at the final fit
                self.status.setText("Final fit: drag a point to correct it.")
        elif event in (FitEvent.COMPARISON, FitEvent.PINS, FitEvent.DETECTION):
            self._redraw()

    def _enable_manual(self) -> None:
        has_manual = self.session.manual is not None
        self.manual_box.setEnabled(has_manual)
        self.error_colour_box.setEnabled(has_manual)

    def _sync_replay(self) -> None:
        n, k = self.session.n_steps, self.session.replay
        self.replay.blockSignals(True)
        self.replay.setRange(0, n)
        self.replay.setValue(n if k is None else k)
        self.replay.blockSignals(False)

    def _replay_moved(self, value: int) -> None:
        self.session.set_replay(None if value >= self.session.n_steps else value)

    @property
    def asm(self):
        """The active shape model (the bundled default unless one was given)."""
        if self._asm is None:
            from engine.fitting.asm import load_default_asm

            self._asm = load_default_asm()
            self.session.scheme = self.scheme
        return self._asm

    def set_asm(self, asm) -> None:
        """Use ``asm`` from now on (e.g. one trained from the dataset); an open photo is fitted again with it."""
        self._asm = asm
        self.session.scheme = self.scheme
        if self.image is None or self.detection is None:
            return
        self.worker.restart()
        self.session.restart()
        self.request_fit(self.detection, None, start=FitStart.DETECTOR)

    @property
    def scheme(self):
        """The ASM's landmark scheme."""
        from engine.shapes.scheme import load_scheme

        return load_scheme(self.asm.scheme)

    # -- opening and fitting -----------------------------------------------------------------------------------
    def open_photo(self, photo: str | Path, image: np.ndarray | None = None) -> None:
        """Show ``photo``, load a manual labelling beside it if any, detect the face and start the fit."""
        from engine.fitting.detect import detect_face
        from engine.files.imageio import read_image
        from engine.shapes.shapes_io import load_shape

        photo = Path(photo)
        image = read_image(photo) if image is None else image
        scheme = self.scheme
        self.session.scheme = scheme
        manual = None
        manual_path = photo.with_suffix(".pts")
        if manual_path.exists():
            try:
                manual, _ = load_shape(manual_path, scheme)
            except MienError as exc:
                self.status.setText(f"manual labelling ignored: {exc}")
        self.worker.restart()  # whatever is in flight belongs to the previous photo
        detection = detect_face(image)
        self.session.open(photo, image, manual=manual, manual_origin=manual_path.name, detection=detection)
        if detection is None:
            self.status.setText("No face found by the detector. " + BOX_HINT)
            self.canvas.message = "drag a box around the face"
            self.canvas.update()
            return
        self.request_fit(detection, None, start=FitStart.DETECTOR)

    def fit_in_box(self, box: tuple[float, float, float, float]) -> int:
        """Fit starting from a face box ``(x, y, w, h)`` (when the detector found none, or to start over)."""
        from engine.fitting.detect import FaceDetection

        self.worker.restart()
        self.canvas.message = ""
        self.session.restart(FaceDetection(tuple(float(v) for v in box)))
        return self.request_fit(np.array(box, dtype=float), None, start=FitStart.BOX)

    def request_fit(self, init: Any, pinned: Mapping[int, tuple[float, float]] | None, *,
                    start: FitStart = FitStart.REFIT) -> int:
        """Start an ASM fit off the GUI thread (latest request wins); returns its sequence number."""
        self.status.setText("fitting…")
        if isinstance(init, (np.ndarray, list, tuple)):
            init = np.array(init, dtype=float)  # a snapshot: the GUI keeps editing its own copy
        return self.worker.submit(FitRequest(self.image, init, dict(pinned) if pinned else None, start))

    def _run_fit(self, req: FitRequest):
        """Worker thread: the ASM fit and how long it took."""
        timer = QElapsedTimer()
        timer.start()
        from engine.fitting.asm_fitting import AsmFitter
        from engine.fitting.detect import FaceDetection

        fitter = AsmFitter(self.asm)
        if isinstance(req.init, FaceDetection):
            result = fitter.fit_from_detection(req.image, req.init)
        elif req.start is FitStart.BOX:
            result = fitter.fit_from_bb(req.image, tuple(req.init))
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
        result, ms = payload
        first = self.fit is None
        pins = f", {len(req.pinned)} pinned" if req.pinned else ""
        self.status.setText(f"fit in {ms} ms{pins}")
        self.session.add_fit(result, req.start, req.pinned)
        if first:  # zoom onto the first fit only: corrections must not move the view under the mouse
            self._zoom()
        self.fitShown.emit(result)

    def _on_failed(self, seq: int, req: FitRequest, message: str) -> None:
        self.status.setText(f"fit failed: {message}")

    def _info_text(self) -> str:
        s, c = self.session, self.session.comparison
        if c is None:
            return s.comparison_note
        step = s.replay_step()
        what = "Fit" if step is None else "This step"
        against = "manual labelling" if s.manual_origin.endswith(".pts") or not s.manual_origin else s.manual_origin
        worst = int(np.nanargmax(c.errors))
        return (f"<b>{what} vs {against}</b><br>NME {100 * c.nme:.2f}% (of the outer-eye-corner<br>"
                f"distance, {c.normaliser:.0f} px)<br>mean error {c.mean_error:.1f} px<br>worst point: "
                f"{point_name(s.scheme.names[worst])} ({c.errors[worst]:.1f} px)")

    # -- replay and drawing ----------------------------------------------------------------------------------
    def replay_step(self):
        """The replay step shown (a :class:`~gui.fit_session.ReplayStep`), or None at the final fit."""
        return self.session.replay_step()

    def shown_shape(self) -> np.ndarray | None:
        """The shape drawn now: a history step while replaying, else the (corrected) fit."""
        return self.session.shown_shape()

    def _replay_text(self) -> str:
        s = self.session
        step = s.replay_step()
        n_fits = len(s.fits)
        if step is None:
            if s.fit is None:
                return ""
            refits = f", {n_fits - 1} refit{'s' if n_fits > 2 else ''}" if n_fits > 1 else ""
            return f"final fit ({s.n_steps} steps{refits})"
        rec = step.record
        which = "fit" if step.fit_index == 0 else f"refit {step.fit_index} ({len(rec.pinned)} pinned)"
        return (f"{which} · level {step.step.level} · iteration {step.step.iteration} · {step.step.n_moved} points "
                f"moved  ({s.replay + 1}/{s.n_steps})")

    def _redraw(self) -> None:
        c, s = self.canvas, self.session
        box = s.detection.box if (s.detection is not None and self.box_box.isChecked()) else None
        c.set_overlay("detection", Overlay(box=box) if box is not None else None)
        self.replay_label.setText(self._replay_text())
        self.info.setText(self._info_text())
        text, colour = confidence_text(s.fit, s.fits[-1].start if s.fits else None, self._asm)
        self.confidence.setText(text)
        self.confidence.setStyleSheet(f"color: {colour.name()};")
        c.set_overlay("expected box", self._expected_box_overlay())
        shape = s.shown_shape()
        if shape is None:
            for name in ("manual", "fit", "pinned"):
                c.set_overlay(name, None)
            return
        step = s.replay_step()
        if step is not None:
            fit = Overlay(points=shape, colour=QColor(255, 200, 40), radius=3.0, polylines=self._contours(shape),
                          line_colour=CONTOUR)
        else:
            by_error = s.comparison is not None and self.error_colour_box.isChecked()
            self.legend.setText(LEGEND_ERROR if by_error else LEGEND_QUALITY)
            if by_error:
                colours = error_colours(s.comparison.errors, s.comparison.normaliser)
            else:
                colours = quality_colours(s.fit.quality) if s.fit is not None else None
            fit = Overlay(points=shape, colours=colours, radius=3.5, polylines=self._contours(shape),
                          line_colour=CONTOUR)
        manual = None
        if s.manual is not None and self.manual_box.isChecked():
            present = ~np.isnan(s.manual).any(axis=1)
            vectors = [np.array([shape[i], s.manual[i]]) for i in np.flatnonzero(present)]
            manual = Overlay(points=s.manual[present], colour=MANUAL, radius=2.0, polylines=vectors,
                             line_colour=ERROR_VECTOR, line_width=1.0)
        c.set_overlay("manual", manual)
        c.set_overlay("fit", fit)
        pins = np.array([shape[i] for i in s.pinned]) if s.pinned and step is None else None
        c.set_overlay("pinned", Overlay(points=pins, colour=QColor(255, 255, 255, 90), radius=7.0)
                      if pins is not None else None)

    def _box_mode(self, on: bool) -> None:
        """Drawing a face box: say (and, over a fit, show in green) the kind of box the fit expects."""
        if on:
            self.status.setText(BOX_HINT + (" The green box is the one that gives the fit shown." if self.shape is not
                                            None else ""))
        self._redraw()

    def _expected_box_overlay(self) -> Overlay | None:
        """The box a user should draw for the shape shown (while the box button is down), as a green outline."""
        if not self.box_button.isChecked() or self.shape is None:
            return None
        from engine.fitting.asm_fitting import AsmFitter

        x, y, w, h = AsmFitter(self.asm).expected_box(self.shape)
        rect = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h], [x, y]])
        return Overlay(polylines=[rect], line_colour=EXPECTED_BOX, line_width=2.0)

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
        for ct in self.session.scheme.contours:
            idx = list(ct.indices) + ([ct.indices[0]] if ct.closed and len(ct.indices) > 2 else [])
            if len(idx) > 1:
                out.append(shape[idx])
        return out

    # -- correcting -------------------------------------------------------------------------------------------
    def _press(self, x: float, y: float) -> None:
        if self.image is None:
            return
        if self.replay_step() is not None:
            self.status.setText(REPLAY_HINT)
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
        self.session.move_point(self._drag, (x, y))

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
        self.session.pin(index, (x, y))
        return self.request_fit(self.shape, self.pinned)

    def unpin_all(self) -> None:
        """Forget the corrections' pins (the shape stays as it is)."""
        self.session.unpin_all()

    def accept(self, path: str | Path | None = None, *, confirm: bool = True) -> Path:
        """Write the shown shape as the photo's labelling (``NAME.pts`` beside it unless ``path``), atomically;
        the comparison then uses it."""
        from engine.shapes.shapes_io import write_landmarks

        if self.shape is None:
            raise MienError("nothing to accept: no fit yet")
        if path is None and self.dataset_sink is not None:
            taken = self.dataset_sink(self.photo, self.shape.copy())
            if taken is not None:  # a dataset cell: through its document (undo, autosave, nothing overwritten)
                note, labelling = taken
                self.status.setText(note)
                self.session.set_manual(labelling, "the cell's labelling (accepted)")
                return self.photo.with_suffix(".pts")
        target = Path(path) if path is not None else self.photo.with_suffix(".pts")
        if confirm and target.exists():
            answer = QMessageBox.question(self, "Accept fit", f"{target.name} exists (a manual labelling?). "
                                          "Replace it with this fit?")
            if answer != QMessageBox.StandardButton.Yes:
                return target
        write_landmarks(target, self.shape, self.scheme)
        self.status.setText(f"wrote {target}")
        if target == self.photo.with_suffix(".pts"):
            self.session.set_manual(self.shape.copy(), f"{target.name} (accepted)")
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
        start = str(self.photo.parent) if self.photo is not None else self.start_dir
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", start, "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff)")
        if path:
            try:
                self.open_photo(path)
            except MienError as exc:
                QMessageBox.warning(self, "Open photo", str(exc))

    def shutdown(self) -> None:
        """Stop the background fits (the window is closing)."""
        self.worker.close()

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt override)
        self.shutdown()
        super().closeEvent(event)
