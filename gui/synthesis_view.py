"""Live synthesis view: the photo with its live preview beside the synthesis controls, over a SynthesisState.

The view observes a :class:`~gui.synthesis_state.SynthesisState` (subject, controls, applied result) and changes it
only through its methods: a slider of its :class:`~gui.synthesis_controls.SynthesisControlsPanel` sets a strength
in the state, the state says its controls changed, the view submits them to a :class:`~gui.worker.PreviewWorker`
(warp off the GUI thread, latest request wins) and the frame that comes back is applied to the state, which the
view then paints (:class:`~gui.photo_view.PhotoView`) with its overlays (:mod:`gui.synthesis_overlays`). When the
warp holds the movement back (a blend that would fold), the view says how much of the asked movement it shows and
can draw the asked landmarks beside the applied ones. Hold Space (or the "Before" button) to see the original
photo. Exports are :mod:`gui.synthesis_export`'s, copying another face's expression :mod:`gui.synthesis_copy`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from PySide6.QtCore import QEvent, Qt, Signal
from PySide6.QtWidgets import QFileDialog, QMessageBox, QVBoxLayout, QWidget

from engine.constants import NEUTRAL
from engine.errors import MienError
from gui.layout import lay_out_with_panel
from gui.photo_view import PhotoView, frame_rect, qimage_from_array
from gui.synthesis_controls import TICKS, ZOOMS, SynthesisControlsPanel  # noqa: F401  (TICKS: the sliders' scale)
from gui.synthesis_export import EXPORT_TITLES, SynthesisExports  # noqa: F401
from gui.synthesis_overlays import APPLIED_STYLES, DeformationGrid, applied_severity, applied_text, landmark_overlays
from gui.synthesis_preview import PreviewFrame, SynthesisPreview, SynthesisRequest
from gui.synthesis_state import AUTO, SynthesisEvent, SynthesisParams, SynthesisState
from gui.worker import PreviewWorker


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
        self.grid = DeformationGrid()
        self.exports = SynthesisExports(self)
        self._before = False
        self._open_error: str | None = None  # why the last photo could not be opened (None: it was)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)

        self.canvas = PhotoView(self, left_pans=True)  # nothing to drag on the preview: a drag pans
        self.canvas.setFocusProxy(self)
        self.framing = "face"  # the zoom chosen last (a new photo is framed so; a level "100%"/"200%": the face)
        self.canvas.message = "open a photo with landmarks (or fit them in the Inspector)"
        self.controls = SynthesisControlsPanel(self.state, self)
        self.controls.key_filter = self
        for name in SynthesisControlsPanel.WIDGETS:  # the panel's widgets under the view's names
            setattr(self, name, getattr(self.controls, name))
        side = QVBoxLayout()
        side.setContentsMargins(0, 0, 0, 0)
        side.addWidget(self.controls)
        lay_out_with_panel(self, self.canvas, side, width=380, scroll=True)

        for name, button in self.zoom_buttons.items():
            button.clicked.connect(lambda _=False, n=name: self.zoom_to(n))
        self.split_box.toggled.connect(self.set_split)
        self.canvas.viewChanged.connect(self._on_view_changed)
        self.landmarks_box.toggled.connect(self._update_overlays)
        self.landmarks_box.toggled.connect(self._show_applied)
        self.grid_box.toggled.connect(self._update_overlays)
        self.before_button.pressed.connect(lambda: self.set_before(True))
        self.before_button.released.connect(lambda: self.set_before(False))
        self.reset_button.clicked.connect(self.reset_strengths)
        self.open_button.clicked.connect(self._open_dialog)
        self.copy_button.clicked.connect(self.copy_expression_dialog)
        self.like_remove.clicked.connect(lambda: self.state.set_like(None))
        self.export_image_button.clicked.connect(self.exports.image_dialog)
        self.export_landmarks_button.clicked.connect(self.exports.landmarks_dialog)
        self.export_animation_button.clicked.connect(self.exports.animation_dialog)
        self.state.add_observer(self._on_state)
        for w in self.findChildren(QWidget):  # Space means "before" wherever the focus is (not "press this button")
            w.installEventFilter(self)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt override)
        if event.type() in (QEvent.Type.KeyPress, QEvent.Type.KeyRelease) and event.key() == Qt.Key.Key_Space:
            if not event.isAutoRepeat():
                self.set_before(event.type() == QEvent.Type.KeyPress)
            return True
        return super().eventFilter(obj, event)

    # -- the state's events ---------------------------------------------------------------------------------
    def _on_state(self, event: SynthesisEvent) -> None:
        if event is SynthesisEvent.SUBJECT:
            self._show_subject()
        elif event is SynthesisEvent.PARAMS:
            self.request_preview()
        elif event is SynthesisEvent.RESULT:
            self._show_frame(self.state.frame)
        elif event is SynthesisEvent.FAILED:
            self.status.setText(f"preview failed: {self.state.error}")

    def _show_subject(self) -> None:
        self.worker.restart()  # whatever is in flight belongs to the previous photo (or model)
        self._original = qimage_from_array(self.image)
        self.grid.reset()
        self.canvas.message = ""
        self.canvas.set_image(self._original)
        self.canvas.set_base(self._original)
        self.applied_label.setText("")
        self.zoom_to(self.framing if not self.framing.endswith("%") else "face")
        self._update_overlays()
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
        self._open_error = None

    def open_photo(self, photo: str | Path, landmarks: str | Path | None = None, *, source: str = AUTO) -> None:
        """Open a photo with its landmarks: ``landmarks``, else a ``.pts`` beside it, else an ASM fit; the
        expression it shows is recognised (pre-selected, with its confidence) unless ``source`` names one."""
        from engine.files.imageio import read_image
        from engine.shapes.scheme import load_scheme
        from engine.shapes.shapes_io import load_shape

        photo = Path(photo)
        try:
            image = read_image(photo)
            scheme = load_scheme(self._scheme_name())
            lm = Path(landmarks) if landmarks else photo.with_suffix(".pts")
            if landmarks or lm.exists():
                shape, _ = load_shape(lm, scheme)
            else:
                from engine.fitting.asm_fitting import fit_face

                shape = fit_face(image, self.asm_provider() if self.asm_provider is not None else None).shape
            self.set_subject(image, shape, source=source, name=photo.name, folder=photo.parent)
        except MienError as exc:
            self._open_error = str(exc)  # wait_for_preview says so instead of handing out the last photo's frame
            self.status.setText(f"could not open {photo.name}: {exc}")
            raise
        self._open_error = None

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

        if self.image is None or not self.canvas.isVisible() or min(self.canvas.viewport().width(),
                                                                    self.canvas.viewport().height()) < 2:
            return None  # a hidden canvas has no real size yet: the whole photo
        h, w = self.image.shape[:2]
        region, s = self.canvas.visible_region((w, h))
        if s >= 1.0 and region == (0, 0, w, h):
            return None
        return View(region, min(s, 1.0))

    def _on_view_changed(self) -> None:
        """The canvas shows another part or scale: a frame for it (only when the current one does not fit)."""
        self.zoom_label.setText(f"{100 * self.canvas.zoom:.0f} %" if self.shape is not None else "")
        if self.state.preview is None or self.frame is None:
            return
        if self.preview_view() != self.frame.result.view:
            self.request_preview()

    def wait_for_preview(self, timeout_ms: int = 30000) -> PreviewFrame | None:
        """Process events until the frame for the latest request is shown (tests, screenshots) and return it (None
        when no photo was ever opened).

        Raises
        ------
        MienError
            Opening the last photo failed (its frame would be the previous photo's), the latest render failed, or
            no frame arrived within ``timeout_ms`` (or the previews were shut down) — each with its reason.
        """
        if self._open_error is not None:
            raise MienError(f"no preview: {self._open_error}")
        if self.state.preview is None:
            return None
        if not self.worker.wait_delivered(timeout_ms):
            raise MienError("no preview: the previews were shut down" if self.worker.closed else
                            f"no preview within {timeout_ms / 1000:g} s")
        if self.state.error:
            raise MienError(f"preview failed: {self.state.error}")
        return self.frame

    def prepare_screenshot(self) -> None:
        """Main-window hook before a screenshot: show the latest frame (a failure stays in the status line)."""
        try:
            self.wait_for_preview()
        except MienError as exc:
            self.status.setText(str(exc))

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
        self._show_applied()
        self.status.setText(f"preview {1000 * frame.seconds:.1f} ms")
        self._update_overlays()
        self.frameShown.emit(frame)

    def _show_applied(self) -> None:
        """The applied-vs-asked note, as a warning (fold-over, damping) or a plain note (a few pixels off)."""
        self.applied_label.setText(self.applied_text())
        self.applied_label.setStyleSheet(APPLIED_STYLES[applied_severity(self.state.frame, self.state.movement())])

    def applied_text(self) -> str:
        """What the frame shows when it is not what was asked (empty when it is)."""
        from engine.shapes.scheme import load_scheme

        names = load_scheme(self.preview.model.scheme).names if self.preview is not None else ()
        return applied_text(self.state.frame, self.state.movement(), names, self.landmarks_box.isChecked())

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
        if not event.modifiers() & ~Qt.KeyboardModifier.KeypadModifier and self._zoom_keys(event.key()):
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
            move = None if before else self.state.movement()
            differs = move is not None and move.differs  # where the frame shows less: the asked points, joined to it
            landmarks, asked = landmark_overlays(shown, self.frame.result.requested_shape if differs else None)
        self.canvas.set_overlay("landmarks", None)  # drawn in insertion order: the applied points over the asked
        self.canvas.set_overlay("asked", asked)
        self.canvas.set_overlay("landmarks", landmarks)
        grid = None
        if self.grid_box.isChecked() and self.frame is not None:
            grid = self.grid.overlay(self.image, self.shape, self.frame.params.kernel,
                                     None if before else self._applied_target())
        self.canvas.set_overlay("grid", grid)

    # -- zoom, pan and the split (gui.zoom_view: the labelling canvas's zoom) -------------------------------
    def zoom_to(self, what: str) -> None:
        """Frame the photo: ``"fit"`` (all of it), ``"face"``, ``"mouth"``, ``"eyes"`` (as asked and as shown;
        kept as the window resizes) or zoom to ``"100%"`` / ``"200%"`` at the view's centre. The wheel zooms at
        the cursor and a drag pans from there; every framing renders live (only what is shown, at its
        resolution)."""
        if what not in ZOOMS:
            raise MienError(f"unknown zoom {what!r}; expected one of: {', '.join(ZOOMS)}")
        self.framing = what
        if self.shape is None:
            return
        if what == "fit":
            self.canvas.fit_to_window()
        elif what.endswith("%"):
            self.canvas.set_zoom(float(what[:-1]) / 100.0)
        else:
            self.canvas.fit_to_rect(self.zoom_rect(what))

    def zoom_rect(self, what: str) -> tuple[float, float, float, float]:
        """The photo region ``(x, y, w, h)`` the ``"face"``, ``"mouth"`` or ``"eyes"`` framing shows: the part's
        landmarks, where the photo has them and where the frame shows them, with a margin (a scheme without the
        part: the face)."""
        from engine.expressions.regions import region_points
        from engine.shapes.scheme import load_scheme

        shapes = [self.shape] + ([self._applied_target()] if self.frame is not None else [])
        idx = None
        if what != "face" and self.preview is not None:
            regions = region_points(load_scheme(self.preview.model.scheme))
            parts = [regions[r] for r in (("eyes", "brows") if what == "eyes" else (what,)) if r in regions]
            idx = sorted({int(i) for part in parts for i in part}) or None
        if idx is None:
            return frame_rect(np.vstack(shapes), margin=0.06, top=0.3)
        pts = np.vstack([s[idx] for s in shapes])
        return frame_rect(pts, margin=0.6 if what == "mouth" else 0.12)

    def set_split(self, on: bool, at: float = 0.5) -> None:
        """Split the view (``on``): the original photo left of a divider at ``at`` of the width (drag it), the
        synthesis right of it, at any zoom."""
        self.split_box.blockSignals(True)
        self.split_box.setChecked(bool(on))
        self.split_box.blockSignals(False)
        self.canvas.set_split(at if on else None)

    def _zoom_keys(self, key) -> bool:
        """F, Z, M, E, 1, 2: the zoom buttons; S: the split. True if ``key`` was one."""
        for name, (k, _) in ZOOMS.items():
            if key == getattr(Qt.Key, f"Key_{k}"):
                if self.shape is not None:
                    self.zoom_to(name)
                return True
        if key == Qt.Key.Key_S:
            if self.shape is not None:
                self.set_split(self.canvas.split is None)
            return True
        return False

    def _applied_target(self) -> np.ndarray:
        """The target the shown frame's warp really applied (what the photo shows)."""
        return self.frame.result.target_shape

    # -- export (gui.synthesis_export) and copying an expression (gui.synthesis_copy) --------------------------
    def export_image(self, path: str | Path, *, dialog: bool = False):
        """Write the full-resolution result of the current controls (exact warp); returns the engine result. With
        ``dialog``, it renders off the GUI thread under a progress dialog (and still returns when written)."""
        return self.exports.export_image(path, dialog=dialog)

    def export_landmarks(self, path: str | Path, *, dialog: bool = False) -> np.ndarray:
        """Write the landmarks of the exported image (.pts / .ljson / .csv): the target its exact warp applies."""
        return self.exports.export_landmarks(path, dialog=dialog)

    def export_animation(self, path: str | Path, n_frames: int = 24, fps: float = 12, *, dialog: bool = True,
                         codec: str | None = None) -> int:
        """Write the source → target animation (GIF, WebM, MP4 in ``codec``), off the GUI thread under a progress
        dialog unless ``dialog`` is False; returns the number of frames."""
        return self.exports.export_animation(path, n_frames, fps, dialog=dialog, codec=codec)

    def default_export_name(self, suffix: str) -> str:
        """A file name saying what is exported, e.g. ``astronaut-happy0.80-surprise0.40.png``."""
        return self.exports.default_name(suffix)

    def copy_expression_from(self, path: str | Path, *, wait: bool = False):
        """Copy the expression of a photo (its landmarks beside it, else an ASM fit) or landmark file onto the open
        photo at strength 1 (:func:`gui.synthesis_copy.copy_expression_from`); returns the task."""
        from gui.synthesis_copy import copy_expression_from

        return copy_expression_from(self, path, wait=wait)

    def copy_expression_dialog(self) -> None:
        """"Copy expression from photo…": pick the reference (a photo or a landmark file)."""
        from gui.synthesis_copy import copy_expression_dialog

        copy_expression_dialog(self, self.exports.start_dir())

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open photo", self.exports.start_dir(),
                                              "Images (*.png *.jpg *.jpeg *.bmp *.tif *.tiff)")
        if not path:
            return
        try:
            self.open_photo(path)  # a new photo: its expression recognised again
        except MienError as exc:
            QMessageBox.warning(self, "Open photo", str(exc))

    def shutdown(self) -> None:
        """Stop the background previews (the window is closing)."""
        self.worker.close()

    def closeEvent(self, event) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(event)
