"""Expression ratio images (Liu, Shan & Zhang 2001): the skin detail of a reference face's expression — its folds,
furrows and creases — carried onto another photo as the ratio of the reference's expressive image over its own
neutral image, both aligned to the photo's synthesised shape by their landmarks.

Each reference image is brought into the output's frame by a piecewise-affine map (a Delaunay triangulation of the
output's target shape; each triangle of the reference's landmarks onto it). The ratio is taken of the grey images
smoothed a little (so that neither image's noise multiplies in), and only its detail band is kept — divided by its
own heavily smoothed self — because two photographs rarely share their light: what differs at the scale of the face
is lighting, not expression. The ratio is clipped, raised to the strength, feathered to 1 at the face's edge and
over the eyes, brows, nose and mouth (:func:`feature_polygons`: what two photos' landmarks never register), and
multiplies the output's pixels: the photo's grain, colour and light stay its own. A reference that is its own neutral gives a ratio of exactly 1 (nothing
changes).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import Delaunay

#: Smoothing of both reference images before the ratio (sigma over the eyes' width).
FINE_SIGMA = 0.012
#: The ratio's low band removed (lighting): its Gaussian, over the eyes' width.
LIGHT_SIGMA = 0.05
#: The ratio is clipped to this range before the strength.
RATIO_RANGE = (0.88, 1.12)
#: Feathering of the face mask's edge and of the openings, over the eyes' width.
FEATHER = 0.06


def eyes_distance(shape: np.ndarray) -> float:
    """The outer eye corners' distance of a face78 / iBUG-68 shape (else half its width), pixels.

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks.

    Returns
    -------
    float
        The distance (pixels).
    """
    shape = np.asarray(shape, float)
    return float(np.linalg.norm(shape[45] - shape[36])) if len(shape) > 45 else float(np.ptp(shape[:, 0]) / 2)


def _grey(image: np.ndarray) -> np.ndarray:
    from engine.files.imageio import to_bgr8

    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(to_bgr8(img), cv2.COLOR_BGR2GRAY)
    elif img.dtype != np.uint8:
        img = to_bgr8(img)[..., 0]
    return img.astype(np.float32)


def _scale(shape: np.ndarray) -> float:
    """The face's size: its landmarks' RMS distance from their mean."""
    shape = np.asarray(shape, float)
    return float(np.sqrt(((shape - shape.mean(axis=0)) ** 2).sum(axis=1).mean()))


def align(image: np.ndarray, shape: np.ndarray, target: np.ndarray, box: tuple[int, int, int, int]):
    """``image`` (its face's landmarks ``shape``) in the frame of ``target``, over the output ``box``: each triangle
    of a Delaunay triangulation of ``target`` sampled from the same triangle of ``shape`` (grey, float32).

    Parameters
    ----------
    image : ndarray
        The reference image (grey or colour).
    shape, target, box
        As :func:`warp_values`.

    Returns
    -------
    aligned, inside : ndarray
        The grey reference in the output's frame (0 outside the target's hull), and the hull.
    """
    return warp_values(_grey(image), shape, target, box)


def warp_values(values: np.ndarray, shape: np.ndarray, target: np.ndarray, box: tuple[int, int, int, int]):
    """A float image ``values`` whose face's landmarks are ``shape`` in the frame of ``target``, over ``box``: each
    triangle of a Delaunay triangulation of ``target`` sampled (bilinear) from the same triangle of ``shape``,
    brought to the output's scale first (area-averaged) where it is larger.

    Parameters
    ----------
    values : ndarray of float32, shape (h, w)
        The image (grey levels, a ratio …).
    shape : ndarray, shape (n, 2)
        Its face's landmarks.
    target : ndarray, shape (n, 2)
        Where those landmarks are in the output.
    box : (int, int, int, int)
        ``(x0, y0, x1, y1)`` of the output.

    Returns
    -------
    warped : ndarray of float32, shape (y1 − y0, x1 − x0)
        ``values`` in the output's frame (0 outside the target's hull).
    inside : ndarray of bool, same shape
        The pixels within the target's hull.
    """
    x0, y0, x1, y1 = box
    grey = np.asarray(values, np.float32)
    shape = np.asarray(shape, float)
    # brought to the output's scale first (area-averaged), so that the map's taps do not alias its fine texture
    scale = _scale(target) / max(_scale(shape), 1e-9)
    if scale < 0.8:
        h0, w0 = grey.shape
        size = (max(1, round(w0 * scale)), max(1, round(h0 * scale)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        shape = (shape + 0.5) * [size[0] / w0, size[1] / h0] - 0.5
    h, w = y1 - y0, x1 - x0
    mx, my, inside = piecewise_affine_map(shape, target, box)
    out = cv2.remap(grey, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out[~inside] = 0
    return out, inside


def piecewise_affine_map(shape: np.ndarray, target: np.ndarray, box: tuple[int, int, int, int]):
    """For each pixel of ``box`` in the output, where it comes from in the image whose landmarks are ``shape``: each
    triangle of a Delaunay triangulation of ``target`` by its own affine map onto the same triangle of ``shape``
    (triangles rasterised into an index image, the affine maps applied to their pixels; the pixels of the hull).

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        The landmarks in the source image.
    target : ndarray, shape (n, 2)
        Where they are in the output.
    box : (int, int, int, int)
        ``(x0, y0, x1, y1)`` of the output.

    Returns
    -------
    map_x, map_y : ndarray of float32, shape (y1 − y0, x1 − x0)
        Source coordinates (for ``cv2.remap``); −1 outside the hull.
    inside : ndarray of bool, same shape
        The pixels within the target's hull.
    """
    x0, y0, x1, y1 = box
    h, w = y1 - y0, x1 - x0
    target = np.asarray(target, float)
    tri = Delaunay(target).simplices  # (t, 3)
    index = np.full((h, w), -1.0, np.float32)
    corners = np.rint((target[tri] - [x0, y0]) * 16).astype(np.int32)  # 4 bits of sub-pixel precision
    for k, poly in enumerate(corners):
        cv2.fillConvexPoly(index, poly, float(k), lineType=cv2.LINE_8, shift=4)
    # each triangle's affine map, output (x, y, 1) → source (x, y): [D 1] A = S
    d = np.concatenate([target[tri], np.ones(tri.shape + (1,))], axis=2)  # (t, 3, 3)
    src = np.asarray(shape, float)[tri]  # (t, 3, 2)
    ok = np.abs(np.linalg.det(d)) > 1e-9
    a = np.zeros((len(tri), 3, 2))
    a[ok] = np.linalg.solve(d[ok], src[ok])
    k = index.astype(np.int32)
    k[~ok[np.maximum(k, 0)] & (k >= 0)] = -1
    inside = k >= 0
    ys, xs = np.nonzero(inside)
    ak = a[k[ys, xs]]
    px, py = xs + float(x0), ys + float(y0)
    map_x = np.full((h, w), -1.0, np.float32)
    map_y = np.full((h, w), -1.0, np.float32)
    map_x[ys, xs] = px * ak[:, 0, 0] + py * ak[:, 1, 0] + ak[:, 2, 0]
    map_y[ys, xs] = px * ak[:, 0, 1] + py * ak[:, 1, 1] + ak[:, 2, 1]
    return map_x, map_y, inside


def expression_ratio(expressive: np.ndarray, expressive_shape: np.ndarray, neutral: np.ndarray,
                     neutral_shape: np.ndarray, target: np.ndarray, box: tuple[int, int, int, int],
                     openings: list[np.ndarray] = ()) -> tuple[np.ndarray, np.ndarray]:
    """The reference's expression ratio in the output's frame, and how much of it applies per pixel.

    Parameters
    ----------
    expressive, neutral : ndarray
        The reference face showing the expression, and the same face neutral (two photos).
    expressive_shape, neutral_shape : ndarray, shape (n, 2)
        Their landmarks (the same scheme).
    target : ndarray, shape (n, 2)
        The output's shape (the synthesised target), pixels.
    box : (int, int, int, int)
        ``(x0, y0, x1, y1)`` of the output the ratio covers.
    openings : list of ndarray, each (k, 2)
        Polygons (output pixels) where the ratio does not apply, grown by twice the feather
        (:func:`feature_polygons`).

    Returns
    -------
    ratio : ndarray of float32, shape (y1 − y0, x1 − x0)
        The detail band of expressive / neutral, clipped to :data:`RATIO_RANGE` (1 where nothing changes).
    weight : ndarray of float32, same shape
        0 … 1: the face's hull feathered at its edge, 0 over the openings.
    """
    return expression_ratio_mean([(expressive, expressive_shape)], neutral, neutral_shape, target, box, openings)


def expression_ratio_mean(expressives, neutral: np.ndarray, neutral_shape: np.ndarray, target: np.ndarray,
                          box: tuple[int, int, int, int], openings: list[np.ndarray] = (),
                          weights=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`expression_ratio` of the (weighted) mean of several expressive images, each aligned by its own
    landmarks onto ``target`` first: e.g. a video's frames around one instant, so that the detail does not flicker
    with each frame's landmark noise. One pair gives :func:`expression_ratio` exactly.

    Parameters
    ----------
    expressives : sequence of (ndarray, ndarray)
        ``(image, landmarks)`` of each expressive image of the reference.
    neutral, neutral_shape, target, box, openings
        As :func:`expression_ratio`.
    weights : sequence of float, optional
        Each expressive image's weight (None: equal).

    Returns
    -------
    ratio, weight : ndarray of float32
        As :func:`expression_ratio`.
    """
    e = eyes_distance(target)
    weights = np.ones(len(expressives)) if weights is None else np.asarray(weights, float)
    if len(expressives) == 1:  # bit for bit the single pair's
        a, inside = align(expressives[0][0], expressives[0][1], target, box)
    else:
        a, inside = None, None
        for (image, shape), wk in zip(expressives, weights / weights.sum()):
            ak, inside = align(image, shape, target, box)
            a = ak * np.float32(wk) if a is None else a + ak * np.float32(wk)
    n, _ = align(neutral, neutral_shape, target, box)
    fine = max(FINE_SIGMA * e, 0.6)
    a = cv2.GaussianBlur(a, (0, 0), fine)
    n = cv2.GaussianBlur(n, (0, 0), fine)
    ratio = (a + 1.0) / (n + 1.0)
    # the detail band: the ratio over its own smooth self, normalised within the hull only
    m = inside.astype(np.float32)
    light = LIGHT_SIGMA * e
    low = cv2.GaussianBlur(ratio * m, (0, 0), light) / np.maximum(cv2.GaussianBlur(m, (0, 0), light), 1e-6)
    ratio = np.where(inside, ratio / np.maximum(low, 1e-6), 1.0).astype(np.float32)
    ratio = np.clip(ratio, *RATIO_RANGE)
    return ratio, ratio_weight(inside, openings, box, e)


