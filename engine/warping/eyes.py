"""The eyes as layers under the lids: a rigid iris disc on the eyeball, composed in each target eye opening.

Per eye, once per photo (:class:`EyeSource`): the iris is found in the photo itself (:func:`iris_circle`: the circle
whose rim beside the iris — the lids hide its top and bottom — rises most from iris to sclera, anywhere in the
opening; a landmark pupil is often a pixel or more off the iris, on a 68-point file the lids' centroid; the
landmark and the radius along rays from it, :func:`iris_radius`, when the eye is too small or closed or shows no
such edge). The iris disc, centred there, is cut out with its soft dark rim and completed where the lids hide it
(mirrored across the eye's horizontal, then its median colour); the eyeball — the sclera with the iris taken out —
is filled from the photo's own visible sclera (:func:`sclera_model`: its colour along the eye and its grain), so
that widening the eye reveals this photo's sclera, not a flat grey.

For a target (:meth:`EyeSource.compose`) the eyeball moves rigidly with the skull and the iris disc rigidly to the
target pupil (plus the landmark's offset from the iris): never scaled, never stretched; both are clipped to the
target eye opening (the lids cover what they cover) with an anti-aliased, slightly soft edge inside it. The lids'
rim — their shadow and lashes inside the outline — gives way to sclera where the target's lid has left it; what
the skin map brings near the target outline from the lids shows as the skin has it (the lid's own sharpness).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from engine.warping.face_parts import EyeParts
from engine.warping.face_warp import SeamShape
from engine.warping.layers import Rigid, as_float, blend_into, fill, warp_rigid
from engine.warping.mouth import _depth, _lightness

#: Iris radius search range and default, as shares of the eye's width (corner to corner).
IRIS_MIN, IRIS_MAX, IRIS_DEFAULT = 0.12, 0.32, 0.2
#: Rays (degrees from the eye's horizontal, both sides) along which the iris edge is looked for.
IRIS_RAYS = (-40, -25, -12, 0, 12, 25, 40)
#: Revealed sclera in the lids' shadow: this much darker at the target outline, fading over this share of the eye's
#: width. (How it darkens towards the corners is the photo's own: :func:`sclera_model`.)
LID_SHADOW = 0.15
LID_SHADOW_FALL = 0.1
#: Gaussian σ (px per 30 px of eye width, at least 0.5 px) softening the eye opening's edge.
EYE_EDGE_SOFTNESS = 0.3
#: The source lids' rim stays until the target's lid has moved this many px off it (then gives way to sclera over
#: a pixel).
RIM_KEEP = 0.5
#: … softened by a Gaussian of this σ (px), the gain making up the softening's loss along a one-pixel band.
RIM_SOFT, RIM_SOFT_GAIN = 0.7, 1.6
#: The lids' rim: the opening's outermost pixel, and within this share of the eye's width of the outline, what is
#: darker than the photo's sclera by RIM_DARK (CIELAB L).
RIM_REACH, RIM_DARK = 0.12, 8.0
#: Eyes this wide (px) or wider complete their iris from what lies 1.5 px or more inside the lids.
IRIS_DEEP_WIDTH = 30.0
#: The iris disc carries this many px beyond its fitted radius (the edge's midpoint): the soft dark rim outside it.
IRIS_RIM = 1.0
#: The photo's sclera (:func:`sclera_model`): the fewest pixels to measure it on; the lightest share of the opening's
#: pixels (iris taken out) that it is, in each of so many stretches along the eye; its grain's softness (Gaussian σ,
#: px); how far (px) from the opening the skin whose grain caps it lies.
SCLERA_MIN_PX = 6
SCLERA_LIGHT = 0.4
SCLERA_BINS = 8
SCLERA_GRAIN_BLUR = 0.6
SCLERA_SKIN_GAP = 3
#: An edge counts if lightness rises by at least this much (CIELAB L, 0–100) across it.
IRIS_EDGE = 4.0

#: The iris circle search (:func:`iris_circle`): radii as shares of the eye's width; angles sampled round the circle;
#: the eye's smallest width (px) and visible height (share of the width) worth fitting; the least mean rise (CIELAB
#: L) across the visible rim, and the least share of the rim that must show, for a fit to count.
CIRCLE_MIN, CIRCLE_MAX = 0.14, 0.3
CIRCLE_ANGLES = 24
CIRCLE_SECTOR = 50.0
CIRCLE_FULL_RIM = 0.45
CIRCLE_BALANCE = 0.2
CIRCLE_PRIOR_HEIGHT, CIRCLE_PRIOR_SIZE = 0.5, 2.0
CIRCLE_EDGE_PX = 0.75
CIRCLE_COARSE = 0.04
CIRCLE_MIN_WIDTH = 9.0
CIRCLE_MIN_OPEN = 0.12
CIRCLE_EDGE = 12.0
CIRCLE_MIN_RIM = 0.25


@dataclass(frozen=True)
class IrisCircle:
    """The iris as a circle in a crop: its centre (x, y) and radius in px, and how it was found."""

    centre: np.ndarray  # (2,) crop px
    radius: float
    fitted: bool  # True: fitted to the photo's iris edge; False: the landmark-derived fallback
    reason: str  # why the fallback was used ("" when fitted)
    contrast: float = 0.0  # mean lightness rise across the visible rim (CIELAB L), 0 for the fallback
    rim: float = 0.0  # share of the circle's rim that the lids let show


def _rim_scores(light: np.ndarray, visible: np.ndarray, centres: np.ndarray, radii: np.ndarray, step: float,
                axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rise, shown), each (n_centres, n_radii): the mean lightness rise across each circle's rim over the angles
    whose rim shows (both samples, ``step`` px inside and outside, within ``visible``), and the share of angles that
    show."""
    half = np.deg2rad(np.linspace(-CIRCLE_SECTOR, CIRCLE_SECTOR, CIRCLE_ANGLES // 2))
    t = np.concatenate([half, np.pi + half])  # the rim beside the iris: the lids cover its top and bottom
    d = np.column_stack([np.cos(t), np.sin(t)]) @ axes.T  # (a, 2) in the eye's frame
    nc, nr, na = len(centres), len(radii), len(t)

    def sample(radius_of, img, interp):
        pts = centres[:, None, None, :] + radius_of[None, :, None, None] * d[None, None]
        return cv2.remap(img, pts[..., 0].reshape(nc, -1).astype(np.float32),
                         pts[..., 1].reshape(nc, -1).astype(np.float32), interp, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0).reshape(nc, nr, na)

    # Across the rim: the iris side (just inside the edge and two thirds of the way in, past a pupil's highlight)
    # against the sclera side (just outside and one step further, where that still shows).
    inner = 0.5 * (sample(radii - step, light, cv2.INTER_LINEAR) + sample(0.65 * radii, light, cv2.INTER_LINEAR))
    near, far = sample(radii + step, light, cv2.INTER_LINEAR), sample(radii + 2 * step, light, cv2.INTER_LINEAR)
    far_shown = sample(radii + 2 * step, visible, cv2.INTER_NEAREST) > 0
    outer = np.where(far_shown, 0.5 * (near + far), near)
    shown = (sample(radii - step, visible, cv2.INTER_NEAREST) > 0) & (sample(radii + step, visible,
                                                                            cv2.INTER_NEAREST) > 0)
    # … plus the rise right at the rim (a pixel across), which peaks on the edge itself where the sides' contrast is
    # flat over a step either way.
    edge = sample(radii + CIRCLE_EDGE_PX, light, cv2.INTER_LINEAR) - sample(radii - CIRCLE_EDGE_PX, light,
                                                                            cv2.INTER_LINEAR)
    rise = np.where(shown, 0.5 * (outer - inner + edge), 0.0)
    n = shown.sum(axis=2)
    # The mean rise over the rim that shows, weighed down where little shows: else a circle that keeps only its
    # best arc in the opening (the rest under the lids) wins over the one that shows the iris's whole side; and
    # where it shows on one side only (one that hides the other in the eye's corner matches one edge as well).
    share = n / na
    sides = shown[..., :na // 2].sum(axis=2), shown[..., na // 2:].sum(axis=2)
    balance = np.abs(sides[0] - sides[1]) / np.maximum(n, 1)
    weight = np.minimum(1.0, share / CIRCLE_FULL_RIM) * (1.0 - CIRCLE_BALANCE * balance)
    return rise.sum(axis=2) / np.maximum(n, 1) * weight, share


def _prior(centres: np.ndarray, radii: np.ndarray, pupil: np.ndarray, axes: np.ndarray, width: float) -> np.ndarray:
    """(n_centres, n_radii) weights in (0, 1]: what the rim beside the iris cannot tell well — how high the iris
    sits (the lids hide its top and bottom) and, on a small eye, its size against the pupil's edge — leans on the
    landmark pupil's height and the usual iris (IRIS_DEFAULT × width):
    1 − CIRCLE_PRIOR_HEIGHT × (height off / radius)² − CIRCLE_PRIOR_SIZE × (radius / usual − 1)²."""
    dv = (centres - pupil) @ axes[:, 1]
    high = dv[:, None] / radii[None, :]
    size = (radii / (IRIS_DEFAULT * width) - 1.0)[None, :]
    return np.clip(1.0 - CIRCLE_PRIOR_HEIGHT * high ** 2 - CIRCLE_PRIOR_SIZE * size ** 2, 0.05, 1.0)


def iris_circle(crop: np.ndarray, visible: np.ndarray, pupil: np.ndarray, axes: np.ndarray, width: float,
                fallback_radius: float | None = None, lightness: np.ndarray | None = None) -> IrisCircle:
    """The iris's centre and radius in an eye crop, from the photo: the circle whose visible rim (the part of it
    the lids do not cover) sees the largest lightness rise from inside (iris) to outside (sclera) — Daugman's
    integro-differential operator restricted to the opening — searched over centres anywhere in the opening (a
    landmark pupil, often the lids' centroid, can be pixels off an eye that looks aside) and radii CIRCLE_MIN …
    CIRCLE_MAX × ``width``, on a 1 px grid, then refined to ¼ px.

    Parameters
    ----------
    crop : ndarray, shape (h, w, C)
        Float crop of the photo around the eye.
    visible : ndarray of bool, shape (h, w)
        Pixels of the crop inside the lids (best a pixel in from the outline: the lids' edge is not sclera).
    pupil : ndarray, shape (2,)
        The landmark pupil in crop coordinates (x, y): the fallback's centre.
    axes : ndarray, shape (2, 2)
        The eye's axes (columns: along the eye, down).
    width : float
        The eye's corner-to-corner width in pixels.
    fallback_radius : float, optional
        The radius to fall back on (default IRIS_DEFAULT × width).
    lightness : ndarray, shape (h, w), optional
        The crop's CIELAB lightness, if already computed.

    Returns
    -------
    IrisCircle
        Fitted, or the landmark pupil and ``fallback_radius`` with the reason: an eye narrower than
        CIRCLE_MIN_WIDTH px, an opening under CIRCLE_MIN_OPEN × width high (closed), or no circle whose rim shows
        over CIRCLE_MIN_RIM of its length with a mean rise of CIRCLE_EDGE.
    """
    r0 = IRIS_DEFAULT * width if fallback_radius is None else fallback_radius

    def fallback(reason: str) -> IrisCircle:
        return IrisCircle(np.asarray(pupil, float).copy(), float(r0), False, reason)

    if width < CIRCLE_MIN_WIDTH:
        return fallback(f"eye {width:.1f} px wide, under {CIRCLE_MIN_WIDTH:g}")
    depth = cv2.distanceTransform(np.pad(visible.astype(np.uint8), 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
    if 2 * depth.max() < CIRCLE_MIN_OPEN * width:
        return fallback(f"eye open {2 * depth.max():.1f} px, under {CIRCLE_MIN_OPEN:g} of its width (closed)")
    light = cv2.GaussianBlur(_lightness(crop) if lightness is None else lightness, (0, 0), 0.5).astype(np.float32)
    vis = visible.astype(np.uint8)
    step = max(0.75, 0.04 * width)  # half the rise's span: the iris's edge is a pixel or two soft
    # Coarse to fine: centres every CIRCLE_COARSE × width px (rounded, at least 1) over the opening, radii every
    # half of that (at least ½ px); then a coarse step either way about the best at ¼ px.
    cell = max(1, int(round(CIRCLE_COARSE * width)))
    ys, xs = np.nonzero(visible)
    keep = (xs % cell == 0) & (ys % cell == 0)
    centres = np.column_stack([xs[keep], ys[keep]]).astype(np.float64)
    radii = np.arange(CIRCLE_MIN * width, CIRCLE_MAX * width + 0.5, max(0.5, cell / 2))
    score, shown = _rim_scores(light, vis, centres, radii, step, axes)
    score = np.where(shown >= CIRCLE_MIN_RIM, score * _prior(centres, radii, pupil, axes, width), -np.inf)
    k = int(np.argmax(score)) if score.size else 0
    if not score.size or not np.isfinite(score.flat[k]):
        return fallback("no circle in the opening shows enough of its rim")
    c, r = centres[k // len(radii)], radii[k % len(radii)]
    g = np.arange(-float(cell), cell + 1e-9, 0.25)
    fine = c[None] + np.column_stack([np.repeat(g, len(g)), np.tile(g, len(g))])
    radii = np.arange(max(r - 0.75 * cell, CIRCLE_MIN * width), r + 0.75 * cell + 1e-9, 0.25)
    rise, shown = _rim_scores(light, vis, fine, radii, step, axes)
    score = np.where(shown >= CIRCLE_MIN_RIM, rise * _prior(fine, radii, pupil, axes, width), -np.inf)
    k = int(np.argmax(score))
    c, r, rim = fine[k // len(radii)], float(radii[k % len(radii)]), float(shown.flat[k])
    contrast = float(rise.flat[k])
    if contrast < CIRCLE_EDGE:
        return fallback(f"iris edge rises {contrast:.1f} L, under {CIRCLE_EDGE:g}")
    return IrisCircle(c, r, True, "", contrast, rim)


def iris_radius(crop: np.ndarray, visible: np.ndarray, pupil: np.ndarray, axes: np.ndarray, width: float) -> float:
    """The iris radius (px) around ``pupil`` (crop coordinates): the median over rays of the radius where lightness
    rises most steeply (iris → sclera), among rays that see such a rise; IRIS_DEFAULT × width if too few do.

    Parameters
    ----------
    crop : ndarray, shape (h, w, C)
        Float crop of the photo around the eye.
    visible : ndarray of bool, shape (h, w)
        Pixels of the crop inside the lids; a ray stops where they end.
    pupil : ndarray, shape (2,)
        The pupil in crop coordinates (x, y).
    axes : ndarray, shape (2, 2)
        The eye's axes (columns: along the eye, down), the rays' frame.
    width : float
        The eye's corner-to-corner width in pixels; the radius is searched in IRIS_MIN … IRIS_MAX × width.

    Returns
    -------
    float
        The radius in pixels: the median over at least three rays with a rise of IRIS_EDGE or more, else
        IRIS_DEFAULT × width.
    """
    light = cv2.GaussianBlur(_lightness(crop), (0, 0), max(0.5, 0.01 * width))
    h, w = visible.shape
    radii = np.arange(IRIS_MIN * width * 0.6, IRIS_MAX * width * 1.2, 0.5)
    found = []
    for side in (0.0, 180.0):
        for deg in IRIS_RAYS:
            t = np.deg2rad(side + deg)
            d = axes @ np.array([np.cos(t), np.sin(t)])
            pts = pupil[None] + radii[:, None] * d[None]
            xi, yi = np.rint(pts[:, 0]).astype(int), np.rint(pts[:, 1]).astype(int)
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            ok[ok] &= visible[yi[ok], xi[ok]]
            run = np.flatnonzero(~ok)
            stop = run[0] if len(run) else len(radii)  # the ray ends where the lids begin
            if stop < 6:
                continue
            vals = cv2.remap(light, pts[:stop, 0].astype(np.float32).reshape(1, -1),
                             pts[:stop, 1].astype(np.float32).reshape(1, -1), cv2.INTER_LINEAR).ravel()
            grad = np.gradient(vals) / 0.5
            r = radii[:stop]
            window = (r >= IRIS_MIN * width) & (r <= IRIS_MAX * width)
            if not window.any():
                continue
            k = np.flatnonzero(window)[np.argmax(grad[window])]
            rise = vals[min(k + 4, stop - 1)] - vals[max(k - 4, 0)]
            if rise >= IRIS_EDGE:
                found.append(r[k])
    if len(found) >= 3:
        return float(np.median(found))
    return IRIS_DEFAULT * width


@dataclass(frozen=True)
class EyeSource:
    """What the source photo shows of one eye, for composing it in any target opening."""

    name: str
    box: tuple[int, int, int, int]
    eyeball: np.ndarray  # (h, w, C) float32 sclera (iris taken out, filled beyond the outline)
    iris: np.ndarray | None  # (h, w, C) float32 the completed iris disc (crop coordinates)
    iris_alpha: np.ndarray | None  # (h, w) float32
    pupil: np.ndarray | None  # (2,) image px
    radius: float
    width: float
    sclera: np.ndarray | None = None  # (C,) the clean sclera's colour
    iris_seen: np.ndarray | None = None  # (h, w) bool: the part of the disc the photo shows (not completed)
    rim: np.ndarray | None = None  # (h, w) float32: the source opening's edge band (lid shadow), see compose
    made: np.ndarray | None = None  # (h, w) float32: how much of the eyeball is made (sclera colour), not seen
    offset: np.ndarray | None = None  # (2,) the iris's centre minus the pupil landmark, source px
    circle: IrisCircle | None = None  # how the iris was found (fitted, or the landmark fallback and why)
    fill: np.ndarray | None = None  # (h, w, C) float32 the photo's own sclera (colour along the eye + grain), filled
    sclera_fit: "Sclera | None" = None  # the visible sclera it was measured from
    rim_depth: np.ndarray | None = None  # (h, w) float32: the rim's depth inside the source opening, px (0 elsewhere)
    lid: np.ndarray | None = None  # (h, w) float32: the lids as the photo shows them (beyond the opening, and its rim)
    carry: np.ndarray | None = None  # (h, w) float32: the alpha the iris layer moves with, its rim included

    @classmethod
    def from_photo(cls, image: np.ndarray, source: np.ndarray, eye: EyeParts, down: np.ndarray) -> "EyeSource | None":
        """Analyse one eye of ``image`` with landmarks ``source``; None if its outline is degenerate.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C)
            The source photo.
        source : ndarray, shape (n_points, 2)
            Its landmarks, pixels.
        eye : EyeParts
            The eye's lid seam and pupil in the scheme.
        down : ndarray, shape (2,)
            The face's downward direction.

        Returns
        -------
        EyeSource or None
            The eye's box, eyeball (the photo inside the lids, sclera colour under the iris and beyond), iris
            layer and radius; None when the lids' outline has corners that coincide, an area under 1 px² or a
            crop under 3 px a side.
        """
        lids = eye.lids
        seam = SeamShape.from_points(eye.name, source[list(lids.upper)], source[list(lids.lower)], down)
        if seam is None or seam.area < 1.0:
            return None
        width = seam.length
        pupil = source[eye.pupil] if eye.pupil is not None else None
        radius = IRIS_DEFAULT * width
        pad = max(3.0, 0.45 * width)
        h_img, w_img = image.shape[:2]
        poly = seam.polygon
        lo = np.clip(np.floor(poly.min(axis=0) - pad), 0, [w_img, h_img]).astype(int)
        hi = np.clip(np.ceil(poly.max(axis=0) + pad) + 1, 0, [w_img, h_img]).astype(int)
        if (hi - lo < 3).any():
            return None
        box = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
        crop = as_float(image[box[1]:box[3], box[0]:box[2]])
        light = _lightness(crop)
        inside = (seam.opening_mask(box) > 0.5).astype(np.uint8)
        visible = cv2.erode(inside, np.ones((3, 3), np.uint8)).astype(bool) if inside.sum() > 30 else inside > 0
        iris = alpha = seen = offset = circle = carry = None
        disc = np.zeros(visible.shape, bool)
        if pupil is not None:
            p = pupil - lo
            circle = iris_circle(crop, visible, p, seam.axes, width, lightness=light)
            if not circle.fitted:  # the landmark pupil, and the radius from the edge along rays from it
                circle = replace(circle, radius=iris_radius(crop, visible, p, seam.axes, width))
            radius = circle.radius
            # The disc is centred on the iris the photo shows (a landmark pupil is often a pixel or more off it: a
            # disc on the landmark left the far side's dark rim on the eyeball, a grey crescent beside the moved
            # iris); the landmark's offset from it moves with the head.
            offset = circle.centre - p
            p, pupil = circle.centre, pupil + offset
            ys, xs = np.mgrid[0:crop.shape[0], 0:crop.shape[1]]
            dist = np.hypot(xs - p[0], ys - p[1])
            # Opaque over the disc, fading over the pixel beyond it: the disc's edge pixels (iris and sclera mixed
            # as the photo shows them) travel with it. (Fading inside the disc let the sclera colour under it
            # through: a thin ring round every iris.)
            rim_px = IRIS_RIM if circle.fitted else 0.0  # a fallback's radius is the edge on rays, not a fit's middle
            alpha = np.clip(radius + rim_px + 1.5 - dist, 0.0, 1.0).astype(np.float32)
            disc = dist <= radius + rim_px + 0.5  # the iris layer's support: at the source pupil it covers exactly this
            # Completed from the iris a pixel and a half in from the lids (their edge is shadow, lashes, skin: mirrored,
            # it drew stripes across the disc), where that shows enough of it.
            # (On a small eye that band is most of the iris: there the opening's own pixels.)
            deep_in = _depth(inside > 0) >= 1.5
            use_deep = width >= IRIS_DEEP_WIDTH and (deep_in & disc).sum() >= 12
            iris, unknown = _complete_iris(crop, deep_in if use_deep else inside > 0, disc, p, seam.axes)
            # Where neither the photo nor its mirror shows the disc, beyond its radius it is sclera, not iris: the disc
            # ends there (filled with the iris's colour, a lifted lid showed a dark ring over the iris's top).
            carry = np.where(unknown, np.minimum(alpha, np.clip(radius + 1.0 - dist, 0.0, 1.0)),
                             alpha).astype(np.float32)
            # The disc itself (what the measures of the iris look at): up to its radius, fading over the next pixel.
            alpha = np.clip(radius + 1.5 - dist, 0.0, 1.0).astype(np.float32)
            seen = (dist <= radius + 0.5) & visible
        # The eyeball is filled from the sclera a pixel away from the outline: at the lids it is shadowed (lashes,
        # the lid's edge), and that shadow would stay in the eyeball as a dark line when the lid moves off it.
        clean = cv2.erode(inside, np.ones((3, 3), np.uint8)) > 0 if inside.sum() > 30 else inside > 0
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        u = (seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64))[:, 0]
             / max(seam.length, 1e-6)).reshape(xs.shape)
        known = clean & ~disc
        eyeball, model, made, filled = _eyeball(crop, known, u, seed=box[0] * 7919 + box[1],
                                                measure=known if known.sum() >= 2 * SCLERA_MIN_PX else
                                                (inside > 0) & ~disc, lightness=light)
        sclera = None if model is None else model.colour
        # The rim of the source opening (the lids' shadow, lashes, the iris's edge under them) stays as it is where
        # the target keeps a lid there; where the target opens past it, it would be a dark line across the eye:
        # there the sclera's colour shows (see compose).
        # The lids' shadow reaches further in than a pixel on a larger or softer eye: there, what near the
        # outline is darker than the photo's own sclera by RIM_DARK (CIELAB L) belongs to the lid too.
        depth_s = _depth(inside > 0)
        rim = (inside > 0) & ~clean  # over the iris too: the lid's edge is the lid's wherever it lies
        if model is not None:
            darker = light < _lightness(model.field) - RIM_DARK
            rim |= (inside > 0) & ~disc & (depth_s <= RIM_REACH * width) & darker
        rim = rim.astype(np.float32)
        rim_depth = (depth_s * rim).astype(np.float32)
        eyeball = np.where(((inside > 0) & ~disc)[..., None], crop, eyeball)
        made = np.where((inside > 0) & ~disc, 0.0, made).astype(np.float32)
        return cls(eye.name, box, eyeball, iris, alpha, None if pupil is None else pupil.copy(), radius, width, sclera,
                   seen, rim, made, offset, circle, filled, model, rim_depth,
                   np.maximum(rim, 1.0 - seam.opening_mask(box)).astype(np.float32), carry)

    def _shade_revealed(self, layer: np.ndarray, seam: SeamShape, box, m_ball: np.ndarray, size, rim,
                        depth: np.ndarray) -> np.ndarray:
        """``layer`` with the sclera it makes (where the photo shows none: revealed by a widening eye, or behind a
        moving iris, the photo's own sclera: :attr:`fill`) in the lids' shadow near the target outline
        (:func:`_revealed_shade`); what the photo shows keeps its pixels."""
        made = warp_rigid(self.made, m_ball, size)
        if rim is not None:
            made = np.maximum(made, rim[..., 0])
        if not (made > 0.01).any():
            return layer
        shade = _revealed_shade(depth, self.width)
        return layer * (1.0 - made * (1.0 - shade))[..., None]

    def compose(self, out: np.ndarray, seam: SeamShape | None, skull: Rigid, pupil: np.ndarray | None,
                origin=(0, 0), backward=None) -> None:
        """Compose this eye into ``out`` (the warped skin, a crop of the photo at ``origin``) in place, inside
        ``seam``'s opening: the eyeball moved
        with ``skull``, the iris disc moved rigidly onto ``pupil`` (the target pupil).

        Parameters
        ----------
        out : ndarray, shape (H, W) or (H, W, C)
            The warped image (or a crop of it at ``origin``); changed in place.
        seam : SeamShape or None
            The eye's opening in the target; None (or an area under 0.05 px²) composes nothing.
        skull : Rigid
            Source → target motion of the head, which carries the eyeball.
        pupil : ndarray, shape (2,), optional
            The target pupil, pixels; None leaves the iris where the eyeball takes it.
        origin : (int, int), default (0, 0)
            Top-left (x, y) of ``out`` in photo pixels.
        backward : callable, optional
            The skin warp's backward map over a box (``map_region(box) -> (h, w, 2)``); with it, the lids' rim
            shows where the skin map brings it near the target outline.
        """
        if seam is None or seam.area < 0.05:
            return
        clipped = seam.box(out.shape, 3, origin)
        if clipped is None:
            return
        # Everything is worked out over the whole opening (a view's crop may cut it: the depths, the softened rim
        # are the opening's, not the crop's), then blended where the crop has it.
        box = seam.box((1 << 30, 1 << 30), 3)
        sigma = max(0.5, EYE_EDGE_SOFTNESS * self.width / 30.0)
        opening = seam.opening_mask(box)
        # Soft inside the outline, never beyond it: the skin there shows the lid's edge at the photo's own sharpness
        # (blurred past the outline, the sclera was painted over the lifted lid's lashes, a light line along it).
        alpha = np.minimum(cv2.GaussianBlur(opening, (0, 0), sigma), opening)
        depth = _depth(opening > 0.5)
        if backward is not None and self.rim is not None and (self.rim > 0).any():
            # The lids' edge (lashes, their shadow) lies inside the landmarks' outline: where the skin map brings it,
            # within its own band of the target outline, the skin shows it — it moves with the lid, not the skull.
            # So does what it brings from beyond the source's outline (the lid itself, its lashes drawn on the
            # outline): covered by the eyeball, a lid the skin map lifts a pixel less than the landmarks lost its
            # lash line to a light band of sclera.
            m = backward(box) - np.array(self.box[:2], np.float32)
            lid = self.rim if self.lid is None else self.lid
            rim = cv2.remap(lid, np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1]),
                            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1)
            band = np.clip(2.0 - depth, 0.0, 1.0)
            alpha = alpha * (1.0 - rim * band)
        if not (alpha > 0).any():
            return
        size = (box[2] - box[0], box[3] - box[1])
        src_origin, to = np.array(self.box[:2], float), np.array(box[:2], float)
        m_ball = skull.inverse_affine(src_origin, to)
        layer = warp_rigid(self.eyeball, m_ball, size)
        if self.rim is not None and self.fill is not None and (self.rim > 0).any():
            # The source's lid rim, where the target's lid has left it (the pixel lies RIM_KEEP px deeper in the
            # target's opening than in the source's, fully a pixel further): the photo's own sclera there. (Kept up
            # to two pixels in, the old lash line stayed beside the new one, every other pixel dark along a lifted
            # lid; replaced wherever it lay over a pixel deep, a lid that hardly moved lost its shadow to a
            # checkerboard of sclera pixels along its staircase outline.)
            rim = warp_rigid(self.rim, m_ball, size, constant=True)
            if self.rim_depth is not None:
                was = warp_rigid(self.rim_depth, m_ball, size, constant=True) / np.maximum(rim, 1e-3)
                deep = np.clip(depth - was - RIM_KEEP, 0.0, 1.0)
            else:
                deep = np.clip(depth - 1.0, 0.0, 1.0)
            # Softened over a pixel: decided pixel by pixel along a staircase outline it reads as a dotted line.
            r = np.clip(cv2.GaussianBlur(rim * deep, (0, 0), RIM_SOFT) * RIM_SOFT_GAIN, 0.0, 1.0)[..., None]
            layer = layer * (1 - r) + warp_rigid(self.fill, m_ball, size) * r
        else:
            r = None
        if self.made is not None:
            layer = self._shade_revealed(layer, seam, box, m_ball, size, r, depth)
        if self.iris is not None and pupil is not None:
            centre = np.asarray(pupil, float)
            if self.offset is not None:  # the landmark's offset from the iris's centre turns with the head
                centre = centre + skull.rotation @ self.offset
            move = Rigid(skull.rotation, centre - skull.rotation @ self.pupil)
            m = move.inverse_affine(src_origin, to)
            a = warp_rigid(self.iris_alpha if self.carry is None else self.carry, m, size, constant=True)
            layer = layer * (1 - a[..., None]) + warp_rigid(self.iris, m, size) * a[..., None]
        x0, y0 = clipped[0] - box[0], clipped[1] - box[1]
        x1, y1 = x0 + clipped[2] - clipped[0], y0 + clipped[3] - clipped[1]
        blend_into(out, clipped, layer[y0:y1, x0:x1], alpha[y0:y1, x0:x1], origin)


def _revealed_shade(depth: np.ndarray, width: float) -> np.ndarray:
    """(h, w) float32 the light on revealed sclera: the lids' shadow, LID_SHADOW at the target outline fading over
    LID_SHADOW_FALL of the eye's ``width`` (``depth``: px inside the target opening)."""
    return (1.0 - LID_SHADOW * np.exp(-depth / max(0.5, LID_SHADOW_FALL * width))).astype(np.float32)


@dataclass(frozen=True)
class Sclera:
    """The photo's own sclera in an eye crop, to fill what it does not show: a colour that varies along the eye as
    the visible sclera does (lighter beside the iris, darker towards the corners — or however this photo lights
    it), and its grain."""

    field: np.ndarray  # (h, w, C) float32 the smooth colour over the crop
    grain: np.ndarray  # (C,) std of the visible sclera about the smooth colour
    colour: np.ndarray  # (C,) its median
    samples: int  # how many pixels it was measured on


def sclera_model(crop: np.ndarray, known: np.ndarray, u: np.ndarray,
                 lightness: np.ndarray | None = None) -> Sclera | None:
    """The visible sclera of ``crop`` as a smooth colour along the eye plus grain; None with fewer than
    SCLERA_MIN_PX sclera pixels.

    The sclera is the lighter part of ``known`` (the opening without the iris disc and the lids' edge): in each of
    up to SCLERA_BINS stretches along the eye, its SCLERA_LIGHT share of lightest pixels — lashes, their shadow and
    the iris's edge mix into the rest, and on a small eye that is most of it. Per channel, a quadratic in ``u`` (a
    line with under 3 × SCLERA_MIN_PX pixels) fitted to them by least squares, held constant beyond the ``u`` they
    span and kept within their range; the grain is the robust (MAD) spread of ``known``'s pixels about their 1 px
    blur, at most the skin's around the eye.

    Parameters
    ----------
    crop : ndarray, shape (h, w, C)
        Float crop of the photo around the eye.
    known : ndarray of bool, shape (h, w)
        Pixels that may show sclera.
    u : ndarray, shape (h, w)
        Each pixel's position along the eye (0 at one corner, 1 at the other).
    lightness : ndarray, shape (h, w), optional
        The crop's CIELAB lightness, if already computed.

    Returns
    -------
    Sclera or None
        Its smooth colour over the whole crop, its grain and median colour, and how many pixels it was measured on.
    """
    if known.sum() < SCLERA_MIN_PX:
        return None
    light = _lightness(crop) if lightness is None else lightness
    # The lightest share per stretch along the eye (up to SCLERA_BINS of at least 3 × SCLERA_MIN_PX pixels each):
    # over the whole eye the lightest would all lie where it is lightest, and its shading towards the corners be lost.
    ys, xs = np.nonzero(known)
    order = np.argsort(u[ys, xs], kind="stable")
    lit = np.zeros(known.shape, bool)
    for part in np.array_split(order, int(np.clip(len(order) // (3 * SCLERA_MIN_PX), 1, SCLERA_BINS))):
        lk = light[ys[part], xs[part]]
        k = max(min(SCLERA_MIN_PX, len(part)), int(np.ceil(SCLERA_LIGHT * len(part))))
        pick = part[lk >= np.sort(lk)[-k]]
        lit[ys[pick], xs[pick]] = True
    px, us = crop[lit], u[lit]
    degree = 2 if len(us) >= 3 * SCLERA_MIN_PX and np.ptp(us) > 0.2 else (1 if np.ptp(us) > 0.1 else 0)
    lo_u, hi_u = us.min(), us.max()
    basis = np.vander(us - 0.5, degree + 1)
    coef, *_ = np.linalg.lstsq(basis, px, rcond=None)
    grid = np.vander(np.clip(u, lo_u, hi_u).ravel() - 0.5, degree + 1)
    field = (grid @ coef).reshape(u.shape + (crop.shape[2],))
    field = np.clip(field, px.min(axis=0), px.max(axis=0)).astype(np.float32)
    # The grain: the sclera's own fine detail (its pixels about their 1 px blur), robustly (MAD): the smooth
    # colour's residual would count its shading, a small eye's mixed pixels and the fit's error as grain.
    # On a small eye every sclera pixel borders the iris or a lid, and that edge is no grain: no more than the
    # photo's grain in the skin around the eye (beyond ``known``'s reach by SCLERA_SKIN_GAP px).
    detail = crop - cv2.GaussianBlur(crop, (0, 0), 1.0).reshape(crop.shape)

    def spread(mask):
        hp = detail[mask]
        return 1.4826 * np.median(np.abs(hp - np.median(hp, axis=0)), axis=0)

    grain = spread(known)  # all of it: the lightest alone are the noise's upper tail, their spread too small
    gap = 2 * SCLERA_SKIN_GAP + 1
    skin = cv2.dilate(known.astype(np.uint8), np.ones((gap, gap), np.uint8)) == 0
    if skin.sum() >= 4 * SCLERA_MIN_PX:
        grain = np.minimum(grain, spread(skin))
    return Sclera(field, grain.astype(np.float32), np.median(px, axis=0).astype(np.float32), int(len(us)))


def _grain(shape: tuple[int, int], std: np.ndarray, seed: int) -> np.ndarray:
    """(h, w, C) float32 noise whose fine detail (about its 1 px blur) has the sclera's spread ``std`` per channel, one
    pattern across the channels (a photo's grain is mostly in its lightness), softened over SCLERA_GRAIN_BLUR px as
    a photo's is; the same for the same ``seed``."""
    rng = np.random.default_rng(seed)
    n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), SCLERA_GRAIN_BLUR)
    n /= max(float((n - cv2.GaussianBlur(n, (0, 0), 1.0)).std()), 1e-6)
    return n[..., None] * std[None, None]


def _eyeball(crop: np.ndarray, known: np.ndarray, u: np.ndarray, seed: int = 0, measure: np.ndarray | None = None,
             lightness: np.ndarray | None = None) -> tuple[np.ndarray, Sclera | None, np.ndarray, np.ndarray]:
    """(eyeball, sclera, made, fill): the crop where ``known`` (clean sclera), elsewhere the photo's own sclera
    (:func:`sclera_model`: its colour along the eye, with its grain), feathered over ~1.5 px; ``made`` how much of
    each pixel is filled, not seen; ``fill`` the filled sclera over the whole crop. What a widening eye reveals is
    plain sclera (inpainting from the few visible pixels would drag the lids' and lashes' shadows into it).
    ``measure``: where to measure the sclera (default ``known``; on a small eye, the whole opening)."""
    sclera = sclera_model(crop, known if measure is None else measure, u, lightness)
    if sclera is None:
        filled = fill(crop, known)
        return filled, None, (~known).astype(np.float32), filled
    made_fill = sclera.field + _grain(known.shape, sclera.grain, seed)
    w = np.where(known, 1.0, cv2.GaussianBlur(known.astype(np.float32), (0, 0), 0.8))  # known pixels stay as they are
    eyeball = (crop * w[..., None] + made_fill * (1 - w[..., None])).astype(np.float32)
    return eyeball, sclera, (1.0 - w).astype(np.float32), made_fill.astype(np.float32)


def _complete_iris(crop: np.ndarray, visible: np.ndarray, disc: np.ndarray, pupil: np.ndarray,
                   axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the iris disc's pixels, unknown): where visible the photo's, mirrored across the eye's horizontal through
    the pupil where the lids hide them, the median visible iris colour where both are hidden; ``unknown`` marks
    those last (their colour a guess)."""
    out = crop.copy()
    seen = disc & visible
    hidden = disc & ~visible
    unknown = np.zeros(disc.shape, bool)
    if not hidden.any():
        return out, unknown
    ys, xs = np.nonzero(hidden)
    q = (np.column_stack([xs, ys]) - pupil) @ axes
    mirror = (q * [1.0, -1.0]) @ axes.T + pupil
    mx, my = np.rint(mirror[:, 0]).astype(int), np.rint(mirror[:, 1]).astype(int)
    h, w = visible.shape
    ok = (mx >= 0) & (mx < w) & (my >= 0) & (my < h)
    ok[ok] &= seen[my[ok], mx[ok]]
    out[ys[ok], xs[ok]] = crop[my[ok], mx[ok]]
    rest = ~ok
    if rest.any():
        fill = np.median(crop[seen], axis=0) if seen.sum() >= 3 else np.percentile(
            crop.reshape(-1, crop.shape[2]), 10, axis=0)
        out[ys[rest], xs[rest]] = fill
        unknown[ys[rest], xs[rest]] = True
    return out, unknown
