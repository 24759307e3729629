"""Face regions (brows, eyes, mouth, jaw) and a strength per region on top of an expression.

A region is the union of the scheme's landmark groups whose names say it (``left_brow`` and ``right_brow`` are
*brows* …), so any scheme with named groups works. A region's strength multiplies the movement of its points;
points in no region move as the expression says (factor 1). The factors are blended across region borders by a
Gaussian over landmark distance (σ = 6 % of the outer-eye-corner distance): a point whose neighbours move by other
factors takes a little of theirs, so no landmark moves against its neighbours abruptly; inside a region the factor
stays within a few percent of the one asked for.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from engine.errors import MienError

#: Region → words in group names that belong to it.
REGIONS = {"brows": ("brow",), "eyes": ("eye", "pupil", "lid"), "mouth": ("lip", "mouth", "teeth"),
           "jaw": ("jaw", "chin")}
MAX_REGION_STRENGTH = 2.0
BLEND_SIGMA = 0.06  # of the outer-eye-corner distance (0.10 let the nose move the upper lip by 17 %)


def region_points(scheme) -> dict[str, np.ndarray]:
    """Region name → the scheme's point indices in it (regions the scheme has no group for are left out).

    Parameters
    ----------
    scheme : LandmarkScheme
        Its group names say the regions (``left_brow`` is in *brows*).

    Returns
    -------
    dict of str to ndarray of int
        Point indices per region the scheme has.
    """
    out = {}
    for region, words in REGIONS.items():
        idx = sorted({i for name, members in scheme.groups.items() if any(w in name.lower() for w in words)
                      for i in members})
        if idx:
            out[region] = np.asarray(idx, dtype=int)
    return out


def parse_regions(items: list[str] | tuple[str, ...]) -> dict[str, float]:
    """``["mouth=0.5", "brows=1.2"]`` (or ``"mouth=0.5,brows=1.2"`` items) → ``{"mouth": 0.5, "brows": 1.2}``.

    Parameters
    ----------
    items : list or tuple of str
        ``REGION=STRENGTH`` items as ``--region`` gives them.

    Returns
    -------
    dict of str to float
        Factor per region.

    Raises
    ------
    MienError
        For an unknown region, a factor that is no number or out of 0 … 2, or a region given twice.
    """
    out: dict[str, float] = {}
    for item in (part for it in items for part in it.split(",") if part.strip()):
        name, sep, value = item.strip().partition("=")
        if not sep or name not in REGIONS:
            raise MienError(f"--region {item!r}: expected REGION=STRENGTH with REGION one of {', '.join(REGIONS)}")
        try:
            s = float(value)
        except ValueError:
            raise MienError(f"--region {item!r}: strength {value!r} is not a number") from None
        if not 0.0 <= s <= MAX_REGION_STRENGTH:
            raise MienError(f"--region {item!r}: strength must be between 0 and {MAX_REGION_STRENGTH}")
        if name in out:
            raise MienError(f"--region {name} is given twice")
        out[name] = s
    return out


def region_weights(scheme, reference: np.ndarray, strengths: Mapping[str, float]) -> np.ndarray:
    """(n_points,) movement factor per landmark: each region's strength, 1 elsewhere, blended across borders.

    Parameters
    ----------
    scheme : LandmarkScheme
        The landmark scheme (its groups give the regions).
    reference : ndarray, shape (n_points, 2)
        A shape of the scheme (e.g. the model's mean shape) that gives the landmark distances.
    strengths : mapping of str to float
        Factor per region.

    Returns
    -------
    ndarray, shape (n_points,)
        Movement factor per landmark.

    Raises
    ------
    MienError
        When the scheme has no such region.
    """
    pts = region_points(scheme)
    missing = [r for r in strengths if r not in pts]
    if missing:
        raise MienError(f"scheme {scheme.name} has no {', '.join(missing)} region (its groups: "
                        f"{', '.join(scheme.groups) or 'none'})")
    factor = np.ones(scheme.n_points)
    for region, s in strengths.items():
        factor[pts[region]] = float(s)
    if not strengths:
        return factor
    ref = np.asarray(reference, dtype=float)
    scale = _eye_distance(scheme, ref)
    d2 = ((ref[:, None, :] - ref[None, :, :]) ** 2).sum(axis=-1)
    k = np.exp(-d2 / (2.0 * (BLEND_SIGMA * scale) ** 2))
    return k @ factor / k.sum(axis=1)


def _eye_distance(scheme, ref: np.ndarray) -> float:
    """The scheme's normalising distance (outer eye corners) on ``ref``, else the shape's size."""
    norm = getattr(scheme, "normalisation", None)
    if norm is not None and len(norm) == 2:
        d = float(np.linalg.norm(ref[norm[0]] - ref[norm[1]]))
        if d > 0:
            return d
    return float(np.ptp(ref, axis=0).max()) / 2.0


def apply_regions(source: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``source`` moved towards ``target`` by each point's factor (1 = the whole movement).

    Parameters
    ----------
    source : ndarray, shape (n_points, 2)
        The photo's landmarks.
    target : ndarray, shape (n_points, 2)
        The expression's target.
    weights : ndarray, shape (n_points,)
        Factor per landmark (:func:`region_weights`).

    Returns
    -------
    ndarray, shape (n_points, 2)
        The target with each point's movement scaled.
    """
    source = np.asarray(source, dtype=float)
    return source + np.asarray(weights, dtype=float)[:, None] * (np.asarray(target, dtype=float) - source)
