"""The five-point start regression: the start shape from YuNet's five points and box, seen through their similarity
(learnt by :mod:`engine.fitting.asm_training`, held by :class:`~engine.fitting.starts.StartModel`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.fitting.detect import FaceDetection
from engine.shapes.procrustes import SimilarityTransform

#: Inputs of the five-point shape regression: the five points and the box's top-left and bottom-right corners, all
#: seen through the points' similarity (so in reference-frame pixels).
N_POINT_INPUTS = 14
#: Inputs further than this many standard deviations from their training mean are clipped (no extrapolation).
POINT_INPUT_CLIP = 3.0


@dataclass(frozen=True, eq=False)
class PointsRegression:
    """The start shape from YuNet's five points and box, seen through their similarity: ``y = ȳ + ((q − q̄) / s) W``
    (frame pixels), then placed back by the similarity. ``ȳ`` is the mean shape as the five points see it (each
    point's mean offset); ``W`` says how the face's shape follows the points' configuration (a turned head's nose
    and mouth, a long chin)."""

    input_mean: np.ndarray  # (N_POINT_INPUTS,)
    input_scale: np.ndarray  # (N_POINT_INPUTS,)
    weights: np.ndarray  # (N_POINT_INPUTS, 2 n_points)
    shape_mean: np.ndarray  # (n_points, 2)

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """Frame shapes for rows of regression inputs.

        Parameters
        ----------
        inputs : ndarray, shape (N, N_POINT_INPUTS)
            Rows of :func:`point_inputs`; each is standardised and clipped at :data:`POINT_INPUT_CLIP` first.

        Returns
        -------
        ndarray, shape (N, n_points, 2)
            The predicted shapes in reference-frame pixels.
        """
        z = np.clip((np.asarray(inputs, float) - self.input_mean) / self.input_scale, -POINT_INPUT_CLIP,
                    POINT_INPUT_CLIP)
        return self.shape_mean + (z @ self.weights).reshape(len(z), *self.shape_mean.shape)

    @classmethod
    def fit(cls, inputs: np.ndarray, shapes: np.ndarray, ridge: float = 1.0) -> "PointsRegression":
        """Ridge least squares of frame shapes on standardised inputs.

        Parameters
        ----------
        inputs : ndarray, shape (N, N_POINT_INPUTS)
            Rows of :func:`point_inputs`.
        shapes : ndarray, shape (N, n_points, 2)
            The true shapes, seen through the same similarities (reference-frame pixels).
        ridge : float
            Ridge on the standardised inputs.

        Returns
        -------
        PointsRegression
            The fitted regression.
        """
        X, Y = np.asarray(inputs, float), np.asarray(shapes, float).reshape(len(shapes), -1)
        mean, scale = X.mean(axis=0), X.std(axis=0)
        scale[scale < 1e-9] = 1.0
        Z = np.clip((X - mean) / scale, -POINT_INPUT_CLIP, POINT_INPUT_CLIP)
        y_mean = Y.mean(axis=0)
        w = np.linalg.solve(Z.T @ Z + ridge * np.eye(Z.shape[1]), Z.T @ (Y - y_mean))
        return cls(mean, scale, w, y_mean.reshape(-1, 2))


def point_inputs(points_reference: np.ndarray, detection: FaceDetection) -> tuple[SimilarityTransform, np.ndarray]:
    """The similarity carrying the five points' reference positions onto the detected ones, and the regression's
    inputs: the detected points and box corners seen through it (reference-frame pixels).

    Parameters
    ----------
    points_reference : ndarray, shape (5, 2)
        The five points' mean positions in the reference frame (:attr:`StartModel.points_reference`).
    detection : FaceDetection
        A detection with five points (YuNet) and its box.

    Returns
    -------
    tuple of (SimilarityTransform, ndarray of shape (N_POINT_INPUTS,))
        Reference frame → photo, and the inputs.
    """
    pts = np.asarray(detection.points, float)
    t = SimilarityTransform.estimate(points_reference, pts)
    x, y, w, h = detection.box
    back = t.inverse()
    return t, np.concatenate([back(pts).ravel(), back(np.array([[x, y], [x + w, y + h]])).ravel()])
