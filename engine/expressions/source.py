"""The expression a photo shows: the one given (``--from happy-moderate``), or for ``"auto"`` the one recognised
from its face and landmarks (:mod:`engine.expressions.fusion`; from the landmarks alone where there is no photo),
taken as neutral where the recognition is unsure; and how that was decided, in words."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from engine.expressions.expression import ExpressionModel

AUTO = "auto"
#: ``--from auto`` takes a recognised expression only this sure of its base; below it the photo is taken as
#: neutral: taking an expression off that is not there does as much harm as stacking one on top of another, and the
#: unsure cases are mostly near-neutral faces (CK+: confidence 0.50 on average when wrong, 0.83 when right).
AUTO_MIN_CONFIDENCE = 0.5


def resolve_source(source: str, shape: np.ndarray, model: "ExpressionModel", image: np.ndarray | None = None):
    """The expression a photo shows: ``source`` itself, or for ``"auto"`` the recognised one.

    With the photo's ``image`` (and a model on iBUG-68 / face78 landmarks) the face's appearance and shape are read
    together (:class:`engine.expressions.fusion.Fusion`); the photo is taken as neutral unless that answer is sure
    enough, a reader alone agrees and the landmarks show it (:meth:`engine.expressions.fusion.FusedRecognition.taken`).
    Without it (landmarks alone, e.g. a reference shape) the shape recogniser decides, neutral when less sure than
    :data:`AUTO_MIN_CONFIDENCE`.

    Parameters
    ----------
    source : str
        An expression id, or ``"auto"``.
    shape : ndarray, shape (n, 2)
        The photo's landmarks.
    model : ExpressionModel
        Recognises the expression.
    image : ndarray, optional
        The photo (pixels the landmarks lie on).

    Returns
    -------
    tuple of (str, Recognition or FusedRecognition or None)
        The expression id taken, and the recognition behind it (None unless ``"auto"``).
    """
    if source != AUTO:
        return source, None
    from engine.constants import NEUTRAL
    from engine.expressions.fusion import Fusion, supports
    from engine.expressions.recognition import Recogniser

    if image is not None and supports(model):
        found = Fusion(Recogniser(model)).recognise(image, shape)
        return found.taken()[0], found
    found = Recogniser(model).recognise(shape)
    return (found.expression if found.confidence >= AUTO_MIN_CONFIDENCE else NEUTRAL), found


def describe(found) -> str:
    """How ``--from auto`` decided, for the command's output line.

    Parameters
    ----------
    found : Recognition or FusedRecognition
        What ``--from auto`` recognised.

    Returns
    -------
    str
        E.g. ``recognised, confidence 0.93``, or why it was taken as neutral.
    """
    if hasattr(found, "taken"):  # appearance and shape fused: the decision gives its own reason
        return found.taken()[1]
    if found.confidence >= AUTO_MIN_CONFIDENCE:
        return f"recognised, confidence {found.confidence:.2f}"
    return (f"recognised {found.expression} with confidence {found.confidence:.2f} only "
            f"(< {AUTO_MIN_CONFIDENCE}), so taken as neutral")
