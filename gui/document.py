"""The labelling document: one image's landmarks, per-point states, selection, mode and undo diffs — no Qt.

Widgets observe a :class:`LandmarkDocument` through plain callbacks (``add_observer``) and change it only through
its methods. Every edit produces one :class:`Diff` (before/after of the points it touched); a whole mouse drag is
one diff (``begin_drag`` … ``drag_to`` … ``end_drag``). New diffs go to the document's recorder: by default its own
:class:`History`; the Qt layer installs a recorder that pushes them onto a ``QUndoStack`` instead.
Landmarks are ``(n_points, 2)`` float64 pixel ``(x, y)``, NaN where a point has no position.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterable

import numpy as np

from engine.shapes.scheme import LandmarkScheme
from gui.names import point_name
from gui.observable import Observable

DOCUMENT_FORMAT = "mien-labels"
DOCUMENT_FORMAT_VERSION = 1


class PointState(Enum):
    """What is known about one landmark."""

    MISSING = "missing"  # not placed yet (no position)
    PLACED = "placed"  # placed or confirmed by the user
    SKIPPED = "skipped"  # deliberately left without a position
    OCCLUDED = "occluded"  # placed at a guessed position; hidden in the photo
    SUGGESTED = "suggested"  # derived, mirrored or auto-fitted; not yet confirmed


#: States that carry a position.
POSITIONED = frozenset({PointState.PLACED, PointState.OCCLUDED, PointState.SUGGESTED})
#: States a suggestion may overwrite.
OPEN = frozenset({PointState.MISSING, PointState.SUGGESTED})


class Mode(Enum):
    """What a click on empty canvas does."""

    PLACE = "place"  # place the next point and advance
    EDIT = "edit"  # select (drags still move points)


@dataclass(frozen=True, eq=False)
class Diff:
    """One undoable edit: the points ``indices`` before and after."""

    label: str
    indices: tuple[int, ...]
    before_points: np.ndarray  # (k, 2)
    before_states: tuple[PointState, ...]
    after_points: np.ndarray  # (k, 2)
    after_states: tuple[PointState, ...]

    def inverted(self) -> "Diff":
        """The diff that undoes this one."""
        return Diff(f"undo {self.label}", self.indices, self.after_points, self.after_states,
                    self.before_points, self.before_states)

    def merged(self, later: "Diff") -> "Diff | None":
        """This diff followed by ``later`` as one step, when both nudge the same points (successive arrow presses
        are one undo step, as a drag is); None when they do not merge."""
        if self.label != NUDGE or later.label != NUDGE or self.indices != later.indices:
            return None
        return Diff(NUDGE, self.indices, self.before_points, self.before_states, later.after_points,
                    later.after_states)


#: The label of nudge diffs (they merge, see :meth:`Diff.merged`).
NUDGE = "nudge"


class History:
    """A plain undo/redo list of diffs for one document (the Qt layer uses a QUndoStack instead)."""

    def __init__(self) -> None:
        self.done: list[Diff] = []
        self.undone: list[Diff] = []

    def record(self, diff: Diff) -> None:
        """Remember a new edit (clears the redo list); successive nudges of the same points are one step."""
        merged = self.done[-1].merged(diff) if self.done and not self.undone else None
        if merged is not None:
            self.done[-1] = merged
        else:
            self.done.append(diff)
        self.undone.clear()


class LandmarkDocument(Observable[str]):
    """Landmarks of one image being labelled in a scheme; observers are called with ``"points"``,
    ``"selection"``, ``"current"`` or ``"mode"``."""

    def __init__(self, scheme: LandmarkScheme, points: np.ndarray | None = None,
                 states: Iterable[PointState] | None = None) -> None:
        super().__init__()
        n = scheme.n_points
        self.scheme = scheme
        self._points = np.full((n, 2), np.nan) if points is None else np.array(points, dtype=float).reshape(n, 2)
        if states is None:
            states = [PointState.PLACED if np.isfinite(p).all() else PointState.MISSING for p in self._points]
        self._states = list(states)
        if len(self._states) != n:
            raise ValueError(f"{len(self._states)} states for {n} points")
        for i, s in enumerate(self._states):  # a state without a position cannot claim one, and vice versa
            if s in POSITIONED and not np.isfinite(self._points[i]).all():
                self._states[i] = PointState.MISSING
            if s not in POSITIONED:
                self._points[i] = np.nan
        self._selection: frozenset[int] = frozenset()
        self._mode = Mode.PLACE
        self._current: int | None = self._next_missing(0)
        self.history = History()
        self.recorder: Callable[[Diff], None] = self.history.record
        self._drag: tuple[tuple[int, ...], np.ndarray, tuple[PointState, ...]] | None = None
        self.occlude_next = False
        #: ``auto_suggest(points) -> (positions, mask)``: suggestions refreshed after every edit, in the same diff
        #: (the labelling view installs the scheme's derived points here).
        self.auto_suggest: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None

    # -- read access ---------------------------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of landmarks in the scheme."""
        return self.scheme.n_points

    @property
    def points(self) -> np.ndarray:
        """Read-only ``(n_points, 2)`` view of the positions (NaN where none)."""
        v = self._points.view()
        v.flags.writeable = False
        return v

    @property
    def states(self) -> tuple[PointState, ...]:
        """Per-point states."""
        return tuple(self._states)

    def state(self, i: int) -> PointState:
        """State of point ``i``."""
        return self._states[i]

    @property
    def selection(self) -> frozenset[int]:
        """Selected point indices."""
        return self._selection

    @property
    def mode(self) -> Mode:
        """The interaction mode."""
        return self._mode

    @property
    def current(self) -> int | None:
        """The point a click will place next (None when every point has a position or is skipped)."""
        return self._current

    def count(self, *states: PointState) -> int:
        """How many points are in any of ``states``."""
        return sum(s in states for s in self._states)

    @property
    def n_done(self) -> int:
        """Points the user has placed (occluded ones included). A skipped point is not done: it has no position,
        so the shape stays incomplete (no ``.pts``, not trained on) until it is placed."""
        return self.count(PointState.PLACED, PointState.OCCLUDED)

    @property
    def is_complete(self) -> bool:
        """Whether every point has a position (suggestions included)."""
        return all(s in POSITIONED for s in self._states)

    @property
    def has_unconfirmed(self) -> bool:
        """Whether some points are suggestions awaiting confirmation."""
        return PointState.SUGGESTED in self._states

    # -- non-undoable view state ---------------------------------------------------------------------------------
    def set_mode(self, mode: Mode) -> None:
        """Switch between placing and editing."""
        if mode != self._mode:
            self._mode = mode
            self._notify("mode")

    def set_current(self, i: int | None) -> None:
        """Choose the point a click places next."""
        if i is not None and not 0 <= i < self.n_points:
            raise IndexError(f"point {i} out of range 0…{self.n_points - 1}")
        if i != self._current:
            self._current = i
            self.occlude_next = False
            self._notify("current")

    def select(self, indices: Iterable[int], *, add: bool = False) -> None:
        """Select ``indices`` (added to the selection with ``add``)."""
        new = frozenset(int(i) for i in indices if 0 <= int(i) < self.n_points)
        new = (self._selection | new) if add else new
        if new != self._selection:
            self._selection = new
            self._notify("selection")

    def _next_missing(self, start: int) -> int | None:
        n = self.n_points
        for k in range(n):
            i = (start + k) % n
            if self._states[i] == PointState.MISSING:
                return i
        return None

    # -- edits ---------------------------------------------------------------------------------------------------
    def _edit(self, label: str, indices: Iterable[int], points: np.ndarray, states: Iterable[PointState]) -> Diff | None:
        idx = tuple(int(i) for i in indices)
        if not idx:
            return None
        after_p = np.array(points, dtype=float).reshape(len(idx), 2)
        after_s = tuple(states)
        before_p = self._points[list(idx)].copy()
        before_s = tuple(self._states[i] for i in idx)
        same_p = np.array_equal(before_p, after_p, equal_nan=True)
        if same_p and before_s == after_s:
            return None
        self._write(idx, after_p, after_s)
        idx, before_p, before_s, after_p, after_s = self._with_auto_suggestions(idx, before_p, before_s)
        diff = Diff(label, idx, before_p, before_s, after_p, after_s)
        self.recorder(diff)
        return diff

    def _with_auto_suggestions(self, idx, before_p, before_s):
        """Refresh the automatic suggestions (e.g. derived points) after an edit, inside the same diff."""
        extra = []
        if self.auto_suggest is not None:
            proposal, mask = self.auto_suggest(self._points.copy())
            ok = np.asarray(mask, bool) & np.isfinite(proposal).all(axis=1)
            for i in np.flatnonzero(ok):
                i = int(i)
                if i in idx or self._states[i] not in OPEN:
                    continue
                if self._states[i] == PointState.SUGGESTED and np.array_equal(self._points[i], proposal[i]):
                    continue
                extra.append((i, self._points[i].copy(), self._states[i]))
                self._points[i] = proposal[i]
                self._states[i] = PointState.SUGGESTED
            if extra:
                self._notify("points")
        all_idx = tuple(idx) + tuple(i for i, _, _ in extra)
        if extra:
            before_p = np.vstack([before_p, [p for _, p, _ in extra]])
            before_s = tuple(before_s) + tuple(s for _, _, s in extra)
        after_p = self._points[list(all_idx)].copy()
        after_s = tuple(self._states[i] for i in all_idx)
        return all_idx, before_p, before_s, after_p, after_s

    def _write(self, idx: tuple[int, ...], points: np.ndarray, states: tuple[PointState, ...]) -> None:
        self._points[list(idx)] = points
        for i, s in zip(idx, states):
            self._states[i] = s
        self._notify("points")

    def apply(self, diff: Diff, *, reverse: bool = False) -> None:
        """Apply a recorded diff (``reverse`` = undo it); not recorded again."""
        if reverse:
            diff = diff.inverted()
        states = diff.after_states
        self._write(diff.indices, diff.after_points, states)
        reopened = [i for i, s in zip(diff.indices, states) if s == PointState.MISSING]
        if reopened:  # undoing a placement makes that point the next one to place again
            self._current = min(reopened)
        elif self._current is None or self._states[self._current] != PointState.MISSING:
            self._current = self._next_missing(0 if self._current is None else self._current)
        self._notify("current")

    def undo(self) -> bool:
        """Undo the last edit of the built-in history; False if there is none."""
        if not self.history.done:
            return False
        diff = self.history.done.pop()
        self.history.undone.append(diff)
        self.apply(diff, reverse=True)
        return True

    def redo(self) -> bool:
        """Redo the last undone edit of the built-in history; False if there is none."""
        if not self.history.undone:
            return False
        diff = self.history.undone.pop()
        self.history.done.append(diff)
        self.apply(diff)
        return True

    def place(self, i: int, xy: tuple[float, float], *, advance: bool = True) -> Diff | None:
        """Put point ``i`` at ``xy`` (placed, or occluded if ``occlude_next``) and move on to the next missing one."""
        if not np.isfinite(xy).all():
            raise ValueError(f"position {xy} is not finite")
        state = PointState.OCCLUDED if self.occlude_next else PointState.PLACED
        self.occlude_next = False
        diff = self._edit(f"place {point_name(self.scheme.names[i])}", [i], [xy], [state])
        if advance:
            self._current = self._next_missing(i + 1)
            self._notify("current")
        return diff

    def place_current(self, xy: tuple[float, float]) -> Diff | None:
        """Place the current point at ``xy``; None when there is nothing left to place."""
        if self._current is None:
            return None
        return self.place(self._current, xy)

    def skip_current(self) -> Diff | None:
        """Mark the current point skipped (no position) and advance."""
        i = self._current
        if i is None:
            return None
        diff = self._edit(f"skip {point_name(self.scheme.names[i])}", [i], [(np.nan, np.nan)], [PointState.SKIPPED])
        self._current = self._next_missing(i + 1)
        self._notify("current")
        return diff

    def toggle_occluded(self, indices: Iterable[int] | None = None) -> Diff | None:
        """Flip placed ↔ occluded for positioned points (default: the selection); for the unplaced current point,
        the next placement is marked occluded."""
        idx = sorted(self._selection if indices is None else set(indices))
        idx = [i for i in idx if self._states[i] in POSITIONED]
        if not idx:
            if self._current is not None:
                self.occlude_next = not self.occlude_next
                self._notify("current")
            return None
        occluded = all(self._states[i] == PointState.OCCLUDED for i in idx)
        new = PointState.PLACED if occluded else PointState.OCCLUDED
        return self._edit("mark occluded" if new == PointState.OCCLUDED else "mark visible",
                          idx, self._points[idx], [new] * len(idx))

    def delete(self, indices: Iterable[int] | None = None) -> Diff | None:
        """Remove the positions of ``indices`` (default: the selection); the first becomes current."""
        idx = sorted(self._selection if indices is None else set(indices))
        idx = [i for i in idx if self._states[i] != PointState.MISSING]
        diff = self._edit("delete points", idx, np.full((len(idx), 2), np.nan), [PointState.MISSING] * len(idx))
        if diff is not None:
            self._selection = self._selection - set(idx)
            self._current = idx[0]
            self._notify("selection", "current")
        return diff

    def nudge(self, delta: tuple[float, float], indices: Iterable[int] | None = None) -> Diff | None:
        """Move positioned points (default: the selection) by ``delta`` pixels."""
        idx = sorted(self._selection if indices is None else set(indices))
        idx = [i for i in idx if self._states[i] in POSITIONED]
        moved = self._points[idx] + np.asarray(delta, dtype=float)
        return self._edit(NUDGE, idx, moved, [self._moved_state(i) for i in idx])

    def _moved_state(self, i: int) -> PointState:
        """Moving a suggestion confirms it; occluded stays occluded."""
        return PointState.OCCLUDED if self._states[i] == PointState.OCCLUDED else PointState.PLACED

    def accept(self, indices: Iterable[int] | None = None) -> Diff | None:
        """Confirm suggestions (default: all of them)."""
        idx = [i for i in (range(self.n_points) if indices is None else sorted(set(indices)))
               if self._states[i] == PointState.SUGGESTED]
        return self._edit("accept suggestions", idx, self._points[idx], [PointState.PLACED] * len(idx))

    def suggest(self, points: np.ndarray, label: str, mask: np.ndarray | None = None) -> Diff | None:
        """Offer positions for open points (missing or suggested) where ``mask`` and the position is finite."""
        points = np.asarray(points, dtype=float).reshape(self.n_points, 2)
        ok = np.isfinite(points).all(axis=1)
        if mask is not None:
            ok &= np.asarray(mask, dtype=bool)
        idx = [i for i in np.flatnonzero(ok) if self._states[i] in OPEN]
        diff = self._edit(label, idx, points[idx], [PointState.SUGGESTED] * len(idx))
        if diff is not None and self._current is not None and self._states[self._current] != PointState.MISSING:
            self._current = self._next_missing(self._current)
            self._notify("current")
        return diff

    # -- drags: one diff per gesture -----------------------------------------------------------------------------
    def begin_drag(self, indices: Iterable[int]) -> None:
        """Start moving positioned points; positions change live, the diff is recorded by :meth:`end_drag`."""
        idx = tuple(i for i in sorted(set(indices)) if self._states[i] in POSITIONED)
        self._drag = (idx, self._points[list(idx)].copy(), tuple(self._states[i] for i in idx))

    @property
    def dragging(self) -> bool:
        """Whether a drag is in progress."""
        return self._drag is not None

    def drag_to(self, delta: tuple[float, float]) -> None:
        """Move the dragged points to their start positions + ``delta`` (not recorded yet)."""
        if self._drag is None:
            return
        idx, start, _ = self._drag
        if idx:
            self._points[list(idx)] = start + np.asarray(delta, dtype=float)
            self._notify("points")

    def end_drag(self) -> Diff | None:
        """Finish the drag: record one diff from the start to the final positions (None if nothing moved)."""
        if self._drag is None:
            return None
        idx, start, states = self._drag
        self._drag = None
        if not idx:
            return None
        final = self._points[list(idx)].copy()
        self._points[list(idx)] = start  # rewind, then replay as one recorded edit
        for i, s in zip(idx, states):
            self._states[i] = s
        return self._edit("move points", idx, final, [self._moved_state(i) for i in idx])

    # -- serialisation (the sidecar file and the recovery journal) ----------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready state: scheme name, positions (null where none) and states."""
        return {
            "format": DOCUMENT_FORMAT,
            "format_version": DOCUMENT_FORMAT_VERSION,
            "scheme": self.scheme.name,
            "points": [None if not np.isfinite(p).all() else [float(p[0]), float(p[1])] for p in self._points],
            "states": [s.value for s in self._states],
        }

    @classmethod
    def from_dict(cls, scheme: LandmarkScheme, data: dict) -> "LandmarkDocument":
        """Inverse of :meth:`to_dict` (raises ValueError on a foreign or malformed record)."""
        if not isinstance(data, dict) or data.get("format") != DOCUMENT_FORMAT:
            raise ValueError("not a Mien labels record")
        if data.get("scheme") != scheme.name:
            raise ValueError(f"labels are in scheme {data.get('scheme')!r}, not {scheme.name!r}")
        raw, states = data.get("points"), data.get("states")
        if not isinstance(raw, list) or not isinstance(states, list) or len(raw) != scheme.n_points \
                or len(states) != scheme.n_points:
            raise ValueError(f"labels record must hold {scheme.n_points} points and states")
        try:  # a record from disk may hold anything: every malformed point or state is a ValueError
            if not all(p is None or isinstance(p, list) and len(p) == 2 for p in raw):
                raise TypeError
            pts = np.array([[np.nan, np.nan] if p is None else [float(p[0]), float(p[1])] for p in raw], dtype=float)
            point_states = [PointState(s) for s in states]
        except (TypeError, ValueError, OverflowError):
            raise ValueError("labels record holds a malformed point or state") from None
        if np.isinf(pts).any():
            raise ValueError("labels record holds an infinite coordinate")
        return cls(scheme, pts, point_states)
