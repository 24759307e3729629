"""Evaluating synthesis on labelled photos by what the output *shows*, not by what was asked.

For each photo (manual landmarks), each base expression and strength, from the photo's own expression (neutral by
default), the session renders the export (exact path) and the output is measured:

* ``delivered``: where the source's landmarks ended up in the output — found by inverting the per-pixel map the
  render really applied (Newton steps on the bilinearly sampled map; chain points of an opening on their own side),
  the pupils by matching the source's iris patch in the output — projected on the requested displacement over the
  points the request moves: ``Σ (p − s)·(r − s) / Σ |r − s|²`` (1 = delivered, a global damping α gives α);
* ``foldover``: the applied map's finite-difference Jacobian ≤ 0 anywhere outside the openings (grown by 1.5 px);
* ``teeth_area_ratio``: teeth segmented in the output's mouth opening (the source's own whiteness threshold) over
  the area a rigid model predicts there — the source's teeth the mouth layer keeps (its coherent rows) moved with
  the skull and the jaw (their continuation under the upper lip and to the corners is synthesised, what lies more
  than 2 px from anything the photo's own teeth layers can place or on an exemplar's rows is the exemplar's: both
  counted neither way), clipped to that opening (1 =
  neither stretched, smeared nor lost; a stretched mouth shows > 1); ``teeth_visible_ratio``: the output's teeth over
  the source's (a closing mouth hides some, a lifting lip reveals more); only on photos showing teeth (≥
  :data:`TEETH_MIN_PX`);
* ``iris_aspect_change``: the vertical scale (relative to the horizontal) at which the source's iris disc best
  matches the output's iris where the output's eye opening shows it (1.5 px or more inside it), as ``|scale − 1|``
  (the larger of the two eyes; a stretched iris matches a stretched disc); unmeasured where what shows spans less
  than :data:`IRIS_MIN_SPAN` of the disc's height;
* ``mouth_flat``: the share of the output's mouth opening (2 px inside its outline, where it holds at least
  :data:`FLAT_MIN_PX` such pixels) whose 3×3 neighbourhood varies by less than :data:`FLAT_STD` grey levels (standard
  deviation): a drawn band or fill reads near 1, a photographed inside near 0;
* ``sclera_delta_e``: the colour (median CIELAB, CIE76 ΔE) of the sclera a widened eye reveals — the output's
  opening a pixel or more inside its outline, outside the source's opening and :data:`RING_GAP` + 1 px off the moved
  iris — against the photo's own visible sclera (the lighter half of its opening 1.5 px in, as far off the iris),
  the worse eye; unmeasured where either has fewer than :data:`SCLERA_MIN_PX` pixels. The iris is the same circle
  for any layer: fitted to the photo (:func:`engine.warping.eyes.iris_circle`), carried to where the layer's disc
  is found in the output;
* ``iris_ring_drop``: how much darker (CIELAB L, median) the ring :data:`RING_GAP` … :data:`RING_GAP` + 2 px
  beyond that iris is in the output than in the photo (both 1.5 px inside their openings, the output's where the
  photo's opening had it or its lid has left it by a pixel or more): a rim of the iris left on the eyeball, or a
  grey fill, reads positive, a light halo negative; the eye further from 0;
* ``mouth_seam``: how much sharper the output's mouth outline is than the photo's own edges: the photo's edge σ
  (:func:`engine.warping.appearance.edge_blur` over its mouth crop) over the output's across the outline (within
  :data:`SEAM_BAND` px of it); ≈ 1 where the inside is blended in as soft as the photo's edges, > 1 at a visible cut
  (on openings of at least :data:`FLAT_MIN_PX` px; the estimator is the one the layer softens its edge by, so this
  reads what the layer aimed at, not an independent judge);
* ``mouth_colour``: the CIELAB distance (ΔE of the means) of the exemplars' lips and skin, after their matching to
  the photo, to the photo's own (weighted as the render cross-fades them): how far the matched exemplar's colours
  are from the photo's; None where no exemplar is used;
* ``outside_change``: the largest pixel change beyond the warp's support (the hull of the source, target and
  forehead grown by the margin): 0 means bit-identical there;
* ``judged`` / ``source_judged`` (with ``judge=True``): the class an independent appearance-based recogniser reads on
  the output and on the untouched photo (:mod:`engine.warping.judge_eval`; nothing is tuned against it).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from engine.constants import BASE_EXPRESSIONS
from engine.shapes.dataset import labelled_images
from engine.errors import DatasetError, MienError
from engine.warping.face_warp import bilinear
from engine.files.imageio import read_image
from engine.progress import ProgressCallback
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape

#: Photos show teeth if the source's opening has at least this many teeth pixels (and this share of the mouth width²).
TEETH_MIN_PX = 20
TEETH_MIN_SHARE = 0.05
#: Vertical scales of the source iris tried against the output's (the aspect change is the best one's distance to 1).
IRIS_SCALES = np.linspace(0.7, 1.4, 36)
#: The iris is compared only this many px or more inside the output's eye opening (the band along its outline is
#: the lids' edge).
IRIS_EDGE_BAND = 1.5
#: ... and only where what shows of it spans at least this share of its diameter.
IRIS_MIN_SPAN = 0.6
#: Newton steps when inverting the applied map.
INVERT_STEPS = 10
#: The issue's targets, checked by :func:`summarise` (strength 1).
TARGETS = {"delivered_median": 0.98, "delivered_p10": 0.9, "foldover_photos": 0, "teeth_area_ratio": (0.9, 1.15),
           "iris_aspect_change": 0.05, "mouth_flat": 0.02, "outside_change": 0.0}
#: ``mouth_flat``: a 3×3 neighbourhood is flat below this standard deviation (grey levels of 8-bit pixels); openings
#: with fewer than FLAT_MIN_PX pixels 2 px inside their outline are not measured.
FLAT_STD = 0.5
FLAT_MIN_PX = 30
#: ``mouth_seam`` measures the output's edges within this many px of its mouth opening's outline.
SEAM_BAND = 1.5


@dataclass(frozen=True)
class RenderScore:
    """The measurements of one render (one photo, one expression, one strength)."""

    name: str
    expression: str
    strength: float
    delivered: float
    delivered_landmarks: float
    foldover: bool
    min_jacobian: float
    damping: float
    locally_damped: int
    teeth_area_ratio: float | None
    teeth_visible_ratio: float | None
    iris_aspect_change: float | None
    outside_change: float
    ms: float
    judged: str | None = None  # the class the independent judge reads on the output (None: not judged / no face)
    source_judged: str | None = None  # ... and on the untouched photo
    mouth_flat: float | None = None
    sclera_delta_e: float | None = None  # revealed sclera's colour against the photo's own (CIE76 ΔE, worse eye)
    iris_ring_drop: float | None = None  # how much darker the ring round the moved iris is than the photo's (L)
    mouth_seam: float | None = None
    mouth_colour: float | None = None


def invert_map(mapping: np.ndarray, wanted: np.ndarray, start: np.ndarray) -> np.ndarray:
    """(k, 2) output points p with ``mapping(p) ≈ wanted`` (source points), by Newton steps from ``start`` on the
    bilinearly sampled (H, W, 2) backward map; the Jacobian by central differences of 1 px.

    Parameters
    ----------
    mapping : ndarray, shape (H, W, 2)
        Backward map: output pixel → source (x, y).
    wanted : ndarray, shape (k, 2)
        Source points to find in the output.
    start : ndarray, shape (k, 2)
        First guesses (e.g. the applied target points).

    Returns
    -------
    ndarray of float64, shape (k, 2)
        The output points after at most :data:`INVERT_STEPS` steps (each clipped to ±8 px; a point where the
        Jacobian is singular stays put).
    """
    p = np.asarray(start, dtype=np.float64).copy()
    e = np.array([[1.0, 0.0], [0.0, 1.0]])
    for _ in range(INVERT_STEPS):
        m = bilinear(mapping, p)
        jx = (bilinear(mapping, p + e[0]) - bilinear(mapping, p - e[0])) / 2
        jy = (bilinear(mapping, p + e[1]) - bilinear(mapping, p - e[1])) / 2
        jac = np.stack([jx, jy], axis=-1)  # (k, 2 comps, 2 dirs)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        ok = np.abs(det) > 1e-6
        r = wanted - m
        step = np.zeros_like(p)
        inv = np.empty_like(jac)
        inv[:, 0, 0], inv[:, 1, 1] = jac[:, 1, 1], jac[:, 0, 0]
        inv[:, 0, 1], inv[:, 1, 0] = -jac[:, 0, 1], -jac[:, 1, 0]
        step[ok] = np.einsum("kij,kj->ki", inv[ok], r[ok]) / det[ok, None]
        p += np.clip(step, -8, 8)
        if np.abs(step).max() < 1e-3:
            break
    return p


def _openings_mask(result, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    for seam in result.warp.seams:
        if seam.area > 1e-3:
            cv2.fillPoly(mask, [np.rint((seam.polygon - [x0, y0]) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    return cv2.dilate(mask, np.ones((5, 5), np.uint8)).astype(bool)


def map_folds(result) -> tuple[bool, float]:
    """(folds anywhere outside the openings, min Jacobian there) of the per-pixel map the render applied.

    Parameters
    ----------
    result : SynthesisResult
        A render.

    Returns
    -------
    folds : bool
        Whether the map's finite-difference Jacobian is ≤ 0 anywhere outside the openings (grown by 2 px).
    min_jacobian : float
        Its minimum there; ``(False, 1.0)`` when the render moved no box (or one under 3 px).
    """
    box = result.warp.box
    if result.warp.box_map is None or box[2] - box[0] < 3 or box[3] - box[1] < 3:
        return False, 1.0
    m = result.warp.box_map.astype(np.float64)
    jx, jy = np.gradient(m, axis=1), np.gradient(m, axis=0)
    det = jx[..., 0] * jy[..., 1] - jy[..., 0] * jx[..., 1]
    det[_openings_mask(result, box)] = np.inf
    low = float(det.min())
    return bool(low <= 0), low


def located_points(session, result) -> tuple[np.ndarray, np.ndarray]:
    """(indices, output positions) of the source landmarks as the output shows them: controls by inverting the
    applied map (seam chain points from their own side of an open seam; points of a closed seam are skipped: both
    sides meet there), pupils by matching the source iris in the output.

    Parameters
    ----------
    session : SynthesisSession
        The photo's session (its shape, parts, mouth and eye layers).
    result : SynthesisResult
        A render of it.

    Returns
    -------
    indices : ndarray of int
        The landmarks located.
    positions : ndarray, shape (len(indices), 2)
        Where the output shows each, pixels.
    """
    parts = session.parts
    applied = result.target_shape
    idx, start = [], []
    chains = {}
    for name, seam in ([("mouth", parts.mouth)] if parts.mouth is not None else []) + [
            (f"{e.name}_eye", e.lids) for e in parts.eyes]:
        for i in seam.upper_only:
            chains[i] = (name, -1.0)
        for i in seam.lower_only:
            chains[i] = (name, 1.0)
    seams = {s.name: s for s in result.warp.seams}
    pupils = set(parts.pupils)
    for i in range(len(applied)):
        if i in pupils:
            continue
        if i in chains:
            name, sign = chains[i]
            s = seams.get(name)
            if s is None:
                continue
            q = s.local(applied[i:i + 1])[0]
            gap = float(np.interp(q[0], s.xs, s.yl) - np.interp(q[0], s.xs, s.yu))
            if gap < 2.0:
                continue
        idx.append(i)
        start.append(applied[i])
    mapping = result.warp.map
    found = invert_map(mapping, session.shape[idx], np.asarray(start))
    idx, found = list(idx), [found]
    for eye in parts.eyes:
        key = f"{eye.name}_eye"
        if eye.pupil is not None and key in session.eyes:
            src_eye = session.eyes[key]
            p = _find_iris(src_eye, result.image, applied[eye.pupil])
            if p is not None:
                offset = getattr(src_eye, "offset", None)
                if offset is not None:  # the disc is centred on the iris, the landmark this far off it
                    p = p - offset
                idx.append(eye.pupil)
                found.append(p[None])
    return np.asarray(idx, dtype=int), np.vstack(found)


def _find_iris(eye, image: np.ndarray, near: np.ndarray) -> np.ndarray | None:
    """Where the source's iris disc sits in ``image`` near ``near``: the best masked match of its patch (the disc's
    visible part), within a search window of the eye's width."""
    if eye.iris is None:
        return None
    from engine.warping.layers import as_float

    x0, y0 = eye.box[:2]
    r = int(np.ceil(eye.radius)) + 1
    c = np.rint(eye.pupil - [x0, y0]).astype(int)
    h, w = eye.iris.shape[:2]
    if c[0] - r < 0 or c[1] - r < 0 or c[0] + r + 1 > w or c[1] + r + 1 > h:
        return None
    patch = eye.iris[c[1] - r:c[1] + r + 1, c[0] - r:c[0] + r + 1]
    mask = eye.iris_alpha[c[1] - r:c[1] + r + 1, c[0] - r:c[0] + r + 1]
    offset = (eye.pupil - [x0, y0]) - c  # sub-pixel pupil within the patch centre pixel
    search = int(np.ceil(0.3 * eye.width)) + r
    cx, cy = np.rint(near).astype(int)
    H, W = image.shape[:2]
    sx0, sy0 = max(cx - search, 0), max(cy - search, 0)
    sx1, sy1 = min(cx + search + 1, W), min(cy + search + 1, H)
    region = as_float(image[sy0:sy1, sx0:sx1])
    if region.shape[0] < patch.shape[0] or region.shape[1] < patch.shape[1]:
        return None
    score = np.zeros((region.shape[0] - patch.shape[0] + 1, region.shape[1] - patch.shape[1] + 1), np.float32)
    for ch in range(region.shape[2]):
        score += cv2.matchTemplate(np.ascontiguousarray(region[..., ch]), np.ascontiguousarray(patch[..., ch]),
                                   cv2.TM_SQDIFF, mask=np.ascontiguousarray(mask))
    y, x = np.unravel_index(int(np.argmin(score)), score.shape)
    # Sub-pixel: a parabola through the neighbours of the minimum, per axis.
    dx = dy = 0.0
    if 0 < x < score.shape[1] - 1:
        a, b, cc = score[y, x - 1], score[y, x], score[y, x + 1]
        dx = 0.5 * (a - cc) / (a - 2 * b + cc) if (a - 2 * b + cc) > 0 else 0.0
    if 0 < y < score.shape[0] - 1:
        a, b, cc = score[y - 1, x], score[y, x], score[y + 1, x]
        dy = 0.5 * (a - cc) / (a - 2 * b + cc) if (a - 2 * b + cc) > 0 else 0.0
    return np.array([sx0 + x + r + dx, sy0 + y + r + dy]) + offset


