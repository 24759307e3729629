"""Export from the synthesis view: the full-resolution result (exact warp), the target landmarks, an animation.

The functions are Qt-free and write atomically, so the synthesis view runs them off the GUI thread
(:mod:`gui.tasks`): a progress callback that raises stops them, and nothing is written then.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from engine.workflows.animation import ANIMATION_EXTENSIONS  # noqa: F401  (the export dialog's choices)
from engine.errors import MienError
from engine.files.imageio import to_bgr8, write_image
from engine.progress import ProgressCallback
from engine.shapes.shapes_io import write_landmarks

DEFAULT_FRAMES = 24
DEFAULT_FPS = 12


def render_final(image: np.ndarray, shape: np.ndarray, params, model: Any = None):
    """The full-resolution render of ``params`` (blend, copied expression, region factors) through the exact warp,
    on an engine session of its own (safe beside the previews' sessions on other threads)."""
    from engine.warping.synthesis import SynthesisSession
    from engine.expressions.targets import render_request

    session = SynthesisSession(image, shape, model, source=params.source, mode=params.mode, kernel=params.kernel,
                               detail=params.detail)
    return render_request(session, params.request(), exact=True)


def export_image(path: str | Path, image: np.ndarray, shape: np.ndarray, params, model: Any = None,
                 progress: ProgressCallback | None = None):
    """Render ``params`` on the full-resolution photo through the exact warp and write it (PNG/JPEG/…);
    ``progress`` hears the render begin and end, before anything is written (raising there writes nothing)."""
    if progress is not None:
        progress(0, 2, "rendering at full resolution")
    result = render_final(image, shape, params, model)
    if progress is not None:
        progress(1, 2, "writing")
    write_image(path, result.image)
    return result


def export_landmarks(path: str | Path, shape: np.ndarray, scheme=None) -> None:
    """Write a shape as ``.pts`` / ``.ljson`` / ``.csv`` (by extension), atomically."""
    write_landmarks(path, shape, scheme)


def animation_frames(preview, params, n_frames: int = DEFAULT_FRAMES,
                     progress: ProgressCallback | None = None) -> list[np.ndarray]:
    """8-bit BGR frames from the photo as it is (frame 0: its own expression, as ``mien animate`` starts) to
    ``params`` (the last frame), through ``preview.animation``."""
    if n_frames < 2:
        raise MienError(f"an animation needs at least 2 frames, got {n_frames}")
    frames = []
    for k, result in enumerate(preview.animation(params, n_frames)):
        frames.append(np.ascontiguousarray(to_bgr8(result.image)))
        if progress is not None:
            progress(k + 1, n_frames, f"frame {k + 1}/{n_frames}")
    return frames


def write_animation(path: str | Path, frames: list[np.ndarray], fps: float = DEFAULT_FPS,
                    progress: ProgressCallback | None = None, codec: str | None = None) -> None:
    """Write frames as a GIF (one adaptive palette), WebM (VP9) or MP4 (H.264 where this OpenCV can encode it,
    else a MienError that says so and offers WebM): :func:`engine.workflows.animation.write_animation`, which
    reports its encoding to ``progress`` (raising there, up to the moment the file is complete, writes nothing)."""
    from engine.workflows.animation import write_animation as write

    write(path, frames, fps, codec, progress=progress)


def export_animation(path: str | Path, preview, params, *, n_frames: int = DEFAULT_FRAMES, fps: float = DEFAULT_FPS,
                     codec: str | None = None, progress: ProgressCallback | None = None) -> int:
    """Render and write the source → target animation; returns the number of frames written. ``progress`` hears
    the rendering ("rendering frame k/n") and then the encoding, each with its own count."""
    render = None if progress is None else (lambda k, n, message="": progress(k, n, f"rendering {message}"))
    frames = animation_frames(preview, params, n_frames, render)
    write_animation(path, frames, fps, progress, codec)
    return len(frames)
