"""A target's mouth opening filled from real photographs: an exemplar's inside, matched to the photo, under its lips.

For one photo (:class:`MouthInside`, built once per synthesis session):

* the exemplars of the gallery (:mod:`engine.warping.mouth_gallery`) are weighed per target opening by
  :func:`costs` (the opening's height and width against the exemplar's, both in face units, and the exemplar's
  resolution: an exemplar enlarged beyond the photo's own is blurrier than it); the best is used (:func:`blend_weights` can
  cross-fade it with those nearly as good, weights continuous in the opening, mixing their shading and keeping
  their detail's contrast; off by default, see :data:`FADE_BAND`);
* once per exemplar (:meth:`MouthInside.prepared`, cached) its mouth crop is scaled to the photo's face size, its
  colours moved onto the photo's (:class:`engine.warping.appearance.LabTransfer` from the exemplar's lips and skin
  to the photo's), blurred to the photo's edge sharpness and given the photo's grain (what its noise lacks);
* per frame (:meth:`MouthInside.compose`) one ``cv2.remap`` carries that crop into the target opening, column by
  column in the inner lips' frame (corner to corner), row by row: the exemplar's upper row hangs from the target's
  upper lip at the photo's scale (never stretched), its lower row stands on the lower lip, and only the cavity
  between them (the dark, the tongue) stretches or shrinks with the opening; where the opening is too low for both
  rows the upper one goes in front (a bite). Where the photo shows a coherent row of its own teeth (:func:`row_extent`:
  across most of the opening, more than a sliver high), that row goes on top, rigid (upper with the skull, lower with
  the jaw), continued beyond its ends from its own outermost teeth, and the exemplar's same row lies behind it, its
  edge at the own row's edge (what a lip lifting off the own row, or a wider opening, reveals is the exemplar's
  teeth and gum, never a dark band; as a lip coming down hides the own row, the exemplar's hangs from it again); a
  row the photo shows only in fragments (a few teeth, a thin strip) is the
  exemplar's, its teeth coloured as the photo's own;
* the layer is blended under the lips with an edge as soft as the photo's own edges.

Nothing is drawn: every pixel of the opening is a pixel of a photograph, moved.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.warping.appearance import LabTransfer, edge_blur, from_lab, match_blur, noise_sigma, to_lab
from engine.warping.face_warp import SeamShape
from engine.warping.layers import Rigid, as_float, blend_into, warp_rigid
from engine.warping.mouth import TEETH_EXTEND_SHADE

#: The photo shows its own teeth (composed rigidly on top) above this share of its mouth's width squared.
OWN_TEETH = 0.01
#: The rows' visible heights (share of the opening's height at the middle) never add up to more than this: some
#: cavity is always left to stretch.
ROWS_MAX = 0.9
#: A row of the photo's own teeth is kept (composed rigidly on top) only if its columns cover at least this share of
#: the target opening's length ...
ROW_COVER = 0.55
#: ... and its columns are at least this share of the mouth's width high (median): else it is fragments or a thin
#: strip, and the exemplar's row replaces it.
ROW_THIN = 0.06
#: The exemplar's teeth take the photo's own teeth's lightness by a gain in these bounds (and their chroma's mean).
TEETH_L_GAIN = (0.7, 1.2)
#: ... and their chroma (a, b) moves by at most this much (CIELAB): what a blurred photo segments as its teeth may
#: be a lit tongue or lip, and teeth are never pink.
TEETH_AB_SHIFT = 8.0
#: A kept own row hidden by the target's upper lip beyond the first share of its height (at the middle) lets the
#: exemplar's row behind it hang from the lip instead, fully beyond the second.
HIDDEN = (0.5, 0.85)
#: Fewest pixels of the photo's own teeth to match the exemplar's teeth to.
TEETH_MIN_PX = 12
#: Behind a kept own row, what lies beyond the exemplar's row towards its lip is its row this share of the row's
#: height inside its edge, continued.
ANCHORED_INSET = 0.3
#: How much of the target lip's bending (relative to the exemplar's) a row follows (0: none, the row moves with
#: its lip's middle; 1: each column hangs from its lip).
FOLLOW = 0.35
#: Weights of :func:`costs`: the opening's width mismatch (log ratio) and the exemplar enlarged (log scale).
WIDTH_WEIGHT = 0.5
ENLARGE_WEIGHT = 0.6
#: Openings lower than this share of the face size count as this high when exemplars are compared.
GAP_FLOOR = 0.01
#: Exemplars whose match cost is within this of the best one's are cross-faded with it (weight falling smoothly to 0
#: at this difference), so the mouth never jumps from one exemplar to another as an opening changes. 0 (the
#: default): the best one alone. A band of 0.45 removes the jump (a strength sweep's largest step 25-37x -> 2-7x the
#: median step) but two gallery mouths often fit about equally well over a long stretch (Biden's smile at happy
#: 0.6-1.3), and mixing two differently shaped rows reads, in a still, as a double exposure (teeth doubled, ghosted);
#: looked at on Biden and helen-test faces, that is worse than the jump a drag shows once.
FADE_BAND = 0.0
#: ... each of weight at least this (before normalising; what is left out is at most this share of a difference).
FADE_MIN = 0.01
#: A cross-fade mixes what is coarser than this share of the mouth's width (Gaussian σ) and keeps the contrast of
#: what is finer (the teeth's edges): two exemplars mixed never look washed out.
DETAIL_SCALE = 0.03
#: Gains of the colour transfer: lightness (a gain only: the ratio of the lips' and skin's mean lightness, bounded),
#: chroma (a, b).
L_GAIN = (0.7, 1.4)
AB_GAIN = (0.7, 1.25)
#: An exemplar's teeth keep this share of their own colour (the rest follows the photo's lips and skin).
TEETH_KEEP = 0.75
#: ... and so do its pixels greyer than this (CIELAB chroma: fully below the first, not above the second): teeth
#: in shadow, which the segmentation leaves out (lips and skin are far more saturated).
GREY_CHROMA = (6.0, 12.0)
#: Size of the grain tile (px): the grain added is fixed to the photo's pixels, so it does not crawl as the mouth
#: moves.
GRAIN_TILE = 256


@dataclass(frozen=True)
class Prepared:
    """An exemplar at one photo's scale, colour, sharpness: what :meth:`MouthInside.compose` remaps per frame."""

    name: str
    pixels: np.ndarray  # (h, w, C) float32: the exemplar's mouth crop, scaled, colour-matched, blurred
    seam: SeamShape  # its inner lips, in ``pixels``' frame
    upper: float  # its upper row's visible height over the opening's height at the middle
    lower: float  # its lower row's
    grain: float  # σ of the noise to add (the photo's less what the crop keeps of its own)
    scale: float  # photo face size over the exemplar's
    colour: LabTransfer  # exemplar → photo CIELAB transfer applied


