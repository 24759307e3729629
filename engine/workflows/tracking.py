"""Follow a face through the frames of a video: each frame's fit starts from the face found in the previous one.

The first frame is fitted from the face detector. Every later frame is fitted from the box the previous frame's
landmarks mark (:meth:`engine.fitting.asm_fitting.AsmFitter.expected_box`, the box a user would draw), through the whole
multi-resolution search. Starting only the last stage from the previous *shape* (``refine``) was tried first and
drifts: the search is not a fixed point (on Biden, refining a fit from itself moves it 0.5 % of the eye distance per
call, in one direction), so the error adds up frame after frame (a 12-frame synthetic clip: 10 % by the last frame,
84 % when the head also moves 12 px a frame), while a start from the previous box is as accurate as detecting every
frame (2.2 % mean) and needs no detector. When a frame's fit is doubtful (a cut, a fast turn: its confidence below
:data:`REDETECT_BELOW`), the detector is asked again and the more trusted fit kept.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from engine.errors import FitError
from engine.fitting.fit_result import FitResult

#: A frame whose fit from the previous face is trusted less than this is fitted from the detector again.
REDETECT_BELOW = 0.5


@dataclass(frozen=True)
class TrackedFrame:
    """One frame's fit and how it started (``"detector"``: first frame or re-detected; ``"previous"``)."""

    index: int
    fit: FitResult
    start: str

    @property
    def shape(self) -> np.ndarray:
        """(n_points, 2) the frame's landmarks."""
        return self.fit.shape


def track_faces(frames: Iterable[np.ndarray], fitter) -> Iterator[TrackedFrame]:
    """Fit the face in each of ``frames``, each fit started from the previous frame's face.

    Parameters
    ----------
    frames : iterable of ndarray
        The video's images in order (e.g. :func:`engine.workflows.animation.read_video_frames`).
    fitter : engine.fitting.asm_fitting.AsmFitter
        The ASM fitter (its detector finds the first face and any lost one).

    Yields
    ------
    TrackedFrame
        One per frame, in order: its fit and whether it started from the detector or the previous face.

    Raises
    ------
    FitError
        Naming the frame, when no face is found in it.
    """
    previous: np.ndarray | None = None
    for k, frame in enumerate(frames):
        start = "previous"
        try:
            if previous is None:
                fit, start = fitter.fit(frame), "detector"
            else:
                fit = fitter.fit_from_bb(frame, fitter.expected_box(previous))
                if fit.probably_wrong or fit.confidence < REDETECT_BELOW:
                    fresh = _detected(fitter, frame)
                    if fresh is not None and not fresh.confidence <= fit.confidence:
                        fit, start = fresh, "detector"
        except FitError as exc:
            raise FitError(f"frame {k}: {exc}") from None
        previous = fit.shape
        yield TrackedFrame(k, fit, start)


def _detected(fitter, frame: np.ndarray) -> FitResult | None:
    try:
        return fitter.fit(frame)
    except FitError:  # no face for the detector: keep the fit from the previous face
        return None
