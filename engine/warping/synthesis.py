"""Expression synthesis on a photo: expression model → target shape → face-aware warp of the photo itself, with the
mouth's inside and the eyes composed as layers.

The pipeline (:class:`SynthesisSession`, one per photo and shape; each slider move is one :meth:`render`):

1. the expression model asks for a target shape (``requested_shape``);
2. :class:`engine.warping.face_warp.FaceWarper` makes it consistent, warps the *skin* — the photo with its mouth opening
   and eye openings filled from the lips and lids around them — with the lips and lids as seams, confined to this
   face, resolving folds locally; its applied target is ``target_shape``;
3. :class:`engine.warping.mouth_inside.MouthInside` fills the target's mouth opening from real photographs (an
   exemplar of the mouth gallery matched to the photo, the photo's own teeth rigid on top) and
   :class:`engine.warping.eyes.EyeSource` each eye opening (eyeball, rigid iris disc under the lids).

A strength-0 blend gives back the photo itself, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

import numpy as np

from engine.errors import MienError
from engine.shapes.validation import check_expression, check_in_image, check_mode, check_nondegenerate

if TYPE_CHECKING:  # imported lazily at run time: the warp and the model are heavy
    from engine.expressions.expression import ExpressionModel
    from engine.warping.face_warp import FaceWarpResult
    from engine.warping.mouth_gallery import MouthGallery

#: A target within this many px of the source is the source (the model's neutral of a neutral photo is the photo up
#: to rounding): the photo itself is returned.
IDENTITY_PX = 1e-6
#: A region's delivered ratio is measured over its points that the request moves by more than this (px).
MOVING_PX = 0.5


@dataclass(frozen=True)
class Moves:
    """Largest landmark moves of a synthesis, in pixels."""

    applied_px: float  # largest applied move from the source shape
    asked_px: float  # largest requested move from the source shape
    deviation_px: float  # largest distance between an applied landmark and its requested place
    worst: int  # the landmark furthest from its requested place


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
    view: "View | None" = None  # a preview's region and scale (``image`` is that view), None for the whole photo

    @property
    def damping(self) -> float:
        """The global damping factor (1.0 when the expression was delivered without one)."""
        return float(self.warp.damping)

    @property
    def foldover(self) -> bool:
        """Whether the applied map folds anywhere outside the openings."""
        return bool(self.warp.final_foldover)

    def moves(self) -> "Moves":
        """How far the landmarks moved, were asked to move, and how far the applied ones are from the asked ones.

        Returns
        -------
        Moves
            Largest applied and requested moves from the source shape, the largest applied-to-requested distance
            (all in pixels) and the landmark where that distance is largest.
        """
        applied = np.linalg.norm(np.asarray(self.target_shape) - self.source_shape, axis=1)
        asked = np.linalg.norm(np.asarray(self.requested_shape) - self.source_shape, axis=1)
        apart = np.linalg.norm(np.asarray(self.target_shape) - self.requested_shape, axis=1)
        return Moves(float(applied.max()), float(asked.max()), float(apart.max()), int(apart.argmax()))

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
    request moves (> MOVING_PX): ``Σ a·r / Σ r·r`` (1 = delivered; a global damping factor α gives α).

    Parameters
    ----------
    source : ndarray, shape (n_points, 2)
        The photo's shape.
    requested : ndarray, shape (n_points, 2)
        The target the expression asked for.
    applied : ndarray, shape (n_points, 2)
        The target the image shows.
    regions : mapping of str to tuple of int
        Point indices per region (:meth:`engine.warping.face_parts.FaceParts.regions`).

    Returns
    -------
    dict of str to float
        The ratio for ``"all"`` and each region with a moving point; regions the request does not move are left
        out.
    """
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
    from engine.shapes.scheme import load_scheme

    scheme = load_scheme(model.scheme)
    shape = scheme.complete_shape(shape, "source shape")
    check_nondegenerate(shape, "source shape")
    check_expression(source)
    check_mode(mode)
    return check_in_image(shape, image.shape, "source shape")


