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
#: How the save dialog names each video codec, and where its files play.
CODEC_NAMES = {"h264": ("H.264", "plays everywhere"), "vp9": ("VP9", "plays in browsers"),
               "mp4v": ("MPEG-4 Part 2", "desktop players, not browsers")}


def animation_formats() -> list[tuple[str, str, str | None]]:
    """The animation formats this machine writes, as the save dialog offers them: ``(filter, suffix, codec)``,
    the GIF always, WebM and each MP4 codec only where this OpenCV really writes it
    (:func:`engine.workflows.animation.video_codecs`), H.264 first."""
    from engine.workflows.animation import CODECS, video_codecs

    have = video_codecs()
    out: list[tuple[str, str, str | None]] = [("GIF, one palette (*.gif)", ".gif", None)]
    for suffix in (".mp4", ".webm"):
        for codec in CODECS:
            if suffix in have.get(codec, ()):
                name, plays = CODEC_NAMES.get(codec, (codec, ""))
                container = {".mp4": "MP4", ".webm": "WebM"}[suffix]
                out.append((f"{container} · {name}, {plays} (*{suffix})", suffix, codec))
    return out


def pick_format(path: str, chosen_filter: str, formats: list[tuple[str, str, str | None]]
                ) -> tuple[str, str | None]:
    """``(path, codec)`` for a name typed in the save dialog under ``chosen_filter``: a name without a suffix gets
    the filter's; the codec is the filter's where the suffixes agree, else the first offered for the suffix typed
    (a MienError naming what this machine writes when none is)."""
    chosen = next((f for f in formats if f[0] == chosen_filter), formats[0])
    if not Path(path).suffix:
        path += chosen[1]
    suffix = Path(path).suffix.lower()
    if suffix == chosen[1]:
        return path, chosen[2]
    for _, s, codec in formats:
        if s == suffix:
            return path, codec
    raise MienError(f"{Path(path).name}: this machine cannot write {suffix} animations; it writes "
                    + ", ".join(dict.fromkeys(s for _, s, _ in formats)))


class SynthesisExports:
    """Exports of a :class:`~gui.synthesis_view.SynthesisView`'s current result."""

    def __init__(self, view: Any) -> None:
        from gui.file_dialogs import ExportFolders

        self.view = view
        self.task = None  # the running (or last) export's TaskDialog
        self.folders = ExportFolders()  # the main window shares its own: the last export folder of the run

    def export_image(self, path: str | Path, *, dialog: bool = False):
        """Write the full-resolution result of the current controls (exact warp); returns the engine result. With
        ``dialog``, it renders off the GUI thread under a progress dialog (and still returns when written)."""
        return self._export("image", path, dialog)

    def export_landmarks(self, path: str | Path, *, dialog: bool = False) -> np.ndarray:
        """Write the landmarks of the exported image (.pts / .ljson / .csv): the target its exact warp applies."""
        return self._export("landmarks", path, dialog)

    def export_animation(self, path: str | Path, n_frames: int = 24, fps: float = 12, *, dialog: bool = True,
                         codec: str | None = None) -> int:
        """Write the source → target animation (GIF, WebM, MP4; a video in ``codec``, default the container's),
        off the GUI thread under a progress dialog unless ``dialog`` is False; returns the number of frames."""
        return self._export("animation", path, dialog, n_frames=n_frames, fps=fps, codec=codec)

    def job(self, kind: str, path: str | Path, n_frames: int = 24, fps: float = 12, codec: str | None = None):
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
                                    codec=codec, progress=progress)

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
            parts.append(f"like-{Path(p.like.name).stem or 'reference'}-{p.request().like_strength:.2f}")
        parts += [f"{r}{v:.2f}" for r, v in sorted(p.regions.items())]
        blend = "-".join(parts) or "unchanged"
        return f"{stem}-{blend}{suffix}"

    def dialog(self, kind: str, filters: str, suffix: str,
               formats: list[tuple[str, str, str | None]] | None = None) -> None:
        """Ask where to export ``kind`` and export it there off the GUI thread (the status line says how it went);
        ``formats`` (animations): the filters offered with their suffix and codec, the chosen one decides."""
        from gui.tasks import run_task

        view = self.view
        title = EXPORT_TITLES[kind]
        folder = self.folders.start(self.start_dir())  # the last export's folder, else the photo's
        start = Path(folder) / self.default_name(suffix) if folder else Path(self.default_name(suffix))
        path, chosen = QFileDialog.getSaveFileName(view, title, str(start), filters)
        if not path:
            return
        try:
            options = {}
            if formats:
                path, options["codec"] = pick_format(path, chosen, formats)
            elif not Path(path).suffix:
                path += suffix  # a name typed without an extension gets the default format, not an error
            job = self.job(kind, path, **options)
        except MienError as exc:
            QMessageBox.warning(view, title, str(exc))
            return
        self.task = run_task(view, title, job, lambda _result: self._written(path),
                             lambda message: self._failed(title, message))

    def _written(self, path: str) -> None:
        self.folders.used(path)
        late = " (it was complete before Cancel took effect)" if self.task.cancel_requested else ""
        self.view.status.setText(f"wrote {path}{late}")
        self.view.status.setToolTip("")

    def _failed(self, title: str, message: str) -> None:
        if message == "cancelled":
            self.view.status.setText(f"{title}: cancelled, nothing written")
            self.view.status.setToolTip("")
        else:  # the whole reason in the box and the tooltip; one short line in the side panel
            self.view.status.setText(f"{title} failed (hover for why)")
            self.view.status.setToolTip(message)
            QMessageBox.warning(self.view, title, message)

    def image_dialog(self) -> None:
        """"Export image…"."""
        self.dialog("image", "Images (*.png *.jpg *.jpeg)", ".png")

    def landmarks_dialog(self) -> None:
        """"Export landmarks…"."""
        self.dialog("landmarks", "Landmarks (*.pts *.ljson *.csv)", ".pts")

    def animation_dialog(self) -> None:
        """"Export animation…": the formats this machine writes, each video codec a choice of its own."""
        formats = animation_formats()
        self.dialog("animation", ";;".join(f for f, _, _ in formats), ".gif", formats)