def _descriptor(seam: SeamShape, face: float) -> tuple[float, float]:
    """(opening height at the middle, corner-to-corner length), in units of the face size."""
    mid = 0.5 * seam.length
    gap = float(np.interp(mid, seam.xs, seam.yl) - np.interp(mid, seam.xs, seam.yu))
    return max(gap, 0.0) / face, seam.length / face


def costs(seam: SeamShape, face: float, exemplars, width_px: float) -> np.ndarray:
    """Each exemplar's match cost for a target's opening (lower fits better).

    Parameters
    ----------
    seam : SeamShape
        The target's mouth opening.
    face : float
        The photo's face size (px between the scheme's normalisation points).
    exemplars : sequence of Exemplar
        The gallery's analysed exemplars.
    width_px : float
        The photo's mouth width (px): its resolution.

    Returns
    -------
    ndarray of float, shape (len(exemplars),)
        ``|log(gap_t / gap_e)| + WIDTH_WEIGHT |log(len_t / len_e)| + ENLARGE_WEIGHT max(0, log(width_px /
        width_e))`` (gaps floored at :data:`GAP_FLOOR`): continuous in the opening.
    """
    gap_t, len_t = _descriptor(seam, face)
    out = np.empty(len(exemplars))
    for k, ex in enumerate(exemplars):
        gap_e, len_e = _descriptor(ex.seam, ex.face)
        out[k] = abs(np.log(max(gap_t, GAP_FLOOR) / max(gap_e, GAP_FLOOR))) \
            + WIDTH_WEIGHT * abs(np.log(max(len_t, 1e-6) / max(len_e, 1e-6))) \
            + ENLARGE_WEIGHT * max(0.0, np.log(width_px / max(ex.width_px, 1.0)))
    return out


def blend_weights(seam: SeamShape, face: float, exemplars, width_px: float) -> list[tuple[int, float]]:
    """The exemplars a target's opening is cross-faded from, with their weights: each whose :func:`costs` is within
    :data:`FADE_BAND` of the best one's, weighted by the smoothstep of ``1 - (c - c_best) / FADE_BAND`` (normalised);
    with no band (the default) the best one alone, weight 1.

    With a band the weights are continuous in the opening (so in an expression's strength and blend): as one exemplar
    overtakes another the mouth fades from one to the other instead of jumping; they depend on the request alone
    (preview and export show the same mouth).

    Parameters
    ----------
    seam, face, exemplars, width_px
        As :func:`costs`.

    Returns
    -------
    list of (int, float)
        ``(index, weight)``, the best first, weights summing to 1; empty without exemplars.
    """
    if not exemplars:
        return []
    c = costs(seam, face, exemplars, width_px)
    if FADE_BAND <= 0.0:
        return [(int(np.argmin(c)), 1.0)]
    t = np.clip(1.0 - (c - c.min()) / FADE_BAND, 0.0, 1.0)
    w = t * t * (3.0 - 2.0 * t)  # smoothstep: no kink where an exemplar comes in or leaves
    order = [int(k) for k in np.argsort(c, kind="stable") if w[k] >= FADE_MIN]
    total = float(w[order].sum())
    return [(k, float(w[k]) / total) for k in order]


def row_extent(row: np.ndarray, seam: SeamShape | None, origin) -> tuple[float, float]:
    """(the length a row of teeth covers along the opening, px: its seam-frame columns holding a tooth pixel; its
    median column height, px).

    Parameters
    ----------
    row : ndarray of bool, shape (h, w)
        The row's teeth over a crop.
    seam : SeamShape or None
        The inner lips.
    origin : (float, float)
        Top-left (x, y) of the crop in image pixels.

    Returns
    -------
    (float, float)
        (0, 0) for an empty row or without a seam.
    """
    ys, xs = np.nonzero(row)
    if seam is None or len(ys) == 0:
        return 0.0, 0.0
    q = seam.local(np.column_stack([xs + origin[0], ys + origin[1]]).astype(np.float64))
    _, counts = np.unique(np.rint(q[:, 0]).astype(int), return_counts=True)
    return float(len(counts)), float(np.median(counts))


