"""What a photo shows of its mouth, taken apart once per photo (:class:`MouthSource`), for composing any target's
opening (:mod:`engine.warping.mouth_inside`):

* **teeth**: pixels clearly whiter than the lips — the brighter class of an Otsu split of a whiteness score
  (lightness less chroma, CIELAB) inside the opening, kept only where it is whiter than the lips by
  :data:`TEETH_MARGIN` — split into an upper and a lower row at the darkest gap between them per column (or, where
  there is none, by which lip the run touches);
* **the rows continued**: the upper row under its lip (each column's edge pixels going on, darkening), and each row
  beyond its ends where it reaches its corner (its outermost teeth mirrored, :func:`extend_sideways`): what a lip
  lifting off them or a widening opening reveals is more of the *same* teeth;
* **the rest of the opening** (tongue, its dark back) in solid pieces, the lips' rim inside the landmarks' outline,
  the lips' and the cavity's colours;
* **skin**: the photo with the opening (and the teeth next to it) filled from the lips around it, so that a
  closing mouth shows lips, never teeth dragged into them.

The upper teeth move rigidly with the skull (rotation and translation of the stable points, never scaled), the
lower teeth with the jaw (:func:`skull_and_jaw`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.warping.face_parts import FaceParts
from engine.warping.face_warp import SeamShape, smoothstep
from engine.warping.layers import Rigid, as_float

#: Teeth must be whiter than the lips by this much (whiteness units ≈ CIELAB lightness, 0–255).
TEETH_MARGIN = 12.0
#: ... and lighter than the lips by this much (CIELAB L); a lower row, at its median, lighter than the lower lip by
#: as much (a grey photo's light lower lip, joined to the teeth by lightness alone, is no row) ...
TEETH_LIGHTER = 5.0
#: ... unless it is much less saturated than that lip: its median chroma under this share of the lip's (and the lip
#: at least GREY_CHROMA: in a grey photo only lightness tells).
ROW_DESATURATED = 0.6
GREY_CHROMA = 3.0
#: Teeth in shadow, joined to sure teeth: chroma below this share of the lips', lightness above this share of theirs.
TEETH_WEAK_CHROMA = 0.6
TEETH_WEAK_LIGHT = 0.55
#: Weight of chroma in the whiteness score ``L − k·C``.
CHROMA_WEIGHT = 1.5
#: Teeth are never as red as this photo's lips: a pixel's redness is its CIELAB a (red–green) less the skin's, over the
#: lips' less the skin's (0 at the skin's, 1 at the lips'; a colour cast moves all three about alike; b is left out:
#: lips and teeth are both often less yellow than skin). Balancing the photo to make its skin grey first was tried: it
#: lost the teeth of a strongly cast photo and a sepia one (3231797341_1, 3253427659_1), whose bright teeth carry
#: less of the cast than the skin. A pixel redder than RED_PIXEL, a piece of teeth whose median
#: is redder than RED_PIECE (a lip's or the tongue's highlight), is no tooth. On helen-test: teeth pieces −3 … 0.05,
#: lip and tongue highlights segmented as teeth 1.0–2.2.
RED_PIXEL = 0.75
RED_PIECE = 0.5
#: The skin → lips step of a is taken at least this long (CIELAB units): lips hardly redder than their skin (or a
#: photo nearly grey) rule out only what is far redder than the skin.
RED_STEP = 6.0
#: The cavity colour where the photo shows no inner mouth: the lips' colour times this (and never lighter than that
#: where it does: what the photo shows of its inner mouth is mostly the lit part near the lips).
CAVITY_FROM_LIPS = 0.16
#: The photo's inner mouth counts as its cavity only if darker than this share of the lips' lightness.
CAVITY_DARK = 0.6
#: Fewest dark pixels of the opening (share of its area, and at least 12) to take the cavity colour from the photo.
CAVITY_MIN_SHARE = 0.08
#: The lips' edge inside the landmarks' outline: lip-coloured pixels (CIELAB distance below RIM_DE, lightness at
#: least RIM_LIGHT of the lips') within RIM_DEPTH_SHARE of the opening's depth from its outline stay lip.
RIM_DE = 18.0
RIM_LIGHT = 0.7
RIM_DEPTH_SHARE = 0.4
#: The teeth split into two rows along an occlusal line only if at least this share of their columns show a gap.
OCCLUSAL_SHARE = 0.3
#: ... or where a dark line crosses a run this much darker (CIELAB L) than the teeth on either side of it.
OCCLUSAL_DIP = 12.0
#: A split is kept only if each row holds at least this share of the teeth.
ROW_MIN_SHARE = 0.2
#: One row of teeth is the lower row only if its top (10th percentile) lies this low in the opening (0 at the upper
#: lip, 1 at the lower): a single row is much more often the upper one (a smile), whose top the lip's shadow hides.
ONE_ROW_LOWER = 0.7
#: The source's inside beyond its teeth is carried over only in pieces at least this share of the mouth width thick.
INTERIOR_SOLID = 0.04
#: A row of teeth is continued under its lip by this share of its own height, darkening to TEETH_EXTEND_SHADE.
TEETH_EXTEND = 0.6
TEETH_EXTEND_SHADE = 0.6
#: The source's inside (beyond teeth) counts only where its opening is this many px high on average.
MIN_GAP_PX = 2.0
#: Jaw points that carry the lower teeth: the middle of the jaw contour (this share of its points around the chin).
JAW_SHARE = 0.55
#: A row is continued beyond an end only if that end is within SIDE_REACH of the mouth's width of its corner (else
#: the photo shows its own dark corner there); its outermost SIDE_TOOTH of the width is mirrored, darkening by
#: SIDE_DARK over SIDE_FALL of the width (the teeth further back are in the cheeks' shadow).
SIDE_REACH = 0.15
SIDE_TOOTH = 0.09
SIDE_DARK = 0.55
SIDE_FALL = 0.2
#: A piece of the upper row under this share of its largest piece, lying below that piece's middle, is lower teeth.
STRAY_SHARE = 0.2
#: The rows' edges at the middle are read over the columns within this share of the opening's length of it.
MIDDLE = 0.15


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
    seam: SeamShape | None = None  # the source's inner lips
    pixels: np.ndarray | None = None  # (h, w, C) float32: the photo's own pixels over ``box`` (no continuations)
    outer: np.ndarray | None = None  # (k, 2) image px: the outer lips' polygon
    face: float = 0.0  # face size: px between the scheme's normalisation points
    upper_y: float | None = None  # seam-frame y of the upper row's lower edge at the middle (None: not shown there)
    lower_y: float | None = None  # seam-frame y of the lower row's upper edge at the middle
    side: np.ndarray | None = None  # (h, w, C) float32: the rows continued sideways beyond their ends (texture)
    side_upper: np.ndarray | None = None  # (h, w) float32 alpha of the upper row's continuation beyond its ends
    side_lower: np.ndarray | None = None  # (h, w) float32 alpha of the lower row's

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
        near = _depth(lips == 0)
        skin_px = (near >= 2.0) & (near <= max(3.0, 0.2 * width))
        teeth, threshold = _teeth_mask(crop, inside, lip_px, skin_px)
        upper, lower = _split_rows(teeth, crop, seam, lo) if teeth.any() else (teeth, teeth)
        upper, lower = _stray_to_lower(upper, lower)
        if seam is not None:
            upper, lower = _rows_lighter_than_their_lips(crop, upper, lower, lip_px, seam, lo)
            teeth = upper | lower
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
        pixels = crop
        crop = crop.copy()
        seen_upper, seen_lower = upper, lower
        edge = _row_edge(upper, seam, lo) if seam is not None and upper.sum() >= 12 else None
        teeth_colour = np.median(crop[upper], axis=0).astype(np.float32) if edge is not None else None
        upper = extend_row(crop, upper, seam, lo, -1, rim_depth) if upper.any() else upper.astype(np.float32)
        upper_y = row_edge_at_middle(seen_upper, seam, lo, lowest=True) if seam is not None else None
        lower_y = row_edge_at_middle(seen_lower, seam, lo, lowest=False) if seam is not None else None
        # Where a wider opening reveals more of a row, the same teeth go on: each row's outermost teeth mirrored
        # beyond its ends, in the photo's frame (they move with their row).
        side = np.zeros_like(crop)
        sides = []
        for row, is_upper in ((upper > 0.5, True), (lower, False)):
            got = extend_sideways(crop, row, seam, lo, width, is_upper) if seam is not None else None
            if got is None:
                sides.append(None)
                continue
            tex, a = got
            side = side * (1 - a[..., None]) + tex * a[..., None]
            sides.append(a)
        a, b = np.asarray(parts.normalisation[:2], int) if len(parts.normalisation) >= 2 else (0, 0)
        face = float(np.hypot(*(source[b] - source[a]))) if a != b else width
        return cls(parts, np.asarray(source, float), box, crop, soft(upper), soft(lower), rest, soft(rim), rim_depth,
                   np.asarray(cavity, np.float32), np.asarray(lip, np.float32), seam.area if seam else 0.0, width,
                   float(teeth.sum()), threshold, seen_upper, seen_lower, edge, teeth_colour, seam, pixels, outer, face,
                   upper_y, lower_y, side if any(x is not None for x in sides) else None, sides[0], sides[1])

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

    def lip_mask(self) -> np.ndarray:
        """(h, w) bool over ``box``: the lips (inside the outer lips, outside the inner lips' opening and its rim).

        Returns
        -------
        ndarray of bool, shape (h, w)
            The lip pixels.
        """
        lips = np.zeros(self.crop.shape[:2], np.uint8)
        lo = np.array(self.box[:2])
        outer = self.outer if self.outer is not None else (self.seam.polygon if self.seam is not None else None)
        if outer is None:
            return lips > 0
        cv2.fillPoly(lips, [np.rint((outer - lo) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        opening = self.seam.opening_mask(self.box) if self.seam is not None else np.zeros(lips.shape, np.float32)
        return (lips > 0) & (opening < 0.5)

    def skin_mask(self) -> np.ndarray:
        """(h, w) bool over ``box``: the skin around the lips (outside the outer lips grown by 2 px, within a
        fifth of the mouth's width of them).

        Returns
        -------
        ndarray of bool, shape (h, w)
            The skin pixels.
        """
        lips = np.zeros(self.crop.shape[:2], np.uint8)
        if self.outer is None:
            return lips > 0
        cv2.fillPoly(lips, [np.rint((self.outer - self.box[:2]) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        near = _depth(lips == 0)
        return (near >= 2.0) & (near <= max(3.0, 0.2 * self.width))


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


def _redness(lab: np.ndarray, red: tuple) -> np.ndarray:
    """(h, w) float32 redness (see :data:`RED_PIXEL`) of CIELAB pixels, ``red`` = (the skin's a, the step from it to
    the lips' a, at least :data:`RED_STEP`; a zero step: no redness)."""
    skin, step = red
    if step <= 0.0:
        return np.zeros(lab.shape[:2], np.float32)
    return ((lab[..., 1] - skin) / step).astype(np.float32)


def _red_reference(lab: np.ndarray, lip_px: np.ndarray, skin_px: np.ndarray) -> tuple:
    """(the skin's median CIELAB a, the step to the lips' median a, at least :data:`RED_STEP`); (0, 0): no lips or
    skin to read, or a grey photo (no a at all)."""
    if lip_px.sum() < 4 or skin_px.sum() < 4 or not np.any(lab[..., 1]):
        return (0.0, 0.0)
    skin = float(np.median(lab[skin_px][:, 1]))
    return (skin, max(float(np.median(lab[lip_px][:, 1])) - skin, RED_STEP))


def _rows_lighter_than_their_lips(crop: np.ndarray, upper: np.ndarray, lower: np.ndarray, lip_px: np.ndarray,
                                  seam: SeamShape, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(upper, lower) with the lower row dropped if it is neither lighter than the lower lip (the lip pixels below
    the opening's middle line) by TEETH_LIGHTER nor much less saturated (median chroma under ROW_DESATURATED of the
    lip's, a lip of at least GREY_CHROMA) at its median: what lightness alone joins to the teeth in a grey photo (a
    light lower lip) is lip; teeth in shadow are grey. (The upper row is left: an upper lip is seldom lit like its
    teeth, and where the segmentation spills over it, what it keeps is still mostly the photo's teeth.)"""
    if not lower.any():
        return upper, lower
    h, w = upper.shape
    ys, xs = np.mgrid[0:h, 0:w]
    q = seam.local(np.column_stack([xs.ravel() + origin[0], ys.ravel() + origin[1]]).astype(np.float64))
    below = (q[:, 1] > np.interp(q[:, 0], seam.xs, 0.5 * (seam.yu + seam.yl))).reshape(h, w)
    ref = lip_px & below
    if ref.sum() < 4:
        return upper, lower
    lab = _lab(crop)
    light, chroma = lab[..., 0], np.hypot(lab[..., 1], lab[..., 2])
    lip_chroma = float(np.median(chroma[ref]))
    grey = lip_chroma >= GREY_CHROMA and np.median(chroma[lower]) < ROW_DESATURATED * lip_chroma
    if np.median(light[lower]) < np.median(light[ref]) + TEETH_LIGHTER and not grey:
        return upper, np.zeros_like(lower)
    return upper, lower


def _teeth_mask(crop: np.ndarray, inside: np.ndarray, lip_px: np.ndarray,
                skin_px: np.ndarray | None = None) -> tuple[np.ndarray, tuple]:
    """((h, w) bool, thresholds): the teeth in the opening, by hysteresis. Sure teeth: the whiter class of an Otsu
    split of the whiteness inside the opening, at least TEETH_MARGIN above the lips' median whiteness and lighter
    than the lips by TEETH_LIGHTER (saturated lips score low on whiteness, and so does a dark cavity: lightness
    tells teeth from both). Then the teeth in shadow (the side teeth, the top under the lip) joined to them: pixels
    with less than TEETH_WEAK_CHROMA of the lips' chroma and more than TEETH_WEAK_LIGHT of their lightness. Neither
    may be redder than RED_PIXEL, nor a piece of them redder than RED_PIECE at its median (:data:`RED_PIXEL`: lips
    and tongue, lit, are light and may be pale, but they are red relative to this photo's skin)."""
    none = (float("inf"), float("inf"), 0.0, float("inf"), (0.0, 0.0))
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
    red = _red_reference(lab, lip_px, skin_px) if skin_px is not None else (0.0, 0.0)
    thr = (max(lo + t / 255.0 * (hi - lo), lip_white + TEETH_MARGIN), lip_light + TEETH_LIGHTER,
           TEETH_WEAK_CHROMA * max(lip_chroma, 1.0), TEETH_WEAK_LIGHT * lip_light, red)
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
        A photo's thresholds (:attr:`MouthSource.teeth_threshold`); a non-finite first one finds no teeth. An
        optional fifth, (the skin's CIELAB a, the step to the lips'), rules out what is red like the lips
        (:data:`RED_PIXEL`).

    Returns
    -------
    ndarray of bool, shape (h, w)
        The teeth pixels.
    """
    if not inside.any() or not np.isfinite(threshold[0]):
        return np.zeros(inside.shape, bool)
    lab = _lab(crop)
    light, chroma = lab[..., 0], np.hypot(lab[..., 1], lab[..., 2])
    red = _redness(lab, threshold[4]) if len(threshold) > 4 else np.zeros(light.shape, np.float32)
    pale = red <= RED_PIXEL
    sure = inside & (_whiteness(crop) > threshold[0]) & (light > threshold[1]) & pale
    weak = inside & (chroma < threshold[2]) & (light > threshold[3]) & pale
    sure = cv2.morphologyEx(sure.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)) > 0
    n, labels = cv2.connectedComponents((sure | weak).astype(np.uint8), connectivity=8)
    seeded = np.zeros(n, bool)
    seeded[np.unique(labels[sure])] = True
    seeded[0] = False
    mask = seeded[labels].astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= max(3, 0.01 * inside.sum())
    if keep.any() and len(threshold) > 4:  # a piece as red as the lips at its median: their highlight, or the tongue's
        sel = labels > 0
        for k in np.flatnonzero(keep):
            if np.median(red[sel][labels[sel] == k]) > RED_PIECE:
                keep[k] = False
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


def extend_row(crop: np.ndarray, row: np.ndarray, seam: SeamShape, origin: np.ndarray, direction: int,
                slack: float = 0.0) -> np.ndarray:
    """(h, w) float32 alpha of a teeth row continued beyond the edge where it meets its lip (``direction`` −1: up,
    for the upper row; +1: down): per image column that reaches within 2 px of the lip's outline, its edge pixel
    replicated over TEETH_EXTEND × the row's median height, darkening to TEETH_EXTEND_SHADE. Writes the texture into
    ``crop`` there (under the lip, so nothing shows until a lip moves away).

    Parameters
    ----------
    crop : ndarray of float32, shape (h, w, C)
        The photo's pixels around the mouth; the continuation's texture is written into it.
    row : ndarray of bool, shape (h, w)
        The row's teeth.
    seam : SeamShape
        The inner lips (the lip the row meets).
    origin : ndarray, shape (2,)
        Top-left (x, y) of ``crop`` in image pixels.
    direction : int
        −1: continue upwards (the upper row), +1: downwards.
    slack : float, default 0.0
        Extra px within which a column's edge counts as meeting the lip.

    Returns
    -------
    ndarray of float32, shape (h, w)
        The row's alpha with its continuation.
    """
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


def row_edge_at_middle(row: np.ndarray, seam: SeamShape | None, origin: np.ndarray, lowest: bool) -> float | None:
    """The seam-frame y of a row's edge facing the other row over the middle columns of the opening (the median of
    each column's lowest or highest tooth pixel, within :data:`MIDDLE` of the middle).

    Parameters
    ----------
    row : ndarray of bool, shape (h, w)
        The row's teeth over a crop.
    seam : SeamShape or None
        The inner lips.
    origin : ndarray, shape (2,)
        Top-left (x, y) of the crop in image pixels.
    lowest : bool
        True: the row's lower edge (the upper row's); False: its upper edge (the lower row's).

    Returns
    -------
    float or None
        The edge's y in the seam frame; None when the row does not reach the middle (or there is no seam).
    """
    ys, xs = np.nonzero(row)
    if seam is None or len(ys) < 6:
        return None
    q = seam.local(np.column_stack([xs + origin[0], ys + origin[1]]).astype(np.float64))
    mid = np.abs(q[:, 0] - 0.5 * seam.length) <= MIDDLE * seam.length
    if mid.sum() < 3:
        return None
    col = np.rint(q[mid, 0]).astype(int)
    y = q[mid, 1]
    order = np.lexsort((y, col))
    col, y = col[order], y[order]
    starts = np.r_[0, np.flatnonzero(np.diff(col)) + 1]
    ends = np.r_[starts[1:], len(col)]
    ext = y[ends - 1] if lowest else y[starts]
    return float(np.median(ext))


def extend_sideways(crop: np.ndarray, row: np.ndarray, seam: SeamShape, origin: np.ndarray, width: float,
                    upper: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """A row of teeth continued beyond its ends: at each end that comes within :data:`SIDE_REACH` of the mouth's
    width of its corner, its outermost :data:`SIDE_TOOTH` of the width mirrored outwards again and again (the
    same teeth, never a drawn one), following the row's edge (a quadratic through its columns, continued parallel
    to its lip), darkening by :data:`SIDE_DARK` over :data:`SIDE_FALL` of the width.

    Parameters
    ----------
    crop : ndarray of float32, shape (h, w, C)
        The photo's pixels around the mouth.
    row : ndarray of bool, shape (h, w)
        The row's teeth (with their continuation under the lip).
    seam : SeamShape
        The inner lips.
    origin : ndarray, shape (2,)
        Top-left (x, y) of ``crop`` in image pixels.
    width : float
        The mouth's width (outer corners), px.
    upper : bool
        The upper row (its lower edge continues along the upper lip) or the lower one.

    Returns
    -------
    (texture, alpha) or None
        (h, w, C) float32 pixels and (h, w) float32 alpha of the continuation beyond the row's ends (0 on the row
        itself); None for a row under a fifth of the opening long or with no end near its corner.
    """
    if seam is None or row.sum() < 12:
        return None
    h, w = row.shape
    ys, xs = np.mgrid[0:h, 0:w]
    q = seam.local(np.column_stack([xs.ravel() + origin[0], ys.ravel() + origin[1]]).astype(np.float64))
    qx, qy = q[:, 0].reshape(h, w), q[:, 1].reshape(h, w)
    rx, ry = qx[row], qy[row]
    x_lo, x_hi = float(np.percentile(rx, 1)), float(np.percentile(rx, 99))
    if x_hi - x_lo < 0.2 * seam.length:
        return None
    col = np.rint(rx).astype(int)
    order = np.lexsort((ry, col))
    col, yy = col[order], ry[order]
    starts = np.r_[0, np.flatnonzero(np.diff(col)) + 1]
    ends = np.r_[starts[1:], len(col)]
    cols = col[starts].astype(float)
    edge_y = yy[ends - 1] if upper else yy[starts]
    coef = np.polyfit(cols, edge_y, 2 if len(cols) >= 8 else 1)
    lip = seam.yu if upper else seam.yl

    def edge(x):
        xc = np.clip(x, x_lo, x_hi)
        return np.polyval(coef, xc) + np.interp(x, seam.xs, lip) - np.interp(xc, seam.xs, lip)

    tooth = max(2.0, SIDE_TOOTH * width)
    src_x = np.full((h, w), np.nan)
    beyond = np.zeros((h, w))
    for end, sign, corner in ((x_lo, -1.0, 0.0), (x_hi, 1.0, seam.length)):
        if abs(corner - end) > SIDE_REACH * width:
            continue  # the photo shows its own dark corner beside this end
        d = sign * (qx - end)
        sel = d > 0
        r = np.mod(d[sel], 2 * tooth)
        back = np.where(r <= tooth, r, 2 * tooth - r)  # mirrored into the outermost tooth's strip
        src_x[sel] = end - sign * back
        beyond[sel] = d[sel]
    sel = np.isfinite(src_x)
    if not sel.any():
        return None
    src_y = qy + edge(np.where(sel, src_x, qx)) - edge(qx)
    p = seam.origin + np.column_stack([np.where(sel, src_x, -1e4).ravel(), src_y.ravel()]) @ seam.axes.T - origin
    mx = p[:, 0].reshape(h, w).astype(np.float32)
    my = p[:, 1].reshape(h, w).astype(np.float32)
    tex = np.dstack([cv2.remap(np.ascontiguousarray(crop[..., c]), mx, my, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE) for c in range(crop.shape[2])])
    alpha = cv2.remap(row.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    alpha = np.where(sel, alpha, 0.0)
    shade = 1.0 - SIDE_DARK * smoothstep(np.clip(beyond / max(SIDE_FALL * width, 1e-6), 0.0, 1.0))
    return (tex * shade[..., None]).astype(np.float32), alpha.astype(np.float32)


def _stray_to_lower(upper: np.ndarray, lower: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(upper, lower) with the upper row's stray pieces given to the lower row: pieces under STRAY_SHARE of the
    row's largest whose top lies below that piece's middle (lower teeth the split missed; on the skull they would
    float in an opening that drops the jaw)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(upper.astype(np.uint8), connectivity=8)
    if n <= 2:
        return upper, lower
    areas = stats[1:, cv2.CC_STAT_AREA]
    main = 1 + int(np.argmax(areas))
    middle = stats[main, cv2.CC_STAT_TOP] + 0.5 * stats[main, cv2.CC_STAT_HEIGHT]
    stray = [k for k in range(1, n) if k != main and stats[k, cv2.CC_STAT_AREA] < STRAY_SHARE * areas.max()
             and stats[k, cv2.CC_STAT_TOP] > middle]
    if not stray:
        return upper, lower
    moved = np.isin(labels, stray)
    return upper & ~moved, lower | moved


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
            upper = np.full(len(v), bool(np.percentile(v, 10) < ONE_ROW_LOWER))
    else:  # one row: the upper teeth (what a smile shows) unless even its top lies low in the opening
        upper = np.full(len(v), bool(np.percentile(v, 10) < ONE_ROW_LOWER))
    up = np.zeros((h, w), bool)
    lo = np.zeros((h, w), bool)
    up[ys[upper], xs[upper]] = True
    lo[ys[~upper], xs[~upper]] = True
    return up, lo


def skull_and_jaw(source: np.ndarray, target: np.ndarray, parts: FaceParts) -> tuple[Rigid, Rigid]:
    """The rigid motions of the upper teeth (the stable points: skull) and lower teeth (the middle of the jaw with
    the lower lip).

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
        Fitted on the middle :data:`JAW_SHARE` of the jaw contour and the lower lip (inner and outer, corners left
        out); the skull's motion with fewer than 3 such points.
    """
    stable = list(parts.stable) or list(range(len(source)))
    skull = Rigid.fit(source[stable], target[stable])
    lip = []
    if parts.mouth is not None and parts.outer_lips is not None:
        # The lower teeth sit on the jaw, behind the lower lip: fitted on both (the jaw contour alone, further off,
        # lags behind a lip the expression drops, and teeth left behind float in the opening).
        lip = list(parts.mouth.lower_only) + list(parts.outer_lips.lower_only)
    jaw_idx = list(parts.jaw)
    if len(jaw_idx) >= 3:
        k = max(3, int(round(JAW_SHARE * len(jaw_idx))))
        mid = len(jaw_idx) // 2
        jaw_idx = jaw_idx[max(0, mid - k // 2): mid - k // 2 + k]
    else:
        jaw_idx = []
    idx = jaw_idx + lip
    jaw = Rigid.fit(source[idx], target[idx]) if len(idx) >= 3 else skull
    return skull, jaw
