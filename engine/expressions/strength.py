"""Expression strength by quadratic Lagrange interpolation through neutral (s=0), moderate (½) and extreme (1).

``s_d = 2(s−½)(s−1)·s0 − 4s(s−1)·sm + 2s(s−½)·sf`` (the paper's printed eq. 15 is garbled). For ``s > 1`` the
parabola extrapolates (exaggeration, up to ``MAX_STRENGTH``); callers clamp the result to the PDM. A model that knows
only one intensity of an expression interpolates linearly through neutral and that one (:func:`strength_weights`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from engine.errors import ShapeError
from engine.shapes.validation import check_strength


def lagrange_weights(s: float) -> tuple[float, float, float]:
    """Weights ``(w_neutral, w_moderate, w_extreme)`` of the three nodes at strength ``s`` (they sum to 1).

    Parameters
    ----------
    s : float
        Strength 0 … ``MAX_STRENGTH`` (1.5); 0 neutral, ½ moderate, 1 extreme.

    Returns
    -------
    (float, float, float)
        ``(2(s−½)(s−1), −4s(s−1), 2s(s−½))``.

    Raises
    ------
    MienError
        ``s`` is not a finite number within 0 … ``MAX_STRENGTH``.
    """
    s = check_strength(s)
    return 2.0 * (s - 0.5) * (s - 1.0), -4.0 * s * (s - 1.0), 2.0 * s * (s - 0.5)


def strength_weights(s: float, has_moderate: bool = True, has_extreme: bool = True) -> tuple[float, float]:
    """Weights ``(w_moderate, w_extreme)`` of an expression's displacements from neutral at strength ``s``.

    Parameters
    ----------
    s : float
        Strength 0 … ``MAX_STRENGTH``.
    has_moderate, has_extreme : bool
        Which intensities are known (at least one).

    Returns
    -------
    (float, float)
        With both: the quadratic Lagrange weights (:func:`lagrange_weights`). With the extreme only: the line
        through neutral (0) and extreme (1), ``(0, s)``. With the moderate only: the line through neutral and
        moderate (½), ``(2s, 0)``.

    Raises
    ------
    MienError
        ``s`` is not a finite number within 0 … ``MAX_STRENGTH``.
    ShapeError
        Neither intensity is known.
    """
    s = check_strength(s)
    if has_moderate and has_extreme:
        return lagrange_weights(s)[1:]
    if has_extreme:
        return 0.0, s
    if has_moderate:
        return 2.0 * s, 0.0
    raise ShapeError("strength_weights needs the moderate or the extreme intensity")


def interpolate(s0: ArrayLike, sm: ArrayLike, sf: ArrayLike, s: float) -> np.ndarray:
    """Shape (or any array) at strength ``s`` from the neutral ``s0``, moderate ``sm`` and extreme ``sf`` ones.

    Parameters
    ----------
    s0, sm, sf : array_like
        Neutral, moderate and extreme values, all of one shape (e.g. ``(n_points, 2)`` shapes).
    s : float
        Strength 0 … ``MAX_STRENGTH`` (1.5).

    Returns
    -------
    ndarray
        ``w0·s0 + wm·sm + wf·sf`` with the :func:`lagrange_weights` of ``s``, same shape as the inputs.

    Raises
    ------
    ShapeError
        Non-numeric inputs or inputs of different shapes.
    MienError
        ``s`` out of range.
    """
    w0, wm, wf = lagrange_weights(s)
    try:
        nodes = [np.asarray(v, dtype=float) for v in (s0, sm, sf)]
    except (TypeError, ValueError):
        raise ShapeError("the neutral, moderate and extreme shapes must be numeric arrays") from None
    if not nodes[0].shape == nodes[1].shape == nodes[2].shape:
        raise ShapeError(f"the neutral, moderate and extreme shapes differ in shape: {[v.shape for v in nodes]}")
    return w0 * nodes[0] + wm * nodes[1] + wf * nodes[2]
