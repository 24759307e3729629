"""Export from the synthesis view: the full-resolution result (exact warp), the target landmarks, an animation.

The functions are Qt-free and write atomically, so the synthesis view runs them off the GUI thread
(:mod:`gui.tasks`): a progress callback that raises stops them, and nothing is written then.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from engine.atomic import atomic_write_with
from engine.errors import ImageError, MienError
from engine.imageio import to_bgr8, write_image
from engine.progress import ProgressCallback
from engine.shapes_io import write_landmarks

ANIMATION_EXTENSIONS = (".gif", ".mp4")
DEFAULT_FRAMES = 24
DEFAULT_FPS = 12


def export_image(path: str | Path, image: np.ndarray, shape: np.ndarray, params, model: Any = None):
    """Render ``params`` on the full-resolution photo through the exact warp and write it (PNG/JPEG/…)."""
    from engine.synthesis import synthesize

    result = synthesize(image, shape, model, source=params.source, targets=params.targets(), mode=params.mode,
                        kernel=params.kernel, exact=True)
    write_image(path, result.image)
    return result


def export_landmarks(path: str | Path, shape: np.ndarray, scheme=None) -> None:
    """Write a shape as ``.pts`` / ``.ljson`` / ``.csv`` (by extension), atomically."""
    write_landmarks(path, shape, scheme)


def animation_frames(preview, params, n_frames: int = DEFAULT_FRAMES,
                     progress: ProgressCallback | None = None) -> list[np.ndarray]:
    """8-bit BGR frames from the source expression (t = 0) to ``params`` (t = 1), through ``preview.render``."""
    if n_frames < 2:
        raise MienError(f"an animation needs at least 2 frames, got {n_frames}")
    frames = []
    for k in range(n_frames):
        t = k / (n_frames - 1)
        frames.append(np.ascontiguousarray(to_bgr8(preview.render(params.scaled(t)).result.image)))
        if progress is not None:
            progress(k + 1, n_frames, f"frame {k + 1}/{n_frames}")
    return frames


def write_animation(path: str | Path, frames: list[np.ndarray], fps: float = DEFAULT_FPS) -> None:
    """Write frames as an animated GIF (``cv2.imwriteanimation``, looping) or MP4 (``cv2.VideoWriter``, mp4v)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in ANIMATION_EXTENSIONS:
        raise ImageError(f"{path}: unsupported animation format {ext or '(none)'}; use .gif or .mp4")
    if not frames:
        raise ImageError(f"{path}: no frames to write")
    h, w = frames[0].shape[:2]

    def write_gif(tmp: Path) -> None:
        anim = cv2.Animation()
        anim.frames = list(frames)
        anim.durations = [int(round(1000 / fps))] * len(frames)
        anim.loop_count = 0
        if not cv2.imwriteanimation(str(tmp), anim):
            raise ImageError(f"{path}: OpenCV could not encode the GIF")

    def write_mp4(tmp: Path) -> None:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise ImageError(f"{path}: OpenCV cannot write MP4 (mp4v) here")
        try:
            for f in frames:
                writer.write(f)
        finally:
            writer.release()

    atomic_write_with(path, write_gif if ext == ".gif" else write_mp4, suffix=ext)


def export_animation(path: str | Path, preview, params, *, n_frames: int = DEFAULT_FRAMES, fps: float = DEFAULT_FPS,
                     progress: ProgressCallback | None = None) -> int:
    """Render and write the source → target animation; returns the number of frames written."""
    frames = animation_frames(preview, params, n_frames, progress)
    write_animation(path, frames, fps)
    return len(frames)
