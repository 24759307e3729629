"""Landmark names as the GUI shows them: one spelling everywhere (``jaw_05`` → ``jaw 05``), in the labelling
messages, undo steps, the inspector and the synthesis view alike."""

from __future__ import annotations


def point_name(name: str) -> str:
    """A scheme's landmark name for people: ``right_eye_upper_lid_1`` → ``right eye upper lid 1``."""
    return name.replace("_", " ")
