"""Trained refinement: a cascade of ridge-regularised linear regressors on HOG-like descriptors (supervised descent,
Xiong & De la Torre 2013), run in the normalised face frame, with the PDM constraining every step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from engine.fitting.descriptors import cell_channels, cell_offsets, describe, orientation_channels
from engine.errors import ModelError
from engine.fitting.frame import FaceFrame, warp_similarity
from engine.files.model_io import require
from engine.shapes.procrustes import SimilarityTransform
from engine.progress import ProgressCallback

#: Stages whose cells are at least this large (frame pixels) compute descriptors at half resolution.
COARSE_CELL = 8
#: Bounds a loaded cascade's layout must respect.
MAX_GRID = 8
MAX_BINS = 64
MAX_STAGES = 32

Constrain = Callable[[np.ndarray], np.ndarray]
"""Maps ``(N, n_points, 2)`` frame shapes to their nearest plausible shapes."""


def _ridge_weights(phi: np.ndarray, target: np.ndarray, ridge: float) -> np.ndarray:
    """``(ΦᵀΦ + λI)⁻¹ Φᵀ T`` with ``λ = ridge · trace(ΦᵀΦ) / d``; with fewer samples than features (a data set of a
    few dozen faces) as the identical ``Φᵀ (ΦΦᵀ + λI)⁻¹ T``, an N×N solve instead of a d×d one."""
    n, d = phi.shape
    if n < d:
        gram = phi.astype(np.float64) @ phi.T.astype(np.float64)
        lam = ridge * float(np.trace(gram)) / d
        gram[np.diag_indices_from(gram)] += lam
        return (phi.T.astype(np.float64) @ np.linalg.solve(gram, target.astype(np.float64))).astype(np.float32)
    gram = phi.T @ phi
    lam = ridge * float(np.trace(gram)) / d
    gram[np.diag_indices_from(gram)] += lam
    return np.linalg.solve(gram.astype(np.float64), (phi.T @ target).astype(np.float64)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class CascadeRegressor:
    """Per stage ``k``: ``Δx = (φ_k(x) − μ_k) W_k + δ̄_k`` in frame pixels; ``φ_k`` uses cells of ``cells[k]`` px."""

    feature_mean: np.ndarray  # (n_stages, d) float32
    weights: np.ndarray  # (n_stages, d, 2 n_points) float32
    bias: np.ndarray  # (n_stages, 2 n_points)
    cells: np.ndarray  # (n_stages,) int
    grid: int
    n_bins: int

    @property
    def n_stages(self) -> int:
        """Number of regression stages."""
        return len(self.cells)

    def features(self, frame: FaceFrame, grey: np.ndarray, to_frame: SimilarityTransform, points: np.ndarray,
                 stage: int) -> np.ndarray:
        """Descriptor ``φ_stage`` of frame-pixel ``points`` (the photo seen through the frame transform).

        Parameters
        ----------
        frame : FaceFrame
            The normalised face frame.
        grey : ndarray, shape (H, W)
            The photo, grey levels.
        to_frame : SimilarityTransform
            Image → frame pixels.
        points : ndarray, shape (n_points, 2)
            Landmarks in frame pixels.
        stage : int
            Stage index, which picks the cell size.

        Returns
        -------
        ndarray, shape (n_points · grid² · n_bins,)
            The descriptor vector (:func:`stage_features`).
        """
        return stage_features(frame, grey, to_frame, points, int(self.cells[stage]), self.grid, self.n_bins)

    def step(self, stage: int, frame: FaceFrame, grey: np.ndarray, to_frame: SimilarityTransform,
             points: np.ndarray) -> np.ndarray:
        """Frame points after this stage's regression update (unconstrained).

        Parameters
        ----------
        stage : int
            Stage index.
        frame : FaceFrame
            The normalised face frame.
        grey : ndarray, shape (H, W)
            The photo, grey levels.
        to_frame : SimilarityTransform
            Image → frame pixels.
        points : ndarray, shape (n_points, 2)
            Current landmarks in frame pixels.

        Returns
        -------
        ndarray, shape (n_points, 2)
            ``points + Δx`` in frame pixels.
        """
        phi = self.features(frame, grey, to_frame, points, stage) - self.feature_mean[stage]
        delta = phi @ self.weights[stage] + self.bias[stage]
        return points + delta.reshape(-1, 2)

    @classmethod
    def train(cls, frame: FaceFrame, greys: Sequence[np.ndarray], truths: np.ndarray,
              starts: Sequence[tuple[int, np.ndarray]], *, cells: Sequence[int] = (17, 12, 8, 6, 5), grid: int = 2,
              n_bins: int = 8, ridge: float | Sequence[float] = 1.5, constrain: Constrain | None = None,
              progress: ProgressCallback | None = None) -> "CascadeRegressor":
        """Learn the cascade from ``starts`` = (image index, initial image shape) pairs; ``ridge`` (per stage or one
        value) scales the mean diagonal of ``ΦᵀΦ`` added to it.

        Parameters
        ----------
        frame : FaceFrame
            The normalised face frame the cascade works in.
        greys : sequence of ndarray, shape (H, W)
            Training photos, grey levels.
        truths : ndarray, shape (n_images, n_points, 2)
            Their true landmarks, image pixels.
        starts : sequence of (int, ndarray)
            Training samples: the index of a photo in ``greys`` and an initial shape on it, image pixels.
        cells : sequence of int, default (17, 12, 8, 6, 5)
            Cell size per stage in frame pixels; one stage per entry.
        grid : int, default 2
            Cells per side of each landmark's descriptor block.
        n_bins : int, default 8
            Orientation bins of the descriptors.
        ridge : float or sequence of float, default 1.5
            Ridge per stage (or one for all), in units of the mean diagonal of ``ΦᵀΦ``.
        constrain : callable, optional
            Maps ``(N, n_points, 2)`` frame shapes to plausible ones after each stage's update (e.g. the PDM).
        progress : callable, optional
            ``progress(done, total, message)``, every 200 samples of each stage and at the end.

        Returns
        -------
        CascadeRegressor
            One regressor per entry of ``cells``.
        """
        n_samples = len(starts)
        idx = np.array([i for i, _ in starts])
        current = np.stack([np.asarray(s, float) for _, s in starts])
        n_points = current.shape[1]
        means, weights, biases = [], [], []
        total = len(cells) * n_samples
        for k, cell in enumerate(cells):
            d = n_points * grid * grid * n_bins
            phi = np.empty((n_samples, d), np.float32)
            target = np.empty((n_samples, 2 * n_points), np.float32)
            in_frame = np.empty_like(current)
            transforms = []
            for j in range(n_samples):
                t = frame.to_frame(current[j])
                pts = t(current[j])
                phi[j] = stage_features(frame, greys[idx[j]], t, pts, cell, grid, n_bins)
                target[j] = (t(truths[idx[j]]) - pts).reshape(-1)
                in_frame[j] = pts
                transforms.append(t)
                if progress is not None and j % 200 == 0:
                    progress(k * n_samples + j, total, f"refinement stage {k + 1}/{len(cells)}")
            mu = phi.mean(axis=0)
            phi -= mu
            bias = target.mean(axis=0)
            w = _ridge_weights(phi, target - bias, ridge[k] if np.ndim(ridge) else ridge)
            moved = in_frame + (phi @ w + bias).reshape(n_samples, n_points, 2)
            if constrain is not None:
                moved = constrain(moved)
            for j in range(n_samples):
                current[j] = transforms[j].inverse()(moved[j])
            means.append(mu)
            weights.append(w)
            biases.append(bias)
        if progress is not None:
            progress(total, total, "refinement done")
        return cls(np.stack(means), np.stack(weights), np.stack(biases).astype(np.float32),
                   np.asarray(cells, np.int32), int(grid), int(n_bins))

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """Arrays for a model file.

        Parameters
        ----------
        prefix : str, default ""
            Put before each array name.

        Returns
        -------
        dict of str to ndarray
            ``feature_mean``, ``weights``, ``bias``, ``cells`` and ``layout`` (grid, n_bins), prefixed.
        """
        return {prefix + "feature_mean": self.feature_mean, prefix + "weights": self.weights,
                prefix + "bias": self.bias, prefix + "cells": self.cells,
                prefix + "layout": np.array([self.grid, self.n_bins], np.int32)}

    @classmethod
    def from_arrays(cls, arrays: dict, n_points: int, path="<model>", prefix: str = "") -> "CascadeRegressor":
        """Rebuild from model-file arrays, checking shapes.

        Parameters
        ----------
        arrays : dict of str to ndarray
            Arrays of a loaded model file.
        n_points : int
            Landmarks of the model the cascade belongs to.
        path : str or Path, default "<model>"
            The file, for error messages.
        prefix : str, default ""
            As given to :meth:`to_arrays`.

        Returns
        -------
        CascadeRegressor
            The cascade, arrays as stored.

        Raises
        ------
        ModelError
            A missing, non-numeric, non-finite or misshaped array, a layout beyond :data:`MAX_GRID`,
            :data:`MAX_BINS` or :data:`MAX_STAGES`, or a cell size below 1.
        """
        cells = require(arrays, path, prefix + "cells", (None,))
        grid, n_bins = (int(v) for v in require(arrays, path, prefix + "layout", (2,)))
        if not (1 <= grid <= MAX_GRID and 1 <= n_bins <= MAX_BINS) or not 1 <= len(cells) <= MAX_STAGES:
            raise ModelError(f"{path}: refinement layout out of range: grid {grid} (1…{MAX_GRID}), {n_bins} "
                             f"orientations (1…{MAX_BINS}), {len(cells)} stages (1…{MAX_STAGES})")
        d = n_points * grid * grid * n_bins
        mean = require(arrays, path, prefix + "feature_mean", (len(cells), d))
        w = require(arrays, path, prefix + "weights", (len(cells), d, 2 * n_points))
        bias = require(arrays, path, prefix + "bias", (len(cells), 2 * n_points))
        if (cells < 1).any():
            raise ModelError(f"{path}: refinement cell sizes must be positive")
        return cls(mean, w, bias, cells, grid, n_bins)


def stage_features(frame: FaceFrame, grey: np.ndarray, to_frame: SimilarityTransform, points: np.ndarray,
                   cell: int, grid: int, n_bins: int) -> np.ndarray:
    """Descriptors of frame ``points``; stages with cells of ≥ ``COARSE_CELL`` px work on a half-resolution frame.

    Parameters
    ----------
    frame : FaceFrame
        The normalised face frame.
    grey : ndarray, shape (H, W)
        The photo, grey levels.
    to_frame : SimilarityTransform
        Image → frame pixels.
    points : ndarray, shape (n_points, 2)
        Landmarks in frame pixels.
    cell : int
        Cell size in frame pixels.
    grid : int
        Cells per side of each landmark's block.
    n_bins : int
        Orientation bins.

    Returns
    -------
    ndarray, shape (n_points · grid² · n_bins,)
        The landmarks' descriptors (:func:`engine.fitting.descriptors.describe`), each L2-normalised.
    """
    if cell >= COARSE_CELL:
        to_frame = SimilarityTransform(0.5).compose(to_frame)
        size = (int(np.ceil(frame.size[0] / 2)), int(np.ceil(frame.size[1] / 2)))
        points, cell = points * 0.5, max(1, int(round(cell / 2)))
    else:
        size = frame.size
    image = warp_similarity(grey, to_frame, size)
    cells = cell_channels(orientation_channels(image, n_bins), cell)
    return describe(cells, points, cell_offsets(grid, cell))