def _scaled_seam(ex, scale: float, origin: np.ndarray) -> SeamShape:
    """The exemplar's inner lips in the frame of its crop scaled by ``scale`` (pixel centres kept)."""
    seam = ex.seam
    return SeamShape(seam.name, (seam.origin - origin + 0.5) * scale - 0.5, seam.axes, seam.length * scale,
                     seam.xs * scale, seam.yu * scale, seam.yl * scale)


def _channels(pixels: np.ndarray, channels: int, peak: float) -> np.ndarray:
    """An 8-bit-range BGR crop as ``channels`` channels of a photo whose white is ``peak``."""
    p = pixels[..., :3] * (peak / 255.0)
    if channels == 1:
        return p.mean(axis=2, keepdims=True).astype(np.float32)
    if channels == 4:
        return np.dstack([p, np.full(p.shape[:2], peak, np.float32)]).astype(np.float32)
    return p.astype(np.float32)


def _lower_reach(mouth) -> float | None:
    """How high (px, seam frame) above its lower lip the photo shows what rides on its jaw (its lower teeth, its
    inside beyond the teeth): the 98th percentile over those pixels; None without a seam or any such pixel."""
    seam = mouth.seam
    if seam is None:
        return None
    ride = (mouth.lower_teeth > 0.5) | (mouth.interior > 0.5)
    if mouth.side_lower is not None:
        ride |= mouth.side_lower > 0.5
    ys, xs = np.nonzero(ride)
    if len(ys) == 0:
        return None
    q = seam.local(np.column_stack([xs + mouth.box[0], ys + mouth.box[1]]).astype(np.float64))
    return float(np.percentile(np.interp(q[:, 0], seam.xs, seam.yl) - q[:, 1], 98))


def _rim_reach(mouth) -> tuple[float, float]:
    """How far (px) the photo's lip rim (lip inside the landmarks' opening, which stays lip in any target: see
    :meth:`MouthInside.compose`) reaches into the opening from its upper and its lower lip over the middle of the
    mouth (the median over the columns within :data:`engine.warping.mouth.MIDDLE` of the middle, bounded by the depth
    it is kept to); (0, 0) without a seam or a rim there."""
    from engine.warping.mouth import MIDDLE

    seam = mouth.seam
    ys, xs = np.nonzero(mouth.rim > 0.5)
    if seam is None or len(ys) == 0:
        return 0.0, 0.0
    q = seam.local(np.column_stack([xs + mouth.box[0], ys + mouth.box[1]]).astype(np.float64))
    yu = np.interp(q[:, 0], seam.xs, seam.yu)
    yl = np.interp(q[:, 0], seam.xs, seam.yl)
    mid = np.abs(q[:, 0] - 0.5 * seam.length) <= MIDDLE * seam.length
    col = np.rint(q[:, 0]).astype(int)
    out = []
    for sel, depth in ((mid & (q[:, 1] - yu <= yl - q[:, 1]), q[:, 1] - yu), (mid & (q[:, 1] - yu > yl - q[:, 1]),
                                                                           yl - q[:, 1])):
        if not sel.any():
            out.append(0.0)
            continue
        per = [depth[sel][col[sel] == c].max() + 0.5 for c in np.unique(col[sel])]
        out.append(float(min(np.median(per), mouth.rim_depth + 1.0)))
    return out[0], out[1]