def synthesize(image: np.ndarray, shape: np.ndarray, model: "ExpressionModel | None" = None, *,
               source: str = "neutral", targets: Mapping[str, float] | None = None, mode: str = "transfer",
               kernel: str = "tps", exact: bool = True) -> SynthesisResult:
    """Render ``image`` (whose face has landmarks ``shape`` showing ``source``) with the blended ``targets``.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo.
    shape : ndarray, shape (n_points, 2)
        Its face's landmarks, pixels, in the model's scheme (or one whose point count derives to it).
    model : ExpressionModel, optional
        The expression model; None: the bundled default.
    source : str, default "neutral"
        The expression the photo shows.
    targets : mapping of str to float, optional
        Strength per base expression; None: ``{"happy": 1.0}``.
    mode : str, default "transfer"
        ``"transfer"`` or ``"paper"``.
    kernel : str, default "tps"
        RBF kernel of the warp.
    exact : bool, default True
        The exact warp (False: the fast preview warp).

    Returns
    -------
    SynthesisResult
        The synthesised photo, the shapes and what was delivered.

    Raises
    ------
    MienError
        An image that is not a non-empty 2-D / 3-D array or cannot be warped (``ImageError``), a malformed,
        degenerate or out-of-image shape (``ShapeError``), an unknown source, mode or blend.
    """
    return SynthesisSession(image, shape, model, source=source, mode=mode, kernel=kernel).render(
        targets if targets is not None else {"happy": 1.0}, exact=exact)


