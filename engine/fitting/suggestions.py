"""Suggested positions for open landmarks (derived points, the mirror helper, a whole-face start for a fit)."""

from __future__ import annotations

import numpy as np

from engine.errors import MienError
from engine.shapes.procrustes import SimilarityTransform
from engine.shapes.scheme import LandmarkScheme

#: Minimum number of point pairs known on both sides before the mirror helper trusts its axis.
MIN_MIRROR_PAIRS = 3


def derived_suggestions(scheme: LandmarkScheme, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the scheme's derived points (e.g. face78's 68–77 from iBUG-68 neighbours) and their mask.

    Parameters
    ----------
    scheme : LandmarkScheme
        The labelling's scheme.
    points : ndarray, shape (n_points, 2)
        Current positions, pixel (x, y); NaN for open points.

    Returns
    -------
    positions : ndarray, shape (n_points, 2)
        Suggested positions of the derived points, NaN elsewhere (and where a source point is open).
    mask : ndarray of bool, shape (n_points,)
        True where a position is suggested.
    """
    out = np.full((scheme.n_points, 2), np.nan)
    mask = np.zeros(scheme.n_points, dtype=bool)
    for source in scheme.derivations:
        shape, derived = scheme.derive_from(scheme.project_to(points, source), source)
        take = derived & ~mask
        out[take] = shape[take]
        mask |= derived
    return out, mask & np.isfinite(out).all(axis=1)


def mirror_suggestions(scheme: LandmarkScheme, points: np.ndarray) -> np.ndarray:
    """Positions for points whose mirror partner is placed, reflected about the face's own symmetry axis.

    The scheme's mirror (x-flip + relabelling) is aligned back onto the placed points with a similarity
    transform; that composite is the reflection about the face's axis. Raises MienError when too few
    points are known on both sides to find the axis.

    Parameters
    ----------
    scheme : LandmarkScheme
        The labelling's scheme (with mirror pairs).
    points : ndarray, shape (n_points, 2)
        Current positions, pixel (x, y); NaN for open points.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Suggestions for open points whose partner is placed; NaN elsewhere.

    Raises
    ------
    MienError
        The scheme has no mirror pairs, or fewer than ``MIN_MIRROR_PAIRS`` points are known with their partners.
    """
    if scheme.mirror is None:
        raise MienError(f"scheme {scheme.name!r} defines no mirror pairs")
    pts = np.asarray(points, dtype=float)
    flipped = scheme.mirror_shape(pts, width=0.0)
    both = np.isfinite(flipped).all(axis=1) & np.isfinite(pts).all(axis=1)
    if both.sum() < MIN_MIRROR_PAIRS:
        raise MienError(f"mirror needs at least {MIN_MIRROR_PAIRS} points known on both sides or on the midline "
                        f"(e.g. nose bridge, chin); {int(both.sum())} known")
    t = SimilarityTransform.estimate(flipped[both], pts[both])
    out = np.full_like(pts, np.nan)
    want = np.isfinite(flipped).all(axis=1) & ~np.isfinite(pts).all(axis=1)
    out[want] = t(flipped[want])
    return out


#: Points placed by hand before auto-fit starts from them instead of the face detector.
MIN_INIT_POINTS = 3


def initial_shape(mean: np.ndarray, points: np.ndarray, placed: np.ndarray) -> np.ndarray | None:
    """A whole-face start for a fit: the canonical ``mean`` shape aligned onto the placed points (None if too few).

    Parameters
    ----------
    mean : ndarray, shape (n_points, 2)
        Canonical shape (any frame).
    points : ndarray, shape (n_points, 2)
        Current positions, pixel (x, y); NaN for open points.
    placed : ndarray of bool, shape (n_points,)
        Points placed by hand.

    Returns
    -------
    ndarray, shape (n_points, 2) or None
        ``mean`` moved by the similarity fitted on the placed points; None with fewer than ``MIN_INIT_POINTS``.
    """
    placed = np.asarray(placed, dtype=bool) & np.isfinite(points).all(axis=1)
    if placed.sum() < MIN_INIT_POINTS:
        return None
    t = SimilarityTransform.estimate(np.asarray(mean, dtype=float)[placed], np.asarray(points, dtype=float)[placed])
    return t(mean)
