"""The eyes as layers under the lids: a rigid iris disc on the eyeball, composed in each target eye opening.

Per eye, once per photo (:class:`EyeSource`): the iris radius is measured from the photo (the dark-to-light edge
along rays from the pupil landmark to either side, :func:`iris_radius`), the iris disc is cut out and completed
where the lids hide it (mirrored across the eye's horizontal through the pupil, then its median colour), and the
eyeball — the sclera with the iris taken out — is filled from the visible sclera beyond the eye's outline, so that
widening the eye has something to reveal.

For a target (:meth:`EyeSource.compose`) the eyeball moves rigidly with the skull and the iris disc rigidly to the
target pupil: never scaled, never stretched; both are clipped to the target eye opening (the lids cover what
they cover) with an anti-aliased, slightly soft edge.
"""

from __future__ import annotations

from dataclasses import dataclass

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
#: width; and this much darker at the corners than in the middle (the eyeball is round).
LID_SHADOW = 0.15
LID_SHADOW_FALL = 0.1
SPHERE_SHADE = 0.1
#: Gaussian σ (px per 30 px of eye width, at least 0.5 px) softening the eye opening's edge.
EYE_EDGE_SOFTNESS = 0.3
#: An edge counts if lightness rises by at least this much (CIELAB L, 0–100) across it.
IRIS_EDGE = 4.0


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
        inside = (seam.opening_mask(box) > 0.5).astype(np.uint8)
        visible = cv2.erode(inside, np.ones((3, 3), np.uint8)).astype(bool) if inside.sum() > 30 else inside > 0
        iris = alpha = seen = None
        disc = np.zeros(visible.shape, bool)
        if pupil is not None:
            p = pupil - lo
            radius = iris_radius(crop, visible, p, seam.axes, width)
            ys, xs = np.mgrid[0:crop.shape[0], 0:crop.shape[1]]
            dist = np.hypot(xs - p[0], ys - p[1])
            # Opaque over the disc, fading over the pixel beyond it: the disc's edge pixels (iris and sclera mixed
            # as the photo shows them) travel with it. (Fading inside the disc let the sclera colour under it
            # through: a thin ring round every iris.)
            alpha = np.clip(radius + 1.5 - dist, 0.0, 1.0).astype(np.float32)
            disc = dist <= radius + 0.5  # the iris layer's support: at the source pupil it covers exactly this
            iris = _complete_iris(crop, inside > 0, disc, p, seam.axes)
            seen = disc & visible
        # The eyeball is filled from the sclera a pixel away from the outline: at the lids it is shadowed (lashes,
        # the lid's edge), and that shadow would stay in the eyeball as a dark line when the lid moves off it.
        clean = cv2.erode(inside, np.ones((3, 3), np.uint8)) > 0 if inside.sum() > 30 else inside > 0
        eyeball, sclera, made = _eyeball(crop, clean & ~disc)
        # The rim of the source opening (the lids' shadow, lashes, the iris's edge under them) stays as it is where
        # the target keeps a lid there; where the target opens past it, it would be a dark line across the eye:
        # there the sclera's colour shows (see compose).
        rim = ((inside > 0) & ~clean & ~disc).astype(np.float32)
        eyeball = np.where(((inside > 0) & ~disc)[..., None], crop, eyeball)
        made = np.where((inside > 0) & ~disc, 0.0, made).astype(np.float32)
        return cls(eye.name, box, eyeball, iris, alpha, None if pupil is None else pupil.copy(), radius, width, sclera,
                   seen, rim, made)

    def _shade_revealed(self, layer: np.ndarray, seam: SeamShape, box, m_ball: np.ndarray, size, rim,
                        depth: np.ndarray) -> np.ndarray:
        """``layer`` with the sclera it makes (where the photo shows none: revealed by a widening eye, or behind a
        moving iris) lit as the photo's own is — in the lids' shadow near the target outline, darker towards the
        corners (:func:`_revealed_shade`) — instead of one flat colour; what the photo shows keeps its pixels."""
        made = warp_rigid(self.made, m_ball, size)
        if rim is not None:
            made = np.maximum(made, rim[..., 0])
        if not (made > 0.01).any():
            return layer
        shade = _revealed_shade(depth, seam, box, self.width)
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
        box = seam.box(out.shape, 3, origin)
        if box is None:
            return
        sigma = max(0.5, EYE_EDGE_SOFTNESS * self.width / 30.0)
        opening = seam.opening_mask(box)
        alpha = cv2.GaussianBlur(opening, (0, 0), sigma)
        depth = _depth(opening > 0.5)
        if backward is not None and self.rim is not None and (self.rim > 0).any():
            # The lids' edge (lashes, their shadow) lies inside the landmarks' outline: where the skin map brings it,
            # within its own band of the target outline, the skin shows it — it moves with the lid, not the skull.
            m = backward(box) - np.array(self.box[:2], np.float32)
            rim = cv2.remap(self.rim, np.ascontiguousarray(m[..., 0]), np.ascontiguousarray(m[..., 1]),
                            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            band = np.clip(2.0 - depth, 0.0, 1.0)
            alpha = alpha * (1.0 - rim * band)
        if not (alpha > 0).any():
            return
        size = (box[2] - box[0], box[3] - box[1])
        src_origin, to = np.array(self.box[:2], float), np.array(box[:2], float)
        m_ball = skull.inverse_affine(src_origin, to)
        layer = warp_rigid(self.eyeball, m_ball, size)
        if self.rim is not None and self.sclera is not None and (self.rim > 0).any():
            # The source's lid rim, where the target's opening runs past it (more than its own pixel-wide band
            # inside the outline, fully at two): sclera there. (Kept up to two pixels in, the old lash line stayed
            # beside the new one, every other pixel dark along a lifted lid.)
            rim = warp_rigid(self.rim, m_ball, size, constant=True)
            deep = np.clip(depth - 1.0, 0.0, 1.0)
            r = (rim * deep)[..., None]
            layer = layer * (1 - r) + self.sclera[None, None] * r
        else:
            r = None
        if self.made is not None:
            layer = self._shade_revealed(layer, seam, box, m_ball, size, r, depth)
        if self.iris is not None and pupil is not None:
            move = Rigid(skull.rotation, np.asarray(pupil, float) - skull.rotation @ self.pupil)
            m = move.inverse_affine(src_origin, to)
            a = warp_rigid(self.iris_alpha, m, size, constant=True)
            layer = layer * (1 - a[..., None]) + warp_rigid(self.iris, m, size) * a[..., None]
        blend_into(out, box, layer, alpha, origin)


def _revealed_shade(depth: np.ndarray, seam: SeamShape, box, width: float) -> np.ndarray:
    """(h, w) float32 the light on revealed sclera over ``box``: the lids' shadow (LID_SHADOW at the target
    outline, fading over LID_SHADOW_FALL of the eye's width) and the eyeball's roundness (SPHERE_SHADE darker at the
    corners than in the middle); ``depth``: px inside the target opening over ``box``."""
    lid = 1.0 - LID_SHADOW * np.exp(-depth / max(0.5, LID_SHADOW_FALL * width))
    x0, y0, x1, y1 = box
    ys, xs = np.mgrid[y0:y1, x0:x1]
    u = seam.local(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64))[:, 0] / max(seam.length, 1e-6)
    sphere = 1.0 - SPHERE_SHADE * np.clip(2.0 * u - 1.0, -1.0, 1.0) ** 2
    return (lid * sphere.reshape(lid.shape)).astype(np.float32)


