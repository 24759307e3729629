"""Blends, ``{base expression: strength}``: the one that reproduces a photo's own expression, and the way from one
blend to another (each strength linearly, so the way to an extreme passes the moderate shape), as an animation's
frames go."""

from __future__ import annotations

from collections.abc import Mapping

from engine.constants import BASE_EXPRESSIONS, NEUTRAL, STRENGTH_OF
from engine.errors import MienError


def source_blend(source: str) -> dict[str, float]:
    """The blend that reproduces the photo's own expression (``happy-moderate`` → ``{"happy": 0.5}``).

    Parameters
    ----------
    source : str
        An expression id (``neutral``, ``BASE-moderate``, ``BASE-extreme``).

    Returns
    -------
    dict of str to float
        Empty for neutral, else its base at 0.5 or 1.

    Raises
    ------
    MienError
        For an unknown expression.
    """
    if source == NEUTRAL:
        return {}
    base, _, intensity = source.partition("-")
    if base not in BASE_EXPRESSIONS or intensity not in STRENGTH_OF:
        raise MienError(f"unknown source expression {source!r}")
    return {base: STRENGTH_OF[intensity]}


def animation_blends(source: str, targets: Mapping[str, float], n_frames: int) -> list[dict[str, float]]:
    """Blends for ``n_frames`` frames from the photo as it is (t = 0: its own expression) to ``targets`` (t = 1).

    Each base expression's strength goes linearly from its value in the source blend to its target, so the
    Lagrange strength curve passes through the moderate shape on the way to the extreme one.

    Parameters
    ----------
    source : str
        The expression the photo shows.
    targets : mapping of str to float
        The last frame's blend.
    n_frames : int
        At least 2.

    Returns
    -------
    list of dict of str to float
        One blend per frame.
    """
    if n_frames < 2:
        raise MienError(f"an animation needs at least 2 frames, got {n_frames}")
    start = source_blend(source)
    return [blend_between(start, targets, k / (n_frames - 1)) for k in range(n_frames)]


def blend_between(start: Mapping[str, float], end: Mapping[str, float], t: float) -> dict[str, float]:
    """The blend a fraction ``t`` of the way from ``start`` (t = 0) to ``end`` (t = 1), each strength linearly.

    Parameters
    ----------
    start : mapping of str to float
        The blend at t = 0.
    end : mapping of str to float
        The blend at t = 1.
    t : float
        The fraction of the way.

    Returns
    -------
    dict of str to float
        Every expression of either blend at its interpolated strength.
    """
    names = list(dict.fromkeys([*start, *end]))
    return {n: (1 - t) * float(start.get(n, 0.0)) + t * float(end.get(n, 0.0)) for n in names}
