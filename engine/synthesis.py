"""Expression synthesis on a photo: expression model → target shape → face-aware warp of the photo itself, with the
mouth's inside and the eyes composed as layers.

The pipeline (:class:`SynthesisSession`, one per photo and shape; each slider move is one :meth:`render`):

1. the expression model asks for a target shape (``requested_shape``);
2. :class:`engine.face_warp.FaceWarper` makes it consistent, warps the *skin* — the photo with its mouth opening
   and eye openings filled from the lips and lids around them — with the lips and lids as seams, confined to this
   face, resolving folds locally; its applied target is ``target_shape``;
3. :class:`engine.mouth.MouthSource` composes the target's mouth opening (rigid teeth, shaded cavity) and
   :class:`engine.eyes.EyeSource` each eye opening (eyeball, rigid iris disc under the lids).

A strength-0 blend gives back the photo itself, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

import numpy as np

from engine.errors import MienError
from engine.validation import check_expression, check_in_image, check_mode, check_nondegenerate

if TYPE_CHECKING:  # imported lazily at run time: the warp and the model are heavy
    from engine.expression import ExpressionModel
    from engine.face_warp import FaceWarpResult

#: A target within this many px of the source is the source (the model's neutral of a neutral photo is the photo up
#: to rounding): the photo itself is returned.
IDENTITY_PX = 1e-6
#: A region's delivered ratio is measured over its points that the request moves by more than this (px).
MOVING_PX = 0.5


@dataclass(frozen=True)
class SynthesisResult:
    """A synthesised photo with the shapes that produced it (so callers can overlay them) and what was done.

    ``target_shape`` is the shape the image shows (the applied target); ``requested_shape`` is what the expression
    model asked for. They differ where a target was impossible (lips or lids crossing, a flipped triangle: made
    consistent) or where the warp had to hold the movement back near a fold (``warp.keep`` < 1, locally) or, as a
    last resort, everywhere (``damping`` < 1). ``delivered`` gives, per region of the face, the share of the
    requested movement applied (1 = all of it)."""

    image: np.ndarray
    source_shape: np.ndarray
    target_shape: np.ndarray
    requested_shape: np.ndarray
    warp: "FaceWarpResult"
    delivered: dict[str, float] = field(default_factory=dict)

    @property
    def damping(self) -> float:
        """The global damping factor (1.0 when the expression was delivered without one)."""
        return float(self.warp.damping)

    @property
    def foldover(self) -> bool:
        """Whether the applied map folds anywhere outside the openings."""
        return bool(self.warp.final_foldover)

    def summary(self) -> dict:
        """A JSON-ready record of what was asked and what was done."""
        keep = self.warp.keep
        return {
            "requested_landmarks": np.round(self.requested_shape, 3).tolist(),
            "applied_landmarks": np.round(self.target_shape, 3).tolist(),
            "damping": round(self.damping, 4),
            "foldover": self.foldover,
            "requested_foldover": bool(self.warp.foldover),
            "min_jacobian": round(float(self.warp.final_min_jacobian), 4),
            "delivered": {k: round(v, 4) for k, v in self.delivered.items()},
            "locally_damped_points": [int(i) for i in np.flatnonzero(keep < 1)],
            "corrected_points": {k: list(v) for k, v in self.warp.corrected.items()},
        }


def delivered_ratios(source: np.ndarray, requested: np.ndarray, applied: np.ndarray,
                     regions: Mapping[str, tuple[int, ...]]) -> dict[str, float]:
    """Per region (and ``"all"``), the applied displacement projected on the requested one over the points the
    request moves (> MOVING_PX): ``Σ a·r / Σ r·r`` (1 = delivered; a global damping factor α gives α)."""
    r = requested - source
    a = applied - source
    moving = np.hypot(r[:, 0], r[:, 1]) > MOVING_PX
    out = {}
    for name, idx in {"all": tuple(range(len(source))), **regions}.items():
        sel = np.asarray(idx, dtype=int)
        sel = sel[moving[sel]]
        if len(sel):
            out[name] = float((a[sel] * r[sel]).sum() / (r[sel] ** 2).sum())
    return out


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
    """Synthesis for one photo and shape, caching everything that does not depend on the sliders (live previews):
    the parts of the face, the mouth and eye layers' analysis of the photo, the skin image and the warper."""

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: "ExpressionModel | None" = None, *,
                 source: str = "neutral", mode: str = "transfer", kernel: str = "tps") -> None:
        from engine.expression import load_default_expression_model
        from engine.face_parts import FaceParts, face_frame
        from engine.face_warp import FaceWarper
        from engine.scheme import load_scheme
        from engine.warp import _check_image

        self.model = model if model is not None else load_default_expression_model()
        self.shape = _check_inputs(image, shape, self.model, source, mode)
        self.image = _check_image(image)
        self.source = source
        self.mode = mode
        self.kernel = kernel
        self.parts = FaceParts.from_scheme(load_scheme(self.model.scheme))
        _, rot = face_frame(self.shape, self.parts)
        self._down = rot[:, 1]
        self.mouth = self._mouth_source()
        self.eyes = self._eye_sources()
        self.skin = self._skin()
        self._warper = FaceWarper(self.skin, self.shape, self.parts, kernel=kernel)

    def _mouth_source(self):
        from engine.mouth import MouthSource

        if self.parts.mouth is None or self.parts.outer_lips is None:
            return None
        return MouthSource.from_photo(self.image, self.shape, self.parts, self._down)

    def _eye_sources(self) -> dict:
        from engine.eyes import EyeSource

        out = {}
        for eye in self.parts.eyes:
            src = EyeSource.from_photo(self.image, self.shape, eye, self._down)
            if src is not None:
                out[f"{eye.name}_eye"] = src
        return out

    def _skin(self) -> np.ndarray:
        """The photo with the mouth's inside (its teeth, its dark back) filled from the lips around it: what the warp
        moves, so that no teeth are ever dragged onto the lips. (The eyes keep their pixels: a lid that closes
        covers the eye layer, and what the outline leaves of the eye's rim is the eye's own edge.)"""
        from engine.layers import as_float, fill, from_float

        masks = []
        if self.mouth is not None:
            masks.append(self.mouth.fill_mask())
        skin = self.image.copy()
        for (x0, y0, x1, y1), mask in masks:
            if not mask.any() or x1 <= x0 or y1 <= y0:
                continue
            region = skin[y0:y1, x0:x1]
            filled = fill(as_float(region), mask == 0)
            region[...] = from_float(filled, skin.dtype).reshape(region.shape)
        return skin

    def target_shape(self, targets: Mapping[str, float]) -> np.ndarray:
        """The target shape for a blend, in the photo's pixel frame (the model validates the blend)."""
        return self.model.target_shape(self.shape, self.source, targets, mode=self.mode)

    def render(self, targets: Mapping[str, float], *, exact: bool = False) -> SynthesisResult:
        """Warp the photo to the blend's target shape (fast path for previews, exact for final renders)."""
        requested = self.target_shape(targets)
        return self.render_shape(requested, exact=exact)

    def render_shape(self, requested: np.ndarray, *, exact: bool = False) -> SynthesisResult:
        """Render the photo for a requested target shape (n, 2) in its frame."""
        from engine.mouth import skull_and_jaw

        warp = self._warper.warp(requested, exact=exact)
        applied = warp.target_shape
        delivered = delivered_ratios(self.shape, requested, applied, self.parts.regions())
        if np.abs(applied - self.shape).max() < IDENTITY_PX:  # nothing moves: the photo itself, not a re-render of it
            from dataclasses import replace

            warp = replace(warp, image=self.image.copy(), target_shape=self.shape.copy())
            return SynthesisResult(warp.image, self.shape, warp.target_shape, requested, warp, delivered)
        image = warp.image
        skull, jaw = skull_and_jaw(self.shape, applied, self.parts)
        seams = {s.name: s for s in warp.seams}
        if self.mouth is not None:
            self.mouth.compose(image, seams.get("mouth"), skull, jaw, warp.map_region)
        for eye in self.parts.eyes:
            key = f"{eye.name}_eye"
            if key in self.eyes:
                pupil = applied[eye.pupil] if eye.pupil is not None else None
                self.eyes[key].compose(image, seams.get(key), skull, pupil)
        return SynthesisResult(image, self.shape, applied, requested, warp, delivered)