class SynthesisSession:
    """Synthesis for one photo and shape, caching everything that does not depend on the sliders (live previews):
    the parts of the face, the mouth and eye layers' analysis of the photo, the skin image and the warper.
    ``gallery`` (:class:`engine.warping.mouth_gallery.MouthGallery`) gives the open mouths a new opening is filled
    from; None: the bundled one (add a data set's own with ``MouthGallery.from_dataset(folder) + default_gallery()``).
    """

    #: Strength of the skin's folds (:mod:`engine.warping.skin_detail`); 0: the warp alone.
    detail: float = 1.0

    def __init__(self, image: np.ndarray, shape: np.ndarray, model: "ExpressionModel | None" = None, *,
                 source: str = "neutral", mode: str = "transfer", kernel: str = "tps", detail: float = 1.0,
                 gallery: "MouthGallery | None" = None) -> None:
        from engine.expressions.expression import load_default_expression_model
        from engine.warping.face_parts import FaceParts
        from engine.shapes.scheme import load_scheme
        from engine.warping.warp import _check_image

        self.model = model if model is not None else load_default_expression_model()
        self.shape = _check_inputs(image, shape, self.model, source, mode)
        self.image = _check_image(image)
        self.source = source
        self.mode = mode
        self.kernel = kernel
        from engine.warping.skin_detail import check_detail

        self.detail = check_detail(detail)  # strength of the skin's folds (engine.warping.skin_detail); 0: off
        self.gallery = gallery
        self._prepare(FaceParts.from_scheme(load_scheme(self.model.scheme)))

    def _prepare(self, parts) -> None:
        """Everything the sliders do not change, for ``self.image`` and ``self.shape``: the mouth's and eyes'
        analysis (with the mouth gallery's exemplars), the skin, the warper."""
        from engine.warping.face_parts import face_frame
        from engine.warping.face_warp import FaceWarper

        self.parts = parts
        _, rot = face_frame(self.shape, self.parts)
        self._down = rot[:, 1]
        self.mouth = self._mouth_source()
        self.eyes = self._eye_sources()
        self.skin = self._skin()
        self.inside = self._mouth_inside()
        self._warper = FaceWarper(self.skin, self.shape, self.parts, kernel=self.kernel)
        self._levels: dict = {}
        self._light = None  # the photo's light across the face (skin_detail.light_direction), on the first fold

    def with_detail(self, detail: float) -> "SynthesisSession":
        """This session at another skin-detail strength, sharing everything the detail does not change (the
        analysis, the skin, the warper, the reduced levels built so far): a preview's detail control, without the
        session's set-up again.

        Parameters
        ----------
        detail : float
            The skin detail's strength, 0 … :data:`engine.warping.skin_detail.MAX_DETAIL`.

        Returns
        -------
        SynthesisSession
            ``self`` when the detail is the same, else a twin (levels it builds later are its own).
        """
        import copy

        from engine.warping.skin_detail import check_detail

        detail = check_detail(detail)
        if detail == self.detail:
            return self
        twin = copy.copy(self)
        twin.detail = detail
        twin._levels = {k: (level.with_detail(detail), f) for k, (level, f) in self._levels.items()}
        return twin

    def _mouth_source(self):
        from engine.warping.mouth import MouthSource

        if self.parts.mouth is None or self.parts.outer_lips is None:
            return None
        return MouthSource.from_photo(self.image, self.shape, self.parts, self._down)

    def _eye_sources(self) -> dict:
        from engine.warping.eyes import EyeSource

        out = {}
        for eye in self.parts.eyes:
            src = EyeSource.from_photo(self.image, self.shape, eye, self._down)
            if src is not None:
                out[f"{eye.name}_eye"] = src
        return out

    def _mouth_inside(self):
        from engine.warping.mouth_gallery import default_gallery
        from engine.warping.mouth_inside import MouthInside

        if self.mouth is None:
            return None
        gallery = self.gallery if self.gallery is not None else default_gallery()
        return MouthInside(self.mouth, self.image, gallery.exemplars)  # analysed when an opening needs it

    def _skin(self) -> np.ndarray:
        """The photo with the mouth's inside (its teeth, its dark back) filled from the lips around it: what the warp
        moves, so that no teeth are ever dragged onto the lips. (The eyes keep their pixels: a lid that closes
        covers the eye layer, and what the outline leaves of the eye's rim is the eye's own edge.)"""
        from engine.warping.layers import as_float, fill, from_float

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
        """The target shape for a blend, in the photo's pixel frame (the model validates the blend).

        Parameters
        ----------
        targets : mapping of str to float
            Strength per base expression.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The requested target shape.

        Raises
        ------
        MienError
            An unknown expression or base, a strength out of range, or a base the model does not know.
        """
        return self.model.target_shape(self.shape, self.source, targets, mode=self.mode)

    def render(self, targets: Mapping[str, float], *, exact: bool = False, view: "View | None" = None) -> SynthesisResult:
        """Warp the photo to the blend's target shape (fast path for previews, exact for final renders); ``view``
        renders only a region of the photo at a scale (what a preview shows), decided as the whole photo is.

        Parameters
        ----------
        targets : mapping of str to float
            Strength per base expression.
        exact : bool, default False
            The exact warp (final renders); False: the fast path (previews).
        view : View, optional
            The region and scale to render; None: the whole photo.

        Returns
        -------
        SynthesisResult
            The rendered image (the view's pixels with ``view``) and what was applied.

        Raises
        ------
        MienError
            An unknown expression or base, a strength out of range, or a base the model does not know.
        """
        requested = self.target_shape(targets)
        return self.render_shape(requested, exact=exact, view=view)

    def render_shape(self, requested: np.ndarray, *, exact: bool = False, view: "View | None" = None) -> SynthesisResult:
        """Render the photo (or ``view`` of it) for a requested target shape (n, 2) in the photo's frame.

        Parameters
        ----------
        requested : ndarray, shape (n_points, 2)
            The target shape, photo pixels.
        exact : bool, default False
            The exact warp (final renders); False: the fast path (previews).
        view : View, optional
            The region and scale to render; None: the whole photo.

        Returns
        -------
        SynthesisResult
            The image (a copy of the photo when nothing moves), the applied target (made consistent, held back
            near folds), the requested one and the share delivered per region.
        """
        from dataclasses import replace

        decision = self._warper.decide(requested)
        applied = decision.applied
        delivered = delivered_ratios(self.shape, requested, applied, self.parts.regions())
        if np.abs(applied - self.shape).max() < IDENTITY_PX:  # nothing moves: the photo itself, not a re-render of it
            decision = replace(decision, applied=self.shape.copy())
            image = self.image.copy() if view is None else view.crop(self.image)
            warp = replace(self._warper.render(decision, False, region=(0, 0, 1, 1)), image=image,
                           target_shape=self.shape.copy(), box=(0, 0, 0, 0), box_map=None)
            return SynthesisResult(image, self.shape, self.shape.copy(), requested, warp, delivered, view)
        if view is None:
            warp = self._warper.render(decision, exact)
            self._fold(warp.image, warp, applied, (0, 0))
            self._compose(warp.image, warp, applied, (0, 0))
            return SynthesisResult(warp.image, self.shape, applied, requested, warp, delivered)
        level, factor = self._level(view.scale)
        region = view.level_region(factor, level.image.shape)
        w = level._warper.render(decision if level is self else decision.scaled(factor), exact, region=region)
        level._fold(w.image, w, w.target_shape, region[:2])
        level._compose(w.image, w, w.target_shape, region[:2])
        image = view.resample(w.image, factor, region[:2], copy=False)  # w.image is this frame's own
        warp = replace(w, image=image, target_shape=applied)
        return SynthesisResult(image, self.shape, applied, requested, warp, delivered, view)

    def _fold(self, image: np.ndarray, warp, applied: np.ndarray, origin) -> None:
        """Shade the folds the expression compresses into the skin (:mod:`engine.warping.skin_detail`) into
        ``image`` (the warped skin, a crop at ``origin``) in place, before the mouth and eye layers cover their
        openings — or, with a model that learnt its skin detail from photos, its expressions' ratio images
        (:mod:`engine.warping.learnt_detail`); nothing with ``detail`` 0."""
        if self.detail <= 0:
            return
        if getattr(self.model, "skin", None) is not None:  # a model that learnt its detail from photos: that instead
            from engine.warping.learnt_detail import apply_learnt

            apply_learnt(image, origin, self.shape, applied, self.model, self.parts, self.detail)
            return
        from engine.warping.skin_detail import apply_detail, folds, light_direction

        if self._light is None:  # the photo's light, once per photo
            self._light = light_direction(self.image, self.shape)
        apply_detail(image, folds(self.shape, applied, self.detail, self._light), origin, warp.support)

    def _compose(self, image: np.ndarray, warp, applied: np.ndarray, origin) -> None:
        """Compose the mouth and eye layers into ``image`` (the warped skin, a crop at ``origin``) in place."""
        from engine.warping.mouth import skull_and_jaw

        skull, jaw = skull_and_jaw(self.shape, applied, self.parts)
        seams = {s.name: s for s in warp.seams}
        if self.mouth is not None:
            self.inside.compose(image, seams.get("mouth"), skull, jaw, warp.map_region, origin)
        for eye in self.parts.eyes:
            key = f"{eye.name}_eye"
            if key in self.eyes:
                pupil = applied[eye.pupil] if eye.pupil is not None else None
                self.eyes[key].compose(image, seams.get(key), skull, pupil, origin, warp.map_region)

    def _level(self, scale: float) -> tuple["SynthesisSession", np.ndarray]:
        """(the session rendering at ``scale``, its size over the photo's per axis): the photo itself for scales
        from ½ up, else a copy halved as often as the scale allows (built once, kept)."""
        import cv2

        k = 0
        h, w = self.image.shape[:2]
        while scale <= 0.5 ** (k + 1) and min(h, w) * 0.5 ** (k + 1) >= MIN_LEVEL_PX:
            k += 1
        if k == 0:
            return self, np.array([1.0, 1.0])
        if k not in self._levels:
            size = (max(1, round(w * 0.5 ** k)), max(1, round(h * 0.5 ** k)))
            small = cv2.resize(self.image, size, interpolation=cv2.INTER_AREA)
            f = np.array([size[0] / w, size[1] / h])
            level = SynthesisSession(small, (self.shape + 0.5) * f - 0.5, self.model, source=self.source,
                                     mode=self.mode, kernel=self.kernel, detail=self.detail, gallery=self.gallery)
            if level.inside is not None and self.inside is not None:  # the same exemplars as the photo's export
                level.inside.resolution = self.inside.resolution
            self._levels[k] = (level, f)
        return self._levels[k]


