"""The fit inspector's state, without Qt: photo, detection, the fits and their history, pins, manual labels,
comparison and replay position.

:class:`FitSession` is to the inspector what :class:`~gui.document.LandmarkDocument` is to labelling: the view
changes it through its methods and observes it through :class:`FitEvent` s. A session keeps every fit since the
last fresh start (the detector's or a drawn box's fit, then each pinned refit), so the replay steps through the
whole search — the first fit's levels and iterations, then each refit's — instead of only the latest refit's. The
comparison with the manual labelling is recomputed whenever the shape or the labelling changes (an accepted fit
becomes the labelling it is compared with).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from engine.errors import MienError
from gui.observable import Observable


class FitStart(Enum):
    """How a fit of the session started."""

    DETECTOR = "detector"  # the face detector's box
    BOX = "box"  # a box drawn by the user (or --box)
    REFIT = "refit"  # the corrected shape, with pinned points


@dataclass(frozen=True, eq=False)
class FitRecord:
    """One fit of the session: the engine's result, how it started and the points pinned for it."""

    result: Any  # engine.fitting.fit_result.FitResult
    start: FitStart
    pinned: Mapping[int, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class ReplayStep:
    """One step of the replay: the ``index``-th fit of the session and one step of its history."""

    fit_index: int
    record: FitRecord
    step: Any  # engine.fitting.fit_result.FitStep

    @property
    def shape(self) -> np.ndarray:
        """The shape at this step."""
        return np.asarray(self.step.shape)


class FitEvent(Enum):
    """What changed in a :class:`FitSession`."""

    PHOTO = "photo"  # another photo (image, manual labels; fits and pins cleared)
    DETECTION = "detection"  # the face box changed
    FIT = "fit"  # a fit arrived, or the fits were cleared for a fresh start
    SHAPE = "shape"  # the shape shown changed (a point dragged or pinned)
    PINS = "pins"  # the pinned points changed
    MANUAL = "manual"  # the manual labelling changed (e.g. the fit was accepted as the labelling)
    REPLAY = "replay"  # the replay position changed
    COMPARISON = "comparison"  # the comparison with the manual labelling was recomputed



class FitSession(Observable[FitEvent]):
    """One photo being fitted, inspected and corrected."""

    def __init__(self, scheme: Any = None) -> None:
        super().__init__()
        self.scheme = scheme  # engine.shapes.scheme.LandmarkScheme of the fits (for comparisons)
        self.photo: Path | None = None
        self.image: np.ndarray | None = None
        self.detection: Any = None  # engine.fitting.detect.FaceDetection
        self.fits: list[FitRecord] = []
        self.shape: np.ndarray | None = None  # the latest fit, with the user's corrections
        self.pinned: dict[int, tuple[float, float]] = {}
        self.manual: np.ndarray | None = None
        self.manual_origin = ""  # where the manual labelling came from ("NAME.pts", "accepted fit")
        self.comparison = None  # engine.fitting.fit_compare.FitComparison of the shown shape, or None
        self.comparison_note = ""  # why there is no comparison
        self._replay: int | None = None  # index into steps(), None = the final (corrected) fit

    # -- read access ---------------------------------------------------------------------------------------------
    @property
    def fit(self) -> Any:
        """The latest fit result (None before the first)."""
        return self.fits[-1].result if self.fits else None

    def steps(self) -> list[ReplayStep]:
        """Every step of every fit since the last fresh start, in order."""
        return [ReplayStep(k, rec, st) for k, rec in enumerate(self.fits) for st in rec.result.history]

    @property
    def n_steps(self) -> int:
        """Number of replay steps."""
        return sum(len(rec.result.history) for rec in self.fits)

    @property
    def replay(self) -> int | None:
        """The replayed step's index, or None at the final fit."""
        return self._replay

    def replay_step(self) -> ReplayStep | None:
        """The step the replay shows, or None at the final fit."""
        return None if self._replay is None else self.steps()[self._replay]

    def shown_shape(self) -> np.ndarray | None:
        """The shape drawn now: a history step while replaying, else the (corrected) fit."""
        step = self.replay_step()
        return step.shape if step is not None else self.shape

    # -- photo and fits ------------------------------------------------------------------------------------------
    def open(self, photo: Path | None, image: np.ndarray, *, manual: np.ndarray | None = None,
             manual_origin: str = "", detection: Any = None) -> None:
        """Show another photo (everything of the previous one is dropped)."""
        self.photo, self.image = (Path(photo) if photo is not None else None), image
        self.manual = None if manual is None else np.array(manual, dtype=float)
        self.manual_origin = manual_origin if manual is not None else ""
        self.detection = detection
        self.fits, self.shape, self.pinned, self._replay = [], None, {}, None
        self._notify(FitEvent.PHOTO)
        self._compare()

    def restart(self, detection: Any = None) -> None:
        """A fresh start (another box, another model): the fits, the corrections and the pins are dropped."""
        if detection is not None:
            self.detection = detection
        self.fits, self.shape, self.pinned, self._replay = [], None, {}, None
        self._notify(FitEvent.DETECTION, FitEvent.FIT, FitEvent.PINS)
        self._compare()

    def add_fit(self, result: Any, start: FitStart, pinned: Mapping[int, tuple[float, float]] | None = None) -> None:
        """A fit arrived: a fresh start replaces the session's fits, a refit is appended to them."""
        record = FitRecord(result, start, dict(pinned or {}))
        self.fits = [record] if start is not FitStart.REFIT else [*self.fits, record]
        self.shape = np.array(result.shape, dtype=float)
        # The fit is final for its pins; pins the user set while it ran are kept (the next refit has them).
        for i, xy in self.pinned.items():
            self.shape[i] = xy
        if result.detection is not None:
            self.detection = result.detection
        self._replay = None
        self._notify(FitEvent.FIT, FitEvent.SHAPE)
        self._compare()

    # -- corrections ---------------------------------------------------------------------------------------------
    def move_point(self, index: int, xy: tuple[float, float]) -> None:
        """Move point ``index`` (a drag in progress; not pinned yet)."""
        self._need_shape()
        self.shape[int(index)] = (float(xy[0]), float(xy[1]))
        self._notify(FitEvent.SHAPE)
        self._compare()

    def pin(self, index: int, xy: tuple[float, float]) -> None:
        """Put point ``index`` at ``xy`` and pin it there (the next refit keeps it exactly)."""
        self._need_shape()
        xy = (float(xy[0]), float(xy[1]))
        self.shape[int(index)] = xy
        self.pinned[int(index)] = xy
        self._notify(FitEvent.SHAPE, FitEvent.PINS)
        self._compare()

    def unpin_all(self) -> None:
        """Forget the pins (the shape stays as it is)."""
        if self.pinned:
            self.pinned = {}
            self._notify(FitEvent.PINS)

    def _need_shape(self) -> None:
        if self.shape is None:
            raise MienError("nothing to correct: no fit yet")

    # -- replay and labelling ------------------------------------------------------------------------------------
    def set_replay(self, index: int | None) -> None:
        """Show step ``index`` of :meth:`steps` (None, or the number of steps: the final fit)."""
        if index is not None and not 0 <= index < self.n_steps:
            index = None
        if index != self._replay:
            self._replay = index
            self._notify(FitEvent.REPLAY)
            self._compare()

    def set_manual(self, shape: np.ndarray | None, origin: str = "") -> None:
        """The manual labelling compared with (e.g. the fit just accepted as the photo's labelling)."""
        self.manual = None if shape is None else np.array(shape, dtype=float)
        self.manual_origin = origin if shape is not None else ""
        self._notify(FitEvent.MANUAL)
        self._compare()

    def _compare(self) -> None:
        from engine.fitting.fit_compare import compare_fit

        shape = self.shown_shape()
        self.comparison, self.comparison_note = None, ""
        if shape is None:
            pass
        elif self.manual is None:
            self.comparison_note = "No manual labelling beside this photo."
        elif self.scheme is None:
            self.comparison_note = "No landmark scheme to compare in."
        else:
            try:
                self.comparison = compare_fit(shape, self.manual, self.scheme)
            except MienError as exc:
                self.comparison_note = f"cannot compare with the manual labelling: {exc}"
        self._notify(FitEvent.COMPARISON)
