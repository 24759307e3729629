"""The synthesis view's exports: the full-resolution image, its landmarks and the animation, with their file
dialogs, default names and progress dialogs.

:class:`SynthesisExports` snapshots the view's photo, shape, controls and model into a job and runs it off the GUI
thread under a cancellable progress dialog (:mod:`gui.tasks`); the writing itself is :mod:`gui.export`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtWidgets import QFileDialog, QMessageBox

from engine.errors import MienError

EXPORT_TITLES = {"image": "Exporting the image", "landmarks": "Exporting the landmarks",
                 "animation": "Exporting the animation"}


class SynthesisExports:
    """Exports of a :class:`~gui.synthesis_view.SynthesisView`'s current result."""

    def __init__(self, view: Any) -> None:
        self.view = view
        self.task = None  # the running (or last) export's TaskDialog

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

    def job(self, kind: str, path: str | Path, n_frames: int = 24, fps: float = 12):
        """``job(progress)`` writing ``kind`` to ``path`` for the current controls. It works on a snapshot (photo,
        shape, controls, model, its own engine session), so it is safe on a worker thread while previews run."""
        from gui.export import export_animation, export_image, export_landmarks, render_final
        from gui.synthesis_preview import SynthesisPreview

        view = self.view
        if view.preview is None:
            raise MienError("nothing to export: open a photo first")
        image, shape, params, model = view.image, view.shape, view.params(), view.preview.model

        def job(progress=None):
            if kind == "image":
                return export_image(path, image, shape, params, model, progress)
            if kind == "landmarks":
                from engine.shapes.scheme import load_scheme

                # The target the exact warp really applies, so the landmarks match the exported image.
                if progress is not None:
                    progress(0, 2, "rendering at full resolution")
                target = render_final(image, shape, params, model).target_shape
                if progress is not None:
                    progress(1, 2, "writing")  # a Cancel pressed while rendering stops here
                export_landmarks(path, target, load_scheme(model.scheme))
                return target
            return export_animation(path, SynthesisPreview(image, shape, model), params, n_frames=n_frames, fps=fps,
                                    progress=progress)

        return job

    def _export(self, kind: str, path: str | Path, dialog: bool, **options):
        job = self.job(kind, path, **options)
        if not dialog:
            return job()
        from gui.tasks import TaskCancelled, run_task

        task = run_task(self.view, EXPORT_TITLES[kind], job)
        task.wait_done()
        if task.error == "cancelled":
            raise TaskCancelled(f"{EXPORT_TITLES[kind]}: cancelled; nothing written")
        if task.error:
            raise MienError(task.error)
        return task.result

    def start_dir(self) -> str:
        """Where file dialogs start: the open photo's folder (else the view's start folder)."""
        subject = self.view.state.subject
        return str(subject.folder) if subject is not None and subject.folder is not None else self.view.start_dir

    def default_name(self, suffix: str) -> str:
        """A file name saying what is exported, e.g. ``astronaut-happy0.80-surprise0.40.png``."""
        subject = self.view.state.subject
        stem = Path(subject.name if subject is not None else "").stem or "face"
        p = self.view.params()
        parts = [f"{n}{s:.2f}" for n, s in p.targets().items() if s > 0]
        if p.like is not None and p.request().like_strength > 0:
            parts.append(f"like-{Path(p.like.name).stem or 'reference'}{p.request().like_strength:.2f}")
        parts += [f"{r}{v:.2f}" for r, v in sorted(p.regions.items())]
        blend = "-".join(parts) or "unchanged"
        return f"{stem}-{blend}{suffix}"

    def dialog(self, kind: str, filters: str, suffix: str) -> None:
        """Ask where to export ``kind`` and export it there off the GUI thread (the status line says how it went)."""
        from gui.tasks import run_task

        view = self.view
        title = EXPORT_TITLES[kind]
        start = Path(self.start_dir()) / self.default_name(suffix) if self.start_dir() else \
            Path(self.default_name(suffix))
        path, _ = QFileDialog.getSaveFileName(view, title, str(start), filters)
        if path and not Path(path).suffix:
            path += suffix  # a name typed without an extension gets the default format, not an error
        if not path:
            return
        try:
            job = self.job(kind, path)
        except MienError as exc:
            QMessageBox.warning(view, title, str(exc))
            return
        self.task = run_task(view, title, job, lambda _result: self._written(path),
                             lambda message: self._failed(title, message))

    def _written(self, path: str) -> None:
        late = " (it was complete before Cancel took effect)" if self.task.cancel_requested else ""
        self.view.status.setText(f"wrote {path}{late}")

    def _failed(self, title: str, message: str) -> None:
        if message == "cancelled":
            self.view.status.setText(f"{title}: cancelled, nothing written")
        else:
            self.view.status.setText(f"{title}: {message}")
            QMessageBox.warning(self.view, title, message)

    def image_dialog(self) -> None:
        """"Export image…"."""
        self.dialog("image", "Images (*.png *.jpg *.jpeg)", ".png")

    def landmarks_dialog(self) -> None:
        """"Export landmarks…"."""
        self.dialog("landmarks", "Landmarks (*.pts *.ljson *.csv)", ".pts")

    def animation_dialog(self) -> None:
        """"Export animation…"."""
        self.dialog("animation", "Animation (*.gif *.webm *.mp4)", ".gif")