#: The smallest side (px) a preview level of the photo may have.
MIN_LEVEL_PX = 64


@dataclass(frozen=True)
class View:
    """A part of the photo as a preview shows it: ``region`` (x0, y0, x1, y1) in photo pixels and ``scale``
    (output pixels per photo pixel); the output is ``size`` (round((x1 − x0) scale), round((y1 − y0) scale))."""

    region: tuple[int, int, int, int]
    scale: float

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.region
        if not (x1 > x0 and y1 > y0) or not (np.isfinite(self.scale) and self.scale > 0):
            raise MienError(f"a view needs a non-empty region and a positive scale, got {self.region} at {self.scale}")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the output."""
        x0, y0, x1, y1 = self.region
        return max(1, round((x1 - x0) * self.scale)), max(1, round((y1 - y0) * self.scale))

    def crop(self, image: np.ndarray) -> np.ndarray:
        """The view of ``image`` (the photo) itself.

        Parameters
        ----------
        image : ndarray
            The photo, full size.

        Returns
        -------
        ndarray
            The view's ``size`` pixels (:meth:`resample` at factor 1).
        """
        return self.resample(image, np.array([1.0, 1.0]), (0, 0))

    def level_region(self, factor: np.ndarray, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
        """The region in a level's pixels (scaled by ``factor``), grown by 2 px for the resampling, clipped.

        Parameters
        ----------
        factor : ndarray, shape (2,)
            The level's size over the photo's, per axis (x, y).
        shape : tuple of int
            The level image's shape, ``(h, w, …)``.

        Returns
        -------
        (int, int, int, int)
            ``(x0, y0, x1, y1)`` in the level's pixels, inside it and at least one pixel wide and high.
        """
        x0, y0, x1, y1 = self.region
        lo = (np.array([x0, y0], float) + 0.5) * factor - 0.5
        hi = (np.array([x1, y1], float) + 0.5) * factor - 0.5
        h, w = shape[:2]
        a = np.clip(np.floor(lo) - 2, 0, [w - 1, h - 1]).astype(int)
        b = np.clip(np.ceil(hi) + 3, a + 1, [w, h]).astype(int)
        return int(a[0]), int(a[1]), int(b[0]), int(b[1])

    def resample(self, crop: np.ndarray, factor: np.ndarray, origin, *, copy: bool = True) -> np.ndarray:
        """The view's pixels from ``crop`` (a level of the photo scaled by ``factor``, cut at ``origin``): output
        pixel (i, j) shows photo point ``region + ((j, i) + ½) / scale − ½``, bilinear (area-averaged when the level
        is more than 2× the view).

        Parameters
        ----------
        crop : ndarray
            Pixels of a level of the photo.
        factor : ndarray, shape (2,)
            The level's size over the photo's, per axis (x, y).
        origin : (int, int)
            Top-left (x, y) of ``crop`` in the level's pixels.
        copy : bool, default True
            False: when the mapping is 1:1 on whole pixels and the view is all of ``crop``, ``crop`` itself (a
            frame's own pixels need no second copy).

        Returns
        -------
        ndarray
            The view, ``size`` (width, height) pixels; a plain copy (or ``crop`` itself, see ``copy``) when the
            mapping is 1:1 on whole pixels.
        """
        import cv2

        out_w, out_h = self.size
        x0, y0 = self.region[:2]
        # output q ↦ photo p = x0 + (q + ½)/scale − ½ ↦ level crop c = (p + ½) factor − ½ − origin = a q + b
        ax, ay = factor / self.scale
        bx = (x0 + 0.5 / self.scale) * factor[0] - 0.5 - origin[0]
        by = (y0 + 0.5 / self.scale) * factor[1] - 0.5 - origin[1]
        if abs(ax - 1) < 1e-9 and abs(ay - 1) < 1e-9 and abs(bx - round(bx)) < 1e-9 and abs(by - round(by)) < 1e-9:
            bx, by = int(round(bx)), int(round(by))
            part = crop[by:by + out_h, bx:bx + out_w]  # 1:1, the pixels as they are
            whole = bx == 0 and by == 0 and part.shape[:2] == crop.shape[:2]
            return part if whole and not copy else part.copy()
        src, m = crop, np.array([[ax, 0.0, bx], [0.0, ay, by]])
        if ax > 2 or ay > 2:  # shrinking more than 2×: average first, so that the bilinear taps do not alias
            src = cv2.resize(crop, None, fx=1 / max(ax, 1), fy=1 / max(ay, 1), interpolation=cv2.INTER_AREA)
            sx, sy = src.shape[1] / crop.shape[1], src.shape[0] / crop.shape[0]
            m = np.array([[ax * sx, 0.0, (bx + 0.5) * sx - 0.5], [0.0, ay * sy, (by + 0.5) * sy - 0.5]])
        return cv2.warpAffine(src, m, (out_w, out_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
