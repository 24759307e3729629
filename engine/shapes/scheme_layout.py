"""Whether a shape's points lie where a scheme's layout says: mirror pairs across the face in their named order
(``right_…`` on the subject's right), ``layout.above`` pairs down it in theirs, in the face's own axes. Catches a
file in another point order, or mirrored; a face turned in the image plane passes."""

from __future__ import annotations

import re

import numpy as np

from engine.errors import SchemeError

#: How far a point may lie on the wrong side of a layout relation, in units of the normalisation distance (the
#: outer eye corners): labelling noise on near-level points (closed lips) must pass, another point order not.
LAYOUT_TOLERANCE = 0.05


def side_of(name: str) -> int:
    """The side a point's name says: −1 the subject's right (a ``right`` token), +1 the left, else 0.

    Parameters
    ----------
    name : str
        A point name, e.g. ``right_eye_outer``.

    Returns
    -------
    int
        −1, +1 or 0.
    """
    tokens = set(re.split(r"[^a-z0-9]+", name.lower()))
    return (-1 if "right" in tokens else 0) + (1 if "left" in tokens else 0)


def sides_of(names: tuple[str, ...]) -> np.ndarray:
    """Per point the side its name gives (:func:`side_of`).

    Parameters
    ----------
    names : tuple of str
        A scheme's point names.

    Returns
    -------
    ndarray of int, shape (n_points,)
        −1, +1 or 0 per point.
    """
    return np.array([side_of(n) for n in names], dtype=int)


def layout_pairs(layout, names: tuple[str, ...]) -> tuple[tuple[int, int], ...]:
    """``layout.above`` of a scheme's JSON: pairs of point names (or indices), checked.

    Parameters
    ----------
    layout : dict
        The JSON's ``layout`` object.
    names : tuple of str
        The scheme's point names.

    Returns
    -------
    tuple of (int, int)
        (upper, lower) point indices.

    Raises
    ------
    SchemeError
        Not an object, a pair that is not two points, an unknown name or index, one point twice.
    """
    if not isinstance(layout, dict):
        raise SchemeError("'layout' must be an object")
    out = []
    for pair in layout.get("above", []):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise SchemeError(f"layout 'above' entries are [upper, lower] point pairs, got {pair!r}")
        idx = []
        for p in pair:
            if isinstance(p, str):
                if p not in names:
                    raise SchemeError(f"layout names an unknown point {p!r}")
                idx.append(names.index(p))
            elif isinstance(p, int) and not isinstance(p, bool) and 0 <= p < len(names):
                idx.append(p)
            else:
                raise SchemeError(f"layout point {p!r} is neither a point name nor an index")
        if idx[0] == idx[1]:
            raise SchemeError(f"layout pair {pair!r} names one point twice")
        out.append((idx[0], idx[1]))
    return tuple(out)


def layout_problems(shape: np.ndarray, names: tuple[str, ...], mirror: tuple[int, ...] | None,
                    normalisation: tuple[int, int], above: tuple[tuple[int, int], ...],
                    tolerance: float = LAYOUT_TOLERANCE) -> list[str]:
    """Where a checked ``shape`` (NaN for missing points) contradicts a layout, one sentence each (empty:
    consistent); :meth:`engine.shapes.scheme.LandmarkScheme.layout_problems` describes the rule.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Shape, pixel (x, y); NaN allowed.
    names : tuple of str
        The scheme's point names (their ``right``/``left`` tokens give each point's side).
    mirror : tuple of int or None
        The scheme's mirror permutation.
    normalisation : (int, int)
        The points whose distance is the unit.
    above : tuple of (int, int)
        Pairs (a, b): point a lies above point b on an upright face.
    tolerance : float, default LAYOUT_TOLERANCE (0.05)
        Allowed violation, as a fraction of the normalisation points' distance.

    Returns
    -------
    list of str
        One sentence per violated relation; empty if consistent (or if a normalisation point is missing).
    """
    ok = np.isfinite(shape).all(axis=1)
    a, b = normalisation
    if not (ok[a] and ok[b]):
        return []
    unit = float(np.linalg.norm(shape[a] - shape[b]))
    if unit <= 0:
        return [f"its normalisation points {names[a]!r} and {names[b]!r} coincide"]
    sides = sides_of(names)
    pairs = [] if mirror is None else [
        (i, j) for i, j in enumerate(mirror) if sides[i] < 0 < sides[j] and ok[i] and ok[j]]
    across = np.array([1.0, 0.0])
    if pairs:
        r, l = np.array(pairs).T
        v = (shape[l] - shape[r]).sum(axis=0)
        if np.linalg.norm(v) > 1e-9 * unit:
            across = v / np.linalg.norm(v)
    down = np.array([-across[1], across[0]])
    out = []
    for i, j in pairs:
        if (shape[j] - shape[i]) @ across < -tolerance * unit:
            out.append(f"{names[j]!r} ({j}) lies on the subject's right of {names[i]!r} ({i})")
    for i, j in above:
        if ok[i] and ok[j] and (shape[j] - shape[i]) @ down < -tolerance * unit:
            out.append(f"{names[i]!r} ({i}) lies below {names[j]!r} ({j})")
    return out