def ratio_weight(inside: np.ndarray, openings, box: tuple[int, int, int, int], eyes: float) -> np.ndarray:
    """How much of a ratio image applies per pixel: the face's hull shrunk by the feather and smoothed, the
    openings cut out (grown a little) and smoothed.

    Parameters
    ----------
    inside : ndarray of bool, shape (h, w)
        The target's hull over ``box``.
    openings : list of ndarray, each (k, 2)
        Polygons (output pixels) left out (:func:`feature_polygons`).
    box : (int, int, int, int)
        ``(x0, y0, x1, y1)`` of the output ``inside`` covers.
    eyes : float
        The output's eyes' distance, pixels (the feather's scale).

    Returns
    -------
    ndarray of float32, shape (h, w)
        0 … 1.
    """
    f = max(FEATHER * eyes, 1.0)
    k = int(2 * np.ceil(f) + 1)
    weight = cv2.erode(inside.astype(np.uint8), np.ones((k, k), np.uint8)).astype(np.float32)
    holes = np.zeros_like(weight)
    for poly in openings:
        cv2.fillPoly(holes, [np.rint(np.asarray(poly) - box[:2]).astype(np.int32)], 1.0)
    holes = cv2.dilate(holes, np.ones((2 * k + 1, 2 * k + 1), np.uint8))
    return cv2.GaussianBlur(weight * (1 - holes), (0, 0), f / 2)


