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

from engine.procrustes import align_batch, apply_similarity, similarity_params

if TYPE_CHECKING:
    from engine.expression import ExpressionModel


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
            A shape in the model frame.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The shape under the inverse of this face's similarity, in its image's pixels.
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
        The expression model.
    shape : ndarray, shape (n, 2)
        A face's landmarks in image pixels, in the model's scheme or one it derives from.

    Returns
    -------
    full : ndarray, shape (n_points, 2)
        The shape in the model's scheme, image pixels.
    model_frame : ndarray, shape (n_points, 2)
        The same in the model frame (aligned on the model's alignment points, or all).
    params : tuple
        ``(z, c_image, c_model)`` of the image → model frame similarity (:func:`engine.procrustes.similarity_params`).

    Raises
    ------
    ShapeError
        A malformed shape, one that maps into no shape of the scheme, or a degenerate one.
    """
    from engine.scheme import load_scheme
    from engine.validation import check_nondegenerate

    full = check_nondegenerate(load_scheme(model.scheme).complete_shape(shape, f"{model.scheme} shape"))
    params = similarity_params(full, model.reference, _align_index(model))
    return full, apply_similarity(full, *params), params


def face_expression(model: "ExpressionModel", shape: np.ndarray, source: str = "auto") -> FaceExpression:
    """Split an image-frame ``shape`` into neutral shape + expression displacement (model frame).

    Parameters
    ----------
    model : ExpressionModel
        The expression model.
    shape : ndarray, shape (n, 2)
        The face's landmarks, image pixels.
    source : str, default "auto"
        The expression the face shows, or ``"auto"``: recognised (:func:`engine.workflow.resolve_source`).

    Returns
    -------
    FaceExpression
        The shape and its estimated neutral shape in the model frame, the similarity and the source expression.

    Raises
    ------
    ShapeError
        A malformed or degenerate shape.
    """
    from engine.workflow import resolve_source

    full, x, params = model_frame(model, shape)
    source, _ = resolve_source(source, full, model)
    neutral = model.target_shape(full, source, {}, clamp=False)
    return FaceExpression(x, apply_similarity(neutral, *params), params, source)


def with_neutral(model: "ExpressionModel", shape: np.ndarray, neutral: FaceExpression) -> FaceExpression:
    """``shape`` (e.g. a later video frame of the same person) against the neutral estimated on ``neutral``.

    Parameters
    ----------
    model : ExpressionModel
        The expression model.
    shape : ndarray, shape (n, 2)
        The face's landmarks, image pixels.
    neutral : FaceExpression
        The same person's face, whose neutral shape and source expression are kept.

    Returns
    -------
    FaceExpression
        ``shape`` in the model frame with ``neutral``'s neutral shape and source.

    Raises
    ------
    ShapeError
        A malformed or degenerate shape.
    """
    _, x, params = model_frame(model, shape)
    return FaceExpression(x, neutral.neutral, params, neutral.source)


def copy_expression(model: "ExpressionModel", photo: FaceExpression, reference: FaceExpression, *,
                    strength: float = 1.0, weights: np.ndarray | None = None) -> np.ndarray:
    """The photo's target shape (image frame) showing ``reference``'s expression at ``strength`` (1 = as shown;
    ``weights``: a factor per landmark, e.g. :func:`engine.regions.region_weights`).

    Parameters
    ----------
    model : ExpressionModel
        The expression model (its PDM clamps the result).
    photo : FaceExpression
        The photo's face.
    reference : FaceExpression
        The face whose expression is copied.
    strength : float, default 1.0
        Factor on the reference's displacement, 0 … 1.5.
    weights : ndarray, shape (n_points,), optional
        Factor per landmark on top.

    Returns
    -------
    ndarray, shape (n_points, 2)
        The photo's neutral shape plus the displacement, clamped to the PDM (limits widened to the photo's own
        parameters), aligned onto the photo's shape and mapped into its image.

    Raises
    ------
    MienError
        ``strength`` not a finite number in 0 … 1.5.
    """
    from engine.validation import check_strength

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
        The photo's landmarks, pixels.
    reference_shape : ndarray, shape (n, 2)
        The reference face's landmarks, its own image's pixels.
    photo_source, reference_source : str, default "auto"
        The expression each face shows, or ``"auto"``: recognised.
    strength : float, default 1.0
        Factor on the copied displacement, 0 … 1.5.
    regions : mapping of str to float, optional
        Strength per region (:func:`engine.regions.region_weights` on the model's reference shape).

    Returns
    -------
    ndarray, shape (n_points, 2)
        The photo's target shape in its pixels.

    Raises
    ------
    ShapeError
        A malformed or degenerate shape.
    MienError
        A bad strength, or a region the scheme lacks.
    """
    weights = None
    if regions:
        from engine.regions import region_weights
        from engine.scheme import load_scheme

        weights = region_weights(load_scheme(model.scheme), model.reference, regions)
    return copy_expression(model, face_expression(model, photo_shape, photo_source),
                           face_expression(model, reference_shape, reference_source), strength=strength,
                           weights=weights)
