"""Copy an expression from another face: the reference's displacement from its own estimated neutral shape, moved
into the photo's frame and added to the photo's estimated neutral shape.

Both faces are brought into the expression model's frame (a similarity on the stable points), so the copied
movement is measured relative to face size and head pose, not in the reference's pixels. Each face's neutral shape
is the model's estimate from what it shows (``model.target_shape(shape, source, {})``: the transfer model takes the
person's own expression off), the source expression recognised where it is ``"auto"``. The sum is clamped to the PDM
(only the parameters beyond ``±3√λ`` move, as for synthesis) and aligned back onto the photo on its stable points.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from engine.shapes.procrustes import align_batch, apply_similarity, similarity_params

if TYPE_CHECKING:
    from engine.expressions.expression import ExpressionModel


@dataclass(frozen=True)
class FaceExpression:
    """A face in the model frame: its shape, its estimated neutral shape, the similarity (image → model frame) and
    the expression it was taken to show."""

    shape: np.ndarray
    neutral: np.ndarray
    params: tuple
    source: str

    @property
    def displacement(self) -> np.ndarray:
        """(n, 2) the expression's movement from the neutral shape, in the model frame."""
        return self.shape - self.neutral

    def to_image(self, model_frame_shape: np.ndarray) -> np.ndarray:
        """A model-frame shape in this face's image frame.

        Parameters
        ----------
        model_frame_shape : ndarray, shape (n_points, 2)
            A shape in the expression model's frame.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The same in this face's image pixels.
        """
        z, ca, cb = self.params
        return apply_similarity(model_frame_shape, 1.0 / z, cb, ca)


def _align_index(model: "ExpressionModel"):
    return model.align_indices if len(model.align_indices) else None


def model_frame(model: "ExpressionModel", shape: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
    """An image-frame shape (the model's scheme or one it derives from) completed in the model's scheme, the same
    in the model frame, and the similarity between them.

    Parameters
    ----------
    model : ExpressionModel
        Its scheme, reference shape and alignment points give the frame.
    shape : ndarray, shape (n, 2)
        Landmarks in image pixels.

    Returns
    -------
    tuple of (ndarray, ndarray, tuple)
        The completed image-frame shape, the model-frame shape and the similarity parameters (image → model).
    """
    from engine.shapes.scheme import load_scheme
    from engine.shapes.validation import check_nondegenerate

    full = check_nondegenerate(load_scheme(model.scheme).complete_shape(shape, f"{model.scheme} shape"))
    params = similarity_params(full, model.reference, _align_index(model))
    return full, apply_similarity(full, *params), params


def face_expression(model: "ExpressionModel", shape: np.ndarray, source: str = "auto") -> FaceExpression:
    """Split an image-frame ``shape`` into neutral shape + expression displacement (model frame).

    Parameters
    ----------
    model : ExpressionModel
        Estimates the neutral shape (it takes the face's own expression off).
    shape : ndarray, shape (n, 2)
        Landmarks in image pixels.
    source : str, default "auto"
        The expression the face shows, or ``"auto"`` (recognised).

    Returns
    -------
    FaceExpression
        The face, its estimated neutral shape and the similarity to the model frame.
    """
    from engine.expressions.source import resolve_source

    full, x, params = model_frame(model, shape)
    source, _ = resolve_source(source, full, model)
    neutral = model.target_shape(full, source, {}, clamp=False)
    return FaceExpression(x, apply_similarity(neutral, *params), params, source)


def with_neutral(model: "ExpressionModel", shape: np.ndarray, neutral: FaceExpression) -> FaceExpression:
    """``shape`` (e.g. a later video frame of the same person) against the neutral estimated on ``neutral``.

    Parameters
    ----------
    model : ExpressionModel
        Gives the model frame.
    shape : ndarray, shape (n, 2)
        Landmarks in image pixels.
    neutral : FaceExpression
        The same person's face whose neutral estimate is kept.

    Returns
    -------
    FaceExpression
        ``shape`` in the model frame with that neutral shape.
    """
    _, x, params = model_frame(model, shape)
    return FaceExpression(x, neutral.neutral, params, neutral.source)


def copy_expression(model: "ExpressionModel", photo: FaceExpression, reference: FaceExpression, *,
                    strength: float = 1.0, weights: np.ndarray | None = None) -> np.ndarray:
    """The photo's target shape (image frame) showing ``reference``'s expression at ``strength``.

    Parameters
    ----------
    model : ExpressionModel
        Its PDM clamps the sum.
    photo : FaceExpression
        The face that takes the expression.
    reference : FaceExpression
        The face whose expression (displacement from its own neutral) is copied.
    strength : float, default 1.0
        1 = as the reference shows it.
    weights : ndarray, shape (n_points,), or None
        A factor per landmark (e.g. :func:`engine.expressions.regions.region_weights`); None: 1 everywhere.

    Returns
    -------
    ndarray, shape (n_points, 2)
        The target shape in the photo's pixels.
    """
    from engine.shapes.validation import check_strength

    s = check_strength(strength)
    d = reference.displacement * s
    if weights is not None:
        d = d * np.asarray(weights, dtype=float)[:, None]
    y = photo.neutral + d
    pdm = model.pdm
    y = pdm.clamp_shape(y, limits=pdm.limits(at_least=pdm.tangent_params(photo.shape)))
    y = align_batch(y, photo.shape, _align_index(model))
    return photo.to_image(y)


def copy_target(model: "ExpressionModel", photo_shape: np.ndarray, reference_shape: np.ndarray, *,
                photo_source: str = "auto", reference_source: str = "auto", strength: float = 1.0,
                regions: Mapping[str, float] | None = None) -> np.ndarray:
    """:func:`copy_expression` from image-frame shapes (each face's source expression given or recognised).

    Parameters
    ----------
    model : ExpressionModel
        The expression model.
    photo_shape : ndarray, shape (n, 2)
        The photo's landmarks.
    reference_shape : ndarray, shape (n, 2)
        The reference face's landmarks in its own image.
    photo_source : str, default "auto"
        The expression the photo shows, or ``"auto"``.
    reference_source : str, default "auto"
        The expression the reference shows, or ``"auto"``.
    strength : float, default 1.0
        1 = as the reference shows it.
    regions : mapping of str to float, or None
        Factor per face region on the copied movement.

    Returns
    -------
    ndarray, shape (n_points, 2)
        The target shape in the photo's pixels.
    """
    weights = None
    if regions:
        from engine.expressions.regions import region_weights
        from engine.shapes.scheme import load_scheme

        weights = region_weights(load_scheme(model.scheme), model.reference, regions)
    return copy_expression(model, face_expression(model, photo_shape, photo_source),
                           face_expression(model, reference_shape, reference_source), strength=strength,
                           weights=weights)