def apply_ratio(image: np.ndarray, ratio: np.ndarray, weight: np.ndarray, box, strength: float = 1.0) -> None:
    """Multiply ``image``'s pixels in ``box`` by ``ratio ** (strength · weight)`` in place (every channel; alpha
    untouched).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The output (uint8/uint16/float).
    ratio, weight : ndarray
        :func:`expression_ratio`.
    box : (int, int, int, int)
        Where they lie in ``image``.
    strength : float, default 1.0
        0: nothing; 1: the reference's detail as it shows it.
    """
    x0, y0, x1, y1 = box
    region = image[y0:y1, x0:x1]
    factor = np.power(ratio, strength * weight).astype(np.float32)
    f = region.astype(np.float32)
    if f.ndim == 3:
        factor = np.repeat(factor[..., None], f.shape[2], axis=2)
        if f.shape[2] == 4:
            factor[..., 3] = 1.0
    f *= factor
    if np.issubdtype(region.dtype, np.integer):
        info = np.iinfo(region.dtype)
        f = np.clip(np.rint(f), info.min, info.max)
    region[...] = f.astype(region.dtype)


def feature_polygons(target: np.ndarray, parts) -> list[np.ndarray]:
    """Where a ratio image is left out: the eyes' and mouth's openings, the lips, and — in face78 — the brows and
    the nose, whose edges two photos' landmarks never register exactly (their ratio is misregistration, not
    expression: it is the skin between them that folds).

    Parameters
    ----------
    target : ndarray, shape (n, 2)
        The output's shape.
    parts : FaceParts
        Its scheme's parts.

    Returns
    -------
    list of ndarray, each (k, 2)
        Polygons, output pixels.
    """
    out = []
    if parts.outer_lips is not None:
        out.append(target[list(parts.outer_lips.polygon)])
    for eye in parts.eyes:
        out.append(target[list(eye.lids.polygon)])
    if len(target) == 78:  # face78: brows (upper edge and lower), nose (bridge and base)
        out.append(target[[17, 18, 19, 20, 21, 75, 74]])
        out.append(target[[22, 23, 24, 25, 26, 77, 76]])
        out.append(target[[27, 31, 32, 33, 34, 35]])
    return out