def delivered_ratio(source: np.ndarray, requested: np.ndarray, idx: np.ndarray, found: np.ndarray,
                    moving_px: float = 0.5) -> float:
    """``Σ (p − s)·(r − s) / Σ |r − s|²`` over the points ``idx`` the request moves by more than ``moving_px``.

    Parameters
    ----------
    source : ndarray, shape (n_points, 2)
        The photo's shape ``s``.
    requested : ndarray, shape (n_points, 2)
        The requested target ``r``.
    idx : ndarray of int
        The landmarks located in the output.
    found : ndarray, shape (len(idx), 2)
        Their positions ``p`` in the output (:func:`located_points`).
    moving_px : float, default 0.5
        Points the request moves less than this are left out.

    Returns
    -------
    float
        The ratio (1 = delivered); 1.0 when the request moves none of the points.
    """
    r = requested[idx] - source[idx]
    a = found - source[idx]
    moving = np.hypot(r[:, 0], r[:, 1]) > moving_px
    if not moving.any():
        return 1.0
    return float((a[moving] * r[moving]).sum() / (r[moving] ** 2).sum())


def teeth_ratios(session, result) -> tuple[float | None, float | None]:
    """(teeth in the output / the source's teeth moved rigidly into the target opening, teeth in the output /
    the source's teeth), or (None, None) for a photo that shows no teeth.

    Parameters
    ----------
    session : SynthesisSession
        The photo's session (its shape, parts, mouth and eye layers).
    result : SynthesisResult
        A render of it.

    Returns
    -------
    area_ratio : float or None
        Output teeth (less the synthesised continuation and side teeth) over the rigidly moved source teeth in the
        target opening; None when that area is under half :data:`TEETH_MIN_PX`; 0.0 when the target has no
        mouth opening.
    visible_ratio : float or None
        The same output teeth over the source's teeth area (0.0 without an opening).
    """
    from engine.warping.layers import Rigid, warp_rigid
    from engine.warping.mouth import segment_teeth, skull_and_jaw

    mouth = session.mouth
    if mouth is None or mouth.teeth_area < max(TEETH_MIN_PX, TEETH_MIN_SHARE * mouth.width ** 2):
        return None, None
    seam = next((s for s in result.warp.seams if s.name == "mouth"), None)
    if seam is None:
        return 0.0, 0.0
    box = seam.box(result.image.shape, 3)
    if box is None:
        return 0.0, 0.0
    from engine.warping.layers import as_float

    inside = seam.opening_mask(box) > 0.5
    out = as_float(result.image[box[1]:box[3], box[0]:box[2]])
    teeth = segment_teeth(out, inside, mouth.teeth_threshold)
    skull, jaw = skull_and_jaw(session.shape, result.target_shape, session.parts)
    size = (box[2] - box[0], box[3] - box[1])
    origin, to = np.array(mouth.box[:2], float), np.array(box[:2], float)

    def moved(rigid, mask):
        return warp_rigid(mask.astype(np.float32), Rigid.inverse_affine(rigid, origin, to), size, constant=True) > 0.5

    # What a rigid model shows of the teeth the source shows: moved with the skull (upper) and the jaw (lower),
    # clipped to the opening. Their continuation under the upper lip is synthesised: counted neither way.
    # Only the rows the mouth layer keeps (a row the photo shows in fragments is the exemplar's).
    keep = session.inside.kept_rows(seam) if session.inside is not None else (True, True)
    none = np.zeros(mouth.seen_upper.shape, bool)
    rows = [(skull, mouth.seen_upper if keep[0] else none, mouth.upper_teeth if keep[0] else none,
             mouth.side_upper if keep[0] else None),
            (jaw, mouth.seen_lower if keep[1] else none, mouth.lower_teeth if keep[1] else none,
             mouth.side_lower if keep[1] else None)]
    seen = (moved(skull, rows[0][1]) | moved(jaw, rows[1][1])) & inside
    continued = moved(skull, (rows[0][2] > 0.5) & ~rows[0][1]) & ~seen
    # The rows continued beyond their ends (what a widening smile reveals, from their own outermost teeth):
    # synthesised, counted neither way.
    for rigid, _, _, side in rows:
        if side is not None:
            continued |= moved(rigid, side > 0.5) & ~seen
    # Beyond 2 px of where the photo's own teeth layers can put anything, and wherever an exemplar's rows show, the
    # opening shows the exemplar (another photo's teeth, cavity, tongue): not the photo's teeth, counted neither way.
    own = moved(skull, rows[0][2] > 0.05) | moved(jaw, rows[1][2] > 0.05)
    for rigid, _, _, side in rows:
        if side is not None:
            own |= moved(rigid, side > 0.05)
    continued |= ~cv2.dilate(own.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & ~seen
    if session.inside is not None:
        continued |= (session.inside.rows_shown(seam, box, skull, jaw) > 0.5) & ~seen
    expected = float(seen.sum())
    after = float((teeth & ~continued).sum())
    ratio = after / expected if expected >= TEETH_MIN_PX / 2 else None
    return ratio, after / mouth.teeth_area


def mouth_flat(result) -> float | None:
    """The share of the output's mouth opening (2 px inside its outline) whose 3×3 neighbourhood is flat (standard
    deviation under :data:`FLAT_STD` grey levels, 8-bit scale): what a drawn fill shows.

    Parameters
    ----------
    result : SynthesisResult
        A render (its seams and image).

    Returns
    -------
    float or None
        0 … 1; None without a mouth opening of at least :data:`FLAT_MIN_PX` pixels 2 px inside its outline.
    """
    seam = next((s for s in result.warp.seams if s.name == "mouth"), None)
    if seam is None or seam.area < FLAT_MIN_PX:
        return None
    box = seam.box(result.image.shape, 2)
    if box is None:
        return None
    inside = cv2.erode((seam.opening_mask(box) > 0.99).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    if inside.sum() < FLAT_MIN_PX:
        return None
    crop = result.image[box[1]:box[3], box[0]:box[2]].astype(np.float32)
    if np.issubdtype(result.image.dtype, np.integer) and np.iinfo(result.image.dtype).max > 255:
        crop = crop * (255.0 / np.iinfo(result.image.dtype).max)
    grey = crop.mean(axis=2) if crop.ndim == 3 else crop
    var = cv2.blur(grey * grey, (3, 3)) - cv2.blur(grey, (3, 3)) ** 2
    return float((np.sqrt(np.maximum(var, 0.0))[inside] < FLAT_STD).mean())


def iris_aspect_change(eye, image: np.ndarray, seam, pupil: np.ndarray) -> float | None:
    """How much the iris in ``image`` is the source's iris scaled vertically (relative to horizontally): the scale
    (of :data:`IRIS_SCALES`, refined by a parabola) whose vertically resized source disc best matches the output
    around ``pupil`` (masked squared difference over the disc's pixels that both the source photo and the output's
    eye opening show, at least IRIS_EDGE_BAND inside its outline, the best of ±½ px shifts), as ``|scale − 1|``;
    None where too little of the iris shows.

    Parameters
    ----------
    eye : EyeSource
        The source eye (its iris layer, radius and pupil).
    image : ndarray
        The output image.
    seam : SeamShape or None
        The eye's opening in the output.
    pupil : ndarray, shape (2,)
        The iris centre found in the output, pixels.

    Returns
    -------
    float or None
        ``|scale − 1|``; None without an iris layer or opening, near the image border, where what shows of the
        iris spans less than :data:`IRIS_MIN_SPAN` of its diameter, or when no scale sees enough of it.
    """
    from engine.warping.layers import as_float

    if eye.iris is None or seam is None:
        return None
    x0, y0 = eye.box[:2]
    r = int(np.ceil(eye.radius * IRIS_SCALES.max())) + 2
    p = np.asarray(pupil, float)
    H, W = image.shape[:2]
    if p[0] - r - 2 < 0 or p[1] - r - 2 < 0 or p[0] + r + 2 > W or p[1] + r + 2 > H:
        return None
    size = 2 * r + 1
    box = (int(np.floor(p[0])) - r, int(np.floor(p[1])) - r, int(np.floor(p[0])) - r + size,
           int(np.floor(p[1])) - r + size)
    out = as_float(image[box[1]:box[3], box[0]:box[2]])
    from engine.warping.mouth import _depth

    # What the output's opening shows of the eye: its edge band is the lids' own (lashes, their shadow), not iris.
    shown = _depth(seam.opening_mask(box) > 0.5) >= IRIS_EDGE_BAND
    src_c = eye.pupil - [x0, y0]
    # A strip between narrowed lids cannot tell the disc's height: measure only where what shows of it (at scale 1)
    # spans IRIS_MIN_SPAN of its diameter.
    c_out = p - box[:2]
    m1 = np.array([[1.0, 0.0, src_c[0] - c_out[0]], [0.0, 1.0, src_c[1] - c_out[1]]])
    a1 = cv2.warpAffine(eye.iris_alpha, m1, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP) > 0.99
    if eye.iris_seen is not None:
        a1 &= cv2.warpAffine(eye.iris_seen.astype(np.float32), m1, (size, size),
                             flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP) > 0.99
    rows = np.flatnonzero((a1 & shown).any(axis=1))
    if len(rows) == 0 or np.ptp(rows) + 1 < IRIS_MIN_SPAN * 2 * eye.radius:
        return None
    scores = []
    for s in IRIS_SCALES:
        best = np.inf
        for dy in (-0.5, 0.0, 0.5):
            for dx in (-0.5, 0.0, 0.5):
                # Window pixel q ↦ source crop point: centred on the pupils, x unchanged, y divided by the scale.
                c_out = p + [dx, dy] - box[:2]
                m = np.array([[1.0, 0.0, src_c[0] - c_out[0]], [0.0, 1.0 / s, src_c[1] - c_out[1] / s]])
                tex = np.dstack([cv2.warpAffine(np.ascontiguousarray(eye.iris[..., k]), m, (size, size),
                                                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
                                 for k in range(eye.iris.shape[2])])
                a = cv2.warpAffine(eye.iris_alpha, m, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
                mask = (a > 0.99) & shown
                if eye.iris_seen is not None:  # the iris the photo shows (its hidden part is completed, not seen)
                    seen = cv2.warpAffine(eye.iris_seen.astype(np.float32), m, (size, size),
                                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP) > 0.99
                    mask &= seen
                if mask.sum() < max(8, 0.3 * (a > 0.99).sum()):
                    continue
                best = min(best, float(((out - tex) ** 2).sum(axis=2)[mask].mean()))
        scores.append(best)
    scores = np.asarray(scores)
    if not np.isfinite(scores).any():
        return None
    k = int(np.nanargmin(np.where(np.isfinite(scores), scores, np.nan)))
    scale = float(IRIS_SCALES[k])
    if 0 < k < len(scores) - 1 and np.isfinite(scores[k - 1:k + 2]).all():
        a, b, cc = scores[k - 1], scores[k], scores[k + 1]
        if a - 2 * b + cc > 0:
            scale += 0.5 * (a - cc) / (a - 2 * b + cc) * (IRIS_SCALES[1] - IRIS_SCALES[0])
    return abs(scale - 1.0)


def iris_change(session, result) -> float | None:
    """The larger of the two irises' :func:`iris_aspect_change` in the output (None if neither is measurable).

    Parameters
    ----------
    session : SynthesisSession
        The photo's session (its shape, parts, mouth and eye layers).
    result : SynthesisResult
        A render of it.

    Returns
    -------
    float or None
        The larger change, or None.
    """
    changes = []
    for eye in session.parts.eyes:
        key = f"{eye.name}_eye"
        src_eye = session.eyes.get(key)
        if eye.pupil is None or src_eye is None:
            continue
        seam = next((s for s in result.warp.seams if s.name == key), None)
        found = _find_iris(src_eye, result.image, result.target_shape[eye.pupil])
        if found is None:
            continue
        change = iris_aspect_change(src_eye, result.image, seam, found)
        if change is not None:
            changes.append(change)
    return max(changes) if changes else None


#: The sclera and ring measures: px off the iris disc's radius where the ring starts; the fewest pixels to measure on.
RING_GAP = 1.0
SCLERA_MIN_PX = 3


def sclera_and_ring(session, result) -> tuple[float | None, float | None]:
    """(``sclera_delta_e``, ``iris_ring_drop``) of a render: see the module's description; each the worse of the
    eyes where measurable, else None.

    Parameters
    ----------
    session : SynthesisSession
        The photo's session (its shape, parts and eye layers).
    result : SynthesisResult
        A render of it.

    Returns
    -------
    (float or None, float or None)
        The revealed sclera's ΔE to the photo's own, and the ring's darkening in L (the eye with the larger
        change, signed).
    """
    from engine.warping.eyes import iris_circle
    from engine.warping.face_warp import SeamShape
    from engine.warping.layers import as_float
    from engine.warping.mouth import _depth, _lab

    deltas, drops = [], []
    for eye in session.parts.eyes:
        key = f"{eye.name}_eye"
        src = session.eyes.get(key)
        seam_t = next((x for x in result.warp.seams if x.name == key), None)
        if src is None or src.iris is None or seam_t is None or eye.pupil is None:
            continue
        seam_s = SeamShape.from_points("s", session.shape[list(eye.lids.upper)], session.shape[list(eye.lids.lower)],
                                       session._down)
        box = seam_t.box(result.image.shape, 4)
        box_s = seam_s.box(session.image.shape, 4) if seam_s is not None else None
        if box is None or box_s is None:
            continue
        box = (min(box[0], box_s[0]), min(box[1], box_s[1]), max(box[2], box_s[2]), max(box[3], box_s[3]))
        found = _find_iris(src, result.image, result.target_shape[eye.pupil])
        if found is None:
            continue
        # The same circle in the photo whatever the layer assumes: the iris the photo shows (fitted to it), carried
        # to the output where the layer's disc was found.
        x0, y0 = src.box[:2]
        visible = cv2.erode((seam_s.opening_mask(src.box) > 0.5).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        landmark = session.shape[eye.pupil]
        circle = iris_circle(as_float(session.image[y0:src.box[3], x0:src.box[2]]), visible, landmark - [x0, y0],
                             seam_s.axes, seam_s.length)
        c_src = circle.centre + [x0, y0]
        c_out = found + (c_src - src.pupil)
        ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
        d_out = np.hypot(xs - c_out[0], ys - c_out[1]) - circle.radius
        d_src = np.hypot(xs - c_src[0], ys - c_src[1]) - circle.radius
        open_t, open_s = seam_t.opening_mask(box) > 0.5, seam_s.opening_mask(box) > 0.5
        deep_t = _depth(open_t) >= 1.5
        deep_s = _depth(open_s) >= 1.5
        lab_out = _lab(as_float(result.image[box[1]:box[3], box[0]:box[2]]))
        lab_src = _lab(as_float(session.image[box[1]:box[3], box[0]:box[2]]))
        seen = deep_s & (d_src > RING_GAP + 1.0)
        if seen.sum() >= SCLERA_MIN_PX:
            light = lab_src[..., 0]
            seen &= light >= np.median(light[seen])
        revealed = (_depth(open_t) >= 1.0) & ~open_s & (d_out > RING_GAP + 1.0)
        if seen.sum() >= SCLERA_MIN_PX and revealed.sum() >= SCLERA_MIN_PX:
            deltas.append(float(np.linalg.norm(np.median(lab_out[revealed], axis=0)
                                               - np.median(lab_src[seen], axis=0))))
        # Not where a lid that moved under a pixel still shades the eye: its shadow is the lid's, not a ring.
        left = deep_s | (_depth(open_t) - _depth(open_s) >= 1.0)
        ring_out = deep_t & left & (d_out >= RING_GAP) & (d_out <= RING_GAP + 2.0)
        ring_src = deep_s & (d_src >= RING_GAP) & (d_src <= RING_GAP + 2.0)
        if ring_out.sum() >= SCLERA_MIN_PX and ring_src.sum() >= SCLERA_MIN_PX:
            drops.append(float(np.median(lab_src[..., 0][ring_src]) - np.median(lab_out[..., 0][ring_out])))
    return (max(deltas) if deltas else None), (max(drops, key=abs) if drops else None)


def outside_change(result, source_image: np.ndarray) -> float:
    """Largest absolute pixel change beyond the warp's support (0 = bit-identical there).

    Parameters
    ----------
    result : SynthesisResult
        A render.
    source_image : ndarray
        The photo it was rendered from (same shape).

    Returns
    -------
    float
        The largest change over the channels beyond the support's core plus margin (over the whole image when the
        render has no support); 0.0 where nothing lies beyond.
    """
    support = result.warp.support
    diff = np.abs(result.image.astype(np.float64) - source_image.astype(np.float64))
    if diff.ndim == 3:
        diff = diff.max(axis=2)
    if support is None:
        return float(diff.max())
    h, w = diff.shape
    ys, xs = np.mgrid[0:h, 0:w]
    pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64)
    beyond = (support.distance(pts) > support.core + support.margin).reshape(h, w)
    return float(diff[beyond].max()) if beyond.any() else 0.0


def mouth_seam(session, result) -> float | None:
    """How much sharper the output's mouth outline is than the photo's own edges (see the module's docstring).

    Parameters
    ----------
    session : SynthesisSession
        The photo's session (its mouth crop).
    result : SynthesisResult
        A render.

    Returns
    -------
    float or None
        The photo's edge σ over the output's along the outline; None without a mouth opening of
        :data:`FLAT_MIN_PX` px or where either has too few edges to measure.
    """
    from engine.warping.appearance import edge_blur

    seam = next((s for s in result.warp.seams if s.name == "mouth"), None)
    mouth = getattr(session, "mouth", None)
    if seam is None or seam.area < FLAT_MIN_PX or mouth is None:
        return None
    box = seam.box(result.image.shape, 4)
    if box is None:
        return None
    inside = seam.opening_mask(box) > 0.5
    k = np.ones((2 * int(np.ceil(SEAM_BAND)) + 1,) * 2, np.uint8)
    band = (cv2.dilate(inside.astype(np.uint8), k) > 0) & ~(cv2.erode(inside.astype(np.uint8), k) > 0)
    out = edge_blur(result.image[box[1]:box[3], box[0]:box[2]], band)
    own = edge_blur(mouth.pixels)
    if out is None or own is None or out <= 0:
        return None
    return float(own / out)


def mouth_colour(session) -> float | None:
    """The CIELAB distance of the matched exemplars' lips and skin to the photo's own, after the last render (see
    the module's docstring); None where it used no exemplar or the photo is grey.

    Parameters
    ----------
    session : SynthesisSession
        The photo's session, after a render.

    Returns
    -------
    float or None
        ΔE of the means, weighted by the render's cross-fade.
    """
    from engine.warping.appearance import to_lab

    inside = getattr(session, "inside", None)
    blend = getattr(inside, "last_blend", None) if inside is not None else None
    if not blend or inside.channels < 3:
        return None
    m = inside.mouth
    crop = m.pixels[..., :3]
    own = to_lab(crop, inside.peak)[m.lip_mask() | m.skin_mask()].mean(axis=0)
    total = 0.0
    for k, weight in blend:
        ex, prep = inside.exemplars[k], inside.prepared(k)
        h, w = prep.pixels.shape[:2]
        mask = ex.mouth.lip_mask() | ex.mouth.skin_mask()
        mask = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        if not mask.any():
            return None
        lab = to_lab(prep.pixels[..., :3], inside.peak)[mask].mean(axis=0)
        total += weight * float(np.linalg.norm(lab - own))
    return total


def score_render(session, targets: dict[str, float], name: str, *, exact: bool = True, judge: bool = False,
                 source_judged: str | None = None) -> RenderScore:
    """Render ``targets`` with ``session`` and measure the output.

    Parameters
    ----------
    session : SynthesisSession
        The photo's session.
    targets : dict of str to float
        The blend; one expression gives the score's expression and strength, more are scored as ``"blend"`` 0.
    name : str
        The photo's name.
    exact : bool, default True
        Measure the export (False: the fast preview).
    judge : bool, default False
        Also record what the independent judge reads on the output (:mod:`engine.warping.judge_eval`).
    source_judged : str, optional
        What it reads on the untouched photo, recorded beside.

    Returns
    -------
    RenderScore
        The render's measurements and its time in ms.
    """
    (expression, strength), = targets.items() if len(targets) == 1 else (("blend", 0.0),)
    t0 = time.perf_counter()
    result = session.render(targets, exact=exact)
    ms = 1000 * (time.perf_counter() - t0)
    idx, found = located_points(session, result)
    delivered = delivered_ratio(session.shape, result.requested_shape, idx, found)
    fold, low = map_folds(result)
    teeth, visible = teeth_ratios(session, result)
    judged = None
    if judge:
        from engine.warping.judge_eval import judge_reading, judged_class

        judged = judged_class(judge_reading(result.image, result.target_shape))
    sclera, ring = sclera_and_ring(session, result)
    return RenderScore(name, expression, float(strength), delivered, result.delivered.get("all", 1.0), fold, low,
                       result.damping, int((result.warp.keep < 1).sum()), teeth, visible,
                       iris_change(session, result), outside_change(result, session.image), ms, judged, source_judged,
                       mouth_flat(result), sclera, ring, mouth_seam(session, result),
                       mouth_colour(session) if _opened(result) else None)


def _opened(result) -> bool:
    """The render has a mouth opening (the layer ran on it)."""
    seam = next((s for s in result.warp.seams if s.name == "mouth"), None)
    return seam is not None and seam.area >= 0.05


def evaluate_synthesis(folder: str | Path, *, model=None, source: str = "neutral",
                       expressions: tuple[str, ...] = BASE_EXPRESSIONS, strengths: tuple[float, ...] = (1.0, 1.5),
                       limit: int | None = None, exact: bool = True, judge: bool = False,
                       photos: set[str] | None = None, detail: float = 1.0,
                       progress: ProgressCallback | None = None) -> list[RenderScore]:
    """Score every ``NAME.<image>`` + ``NAME.<landmarks>`` in ``folder`` (the first ``limit``) under each expression
    and strength, from ``source``.

    Parameters
    ----------
    folder : str or Path
        Folder of labelled photos.
    model : ExpressionModel, optional
        The expression model; None: the bundled default.
    source : str, default "neutral"
        The expression the photos show.
    expressions : tuple of str, default BASE_EXPRESSIONS
        Base expressions to render.
    strengths : tuple of float, default (1.0, 1.5)
        Strengths to render each at.
    limit : int, optional
        Only the first ``limit`` photos.
    exact : bool, default True
        Measure the exports (False: the fast previews).
    judge : bool, default False
        Also record what the independent judge reads on each output and on each untouched photo.
    photos : set of str, optional
        Only the photos of these names (stems); None: all.
    detail : float, default 1.0
        Skin detail strength of the renders (0: the warp alone).
    progress : callable, optional
        ``progress(done, total, message)`` per render.

    Returns
    -------
    list of RenderScore
        One per photo, expression and strength.

    Raises
    ------
    DatasetError
        No labelled photos in ``folder``.
    """
    from engine.expressions.expression import load_default_expression_model
    from engine.warping.synthesis import SynthesisSession

    model = model if model is not None else load_default_expression_model()
    scheme = load_scheme(model.scheme)
    items = labelled_images(folder)
    if photos is not None:
        items = [it for it in items if it.name in photos]
    items = items[:limit]
    if not items:
        raise DatasetError(f"{folder}: no labelled photos" + (" of those named" if photos is not None else ""))
    out = []
    total = len(items) * len(expressions) * len(strengths)
    for j, item in enumerate(items):
        image = read_image(item.image)
        shape, _ = load_shape(item.landmarks, scheme)
        try:
            session = SynthesisSession(image, shape, model, source=source, detail=detail)
        except MienError as exc:  # e.g. landmarks far outside the photo: say which photo
            raise type(exc)(f"{item.image} with {item.landmarks.name}: {exc}") from None
        seen = None
        if judge:
            from engine.warping.judge_eval import judge_reading, judged_class

            seen = judged_class(judge_reading(image, session.shape))
        for k, expr in enumerate(expressions):
            for m, s in enumerate(strengths):
                if progress is not None:
                    progress((j * len(expressions) + k) * len(strengths) + m, total, item.name)
                out.append(score_render(session, {expr: s}, item.name, exact=exact, judge=judge, source_judged=seen))
    if progress is not None:
        progress(total, total, "done")
    return out


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if not len(v):
        return {}
    return {"median": float(np.median(v)), "p10": float(np.percentile(v, 10)), "p90": float(np.percentile(v, 90)),
            "min": float(v.min()), "max": float(v.max()), "n": int(len(v))}


def summarise(scores: list[RenderScore]) -> dict:
    """Per expression and strength: delivered (median, p10), folds, teeth and iris figures, outside change, damping;
    overall: the worst of each and whether the strength-1 targets are met.

    Parameters
    ----------
    scores : list of RenderScore
        The renders.

    Returns
    -------
    dict
        ``per_expression`` (``EXPR@S`` → figures), ``targets`` (:data:`TARGETS`), ``targets_met`` (per target at
        strength 1: True, False, or None where nothing was measurable), ``renders`` and ``photos``.
    """
    groups: dict[str, list[RenderScore]] = {}
    for s in scores:
        groups.setdefault(f"{s.expression}@{s.strength:g}", []).append(s)
    per = {}
    for key, g in groups.items():
        per[key] = {
            "photos": len(g),
            "delivered": _stats(x.delivered for x in g),
            "delivered_landmarks": _stats(x.delivered_landmarks for x in g),
            "foldover_photos": int(sum(x.foldover for x in g)),
            "damped_photos": int(sum(x.damping < 1 for x in g)),
            "locally_damped_photos": int(sum(x.locally_damped > 0 for x in g)),
            "teeth_area_ratio": _stats(x.teeth_area_ratio for x in g),
            "teeth_visible_ratio": _stats(x.teeth_visible_ratio for x in g),
            "iris_aspect_change": _stats(x.iris_aspect_change for x in g),
            "mouth_flat": _stats(x.mouth_flat for x in g),
            "sclera_delta_e": _stats(x.sclera_delta_e for x in g),
            "iris_ring_drop": _stats(x.iris_ring_drop for x in g),
            "mouth_seam": _stats(x.mouth_seam for x in g),
            "mouth_colour": _stats(x.mouth_colour for x in g),
            "outside_change": float(max(x.outside_change for x in g)),
            "ms": _stats(x.ms for x in g),
        }
    at1 = [v for k, v in per.items() if k.endswith("@1")]
    met = {}
    if at1:
        met["delivered_median"] = all(v["delivered"].get("median", 0) >= TARGETS["delivered_median"] for v in at1)
        met["delivered_p10"] = all(v["delivered"].get("p10", 0) >= TARGETS["delivered_p10"] for v in at1)
        met["foldover_photos"] = all(v["foldover_photos"] == 0 for v in at1)
        lo, hi = TARGETS["teeth_area_ratio"]
        teeth = [v["teeth_area_ratio"] for v in at1 if v["teeth_area_ratio"]]
        met["teeth_area_ratio"] = all(lo <= t["median"] <= hi for t in teeth) if teeth else None
        iris = [v["iris_aspect_change"] for v in at1 if v["iris_aspect_change"]]
        met["iris_aspect_change"] = all(t["median"] <= TARGETS["iris_aspect_change"] for t in iris) if iris else None
        flat = [v["mouth_flat"] for v in at1 if v["mouth_flat"]]
        met["mouth_flat"] = all(t["median"] <= TARGETS["mouth_flat"] for t in flat) if flat else None
        met["outside_change"] = all(v["outside_change"] <= TARGETS["outside_change"] for v in at1)
    return {"per_expression": per, "targets": {k: (list(v) if isinstance(v, tuple) else v)
                                               for k, v in TARGETS.items()}, "targets_met": met,
            "renders": len(scores), "photos": len({s.name for s in scores})}


def scores_as_rows(scores: list[RenderScore]) -> list[dict]:
    """Every render's measurements as plain dictionaries (for ``--json --all``).

    Parameters
    ----------
    scores : list of RenderScore
        The renders.

    Returns
    -------
    list of dict
        One :class:`RenderScore` as a dict per render.
    """
    return [asdict(s) for s in scores]
