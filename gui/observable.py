"""Observer lists for the Qt-free models (labelling document, fit session, synthesis state): widgets register a
callback and are told what changed; the models never import Qt."""

from __future__ import annotations

from typing import Callable, Generic, TypeVar

E = TypeVar("E")


class Observable(Generic[E]):
    """A model that calls its observers with an event (what changed) after every change."""

    def __init__(self) -> None:
        self._observers: list[Callable[[E], None]] = []

    def add_observer(self, callback: Callable[[E], None]) -> None:
        """Call ``callback(event)`` after every change."""
        self._observers.append(callback)

    def remove_observer(self, callback: Callable[[E], None]) -> None:
        """Stop calling ``callback``."""
        if callback in self._observers:
            self._observers.remove(callback)

    def _notify(self, *events: E) -> None:
        for e in events:
            for cb in list(self._observers):
                cb(e)
