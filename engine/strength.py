"""Expression strength by quadratic Lagrange interpolation through neutral (s=0), moderate (½) and extreme (1).

``s_d = 2(s−½)(s−1)·s0 − 4s(s−1)·sm + 2s(s−½)·sf`` (the paper's printed eq. 15 is garbled). For ``s > 1`` the
parabola extrapolates (exaggeration, up to ``MAX_STRENGTH``); callers clamp the result to the PDM.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from engine.errors import ShapeError
from engine.validation import check_strength


def lagrange_weights(s: float) -> tuple[float, float, float]:
    """Weights ``(w_neutral, w_moderate, w_extreme)`` of the three nodes at strength ``s`` (they sum to 1)."""
    s = check_strength(s)
    return 2.0 * (s - 0.5) * (s - 1.0), -4.0 * s * (s - 1.0), 2.0 * s * (s - 0.5)


def interpolate(s0: ArrayLike, sm: ArrayLike, sf: ArrayLike, s: float) -> np.ndarray:
    """Shape (or any array) at strength ``s`` from the neutral ``s0``, moderate ``sm`` and extreme ``sf`` ones."""
    w0, wm, wf = lagrange_weights(s)
    try:
        nodes = [np.asarray(v, dtype=float) for v in (s0, sm, sf)]
    except (TypeError, ValueError):
        raise ShapeError("the neutral, moderate and extreme shapes must be numeric arrays") from None
    if not nodes[0].shape == nodes[1].shape == nodes[2].shape:
        raise ShapeError(f"the neutral, moderate and extreme shapes differ in shape: {[v.shape for v in nodes]}")
    return w0 * nodes[0] + wm * nodes[1] + wf * nodes[2]