def face_box(target: np.ndarray, image_shape: tuple) -> tuple[int, int, int, int]:
    """The box a ratio image covers on an output: its face's landmarks' bounds, within the image.

    Parameters
    ----------
    target : ndarray, shape (n, 2)
        The output's face landmarks (pixels).
    image_shape : tuple
        The output's ``shape`` (height, width, …).

    Returns
    -------
    tuple of int
        ``(x0, y0, x1, y1)``.
    """
    h, w = image_shape[:2]
    lo = np.clip(np.floor(np.asarray(target).min(axis=0)).astype(int), 0, [w - 1, h - 1])
    hi = np.clip(np.ceil(np.asarray(target).max(axis=0)).astype(int) + 1, lo + 1, [w, h])
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def transfer(result, expressive: np.ndarray, expressive_shape: np.ndarray, neutral: np.ndarray,
             neutral_shape: np.ndarray, parts, strength: float = 1.0) -> None:
    """Carry a reference's expression detail onto a synthesis ``result`` in place (its ``image``, at its applied
    ``target_shape``), over the face's hull, outside the eyes' and mouth's openings, within the warp's box.

    Parameters
    ----------
    result : SynthesisResult
        A whole-photo render.
    expressive, neutral : ndarray
        The reference showing the expression, and neutral.
    expressive_shape, neutral_shape : ndarray, shape (n, 2)
        Their landmarks, in the result's scheme.
    parts : FaceParts
        The scheme's parts (the openings).
    strength : float, default 1.0
        The copy's strength (0: nothing changes).
    """
    if strength <= 0:
        return
    target = np.asarray(result.target_shape, float)
    box = face_box(target, result.image.shape)
    ratio, weight = expression_ratio(expressive, expressive_shape, neutral, neutral_shape, target, box,
                                     feature_polygons(target, parts))
    apply_ratio(result.image, ratio, weight, box, strength)