class MouthInside:
    """The inside of one photo's mouth for any target opening (see the module's docstring).

    Parameters
    ----------
    mouth : MouthSource
        The photo's mouth analysis (its teeth, lips, skin, scale).
    image : ndarray
        The photo (its dtype sets the white value).
    exemplars : sequence of Exemplar, or callable
        The gallery's analysed exemplars, or what gives them (e.g. the bound
        :meth:`engine.warping.mouth_gallery.MouthGallery.exemplars`), called the first time an opening needs one: a
        render that opens no mouth never analyses the gallery.
    """

    def __init__(self, mouth, image: np.ndarray, exemplars) -> None:
        self.mouth = mouth
        self._exemplars = exemplars
        self.channels = 1 if image.ndim == 2 else image.shape[2]
        self.peak = float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else \
            max(1.0, float(np.max(image))) if image.size else 1.0
        if image.dtype == np.uint8:
            self.peak = 255.0
        self.face = mouth.face if mouth.face > 0 else mouth.width
        crop = mouth.pixels
        self.lips_lab = to_lab(crop[..., :3] if crop.shape[2] >= 3 else crop, self.peak)[mouth.lip_mask()]
        skin = mouth.skin_mask()
        self.skin_lab = to_lab(crop[..., :3] if crop.shape[2] >= 3 else crop, self.peak)[skin]
        self.blur = edge_blur(crop)
        self.noise = noise_sigma(crop, skin)
        self.own_teeth = mouth.teeth_area >= OWN_TEETH * mouth.width ** 2
        origin = mouth.box[:2]
        #: Each own row's (covered length, median height) in px (see :meth:`kept_rows`).
        self.rows = (row_extent(mouth.seen_upper, mouth.seam, origin), row_extent(mouth.seen_lower, mouth.seam, origin))
        seen = mouth.seen_upper | mouth.seen_lower
        self.teeth_lab = to_lab(crop[..., :3] if crop.shape[2] >= 3 else crop, self.peak)[seen] \
            if self.own_teeth and seen.sum() >= TEETH_MIN_PX else None
        self._seen_upper = cv2.GaussianBlur(mouth.seen_upper.astype(np.float32), (0, 0), 0.5)
        #: The photo shows some of its upper teeth (a smile): an opening shows an upper row.
        self.shows_upper = bool(self.own_teeth and mouth.seen_upper.sum() >= TEETH_MIN_PX)
        self._prepared: dict[int, Prepared] = {}
        self._lower_reach = _lower_reach(mouth)
        self._rim = _rim_reach(mouth)  # the photo's lip rim that stays lip: a row hangs from below it
        rng = np.random.default_rng(0)
        self._grain = rng.standard_normal((GRAIN_TILE, GRAIN_TILE)).astype(np.float32)
        self.last: str | None = None  # the exemplar the last frame used (the most weighted)
        self.last_blend: list[tuple[int, float]] = []  # ... and all it cross-faded, with their weights
        self.last_rows: np.ndarray | None = None  # (h, w) float32 over the last layer's box: where its rows show
        self.last_shown: np.ndarray | None = None  # ... where any cross-faded exemplar's rows show (at any weight)
        #: The mouth width (px) the exemplars are chosen for: the full photo's, also in a preview's smaller copy of
        #: it (so that preview and export show the same mouth).
        self.resolution = float(mouth.width)

    @property
    def exemplars(self) -> list:
        """The gallery's analysed exemplars (the gallery is analysed here, on first use)."""
        if not isinstance(self._exemplars, list):
            self._exemplars = list(self._exemplars() if callable(self._exemplars) else self._exemplars)
        return self._exemplars

    def kept_rows(self, seam: SeamShape) -> tuple[bool, bool]:
        """Which of the photo's own rows (upper, lower) are composed on top in the target opening ``seam``: those
        covering at least :data:`ROW_COVER` of its length, at least :data:`ROW_THIN` of the mouth's width high.

        Parameters
        ----------
        seam : SeamShape
            The target's opening.

        Returns
        -------
        (bool, bool)
            Upper row kept, lower row kept.
        """
        if not self.own_teeth:
            return False, False
        length = max(seam.length, 1e-6)
        thin = ROW_THIN * self.mouth.width
        return tuple(bool(cover >= ROW_COVER * length and height >= thin) for cover, height in self.rows)

    def prepared(self, k: int) -> Prepared:
        """Exemplar ``k`` at this photo's scale, colour, sharpness and grain (computed once, kept).

        Parameters
        ----------
        k : int
            Index into ``exemplars``.

        Returns
        -------
        Prepared
            The exemplar ready to be remapped into this photo's openings.
        """
        if k in self._prepared:
            return self._prepared[k]
        ex = self.exemplars[k]
        scale = self.face / ex.face
        transfer = self._transfer(ex)
        px, _ = self._match(ex.mouth.pixels, scale, transfer, ex.teeth)
        own = noise_sigma(px) or 0.0
        want = (self.noise or 0.0) * 255.0 / self.peak
        grain = float(np.sqrt(max(0.0, want ** 2 - own ** 2)))
        seam = _scaled_seam(ex, scale, np.array(ex.mouth.box[:2], float))
        mid = 0.5 * ex.seam.length
        yu, yl = ex.lips_at(mid)
        gap = max(yl - yu, 1e-6)
        up = 0.0 if ex.upper_y is None else float(np.clip((ex.upper_y - yu) / gap, 0.0, 1.0))
        lo = 0.0 if ex.lower_y is None else float(np.clip((yl - ex.lower_y) / gap, 0.0, 1.0))
        if up + lo > ROWS_MAX:
            f = ROWS_MAX / (up + lo)
            up, lo = up * f, lo * f
        out = Prepared(ex.name, np.ascontiguousarray(_channels(px, self.channels, self.peak)), seam, up, lo,
                       grain * self.peak / 255.0, scale, transfer)
        self._prepared[k] = out
        return out

    def _transfer(self, ex) -> LabTransfer:
        """The CIELAB transfer of the exemplar's lips and skin onto the photo's: chroma by mean and spread, lightness
        by the ratio of the means (see :data:`L_GAIN`)."""
        src = np.vstack([ex.lips_lab, ex.skin_lab])
        dst = np.vstack([self.lips_lab, self.skin_lab])
        t = LabTransfer.between(src, dst, AB_GAIN)
        gain, offset = t.gain.copy(), t.offset.copy()
        # Lightness by a gain alone (an exposure: the dark of a cavity stays dark in a bright photo).
        gain[0] = np.clip(dst[:, 0].mean() / max(src[:, 0].mean(), 1e-3), *L_GAIN) if len(src) and len(dst) else 1
        offset[0] = 0.0
        if self.channels == 1:  # a grey photo: the exemplar's lightness only
            gain[1:], offset[1:] = 0.0, 0.0
        return LabTransfer(gain, offset)

    def _match(self, crop: np.ndarray, scale: float, transfer: LabTransfer,
               teeth: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """(An exemplar crop at the photo's scale, its colours moved by ``transfer`` — its ``teeth`` (weights over
        the crop) and its grey pixels keeping :data:`TEETH_KEEP` of their own —, blurred to the photo's sharpness;
        the blur's σ)."""
        h, w = crop.shape[:2]
        size = (max(2, int(round(w * scale))), max(2, int(round(h * scale))))
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
        px = cv2.resize(crop[..., :3] if crop.shape[2] >= 3 else np.repeat(crop, 3, axis=2), size,
                        interpolation=interp)
        lab0 = to_lab(np.clip(px, 0, 255), 255.0)
        lab = transfer(lab0)
        if teeth is not None:  # teeth are not skin: they keep most of their own colour, a little of the photo's
            # (the segmented rows, and whatever is as grey as teeth: the side teeth in the cheeks' shadow) — or, where
            # the photo shows its own teeth, take theirs
            grey = np.clip((GREY_CHROMA[1] - np.hypot(lab0[..., 1], lab0[..., 2])) / (GREY_CHROMA[1] - GREY_CHROMA[0]),
                           0.0, 1.0)
            weight = np.clip(cv2.resize(teeth, size, interpolation=interp), 0.0, 1.0)
            k = np.maximum(weight, grey)[..., None]
            if self.teeth_lab is not None and (weight > 0.5).sum() >= TEETH_MIN_PX:
                lab = lab * (1 - k) + self._teeth_transfer(lab0[weight > 0.5])(lab0) * k
            else:
                lab = lab * (1 - k * TEETH_KEEP) + lab0 * (k * TEETH_KEEP)
        lab[..., 0] = np.clip(lab[..., 0], 0.0, 100.0)
        px = from_lab(lab, 255.0, 3)
        return match_blur(px, self.blur)  # blurred until its edges are as soft as the photo's (never sharpened)

    def _teeth_transfer(self, exemplar_teeth: np.ndarray) -> LabTransfer:
        """The CIELAB transfer of an exemplar's teeth onto the photo's own: lightness by the ratio of the means of
        their lit halves (bounded by :data:`TEETH_L_GAIN`), chroma (a, b) by the difference of those means (bounded
        by :data:`TEETH_AB_SHIFT`)."""
        def lit(lab):  # the lit half of the teeth (edge pixels mixed with lip or shadow left out)
            return lab[lab[:, 0] >= np.median(lab[:, 0])].mean(axis=0)

        own, ex = lit(self.teeth_lab), lit(exemplar_teeth)
        gain = np.ones(3, np.float32)
        gain[0] = np.clip(own[0] / max(ex[0], 1e-3), *TEETH_L_GAIN)
        offset = np.zeros(3, np.float32)
        offset[1:] = np.clip(own[1:] - ex[1:], -TEETH_AB_SHIFT, TEETH_AB_SHIFT)
        if self.channels == 1:
            gain[1:], offset[1:] = 0.0, 0.0
        return LabTransfer(gain, offset)

    def _own_edge(self, seam: SeamShape, y: float | None, rigid: Rigid | None) -> float | None:
        """The target-seam-frame y of the photo's own row edge at seam-frame y ``y`` of its middle, moved by
        ``rigid``; None without either."""
        src = self.mouth.seam
        if y is None or rigid is None or src is None:
            return None
        p = src.origin + src.axes @ np.array([0.5 * src.length, y])
        return float(seam.local(rigid(p[None, :]))[0, 1])

    def layer(self, seam: SeamShape, box, skull: Rigid | None = None, jaw: Rigid | None = None,
              keep: tuple[bool, bool] = (False, False)) -> np.ndarray | None:
        """(h, w, C) float32 over ``box`` (photo px): the chosen exemplar carried into the target opening ``seam``
        (see the module's docstring), with the photo's grain; None without exemplars.

        Parameters
        ----------
        seam : SeamShape
            The target's mouth opening.
        box : (int, int, int, int)
            ``(x0, y0, x1, y1)`` photo pixels.
        skull, jaw : Rigid, optional
            Source → target motions of the photo's own upper and lower teeth.
        keep : (bool, bool), default (False, False)
            The photo's own upper and lower rows go on top (:meth:`kept_rows`): the exemplar's same row lies behind
            each, its edge facing the other row at the own row's (moved by ``skull`` or ``jaw``), never leaving its
            lip.

        Returns
        -------
        ndarray of float32 or None
            The layer's pixels.
        """
        blend = blend_weights(seam, self.face, self.exemplars, self.resolution)
        if not blend:
            return None
        self.last = self.exemplars[blend[0][0]].name
        self.last_blend = blend
        x0, y0, x1, y1 = box
        h, w = y1 - y0, x1 - x0
        # The box's pixels in the target seam's frame (an affine function of the pixel: two planes).
        ax, ay = seam.axes[:, 0], seam.axes[:, 1]
        gx = np.arange(x0, x1, dtype=np.float64) - seam.origin[0]
        gy = np.arange(y0, y1, dtype=np.float64) - seam.origin[1]
        qx = gx[None, :] * ax[0] + gy[:, None] * ax[1]
        qy = gx[None, :] * ay[0] + gy[:, None] * ay[1]
        lips = (np.interp(qx, seam.xs, seam.yu), np.interp(qx, seam.xs, seam.yl))  # the target's, shared
        own_u = self._own_edge(seam, self.mouth.upper_y, skull) if keep[0] else None
        own_l = self._own_edge(seam, self.mouth.lower_y, jaw) if keep[1] else None
        r = self._row_exemplar() if self.shows_upper else None
        out, rows, grain = None, np.zeros((h, w), np.float32), 0.0
        shown = np.zeros((h, w), np.float32)
        if len(blend) > 1:  # cross-faded (see blend_weights): the shading mixed, the detail (tooth edges) kept at
            # full contrast — a mix of two textures' detail scaled by 1 / sqrt(sum of squared weights)
            sigma = max(1.0, DETAIL_SCALE * float(self.mouth.width))
            low, detail = None, None
            for k, weight in blend:
                px, rows_k = self._one(k, r, seam, qx, qy, own_u, own_l, lips)
                lo = cv2.GaussianBlur(px, (0, 0), sigma).reshape(px.shape)
                low = lo * weight if low is None else low + lo * weight
                detail = (px - lo) * weight if detail is None else detail + (px - lo) * weight
                rows += rows_k * weight
                shown = np.maximum(shown, rows_k)
                grain += self.prepared(k).grain * weight
            out = low + detail / float(np.sqrt(sum(x * x for _, x in blend)))
        else:
            out, rows = self._one(blend[0][0], r, seam, qx, qy, own_u, own_l, lips)
            grain, shown = self.prepared(blend[0][0]).grain, rows
        self.last_rows = rows
        self.last_shown = shown
        if grain > 0:
            g = np.take(np.take(self._grain, np.arange(y0, y1) % GRAIN_TILE, axis=0), np.arange(x0, x1) % GRAIN_TILE,
                        axis=1)
            out[..., :3] += (grain * g)[..., None]
        return out

    def _one(self, k: int, r: int | None, seam: SeamShape, qx: np.ndarray, qy: np.ndarray, own_u: float | None,
             own_l: float | None, lips=None) -> tuple[np.ndarray, np.ndarray]:
        """(pixels, where its rows show) of exemplar ``k`` carried into the target opening (see :meth:`layer`);
        ``r``: the exemplar showing the most of its upper row (:meth:`_row_exemplar`), or None."""
        ex = self.prepared(k)
        out, top, bottom = self._carry(ex, seam, qx, qy, own_u, own_l, lips)
        # Where the exemplar's rows show (the photo's own inside beyond its teeth must not cover them).
        rows = np.zeros(qx.shape, np.float32)
        if ex.upper > 0:
            rows[qy <= top] = 1.0
        if ex.lower > 0:
            rows[qy >= bottom] = 1.0
        # A photo that shows some of its upper teeth shows the upper row of the exemplar with the most of one (when
        # this one shows less) over this one's inside: hanging from its lip, or behind a kept own row (what a lip
        # lifting off it reveals is a whole row's worth of teeth).
        if r is not None and self.exemplars[r].rows()[0] > self.exemplars[k].rows()[0]:
            row_ex = self.prepared(r)
            more, top_r, _ = self._carry(row_ex, seam, qx, qy, own_u, None, lips)
            a = np.clip((top_r - qy) / max(1.0, 2.0 * float(self.blur or 0.0)) + 0.5, 0.0, 1.0).astype(np.float32)
            out = out * (1.0 - a[..., None]) + more * a[..., None]
            rows = np.maximum(rows, a)
        return out, rows

    def rows_shown(self, seam: SeamShape, box, skull: Rigid, jaw: Rigid) -> np.ndarray:
        """(h, w) float32 over ``box``: where the layer :meth:`compose` puts into the target opening ``seam`` shows an
        exemplar's rows (under the photo's own kept rows, or instead of them); zeros without exemplars.

        Parameters
        ----------
        seam : SeamShape
            The target's opening.
        box : (int, int, int, int)
            Photo pixels.
        skull, jaw : Rigid
            Source → target motions of the photo's own teeth.

        Returns
        -------
        ndarray of float32, shape (h, w)
            1 on the rows of any exemplar the layer mixes.
        """
        if self.layer(seam, box, skull, jaw, self.kept_rows(seam)) is None:
            return np.zeros((box[3] - box[1], box[2] - box[0]), np.float32)
        return self.last_shown

    def _row_exemplar(self) -> int | None:
        """The exemplar showing the most of its upper row (face units), less :data:`ENLARGE_WEIGHT` × its
        enlargement (log) beyond its own resolution; None without one showing an upper row."""
        best, cost = None, np.inf
        for k, ex in enumerate(self.exemplars):
            up = ex.rows()[0]
            if up <= 0:
                continue
            c = -np.log(up) + ENLARGE_WEIGHT * max(0.0, np.log(self.resolution / max(ex.width_px, 1.0)))
            if c < cost:
                best, cost = k, c
        return best

    def _carry(self, ex: Prepared, seam: SeamShape, qx: np.ndarray, qy: np.ndarray, own_u: float | None,
               own_l: float | None, lips=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pixels, the upper row's lower edge, the lower row's upper edge) over a box whose pixels are at
        ``(qx, qy)`` in the target seam's frame: the prepared exemplar ``ex`` carried into the target opening (see
        the module's docstring); ``own_u``, ``own_l``: the target-frame y of the photo's own kept rows' edges at the
        middle (the exemplar's rows' edges go there), None for a row hanging from its lip; ``lips``: the target's
        (upper, lower) inner lips' y at ``qx`` when already known."""
        h, w = qx.shape
        e = ex.seam
        xe = np.clip(qx / max(seam.length, 1e-6), 0.0, 1.0) * e.length
        yu_t, yl_t = lips if lips is not None else (np.interp(qx, seam.xs, seam.yu), np.interp(qx, seam.xs, seam.yl))
        yu_e = np.interp(xe, e.xs, e.yu)
        yl_e = np.interp(xe, e.xs, e.yl)
        gap_e = yl_e - yu_e
        a_e = yu_e + ex.upper * gap_e  # the cavity's band in the exemplar (between its rows)
        b_e = yl_e - ex.lower * gap_e
        # Each row moves with its lip: by the lips' offset at the middle (below the photo's lip rim, which stays
        # lip), and by FOLLOW of how the target's lip bends away from the exemplar's along the opening (a row keeps
        # its own arch; the lip hides what it covers) — or, behind a kept own row, with its edge at the own row's.
        mid_t, mid_e = 0.5 * seam.length, 0.5 * e.length
        yu_m, yl_m = np.interp(mid_e, e.xs, e.yu), np.interp(mid_e, e.xs, e.yl)
        du0 = np.interp(mid_t, seam.xs, seam.yu) - yu_m + self._rim[0]
        dl0 = np.interp(mid_t, seam.xs, seam.yl) - yl_m - self._rim[1]
        if own_u is not None:
            # ... unless the target's lip comes down over the own row: as it hides it (HIDDEN), the exemplar's row
            # goes back to hanging from the lip (a surprise from a smile shows the upper teeth under the lip).
            anchored = own_u - (yu_m + ex.upper * (yl_m - yu_m))
            shown = (own_u - np.interp(mid_t, seam.xs, seam.yu) - self._rim[0]) / max(self.rows[0][1], 1.0)
            hide = float(np.clip((1.0 - shown - HIDDEN[0]) / (HIDDEN[1] - HIDDEN[0]), 0.0, 1.0))
            du0 = anchored + hide * max(0.0, du0 - anchored)
        if own_l is not None:
            dl0 = own_l - (yl_m - ex.lower * (yl_m - yu_m))
        du = du0 + FOLLOW * (yu_t - yu_e - du0)
        dl = dl0 + FOLLOW * (yl_t - yl_e - dl0)
        top, bottom = a_e + du, b_e + dl  # the rows' edges in the target
        t = np.clip((qy - top) / np.maximum(bottom - top, 1e-6), 0.0, 1.0)
        ye = np.where(qy <= top, qy - du, np.where(qy >= bottom, qy - dl, a_e + t * (b_e - a_e)))
        # Never the exemplar's lips: its inside's edge goes on — behind an own row whose lip lifts beyond the
        # exemplar's row, its teeth a little inside their edge under its lip (not the lip's shadow) go on upwards.
        inset_u = ANCHORED_INSET * ex.upper * gap_e if own_u is not None else 0.0
        inset_l = ANCHORED_INSET * ex.lower * gap_e if own_l is not None else 0.0
        lo_u, hi_l = yu_e + np.maximum(0.5, inset_u), yl_e - np.maximum(0.5, inset_l)
        # ... darkening into the lip's shadow as they go (TEETH_EXTEND_SHADE over the row's height).
        over = np.maximum(lo_u - ye, 0.0) / np.maximum(ex.upper * gap_e, 1.0) if own_u is not None else None
        ye = np.clip(ye, lo_u, hi_l)
        # Beyond the corners the exemplar's own corner goes on (its lips' meeting point, dark).
        xe = xe + (qx - np.clip(qx, 0.0, seam.length))
        px = e.origin[0] + xe * e.axes[0, 0] + ye * e.axes[0, 1]
        py = e.origin[1] + xe * e.axes[1, 0] + ye * e.axes[1, 1]
        out = cv2.remap(ex.pixels, px.astype(np.float32), py.astype(np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).reshape(h, w, -1)
        if over is not None:
            shade = 1.0 - (1.0 - TEETH_EXTEND_SHADE) * np.clip(over, 0.0, 1.0)
            out[..., :3] *= shade[..., None].astype(np.float32)
        return out, top, bottom

    def compose_teeth(self, layer: np.ndarray, box, skull: Rigid, jaw: Rigid,
                      seam: SeamShape | None = None, keep: tuple[bool, bool] = (True, True),
                      cover: np.ndarray | None = None) -> np.ndarray:
        """``layer`` with what the photo's own opening shows on top: its inside beyond the teeth (with the jaw), each
        kept row's continuation beyond its ends (only with no exemplar's rows behind: where there are, their own
        side teeth and the dark of the corners show there — the photo's outermost teeth mirrored and darkened read
        as grey-black blobs with a dark rim, helen-test 3213270807_4, 3059914145_1, 3052865023_4 at happy 1), then
        the lower row (with the jaw), then the upper row (with the skull), all rigid.

        Parameters
        ----------
        layer : ndarray of float32, shape (h, w, C)
            The inside so far over ``box``.
        box : (int, int, int, int)
            Photo pixels.
        skull, jaw : Rigid
            Source → target motions of the upper and lower teeth.
        seam : SeamShape, optional
            The target's opening: what rides on the jaw stays within the photo's reach of its lower lip.
        keep : (bool, bool), default (True, True)
            Which own rows (upper, lower) go on (:meth:`kept_rows`).
        cover : ndarray of float32, shape (h, w), optional
            Where the layer shows an exemplar's rows: the photo's inside beyond its teeth is left out there.

        Returns
        -------
        ndarray of float32, shape (h, w, C)
            The layer with the photo's teeth.
        """
        m = self.mouth
        size = (box[2] - box[0], box[3] - box[1])
        src_origin = np.array(m.box[:2], float)
        to = np.array(box[:2], float)
        # What rides on the jaw is kept only as high above the target's lower lip as it was above the photo's: a
        # lower lip the expression drops further than the jaw's rigid motion must not leave teeth floating.
        near = None
        if seam is not None and self._lower_reach is not None:
            gx = np.arange(box[0], box[2], dtype=np.float64) - seam.origin[0]
            gy = np.arange(box[1], box[3], dtype=np.float64) - seam.origin[1]
            qx = gx[None, :] * seam.axes[0, 0] + gy[:, None] * seam.axes[1, 0]
            qy = gx[None, :] * seam.axes[0, 1] + gy[:, None] * seam.axes[1, 1]
            above = np.interp(qx, seam.xs, seam.yl) - qy
            near = np.clip(self._lower_reach + 1.0 - above, 0.0, 1.0).astype(np.float32)
        steps = [(jaw, m.interior, m.crop, True)]  # what else its opening shows (its tongue, its dark), on the jaw
        if m.side is not None and cover is None:  # (an exemplar's row behind shows the sides, see below)
            for rigid, a, kept in ((jaw, m.side_lower, keep[1]), (skull, m.side_upper, keep[0])):
                if a is not None and kept:
                    steps.append((rigid, a, m.side, rigid is jaw))
        if keep[1]:
            steps.append((jaw, m.lower_teeth, m.crop, True))
        if keep[0]:  # with an exemplar's row behind it, the row as the photo shows it (not continued under its lip)
            steps.append((skull, m.upper_teeth if cover is None else self._seen_upper, m.crop, False))
        for rigid, alpha, pixels, lower in steps:
            if not (alpha > 0).any():
                continue
            mat = rigid.inverse_affine(src_origin, to)
            a = warp_rigid(alpha, mat, size, constant=True)
            if lower and near is not None:
                a = a * near
            if alpha is m.interior and cover is not None:
                a = a * (1.0 - cover)
            layer = layer * (1 - a[..., None]) + warp_rigid(pixels, mat, size) * a[..., None]
        return layer

    def compose(self, out: np.ndarray, seam: SeamShape | None, skull: Rigid, jaw: Rigid, backward=None,
                origin=(0, 0)) -> None:
        """Compose the inside of the mouth into ``out`` (the warped skin, a crop of the photo at ``origin``) in
        place, over ``seam``'s opening.

        Parameters
        ----------
        out : ndarray, shape (H, W) or (H, W, C)
            The warped image (or a crop of it at ``origin``); changed in place.
        seam : SeamShape or None
            The mouth's opening in the target; None (or an area under 0.05 px²) composes nothing.
        skull, jaw : Rigid
            Source → target motions of the upper and the lower teeth.
        backward : callable, optional
            ``backward(box) -> (h, w, 2)``: the skin warp's backward map in source pixels: where it brings the
            photo's own lip rim into the opening, the lip stays.
        origin : (int, int), default (0, 0)
            Top-left (x, y) of ``out`` in photo pixels.
        """
        from engine.warping.mouth import _depth

        self.last_blend = []
        if seam is None or seam.area < 0.05:
            return
        box = seam.box(out.shape, 3, origin)
        if box is None:
            return
        m = self.mouth
        opening = seam.opening_mask(box)
        sigma = max(0.5, float(self.blur or 0.0))
        alpha = cv2.GaussianBlur(opening, (0, 0), sigma)
        if backward is not None and (m.rim > 0).any():
            # The photo's lip rim, where the skin map brings it, stays lip — near the target's outline only.
            mp = backward(box) - np.array(m.box[:2], np.float32)
            rim = cv2.remap(m.rim, np.ascontiguousarray(mp[..., 0]), np.ascontiguousarray(mp[..., 1]),
                            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            band = np.clip(m.rim_depth + 1.0 - _depth(opening > 0.5), 0.0, 1.0)
            alpha = alpha * (1.0 - rim * band)
        if not (alpha > 0).any():
            return
        x0, y0, x1, y1 = box
        keep = self.kept_rows(seam)
        layer = self.layer(seam, box, skull, jaw, keep)
        cover = self.last_rows
        if layer is None:  # no gallery: the warped skin under the photo's own teeth, all of them
            layer = as_float(out[y0 - origin[1]:y1 - origin[1], x0 - origin[0]:x1 - origin[0]])
            keep, cover = (self.own_teeth, self.own_teeth), None
        layer = self.compose_teeth(layer, box, skull, jaw, seam, keep, cover)
        blend_into(out, box, layer, alpha, origin)
