"""Expression synthesis on a photo: expression model → target shape → RBF warp of the source photo itself."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

import numpy as np

from engine.errors import MienError
from engine.validation import check_expression, check_in_image, check_mode, check_nondegenerate

if TYPE_CHECKING:  # imported lazily at run time: the warp and the model are heavy
    from engine.expression import ExpressionModel
    from engine.warp import WarpResult

@dataclass(frozen=True)
class SynthesisResult:
    """A synthesised photo with the shapes that produced it (so callers can overlay them).

    ``target_shape`` is the shape the image shows (the applied target); ``requested_shape`` is what the expression
    model asked for. They differ only where the warp had to hold the movement back (``warp.damping`` < 1).
    """

    image: np.ndarray
    source_shape: np.ndarray
    target_shape: np.ndarray
    requested_shape: np.ndarray
    warp: "WarpResult"


def _check_inputs(image: np.ndarray, shape: np.ndarray, model: "ExpressionModel", source: str, mode: str) -> np.ndarray:
    """The source shape in the model's scheme (derived from another scheme's point count if need be), checked."""
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or min(image.shape[:2]) < 1:
        raise MienError("image must be a non-empty 2-D (grey) or 3-D (colour) array")
    from engine.scheme import load_scheme

    scheme = load_scheme(model.scheme)
    shape = scheme.complete_shape(shape, "source shape")
    check_nondegenerate(shape, "source shape")
    check_expression(source)
    check_mode(mode)
    return check_in_image(shape, image.shape, "source shape")


def synthesize(image: np.ndarray, shape: np.ndarray, model: "ExpressionModel | None" = None, *,
               source: str = "neutral", targets: Mapping[str, float] | None = None, mode: str = "transfer",
               kernel: str = "tps", exact: bool = True) -> SynthesisResult:
    """Render ``image`` (whose face has landmarks ``shape`` showing ``source``) with the blended ``targets``."""
    return SynthesisSession(image, shape, model, source=source, mode=mode, kernel=kernel).render(
        targets if targets is not None else {"happy": 1.0}, exact=exact)


class SynthesisSession:
    """Synthesis for one photo and shape, caching everything that does not depend on the sliders (live previews)."""

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: "ExpressionModel | None" = None, *,
                 source: str = "neutral", mode: str = "transfer", kernel: str = "tps") -> None:
        from engine.expression import load_default_expression_model
        from engine.warp import Warper

        self.model = model if model is not None else load_default_expression_model()
        self.shape = _check_inputs(image, shape, self.model, source, mode)
        self.image = image
        self.source = source
        self.mode = mode
        self.kernel = kernel
        self._warper = Warper(image, self.shape, kernel=kernel)

    def target_shape(self, targets: Mapping[str, float]) -> np.ndarray:
        """The target shape for a blend, in the photo's pixel frame (the model validates the blend)."""
        return self.model.target_shape(self.shape, self.source, targets, mode=self.mode)

    def render(self, targets: Mapping[str, float], *, exact: bool = False) -> SynthesisResult:
        """Warp the photo to the blend's target shape (fast path for previews, exact for final renders)."""
        requested = self.target_shape(targets)
        warp = self._warper.warp(requested, exact=exact)
        applied = warp.target_shape if warp.target_shape is not None else requested
        return SynthesisResult(warp.image, self.shape, applied, requested, warp)
