"""Compare a fitted shape with a manual labelling: per-point error and the normalised mean error (NME)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.errors import ShapeError
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.validation import check_shape


@dataclass(frozen=True)
class FitComparison:
    """Per-point Euclidean error (pixels, NaN where the manual point is missing) and the NME."""

    errors: np.ndarray  # (n_points,)
    normaliser: float  # distance between the scheme's normalisation points on the manual shape (pixels)
    nme: float  # mean error over the present points / normaliser

    @property
    def mean_error(self) -> float:
        """Mean per-point error in pixels over the points the manual labelling has."""
        return float(np.nanmean(self.errors))


def compare_fit(fitted: np.ndarray, manual: np.ndarray, scheme: LandmarkScheme) -> FitComparison:
    """Per-point error of ``fitted`` against ``manual`` and the NME normalised by ``scheme.normalisation``
    (outer eye corners for face78/iBUG-68: the 300-W inter-ocular convention).

    Parameters
    ----------
    fitted : ndarray, shape (n_points, 2)
        Fitted shape, pixel (x, y), complete.
    manual : ndarray, shape (n_points, 2)
        Manual labelling, pixel (x, y); NaN for points it lacks.
    scheme : LandmarkScheme
        The shapes' scheme; its normalisation points give the NME's distance.

    Returns
    -------
    FitComparison
        Per-point errors (pixels, NaN where ``manual`` lacks the point), the normalising distance and the NME.

    Raises
    ------
    ShapeError
        Malformed shapes, missing or coincident normalisation points, or no manual point at all.
    """
    fitted = check_shape(fitted, scheme.n_points, what="fitted shape")
    manual = check_shape(manual, scheme.n_points, allow_nan=True, what="manual shape")
    errors = np.linalg.norm(fitted - manual, axis=1)
    i, j = scheme.normalisation
    d = float(np.linalg.norm(manual[i] - manual[j]))
    if not np.isfinite(d) or d <= 0:
        raise ShapeError(f"manual shape lacks a usable normalisation distance between points {i} and {j}")
    present = ~np.isnan(errors)
    if not present.any():
        raise ShapeError("manual shape has no points to compare")
    return FitComparison(errors, d, float(errors[present].mean() / d))
