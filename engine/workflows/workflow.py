"""One photo through the workflow commands (``animate``, ``batch``): the synthesis session that renders it, built
once per photo, over its landmarks (:mod:`engine.fitting.photo`) and its source expression
(:mod:`engine.expressions.source`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

# Where a photo's face and its source expression come from, for this module's callers (commands, gui).
from engine.expressions.source import AUTO, AUTO_MIN_CONFIDENCE, describe, resolve_source  # noqa: F401
from engine.fitting.photo import BESIDE_EXTENSIONS, Photo, landmarks_beside, load_photo, reference_shape  # noqa: F401

if TYPE_CHECKING:
    from engine.expressions.expression import ExpressionModel


class Renderer:
    """Renders one photo to target shapes (:class:`engine.expressions.targets.Targets`: blends through the expression
    model, copied expressions, a factor per region on top) through the face-aware synthesis
    (:class:`engine.warping.synthesis.SynthesisSession`: lips and lids as seams, the mouth's inside and the eyes as
    layers), built once per photo."""

    def __init__(self, photo: Photo, model: "ExpressionModel", source: str, *, mode: str = "transfer",
                 kernel: str = "tps", regions: dict[str, float] | None = None, detail: float = 1.0) -> None:
        from engine.errors import ShapeError
        from engine.warping.synthesis import SynthesisSession
        from engine.expressions.targets import Targets
        from engine.shapes.validation import check_mode

        self.model, self.source, self.mode = model, source, check_mode(mode)
        try:
            self.session = SynthesisSession(photo.image, photo.shape, model, source=source, mode=mode,
                                            kernel=kernel, detail=detail)
        except ShapeError as exc:
            raise ShapeError(f"{photo.path}: {exc}") from None
        self.photo = photo
        self.shape = self.session.shape
        self.regions = dict(regions or {})
        self.targets = Targets(model, self.shape, source, mode)
        self.targets.weights(self.regions)  # validated now, not at the first frame

    def request(self, blend: dict[str, float] | None = None, like=None, like_strength: float = 1.0):
        """An :class:`engine.expressions.targets.Request` with this renderer's region factors.

        Parameters
        ----------
        blend : dict of str to float, or None
            Strength per base expression.
        like : Reference or None
            An expression to copy.
        like_strength : float, default 1.0
            The copy's strength.

        Returns
        -------
        Request
            The controls, with this renderer's region factors.
        """
        from engine.expressions.targets import Request

        return Request(dict(blend or {}), like, like_strength, self.regions)

    def blend_target(self, blend: dict[str, float]) -> np.ndarray:
        """The target shape of a blend, with the region factors applied.

        Parameters
        ----------
        blend : dict of str to float
            Strength per base expression.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The requested target shape.
        """
        return self.targets.shape_for(self.request(blend))

    def render(self, target: np.ndarray, *, exact: bool = True):
        """The synthesis of the photo at ``target`` (an :class:`engine.warping.synthesis.SynthesisResult`: ``image``,
        ``target_shape`` applied, ``requested_shape``).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            The target shape.
        exact : bool, default True
            The exact warp, or the fast preview one.

        Returns
        -------
        engine.warping.synthesis.SynthesisResult
            The rendered photo and its requested and applied shapes.
        """
        return self.session.render_shape(target, exact=exact)
