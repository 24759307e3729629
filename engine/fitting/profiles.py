"""Grey-level profile models (Cootes 1995): normalised derivative profiles along a direction, Mahalanobis matching.

A profile of half-length ``m`` at point ``p`` along unit direction ``d`` is the grey level sampled (bilinearly) at
``p + j·d`` for ``j = −m−1 … m+1``, differentiated centrally (``g_j = s_{j+1} − s_{j−1}``, ``j = −m … m``) and divided
by ``Σ|g_j|``. Each point has two directions: its contour normal and the tangent (normal turned by 90°); points on a
contour search 1-D along the normal, points off contours (pupils) search a 2-D grid with both profiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from engine.errors import ModelError, ShapeError

#: Normalisation floor so flat profiles do not blow up (grey-level units).
FLAT_FLOOR = 1.0


def tangents(normals: np.ndarray) -> np.ndarray:
    """The normals turned by +90°: ``(−n_y, n_x)``.

    Parameters
    ----------
    normals : ndarray, shape (n, 2)
        Directions (x, y).

    Returns
    -------
    ndarray, shape (n, 2)
        Each direction turned by +90°.
    """
    return np.stack([-normals[:, 1], normals[:, 0]], axis=1)


def sample_lines(grey: np.ndarray, centres: np.ndarray, directions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Bilinear grey levels at ``centres[i] + offsets[j]·directions[i]``: ``(n, len(offsets))`` (border replicated).

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        Grey-level image.
    centres : array_like, shape (n, 2)
        Line centres, pixels (x, y).
    directions : array_like, shape (n, 2)
        Step along each line (one offset unit), pixels.
    offsets : ndarray, shape (k,)
        Positions along every line, in steps.

    Returns
    -------
    ndarray of float64, shape (n, k)
        The sampled grey levels.

    Raises
    ------
    ShapeError
        ``centres`` and ``directions`` are not both ``(n, 2)``.
    """
    c = np.asarray(centres, np.float64)
    d = np.asarray(directions, np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or d.shape != c.shape:
        raise ShapeError(f"centres and directions must both be (n, 2), got {c.shape} and {d.shape}")
    map_x = (c[:, 0, None] + offsets[None, :] * d[:, 0, None]).astype(np.float32)
    map_y = (c[:, 1, None] + offsets[None, :] * d[:, 1, None]).astype(np.float32)
    img = np.asarray(grey, np.float32)
    return cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)


def normalise(derivatives: np.ndarray) -> np.ndarray:
    """Divide derivative profiles (last axis) by the sum of their absolute values.

    Parameters
    ----------
    derivatives : ndarray, shape (..., k)
        Derivative profiles.

    Returns
    -------
    ndarray, shape (..., k)
        ``g / (Σ|g| + FLAT_FLOOR)`` along the last axis.
    """
    return derivatives / (np.abs(derivatives).sum(axis=-1, keepdims=True) + FLAT_FLOOR)


def profiles_at(grey: np.ndarray, centres: np.ndarray, directions: np.ndarray, half_length: int) -> np.ndarray:
    """Normalised derivative profiles ``(n, 2m+1)`` centred on each point.

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        Grey-level image.
    centres : array_like, shape (n, 2)
        Profile centres, pixels (x, y).
    directions : array_like, shape (n, 2)
        Sampling step along each profile (unit normals or tangents).
    half_length : int
        ``m``: the profile has ``2m + 1`` derivatives.

    Returns
    -------
    ndarray of float64, shape (n, 2m + 1)
        Central differences at offsets ``−m … m``, normalised (:func:`normalise`).

    Raises
    ------
    ShapeError
        ``centres`` and ``directions`` are not both ``(n, 2)``.
    """
    m = int(half_length)
    s = sample_lines(grey, centres, directions, np.arange(-m - 1, m + 2, dtype=np.float64))
    return normalise(s[:, 2:] - s[:, :-2])


def profile_windows(grey: np.ndarray, centres: np.ndarray, directions: np.ndarray, half_length: int,
                    n_search: int) -> np.ndarray:
    """Profiles centred at offsets ``−n_search … n_search`` along each direction: ``(n, 2·n_search+1, 2m+1)``.

    Parameters
    ----------
    grey : ndarray, shape (H, W)
        Grey-level image.
    centres : array_like, shape (n, 2)
        Current landmark positions, pixels (x, y).
    directions : array_like, shape (n, 2)
        Search step along each line (unit normals or tangents).
    half_length : int
        ``m``: each profile has ``2m + 1`` derivatives.
    n_search : int
        Candidate offsets on each side of the centre.

    Returns
    -------
    ndarray of float64, shape (n, 2·n_search + 1, 2m + 1)
        For each point and candidate offset, the normalised profile centred there.

    Raises
    ------
    ShapeError
        ``centres`` and ``directions`` are not both ``(n, 2)``.
    """
    m, ns = int(half_length), int(n_search)
    r = m + 1 + ns
    s = sample_lines(grey, centres, directions, np.arange(-r, r + 1, dtype=np.float64))
    g = s[:, 2:] - s[:, :-2]  # derivative at offsets −(m+ns) … m+ns
    return normalise(sliding_window_view(g, 2 * m + 1, axis=1))