def _eyeball(crop: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(eyeball, the sclera's colour): the crop where ``known`` (clean sclera), elsewhere the sclera's colour, feathered
    over ~1.5 px: what a widening eye reveals is plain sclera (inpainting from the few visible pixels would drag the
    lids' and lashes' shadows into it)."""
    if known.sum() < 6:
        return fill(crop, known), None, (~known).astype(np.float32)
    # The sclera's colour from its lighter half: at a few pixels per eye much of it mixes with lashes and iris.
    light = _lightness(crop)
    lit = known & (light >= np.median(light[known]))
    colour = np.median(crop[lit if lit.sum() >= 3 else known], axis=0)
    w = np.where(known, 1.0, cv2.GaussianBlur(known.astype(np.float32), (0, 0), 0.8))  # known pixels stay as they are
    return (crop * w[..., None] + colour[None, None] * (1 - w[..., None])).astype(np.float32), colour, \
        (1.0 - w).astype(np.float32)


def _complete_iris(crop: np.ndarray, visible: np.ndarray, disc: np.ndarray, pupil: np.ndarray,
                   axes: np.ndarray) -> np.ndarray:
    """The iris disc's pixels where visible, mirrored across the eye's horizontal through the pupil where the lids
    hide them, the median visible iris colour where both are hidden."""
    out = crop.copy()
    seen = disc & visible
    hidden = disc & ~visible
    if not hidden.any():
        return out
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
    return out
