"""The inside of the mouth as a layer: rigid teeth and a shaded cavity, composed in the target's opening.

What the source shows between its inner lips is taken apart once per photo (:class:`MouthSource`):

* **teeth**: pixels clearly whiter than the lips — the brighter class of an Otsu split of a whiteness score
  (lightness less chroma, CIELAB) inside the opening, kept only where it is whiter than the lips by
  :data:`TEETH_MARGIN` — split into an upper and a lower row at the darkest gap between them per column (or, where
  there is none, by which lip the run touches);
* **cavity colour**: the median of the opening's dark, non-teeth pixels where the photo shows enough of them, else
  the lips' colour darkened (:data:`CAVITY_FROM_LIPS`);
* **skin**: the photo with the opening (and the teeth next to it) filled from the lips around it, so that a
  closing mouth shows lips, never teeth dragged into them.

For a target (:meth:`MouthSource.compose`) the upper teeth move rigidly with the skull (rotation and translation of
the stable points, never scaled), the lower teeth with the jaw (the same, from the lower jaw points), over a cavity
that darkens towards the corners and the back; everything is clipped to the target opening with an anti-aliased,
slightly soft edge (:data:`EDGE_SOFTNESS`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.warping.face_parts import FaceParts
from engine.warping.face_warp import SeamShape, smoothstep
from engine.warping.layers import Rigid, as_float, blend_into, warp_rigid

#: Teeth must be whiter than the lips by this much (whiteness units ≈ CIELAB lightness, 0–255).
TEETH_MARGIN = 12.0
#: ... and lighter than the lips by this much (CIELAB L).
TEETH_LIGHTER = 5.0
#: Teeth in shadow, joined to sure teeth: chroma below this share of the lips', lightness above this share of theirs.
TEETH_WEAK_CHROMA = 0.6
TEETH_WEAK_LIGHT = 0.55
#: Weight of chroma in the whiteness score ``L − k·C``.
CHROMA_WEIGHT = 1.5
#: The cavity colour where the photo shows no inner mouth: the lips' colour times this (and never lighter than that
#: where it does: what the photo shows of its inner mouth is mostly the lit part near the lips).
CAVITY_FROM_LIPS = 0.16
#: The rim of the cavity (the lips' wet inner side, their colour times RIM_SHADE at the outline) darkens to the
#: cavity colour exponentially, over RIM_FALL of the mouth's width (at most RIM_DEPTH of the opening's depth).
RIM_DEPTH = 0.3
RIM_FALL = 0.05
RIM_SHADE = 0.8
#: The back of the cavity (its deepest point) is this much darker than the cavity colour.
BACK_DARK = 0.5
#: The tongue shows in an opening whose mean height is more than TONGUE_OPEN of its width (fully at twice that):
#: the lips' colour times TONGUE_SHADE, rising from the lower lip.
TONGUE_OPEN = 0.12
TONGUE_SHADE = 0.6
#: The photo's inner mouth counts as its cavity only if darker than this share of the lips' lightness.
CAVITY_DARK = 0.6
#: Fewest dark pixels of the opening (share of its area, and at least 12) to take the cavity colour from the photo.
CAVITY_MIN_SHARE = 0.08
#: Gaussian σ (px, per 100 px of mouth width, at least 0.5 px) softening the opening's edge.
EDGE_SOFTNESS = 1.0
#: The lips' edge inside the landmarks' outline: lip-coloured pixels (CIELAB distance below RIM_DE, lightness at
#: least RIM_LIGHT of the lips') within RIM_DEPTH_SHARE of the opening's depth from its outline stay lip.
RIM_DE = 18.0
RIM_LIGHT = 0.7
RIM_DEPTH_SHARE = 0.4
#: A hint of upper teeth where the source shows (next to) none — below this share of the mouth width² — and the
#: opening is at least HINT_MIN_GAP of the width high: a band HINT_HEIGHT of the width (at most HINT_SHARE of the
#: gap), teeth HINT_TOOTH of the width apart.
HINT_NO_TEETH = 0.01
HINT_MIN_GAP = 0.06
HINT_HEIGHT = 0.09
HINT_SHARE = 0.4
HINT_TOOTH = 0.075
#: The upper row's side teeth (beyond what the photo shows) darken to this share of its colour at the corners.
SIDE_SHADE = 0.5
#: The teeth split into two rows along an occlusal line only if at least this share of their columns show a gap.
OCCLUSAL_SHARE = 0.3
#: ... or where a dark line crosses a run this much darker (CIELAB L) than the teeth on either side of it.
OCCLUSAL_DIP = 12.0
#: A split is kept only if each row holds at least this share of the teeth.
ROW_MIN_SHARE = 0.2
#: The source's inside beyond its teeth is carried over only in pieces at least this share of the mouth width thick.
INTERIOR_SOLID = 0.04
#: A row of teeth is continued under its lip by this share of its own height, darkening to TEETH_EXTEND_SHADE.
TEETH_EXTEND = 0.6
TEETH_EXTEND_SHADE = 0.6
#: The source's inside (beyond teeth) counts only where its opening is this many px high on average.
MIN_GAP_PX = 2.0
#: Jaw points that carry the lower teeth: the middle of the jaw contour (this share of its points around the chin).
JAW_SHARE = 0.55


@dataclass(frozen=True)
class MouthSource:
    """What the source photo shows of its mouth, for composing any target's opening."""

    parts: FaceParts
    source: np.ndarray  # (n, 2) source shape
    box: tuple[int, int, int, int]  # crop of the source holding the mouth
    crop: np.ndarray  # (h, w, C) float32 source pixels over ``box``
    upper_teeth: np.ndarray  # (h, w) float32 alpha of the upper teeth over ``box``
    lower_teeth: np.ndarray  # (h, w) float32 alpha of the lower teeth
    interior: np.ndarray  # (h, w) float32 alpha of the rest of what the opening shows (tongue, its dark back)
    rim: np.ndarray  # (h, w) float32: lip inside the landmarks' opening (their outline overshoots the lips' edge)
    rim_depth: float  # px: how far into the opening the rim reaches
    cavity: np.ndarray  # (C,) float32 cavity colour
    lip: np.ndarray  # (C,) float32 median lip colour
    opening_area: float  # of the source's opening, px²
    width: float  # mouth width (outer corners), px
    teeth_area: float  # px² of teeth the source shows
    teeth_threshold: tuple  # this photo's teeth thresholds (see segment_teeth)
    seen_upper: np.ndarray  # (h, w) bool: the upper teeth the source shows (without their continuation)
    seen_lower: np.ndarray  # (h, w) bool: the lower teeth the source shows
    upper_edge: np.ndarray | None = None  # (k, 2) image px: the upper teeth's lower edge, continued to the corners
    teeth_colour: np.ndarray | None = None  # (C,) the upper teeth's median colour

    @classmethod
    def from_photo(cls, image: np.ndarray, source: np.ndarray, parts: FaceParts, down: np.ndarray) -> "MouthSource":
        """Analyse the mouth of ``image`` (H, W[, C]) with landmarks ``source``; ``down`` is the face's downward
        direction.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The source photo.
        source : ndarray, shape (n_points, 2)
            Its landmarks, pixels.
        parts : FaceParts
            The scheme's parts; needs a mouth seam (the outer lips are used where the scheme has them).
        down : ndarray, shape (2,)
            The face's downward direction.

        Returns
        -------
        MouthSource
            The mouth's crop with the alphas of its upper and lower teeth, the rest of its opening and the lip rim,
            the cavity and lip colours, and the upper teeth's lower edge when the photo shows enough of them.
        """
        seam = SeamShape.from_points("mouth", source[list(parts.mouth.upper)], source[list(parts.mouth.lower)], down)
        outer = source[list(parts.outer_lips.polygon)] if parts.outer_lips is not None else seam.polygon
        width = float(np.ptp(outer @ seam.axes[:, 0])) if seam is not None else float(np.ptp(outer[:, 0]))
        pad = max(4.0, 0.25 * width)
        h_img, w_img = image.shape[:2]
        lo = np.clip(np.floor(outer.min(axis=0) - pad), 0, [w_img, h_img]).astype(int)
        hi = np.clip(np.ceil(outer.max(axis=0) + pad) + 1, 0, [w_img, h_img]).astype(int)
        box = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
        crop = as_float(image[box[1]:box[3], box[0]:box[2]])
        opening = seam.opening_mask(box) if seam is not None else np.zeros(crop.shape[:2], np.float32)
        lips = np.zeros(crop.shape[:2], np.uint8)
        cv2.fillPoly(lips, [np.rint((outer - lo) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        lip_px = (lips > 0) & (opening < 0.5)
        lip = np.median(crop[lip_px], axis=0) if lip_px.sum() >= 4 else np.median(crop.reshape(-1, crop.shape[2]),
                                                                                      axis=0)
        inside = opening > 0.5
        teeth, threshold = _teeth_mask(crop, inside, lip_px)
        upper, lower = _split_rows(teeth, crop, seam, lo) if teeth.any() else (teeth, teeth)
        rim, rim_depth = _lip_rim(crop, inside, teeth, lip, width)
        inside &= ~rim
        dark = inside & ~teeth
        lightness = _lightness(crop)
        cavity = None
        if dark.sum() >= max(12, CAVITY_MIN_SHARE * inside.sum()) and inside.sum() > 0:
            thr = np.percentile(lightness[dark], 50)
            darkest = dark & (lightness <= thr)
            lip_light = float(np.median(lightness[lip_px])) if lip_px.sum() >= 4 else 100.0
            if darkest.sum() >= 6 and np.median(lightness[darkest]) < CAVITY_DARK * lip_light:
                cavity = np.median(crop[darkest], axis=0)
        if cavity is None:
            cavity = CAVITY_FROM_LIPS * lip
        else:  # the photo's own colour, but never lighter than a cavity seen in shadow
            cavity = cavity * min(1.0, CAVITY_FROM_LIPS * float(np.linalg.norm(lip)) / max(
                float(np.linalg.norm(cavity)), 1e-6))
        soft = lambda m: cv2.GaussianBlur(m.astype(np.float32), (0, 0), 0.5)  # noqa: E731
        # The rest of the opening (tongue, the dark back) where it is open at all, in solid pieces: the thin dark
        # lines between teeth and lips would float in the cavity once the jaw moves.
        rest = np.zeros_like(opening)
        if seam is not None and seam.area >= MIN_GAP_PX * seam.length:
            k = 2 * int(max(2, round(INTERIOR_SOLID * width))) + 1
            solid = cv2.morphologyEx((inside & ~teeth).astype(np.uint8), cv2.MORPH_OPEN,
                                     cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
            rest = np.clip(soft(solid) - soft(teeth), 0.0, 1.0)
        # The upper teeth go on under the upper lip: where the row meets the lip, each column continues (darkening),
        # so that a lip lifting off them shows more teeth, not a dark band. (Not the lower row: what the lower lip
        # hides is mostly lip and gum behind it, and continued it reads as a grey curtain.)
        crop = crop.copy()
        seen_upper, seen_lower = upper, lower
        edge = _row_edge(upper, seam, lo) if seam is not None and upper.sum() >= 12 else None
        teeth_colour = np.median(crop[upper], axis=0).astype(np.float32) if edge is not None else None
        upper = _extend_row(crop, upper, seam, lo, -1, rim_depth) if upper.any() else upper.astype(np.float32)
        return cls(parts, np.asarray(source, float), box, crop, soft(upper), soft(lower), rest, soft(rim), rim_depth,
                   np.asarray(cavity, np.float32), np.asarray(lip, np.float32), seam.area if seam else 0.0, width,
                   float(teeth.sum()), threshold, seen_upper, seen_lower, edge, teeth_colour)

    def fill_mask(self, grow: int = 1) -> tuple[tuple[int, int, int, int], np.ndarray]:
        """(box, (h, w) uint8 mask) of what the skin layer must not show: the source's teeth and inside (its
        opening less the lip rim), grown by ``grow`` px.

        Parameters
        ----------
        grow : int, default 1
            Dilation in pixels (0: none).

        Returns
        -------
        box : (int, int, int, int)
            The mouth crop's ``(x0, y0, x1, y1)`` in the photo.
        mask : ndarray of uint8, shape (h, w)
            1 where the skin layer must be filled.
        """
        mask = (((self.upper_teeth + self.lower_teeth) > 0.05) | (self.interior > 0.05)).astype(np.uint8)
        if grow > 0 and mask.any():
            mask = cv2.dilate(mask, np.ones((2 * grow + 1, 2 * grow + 1), np.uint8))
        return self.box, mask & (self.rim < 0.5).astype(np.uint8)

    def compose(self, out: np.ndarray, seam: SeamShape, skull: Rigid, jaw: Rigid, backward=None, origin=(0, 0),
                hint=None) -> None:
        """Compose the mouth's inside into ``out`` (the warped skin, a crop of the photo at ``origin``) in place,
        over ``seam``'s opening.
        ``backward(box)`` gives the skin's backward map over a box ((h, w, 2) source px): where it brings the source's
        lip rim into the opening, the lip stays. ``hint``: a colour for a hint of upper teeth where the source shows
        none (the photo's own sclera: its lighting and white balance).

        Parameters
        ----------
        out : ndarray, shape (H, W) or (H, W, C)
            The warped image (or a crop of it at ``origin``); changed in place.
        seam : SeamShape
            The mouth's opening in the target; None (or an area under 0.05 px²) composes nothing.
        skull : Rigid
            Source → target motion of the upper teeth.
        jaw : Rigid
            Source → target motion of the lower teeth and the tongue.
        backward : callable, optional
            ``backward(box) -> (h, w, 2)``: the skin warp's backward map in source pixels.
        origin : (int, int), default (0, 0)
            Top-left (x, y) of ``out`` in photo pixels.
        hint : array_like, shape (C,), optional
            Colour of the teeth hint, used when the source shows (next to) no teeth.
        """
        if seam is None or seam.area < 0.05:
            return
        box = seam.box(out.shape, 3, origin)
        if box is None:
            return
        sigma = max(0.5, EDGE_SOFTNESS * self.width / 100.0)
        opening = seam.opening_mask(box)
        alpha = cv2.GaussianBlur(opening, (0, 0), sigma)
        if backward is not None and (self.rim > 0).any():
            # The source's lip rim, where the skin map brings it, stays lip — near the target's outline only: deeper
            # in a wide opening a side's map runs on into the other lip, which is not there.
            m = backward(box) - np.array(self.box[:2], np.float32)
            rim = cv2.remap(self.rim, np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1]),
                            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            band = np.clip(self.rim_depth + 1.0 - _depth(opening > 0.5), 0.0, 1.0)
            alpha = alpha * (1.0 - rim * band)
        if not (alpha > 0).any():
            return
        q = _seam_coords(seam, box)
        layer = self._cavity(seam, box, opening, self._lips_around(out, box, opening, origin), q)
        if hint is not None and self.teeth_area < HINT_NO_TEETH * self.width ** 2:
            layer = self._teeth_hint(seam, box, layer, np.asarray(hint, np.float32), q)
        elif self.upper_edge is not None:
            layer = self._side_teeth(seam, box, layer, skull, q)
        size = (box[2] - box[0], box[3] - box[1])
        src_origin = np.array(self.box[:2], float)
        to = np.array(box[:2], float)
        # Back to front: what else the source's opening shows (its tongue rests on the jaw), the lower teeth
        # (jaw), the upper teeth (skull), which a bite puts in front of the lower ones.
        for rigid, teeth_alpha in ((jaw, self.interior), (jaw, self.lower_teeth), (skull, self.upper_teeth)):
            if not (teeth_alpha > 0).any():
                continue
            m = rigid.inverse_affine(src_origin, to)
            a = warp_rigid(teeth_alpha, m, size, constant=True)
            layer = layer * (1 - a[..., None]) + warp_rigid(self.crop, m, size) * a[..., None]
        blend_into(out, box, layer, alpha, origin)

    def side_teeth_alpha(self, seam: SeamShape, box, skull: Rigid,
                         q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """((h, w) float32 alpha, (h, w) float32 receding 0 at the corners … 1 in the middle) of the upper row's
        side teeth over ``box``: from the target's upper lip down to the upper teeth's lower edge (moved with the
        skull, continued to the corners along the lip), where the source shows teeth; None where it shows none.
        What a widening smile reveals beside the teeth the photo shows (the row continues; it is never
        stretched): synthesised, so :func:`engine.warping.synthesis_eval.teeth_ratios` counts it neither way.

        Parameters
        ----------
        seam : SeamShape
            The target's mouth opening.
        box : tuple of int
            (x0, y0, x1, y1) photo pixels to evaluate over.
        skull : Rigid
            The skull's motion from the source to the target (moves the row's edge).
        q : ndarray, optional
            (h·w, 2) the box's pixels in ``seam``'s frame, if already computed.

        Returns
        -------
        tuple of ndarray or None
            (alpha, recede), each (h, w) float32; None if the source shows no upper row to continue.
        """
        if self.upper_edge is None:
            return None
        x0, y0, x1, y1 = box
        q = _seam_coords(seam, box) if q is None else q
        e = seam.local(skull(self.upper_edge))
        e = e[np.argsort(e[:, 0])]
        bottom = np.interp(q[:, 0], e[:, 0], e[:, 1])
        yu = np.interp(q[:, 0], seam.xs, seam.yu)
        u = np.clip(q[:, 0] / seam.length, 0.0, 1.0)
        a = np.clip(bottom - q[:, 1] + 0.5, 0.0, 1.0) * np.clip(q[:, 1] - yu + 1.0, 0.0, 1.0)
        shape = (y1 - y0, x1 - x0)
        return a.reshape(shape).astype(np.float32), np.sqrt(np.sin(np.pi * u)).reshape(shape).astype(np.float32)

    def _side_teeth(self, seam: SeamShape, box, layer: np.ndarray, skull: Rigid,
                    q: np.ndarray | None = None) -> np.ndarray:
        """``layer`` with the upper row's side teeth (:meth:`side_teeth_alpha`) in the photo's own teeth colour,
        in shadow towards the corners (SIDE_SHADE there), under the real teeth that go on top."""
        q = _seam_coords(seam, box) if q is None else q
        got = self.side_teeth_alpha(seam, box, skull, q)
        if got is None or not (got[0] > 0).any():
            return layer
        a, recede = got
        tooth = HINT_TOOTH * seam.length
        phase = (q[:, 0] - 0.5 * seam.length) / tooth
        line = np.exp(-((phase - np.round(phase)) * tooth) ** 2 / 0.5).reshape(a.shape)  # between teeth
        # Fading out into the corners (the dark beside the last teeth), blurred like an edge in the photo.
        a = cv2.GaussianBlur(a * smoothstep(np.clip((recede - 0.45) / 0.25, 0.0, 1.0)), (0, 0), 0.6)
        shade = (SIDE_SHADE + (1.0 - SIDE_SHADE) * recede ** 2) * (1.0 - 0.15 * line)
        teeth = self.teeth_colour[None, None] * shade[..., None]
        t = (1.0 - shade)[..., None]  # in shadow they take on the cavity's tint
        teeth = teeth * (1 - 0.5 * t) + self.cavity[None, None] * (0.5 * t)
        return layer * (1 - a[..., None]) + teeth * a[..., None]

    def _teeth_hint(self, seam: SeamShape, box, layer: np.ndarray, colour: np.ndarray,
                    q: np.ndarray | None = None) -> np.ndarray:
        """``layer`` with a hint of upper teeth hanging from the upper lip where the opening is wide enough: a band
        HINT_HEIGHT of the mouth width (at most HINT_SHARE of the gap), receding (shorter, darker) towards the
        corners, faint gaps between teeth of HINT_TOOTH of the width — a suggestion in the photo's own white, not a
        drawing."""
        x0, y0, x1, y1 = box
        q = _seam_coords(seam, box) if q is None else q
        u = np.clip(q[:, 0] / seam.length, 0.0, 1.0)
        yu = np.interp(q[:, 0], seam.xs, seam.yu)
        yl = np.interp(q[:, 0], seam.xs, seam.yl)
        gap = np.maximum(yl - yu, 0.0)
        recede = np.sqrt(np.sin(np.pi * u))
        height = np.minimum(HINT_SHARE * gap, HINT_HEIGHT * seam.length) * recede
        depth = q[:, 1] - yu
        a = np.clip(height - depth, 0.0, 1.0) * (depth >= -0.5) * (gap >= HINT_MIN_GAP * seam.length)
        if not (a > 0).any():
            return layer
        tooth = HINT_TOOTH * seam.length
        phase = (q[:, 0] - 0.5 * seam.length) / tooth
        line = np.exp(-((phase - np.round(phase)) * tooth) ** 2 / 0.5)  # a pixel-wide darker line between teeth
        shade = (0.45 + 0.55 * recede ** 2) * (1.0 - 0.12 * line) * (1.0 - 0.15 * np.clip(1.0 - depth / np.maximum(
            height, 1e-6), 0.0, 1.0))  # darker up under the lip, receding into the corners
        teeth = (colour[None] * shade[:, None]).reshape(y1 - y0, x1 - x0, -1)
        a = cv2.GaussianBlur(a.reshape(y1 - y0, x1 - x0).astype(np.float32), (0, 0), 0.6)[..., None]
        return layer * (1 - a) + teeth * a

    def _lips_around(self, out: np.ndarray, box, opening: np.ndarray, origin) -> np.ndarray:
        """(h, w, C) float32 over ``box``: the colour of the warped lips next to each pixel of the opening (a
        normalised Gaussian of the pixels outside it, σ RIM_FALL × the mouth width), the lips' median colour where
        none are near — what the cavity's rim continues, so that the lip's edge curls into the dark, not steps."""
        x0, y0, x1, y1 = box
        region = as_float(out[y0 - origin[1]:y1 - origin[1], x0 - origin[0]:x1 - origin[0]])
        known = (opening < 0.5).astype(np.float32)
        sigma = max(1.0, RIM_FALL * self.width)
        weight = cv2.GaussianBlur(known, (0, 0), sigma)
        blur = cv2.GaussianBlur(region * known[..., None], (0, 0), sigma)
        blur = blur.reshape(region.shape)
        w = np.clip(weight / 0.05, 0.0, 1.0)[..., None]
        local = blur / np.maximum(weight, 1e-6)[..., None]
        return (local * w + self.lip[None, None] * (1 - w)).astype(np.float32)

    def _cavity(self, seam: SeamShape, box, opening: np.ndarray, lips: np.ndarray | None = None,
                q: np.ndarray | None = None) -> np.ndarray:
        """(h, w, C) float32 the cavity over ``box``: the lips' wet inner side (their colour in shadow) at the rim,
        darkening with the depth into the opening (distance from its outline over the deepest distance) to the
        cavity colour and darker still at the back (BACK_DARK) and towards the corners; in a tall opening the
        tongue (TONGUE_SHADE × the lips' colour) rises from the lower lip, lit from the front."""
        depth = _depth(opening > 0.5)
        deepest = max(float(depth.max()), 1.0)
        fall = max(0.5, min(RIM_FALL * self.width, RIM_DEPTH * deepest))
        t = 1.0 - np.exp(-depth / fall)  # the lip curling in: its colour at the outline, darkening quickly
        back = smoothstep(np.clip(depth / deepest, 0.0, 1.0))
        q = _seam_coords(seam, box) if q is None else q
        u = np.clip(q[:, 0] / seam.length, 0.0, 1.0).reshape(t.shape)
        yu = np.interp(q[:, 0], seam.xs, seam.yu)
        gap = np.maximum(np.interp(q[:, 0], seam.xs, seam.yl) - yu, 1e-6)
        v = np.clip((q[:, 1] - yu) / gap, 0.0, 1.0).reshape(t.shape)  # 0 at the upper lip, 1 at the lower
        arch = np.sqrt(np.sin(np.pi * u))
        corner = 0.65 + 0.35 * arch  # darker towards the corners
        rim = RIM_SHADE * (self.lip[None, None] if lips is None else lips)
        colour = rim * (1 - t[..., None]) + self.cavity[None, None] * t[..., None]
        colour = colour * (1.0 - BACK_DARK * back)[..., None]
        tall = smoothstep(np.clip((float(seam.area) / max(seam.length, 1.0) ** 2 - TONGUE_OPEN) / TONGUE_OPEN,
                                  0.0, 1.0))
        if tall > 0:
            tongue = tall * smoothstep(np.clip((v - 0.45) / 0.4, 0.0, 1.0)) * arch * (1.0 - 0.5 * back) * t
            colour = colour * (1 - tongue[..., None]) + (TONGUE_SHADE * self.lip)[None, None] * tongue[..., None]
        shade = 1.0 - (1.0 - corner) * t  # the corners darken inside, not at the lips' edge
        return (colour * shade[..., None]).astype(np.float32)


def _seam_coords(seam: SeamShape, box) -> np.ndarray:
    """(h·w, 2) every pixel of ``box`` in ``seam``'s frame (row-major)."""
    x0, y0, x1, y1 = box
    ys, xs = np.mgrid[y0:y1, x0:x1]
    return seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64))


def _row_edge(row: np.ndarray, seam: SeamShape, origin: np.ndarray) -> np.ndarray | None:
    """(k, 2) image px along the seam: the lower edge of the upper teeth row ``row`` (a quadratic through each
    column's lowest tooth pixel, over the columns it covers), continued to the corners parallel to the upper lip
    (the dental arch rises with it); None for a row under a fifth of the mouth wide."""
    ys, xs = np.nonzero(row)
    q = seam.local(np.column_stack([xs + origin[0], ys + origin[1]]).astype(np.float64))
    col = np.rint(q[:, 0]).astype(int)
    cols = np.unique(col)
    if len(cols) < 5 or np.ptp(cols) < 0.2 * seam.length:
        return None
    low = np.array([q[col == c, 1].max() for c in cols])
    coef = np.polyfit(cols.astype(float), low, 2 if len(cols) >= 8 else 1)
    x = seam.xs
    lo_x, hi_x = float(cols.min()), float(cols.max())
    inner = np.clip(x, lo_x, hi_x)
    yu = np.interp(x, seam.xs, seam.yu)
    y = np.polyval(coef, inner) + (yu - np.interp(inner, seam.xs, seam.yu))
    return seam.origin + np.column_stack([x, y]) @ seam.axes.T


def _lab(crop: np.ndarray) -> np.ndarray:
    """(h, w, 3) CIELAB (L 0–100, a, b) of a float crop in the photo's range; grey crops have a = b = 0."""
    c = crop
    peak = 255.0 if c.max() <= 255.0 else (65535.0 if c.max() <= 65535.0 else float(c.max()))
    c = np.clip(c / peak, 0.0, 1.0).astype(np.float32)
    if c.shape[2] == 1:
        grey = cv2.cvtColor(np.repeat(c, 3, axis=2), cv2.COLOR_BGR2LAB)
        grey[..., 1:] = 0
        return grey
    return cv2.cvtColor(np.ascontiguousarray(c[..., :3]), cv2.COLOR_BGR2LAB)


def _lightness(crop: np.ndarray) -> np.ndarray:
    return _lab(crop)[..., 0]


def _whiteness(crop: np.ndarray) -> np.ndarray:
    lab = _lab(crop)
    return 2.55 * (lab[..., 0] - CHROMA_WEIGHT * np.hypot(lab[..., 1], lab[..., 2]))


def _teeth_mask(crop: np.ndarray, inside: np.ndarray, lip_px: np.ndarray) -> tuple[np.ndarray, tuple]:
    """((h, w) bool, thresholds): the teeth in the opening, by hysteresis. Sure teeth: the whiter class of an Otsu
    split of the whiteness inside the opening, at least TEETH_MARGIN above the lips' median whiteness and lighter
    than the lips by TEETH_LIGHTER (saturated lips score low on whiteness, and so does a dark cavity: lightness
    tells teeth from both). Then the teeth in shadow (the side teeth, the top under the lip) joined to them: pixels
    with less than TEETH_WEAK_CHROMA of the lips' chroma and more than TEETH_WEAK_LIGHT of their lightness."""
    none = (float("inf"), float("inf"), 0.0, float("inf"))
    if inside.sum() < 8:
        return np.zeros(inside.shape, bool), none
    white = _whiteness(crop)
    vals = white[inside]
    lab = _lab(crop)
    light, chroma = lab[..., 0], np.hypot(lab[..., 1], lab[..., 2])
    ref = lip_px if lip_px.sum() >= 4 else inside
    lip_white = float(np.median(white[ref]))
    lip_light = float(np.median(light[ref]))
    lip_chroma = float(np.median(chroma[ref]))
    lo, hi = float(vals.min()), float(vals.max())
    if hi - lo < 1e-6:
        return np.zeros(inside.shape, bool), none
    scaled = np.clip((vals - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
    t, _ = cv2.threshold(scaled.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    thr = (max(lo + t / 255.0 * (hi - lo), lip_white + TEETH_MARGIN), lip_light + TEETH_LIGHTER,
           TEETH_WEAK_CHROMA * max(lip_chroma, 1.0), TEETH_WEAK_LIGHT * lip_light)
    return segment_teeth(crop, inside, thr), thr


def segment_teeth(crop: np.ndarray, inside: np.ndarray, threshold: tuple) -> np.ndarray:
    """(h, w) bool: the teeth in ``inside`` by the hysteresis :func:`_teeth_mask` describes (``threshold``: sure
    whiteness, sure lightness, weak chroma ceiling, weak lightness floor), specks (below 1 % of the region, or 3 px)
    removed — the segmentation :class:`MouthSource` uses, to apply to an output as well.

    Parameters
    ----------
    crop : ndarray, shape (h, w, C)
        Float pixels around the mouth.
    inside : ndarray of bool, shape (h, w)
        The opening to look in.
    threshold : tuple of float
        A photo's thresholds (:attr:`MouthSource.teeth_threshold`); a non-finite first one finds no teeth.

    Returns
    -------
    ndarray of bool, shape (h, w)
        The teeth pixels.
    """
    if not inside.any() or not np.isfinite(threshold[0]):
        return np.zeros(inside.shape, bool)
    lab = _lab(crop)
    light, chroma = lab[..., 0], np.hypot(lab[..., 1], lab[..., 2])
    sure = inside & (_whiteness(crop) > threshold[0]) & (light > threshold[1])
    weak = inside & (chroma < threshold[2]) & (light > threshold[3])
    sure = cv2.morphologyEx(sure.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)) > 0
    n, labels = cv2.connectedComponents((sure | weak).astype(np.uint8), connectivity=8)
    seeded = np.zeros(n, bool)
    seeded[np.unique(labels[sure])] = True
    seeded[0] = False
    mask = seeded[labels].astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= max(3, 0.01 * inside.sum())
    return keep[labels]


def _lip_rim(crop: np.ndarray, inside: np.ndarray, teeth: np.ndarray, lip: np.ndarray,
             width: float) -> tuple[np.ndarray, float]:
    """((h, w) bool, its reach in px): the lips' edge inside the landmarks' outline — pixels of the opening that look
    like lip (within RIM_DE of the lips' colour in CIELAB, not darker than RIM_LIGHT × theirs), not teeth, and near the
    outline (within RIM_DEPTH_SHARE of the opening's depth, at least 1.5 px: a thin opening is all rim; a tongue deep in
    a wide one is not)."""
    if not inside.any():
        return np.zeros(inside.shape, bool), 0.0
    lab = _lab(crop)
    ref = _lab(lip.reshape(1, 1, -1).astype(np.float32))[0, 0]
    close = np.linalg.norm(lab - ref, axis=2) < RIM_DE
    light = lab[..., 0] >= RIM_LIGHT * ref[0]
    depth = _depth(inside)
    reach = max(1.5, RIM_DEPTH_SHARE * float(depth.max()))
    return inside & (depth <= reach) & close & light & ~teeth, reach


def _depth(inside: np.ndarray) -> np.ndarray:
    """(h, w) float32 distance (px) from each pixel of ``inside`` to the nearest pixel outside it (0 outside)."""
    padded = cv2.copyMakeBorder(inside.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    return cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1]


def _extend_row(crop: np.ndarray, row: np.ndarray, seam: SeamShape, origin: np.ndarray, direction: int,
                slack: float = 0.0) -> np.ndarray:
    """(h, w) float32 alpha of a teeth row continued beyond the edge where it meets its lip (``direction`` −1: up,
    for the upper row; +1: down): per image column that reaches within 2 px of the lip's outline, its edge pixel
    replicated over TEETH_EXTEND × the row's median height, darkening to TEETH_EXTEND_SHADE. Writes the texture into
    ``crop`` there (under the lip, so nothing shows until a lip moves away)."""
    alpha = row.astype(np.float32)
    h, w = row.shape
    cols = np.flatnonzero(row.any(axis=0))
    heights = row[:, cols].sum(axis=0)
    extent = max(1, int(round(TEETH_EXTEND * float(np.median(heights)))))
    # The colour a column continues with: a little inside its edge (the edge pixel itself mixes in the lip),
    # smoothed along the row so that single mixed pixels do not become streaks.
    edge_y = np.zeros(w, int)
    colour = np.zeros((w, crop.shape[2]), np.float32)
    hidden = np.zeros(w, bool)
    for c in cols:
        ys = np.flatnonzero(row[:, c])
        edge = ys.min() if direction < 0 else ys.max()
        inner = ys[ys >= edge][:3] if direction < 0 else ys[ys <= edge][-3:]
        colour[c] = crop[inner, c].mean(axis=0)
        edge_y[c] = edge
        q = seam.local(np.array([[c + origin[0], edge + origin[1]]], float))[0]
        lip_y = np.interp(q[0], seam.xs, seam.yu if direction < 0 else seam.yl)
        hidden[c] = abs(q[1] - lip_y) <= 2.0 + slack  # the lip hides the row's end (not a tooth's own tip)
    def along_row(v):  # a Gaussian of 1.5 px along the row (columns are the first axis here)
        return cv2.GaussianBlur(np.ascontiguousarray(v, dtype=np.float32).reshape(w, -1), (1, 0), 0, sigmaY=1.5,
                                borderType=cv2.BORDER_REPLICATE)

    weight = along_row(hidden)[:, 0]
    smooth = along_row(colour * hidden[:, None]) / np.maximum(weight, 1e-6)[:, None]
    for c in np.flatnonzero(hidden):
        for k in range(1, extent + 1):
            y = edge_y[c] + direction * k
            if not 0 <= y < h or row[y, c]:
                break
            shade = 1.0 - (1.0 - TEETH_EXTEND_SHADE) * k / extent
            crop[y, c] = smooth[c] * shade
            alpha[y, c] = 1.0
    return alpha


def _split_rows(teeth: np.ndarray, crop: np.ndarray, seam: SeamShape, origin: np.ndarray):
    """(upper, lower) bool masks, split along one smooth occlusal line: in the columns (seam frame) where the teeth
    show two runs with a gap between them, the gap's middle, or one run crossed in its middle by a dark line
    (OCCLUSAL_DIP darker than either side: the upper teeth's edges over the lower ones), that line; a quadratic
    through those (outliers dropped) splits every column. Too few such columns, or a row of less than ROW_MIN_SHARE
    of the teeth: one row, the upper one (what a smile shows) unless it sits in the lower half."""
    h, w = teeth.shape
    ys, xs = np.nonzero(teeth)
    pts = np.column_stack([xs + origin[0], ys + origin[1]]).astype(np.float64)
    q = seam.local(pts)
    yu = np.interp(q[:, 0], seam.xs, seam.yu)
    yl = np.interp(q[:, 0], seam.xs, seam.yl)
    gap = np.maximum(yl - yu, 1e-6)
    v = (q[:, 1] - yu) / gap  # 0 at the upper lip, 1 at the lower
    col = np.rint(q[:, 0]).astype(int)
    light = _lightness(crop)[ys, xs]
    cols, splits = [], []
    for c in np.unique(col):
        sel = np.flatnonzero(col == c)
        order = sel[np.argsort(v[sel])]
        vv = v[order]
        if len(vv) < 2:
            continue
        jumps = np.diff(vv) * float(np.median(gap[sel]))
        k = int(np.argmax(jumps))
        if jumps[k] > 1.5:  # two runs more than 1.5 px apart
            cols.append(c)
            splits.append(0.5 * (vv[k] + vv[k + 1]))
        elif len(vv) >= 5:  # one run: a dark line across it (where the upper teeth's edges meet the lower teeth)
            prof = np.convolve(light[order], np.ones(3) / 3, mode="same")
            lo_k, hi_k = max(1, int(0.3 * len(vv))), min(len(vv) - 1, int(np.ceil(0.7 * len(vv))))
            if hi_k > lo_k:
                k = lo_k + int(np.argmin(prof[lo_k:hi_k]))
                dip = min(prof[:k].max(), prof[k + 1:].max()) - prof[k]
                if dip >= OCCLUSAL_DIP:
                    cols.append(c)
                    splits.append(float(vv[k]))
    n_cols = len(np.unique(col))
    if len(cols) >= max(3, OCCLUSAL_SHARE * n_cols):
        cx, sv = np.asarray(cols, float), np.asarray(splits)
        keep = np.ones(len(cx), bool)
        for _ in range(2):
            coef = np.polyfit(cx[keep], sv[keep], min(2, max(0, keep.sum() - 1)))
            res = np.abs(np.polyval(coef, cx) - sv)
            keep = res <= max(2.5 * np.median(res[keep]), 0.05)
        upper = v < np.polyval(coef, q[:, 0])
        if not ROW_MIN_SHARE <= upper.mean() <= 1 - ROW_MIN_SHARE:  # a sliver of a row: no split after all
            upper = np.full(len(v), bool(np.percentile(v, 10) < 0.5))
    else:  # one row: the upper teeth unless even its top lies in the opening's lower half
        upper = np.full(len(v), bool(np.percentile(v, 10) < 0.5))
    up = np.zeros((h, w), bool)
    lo = np.zeros((h, w), bool)
    up[ys[upper], xs[upper]] = True
    lo[ys[~upper], xs[~upper]] = True
    return up, lo


def skull_and_jaw(source: np.ndarray, target: np.ndarray, parts: FaceParts) -> tuple[Rigid, Rigid]:
    """The rigid motions of the upper teeth (the stable points: skull) and lower teeth (the middle of the jaw).

    Parameters
    ----------
    source : ndarray, shape (n_points, 2)
        The photo's shape.
    target : ndarray, shape (n_points, 2)
        The applied target.
    parts : FaceParts
        The scheme's parts (stable points and jaw).

    Returns
    -------
    skull : Rigid
        Fitted on the stable points (all points if the scheme names none).
    jaw : Rigid
        Fitted on the middle :data:`JAW_SHARE` of the jaw contour; the skull's motion with fewer than 3 jaw points.
    """
    stable = list(parts.stable) or list(range(len(source)))
    skull = Rigid.fit(source[stable], target[stable])
    jaw_idx = list(parts.jaw)
    if len(jaw_idx) >= 3:
        k = max(3, int(round(JAW_SHARE * len(jaw_idx))))
        mid = len(jaw_idx) // 2
        jaw_idx = jaw_idx[max(0, mid - k // 2): mid - k // 2 + k]
        jaw = Rigid.fit(source[jaw_idx], target[jaw_idx])
    else:
        jaw = skull
    return skull, jaw
