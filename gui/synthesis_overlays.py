"""What the synthesis view draws over the frame and says beside it: landmarks, the deformation grid, and how the
frame differs from the asked blend.

The landmark overlay draws the landmarks the frame shows and, where the engine delivered less than asked, the asked
landmarks joined to them; the deformation grid is a regular grid over the face carried by the warp's own forward
map (:meth:`engine.warping.warp.Warper.forward`); :func:`applied_text` words the engine's account of what the frame
shows when it is not what was asked.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from PySide6.QtGui import QColor

from gui.photo_view import Overlay
from gui.names import point_name

GRID_LINES = 12  # deformation grid: lines across the face box each way
GRID_SAMPLES = 40  # points per grid line
APPLIED = QColor(255, 210, 60)  # landmarks the frame shows
ASKED = QColor(255, 255, 255, 190)  # landmarks the model asked for, where the frame shows less
GRID = QColor(80, 220, 255, 170)


def landmark_overlays(shown: np.ndarray, asked: np.ndarray | None) -> tuple[Overlay, Overlay | None]:
    """(the landmarks shown, the asked ones joined to them or None): ``asked`` only where the frame shows less."""
    landmarks = Overlay(points=shown, radius=2.5, colour=APPLIED)
    if asked is None:
        return landmarks, None
    asked = np.asarray(asked)
    return landmarks, Overlay(points=asked, radius=2.0, colour=ASKED,
                              polylines=[np.array([a, b]) for a, b in zip(shown, asked)], line_colour=ASKED,
                              line_width=1.0)


class DeformationGrid:
    """A regular grid over a face, carried to where the warp moves it; keeps the engine's warper of one photo,
    shape and kernel between frames."""

    def __init__(self) -> None:
        self._warper = None  # ((id(image), kernel), engine Warper)

    def reset(self) -> None:
        """Forget the warper (a new photo)."""
        self._warper = None

    def overlay(self, image: np.ndarray, shape: np.ndarray, kernel: str, target: np.ndarray | None) -> Overlay:
        """The grid over ``shape``'s face as an overlay (``target`` None: undeformed)."""
        return Overlay(polylines=self.lines(image, shape, kernel, target), line_colour=GRID, line_width=1.0)

    def lines(self, image: np.ndarray, shape: np.ndarray, kernel: str, target: np.ndarray | None) -> list[np.ndarray]:
        """The grid's polylines: each carried by the map from ``shape`` to ``target`` (None: undeformed)."""
        lo = shape.min(axis=0)
        hi = shape.max(axis=0)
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
        if self._warper is None or self._warper[0] != (id(image), kernel):
            from engine.warping.warp import Warper

            self._warper = ((id(image), kernel), Warper(image, shape, kernel=kernel, precompute=False))
        flat = self._warper[1].forward(target)(np.concatenate(lines))
        return list(flat.reshape(len(lines), GRID_SAMPLES, 2))


#: How the applied-vs-asked note looks: a warning (bold red) for a fold-over or a damped warp, a note (amber) for
#: a frame that is consistent but a few pixels from the asked blend.
APPLIED_STYLES = {"warning": "color: #b00020; font-weight: bold;", "note": "color: #8a5a00;"}


def applied_severity(frame: Any, move: Any) -> str:
    """``"warning"`` when ``frame`` folds or was damped, else ``"note"`` (see :data:`APPLIED_STYLES`)."""
    if frame is not None and (frame.foldover or (move is not None and move.damping < 1)):
        return "warning"
    return "note"


def applied_text(frame: Any, move: Any, names: tuple[str, ...], landmarks_shown: bool) -> str:
    """What ``frame`` shows when it is not what was asked (empty when it is): a fold-over, the engine's damping,
    or how far the furthest landmark is from its asked place (``names``: the scheme's point names) and which
    regions got less than their share; ``move`` is the state's :class:`~gui.synthesis_state.AppliedMovement`."""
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
        where = f" ({point_name(names[move.worst])})" if move.worst < len(names) else ""
        regions = ", ".join(f"{k} {100 * v:.0f}%" for k, v in move.short_regions()[:3])
        px = f"{move.deviation_px:.2f}" if move.deviation_px < 2 else f"{move.deviation_px:.1f}"  # never "1.0" > 1
        lines.append(f"Shown differs from the asked blend by up to {px} px{where}"
                     + (f"; delivered: {regions}" if regions else "") + ".")
    if move.differs and landmarks_shown:
        lines.append("White dots: the asked landmarks.")
    return "\n".join(lines)