def mahalanobis(profiles: np.ndarray, mean: np.ndarray, icov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances of ``(n, …, k)`` profiles to per-point models ``mean (n, k)``, ``icov (n, k, k)``.

    Parameters
    ----------
    profiles : ndarray, shape (n, ..., k)
        Profiles, one or more per point.
    mean : ndarray, shape (n, k)
        Mean profile per point.
    icov : ndarray, shape (n, k, k)
        Inverse covariance per point.

    Returns
    -------
    ndarray, shape (n, ...)
        ``(g − ḡ)ᵀ S⁻¹ (g − ḡ)`` per profile.
    """
    diff = profiles - mean.reshape(mean.shape[0], *([1] * (profiles.ndim - 2)), mean.shape[1])
    flat = diff.reshape(diff.shape[0], -1, diff.shape[-1])
    cost = np.einsum("nok,nkl,nol->no", flat, icov, flat, optimize=True)
    return cost.reshape(diff.shape[:-1])


@dataclass(frozen=True, eq=False)
class ProfileModel:
    """Per level, point and direction (normal, tangent): mean profile and inverse covariance."""

    mean: np.ndarray  # (n_levels, n_points, 2, k)
    icov: np.ndarray  # (n_levels, n_points, 2, k, k)
    half_length: int

    @property
    def n_levels(self) -> int:
        """Number of pyramid levels."""
        return self.mean.shape[0]

    @classmethod
    def from_profiles(cls, profiles: np.ndarray, half_length: int, *, ridge: float = 0.05) -> "ProfileModel":
        """Train from ``(n_samples, n_levels, n_points, 2, k)`` normalised profiles (covariance ridge-regularised).

        Parameters
        ----------
        profiles : array_like, shape (n_samples, n_levels, n_points, 2, k)
            Normalised profiles of the training faces; at least two samples.
        half_length : int
            ``m`` of the profiles (``k = 2m + 1``).
        ridge : float, default 0.05
            Added to each covariance's diagonal, as a fraction of its mean variance (``trace / k``).

        Returns
        -------
        ProfileModel
            Mean profiles and inverse covariances, float32.

        Raises
        ------
        ShapeError
            Not a 5-D array, or fewer than two samples.
        """
        p = np.asarray(profiles, np.float64)
        if p.ndim != 5 or len(p) < 2:
            raise ShapeError("profile training needs (n_samples ≥ 2, levels, points, 2, k) profiles")
        mean = p.mean(axis=0)
        d = p - mean
        cov = np.einsum("slpdk,slpdj->lpdkj", d, d) / (len(p) - 1)
        k = cov.shape[-1]
        scale = np.trace(cov, axis1=-2, axis2=-1)[..., None, None] / k
        cov = cov + ridge * scale * np.eye(k) + 1e-9 * np.eye(k)
        return cls(mean.astype(np.float32), np.linalg.inv(cov).astype(np.float32), int(half_length))

    def cost(self, level: int, profiles: np.ndarray, direction: int, points: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Squared Mahalanobis distance of ``(n, …, k)`` profiles of the given points to their models.

        Parameters
        ----------
        level : int
            Pyramid level.
        profiles : ndarray, shape (n, ..., k)
            Profiles of the selected points, one or more per point.
        direction : int
            0: the normal's model, 1: the tangent's.
        points : index array or slice, default all
            The points the profiles belong to, in order.

        Returns
        -------
        ndarray, shape (n, ...)
            Squared Mahalanobis distance per profile (:func:`mahalanobis`).
        """
        return mahalanobis(profiles, self.mean[level, points, direction].astype(np.float64),
                           self.icov[level, points, direction].astype(np.float64))

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for a model file.

        Parameters
        ----------
        prefix : str, default ""
            Put before each array name (several profile models in one file).

        Returns
        -------
        dict of str to ndarray
            ``mean``, ``icov`` and ``half_length`` (0-d), prefixed.
        """
        return {prefix + "mean": self.mean, prefix + "icov": self.icov,
                prefix + "half_length": np.array(self.half_length)}

    @classmethod
    def from_arrays(cls, arrays: dict, path="<model>", prefix: str = "") -> "ProfileModel":
        """Rebuild from model-file arrays, checking shapes.

        Parameters
        ----------
        arrays : dict of str to ndarray
            Arrays of a loaded model file.
        path : str or Path, default "<model>"
            The file, for error messages.
        prefix : str, default ""
            As given to :meth:`to_arrays`.

        Returns
        -------
        ProfileModel
            The model, arrays as stored.

        Raises
        ------
        ModelError
            A missing, non-numeric, non-finite or misshaped array, or a profile length other than
            ``2·half_length + 1``.
        """
        from engine.files.model_io import require

        mean = require(arrays, path, prefix + "mean", (None, None, 2, None))
        icov = require(arrays, path, prefix + "icov", mean.shape + (mean.shape[-1],))
        m = int(require(arrays, path, prefix + "half_length", ()))
        if mean.shape[-1] != 2 * m + 1:
            raise ModelError(f"{path}: profile length {mean.shape[-1]} does not match half-length {m}")
        return cls(mean, icov, m)
