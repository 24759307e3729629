"""Expression detail on the skin that a warp cannot produce: the folds and creases the expression's geometry
compresses into the skin, shaded into the warped photo's own pixels.

Where the expression compresses the skin across a line where faces fold, the fold deepens: the nasolabial fold as
the mouth corners and the upper lip rise towards the nose (happy, disgust), the vertical furrows between the brows as
they draw together (angry), lines across the forehead as the brows lift (surprise, fear; the middle ones only when
only the inner brows lift, sad), the crease at the root of the nose and the wrinkles across its sides as its root
comes down and the upper lip rises (angry, disgust), the shadow under a brow as it closes on the eye (angry). Each
fold is a path placed by the *applied* target's landmarks (so it moves with the warp); its depth along the path is
the skin's compression across it, measured as the warp's strain between the landmarks that span it (source distance
over target distance, minus 1: the warp interpolates the landmarks, so the strain between them is the warp's, and
the same in a preview and in the export). Stretched or unmoved skin gets no fold. No fold is drawn where this face
has no skin to fold: paths stay between the landmarks of the skin they cross, and the shade is confined to the
warp's support (nothing outside the face changes). Where the expression instead *stretches* the skin across a
nasolabial fold, a brow furrow or the forehead's lines (a smiling photo made sad, a frowning one surprised), the fold
the photo itself shows there is smoothed: its darkness against its surroundings lifted, its finer grain kept.

A fold is a shadow in the photo's own light: it takes a share of the local skin's luma from every channel alike
(only the luma changes; the chroma stays, so the fold reads as deeper skin, not as a grey line), the grain, pores and
noise staying on top at their own amplitude — no line is painted over the skin. Its profile is a crease's: a sharp
bottom in soft walls. The bulge beside a fold (the cheek over the nasolabial fold) catches a little light, more on
the side the photo's light comes from (:func:`light_direction`). Everything scales with the strain, hence with the
expression's strength (strength 0 moves nothing and changes nothing), and with ``detail`` (0 turns it off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from engine.errors import MienError

#: Largest ``detail`` accepted (the folds' depth scales with it).
MAX_DETAIL = 3.0
#: Darkening per unit of compression at ``detail`` 1, per fold kind (by eye on Biden and helen-train faces).
GAIN = {"nasolabial": 1.2, "glabella": 0.75, "forehead": 2.0, "nose_root": 1.0, "nose": 0.8, "brow_shadow": 0.5}
#: The deepest shade a fold may reach (share of the skin's light taken).
MAX_SHADE = 0.3
#: The upper lip's rise towards the nose (its compression) that deepens no fold (most expressions lift it a little).
LIP_RISE_FREE = 0.15
#: The forehead's height over the eyes' width: how much skin a brow's lift compresses.
FOREHEAD = 0.9
#: Compression below this is no fold (the rounding of a warp that barely moves).
MIN_COMPRESSION = 0.01
#: A fold darkens by a share of the skin's light around it, but by no more than this × the pixel's own (a dark hair
#: or a mole in a fold keeps its detail, a pore is not blacked out).
LOCAL_CAP = 1.25
#: Light the bulge beside a fold catches, over the fold's own shade.
BULGE = 0.35
#: Share of a crease's depth in its narrow bottom (CREASE_WIDTH of its width), the rest in its soft walls: a fold's
#: bottom is sharp, a band of even shade reads as painted. Folds of the SOFT kinds are a shadow only.
CREASE = 0.4
CREASE_WIDTH = 0.45
SOFT = frozenset({"brow_shadow"})
#: A crease no sharper than this (px): a photo resolves no finer fold, a sharper one reads as a pen line.
CREASE_MIN_PX = 0.9
#: A bulge's light per unit of the photo's light gradient towards it (relative luma per eye width), and the most it
#: may gain or lose.
LIGHT_GAIN = 2.5
MAX_LIGHT = 0.7
#: Share of a fold the photo shows smoothed away per unit of stretch across it, at ``detail`` 1, and at most.
RELAX_GAIN = 5.0
MAX_RELAX = 0.8


def check_detail(detail: float) -> float:
    """``detail`` checked: a finite number from 0 to :data:`MAX_DETAIL`.

    Parameters
    ----------
    detail : float
        The skin detail's strength (0: off, 1: as measured).

    Returns
    -------
    float
        The value.

    Raises
    ------
    MienError
        Not a number in range.
    """
    try:
        d = float(detail)
    except (TypeError, ValueError):
        raise MienError(f"--detail {detail!r}: expected a number from 0 to {MAX_DETAIL:g}") from None
    if not (np.isfinite(d) and 0.0 <= d <= MAX_DETAIL):
        raise MienError(f"--detail {detail!r}: expected a number from 0 to {MAX_DETAIL:g}")
    return d


@dataclass(frozen=True)
class Fold:
    """One fold to shade: a path in output pixels, the shade along it, its width, and the side its bulge is on."""

    kind: str
    path: np.ndarray  # (k, 2) output pixels
    shade: np.ndarray  # (k,) 0 … MAX_SHADE along the path
    width: float  # Gaussian sigma of the groove, px
    bulge: np.ndarray | None = None  # (2,) unit direction of the bulge beside the fold, or None
    relax: np.ndarray | None = None  # (k,) 0 … MAX_RELAX: how much of the photo's own fold here is smoothed away
    lit: float = 1.0  # the bulge's light over BULGE's: more on the side the photo's light comes from


def _compression(src: np.ndarray, tgt: np.ndarray, a, b) -> float:
    """Source distance over target distance between two points (or point means) minus 1: > 0 where the warp
    compresses the skin between them."""
    def at(shape, i):
        return shape[list(i)].mean(axis=0) if isinstance(i, (tuple, list)) else shape[i]

    (sx, sy), (tx, ty) = at(src, a) - at(src, b), at(tgt, a) - at(tgt, b)
    dt = math.hypot(tx, ty)
    return math.hypot(sx, sy) / dt - 1.0 if dt > 1e-6 else 0.0


def _depth(kind: str, compression, detail: float) -> np.ndarray:
    c = np.maximum(np.asarray(compression, float) - MIN_COMPRESSION, 0.0)
    return np.minimum(GAIN[kind] * detail * c, MAX_SHADE)


def _relax(stretch, detail: float) -> np.ndarray:
    """How much of a fold the photo shows is smoothed away where the expression stretches the skin across it."""
    st = np.maximum(np.asarray(stretch, float) - MIN_COMPRESSION, 0.0)
    return np.minimum(RELAX_GAIN * detail * st, MAX_RELAX)


@lru_cache(maxsize=None)
def _ramp(n: int) -> np.ndarray:
    """(n, 1) evenly spaced 0 … 1 (read-only, shared)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    t.flags.writeable = False
    return t


@lru_cache(maxsize=None)
def _profile(n: int, a: float, b: float, power: float = 1.0) -> np.ndarray:
    """(n,) ``sin(π t) ** power`` for t evenly from ``a`` to ``b``: a fold's depth along it, fading at its ends
    (read-only, shared)."""
    p = np.sin(np.linspace(a, b, n) * np.pi) ** power
    p.flags.writeable = False
    return p


def _curve(points: np.ndarray, n: int = 24) -> np.ndarray:
    """A quadratic Bézier through three control points (start, pull, end), ``n`` samples."""
    t = _ramp(n)
    p0, p1, p2 = points
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2


def folds(source: np.ndarray, target: np.ndarray, detail: float = 1.0, light=None) -> list[Fold]:
    """The folds an expression compresses into the skin, from the photo's landmarks to the applied target's.

    Parameters
    ----------
    source : ndarray, shape (78, 2)
        The photo's landmarks (face78 scheme), pixels of the frame drawn in.
    target : ndarray, shape (78, 2)
        The applied target, same frame.
    detail : float, default 1.0
        Scales every fold's depth.
    light : ndarray, shape (2,), optional
        The photo's light (:func:`light_direction`): a bulge on the side it comes from catches more of it, one on
        the far side less; None: as if from straight ahead.

    Returns
    -------
    list of Fold
        The folds deep enough to show (none for a shape of another scheme, for ``detail`` 0, or when nothing
        compresses).
    """
    s, t = np.asarray(source, float), np.asarray(target, float)
    if s.shape != (78, 2) or t.shape != (78, 2) or detail <= 0:
        return []
    right, down = t[45] - t[36], None
    e = float(np.linalg.norm(right))  # the eyes' outer corners apart: the face's scale
    if e < 8:
        return []
    right = right / e
    down = np.array([-right[1], right[0]])
    out: list[Fold] = []

    def along(v, n):  # the value along a path of n points: a copy (a scalar repeated)
        v = np.asarray(v, float)
        return v.copy() if v.shape == (n,) else np.broadcast_to(v, (n,)).copy()

    def add(kind, path, shade, width, bulge=None, relax=0.0):
        # A fold too faint to show is left out before its path is placed (``path``: the points, or a callable
        # placing them): its shade and relax along the path are already known.
        if not (np.max(shade) > 0.004 or np.max(relax) > 0.02):
            return
        path = np.asarray(path() if callable(path) else path, float)
        shade, relax = along(shade, len(path)), along(relax, len(path))
        lit = 1.0
        if bulge is not None and light is not None:
            lit = float(np.clip(1.0 + LIGHT_GAIN * float(np.dot(bulge, light)), 1 - MAX_LIGHT, 1 + MAX_LIGHT))
        out.append(Fold(kind, path, shade, width, bulge, relax, lit))

    # Nasolabial folds: from above and beside the nose wing, bowing out round the mouth corner to beside and below
    # it. The cheek bunches against them as the corner rises towards the wing (happy) or the upper lip rises
    # towards the nose (happy, disgust; the lip's short span rises a little in most expressions: only beyond
    # LIP_RISE_FREE does it count).
    lip_rise = max(_compression(s, t, 33, 51) - LIP_RISE_FREE, 0.0)
    for wing, corner, sign in ((31, 48, -1.0), (35, 54, 1.0)):
        span = _compression(s, t, wing, corner)
        c = max(span, 0.0) + 0.5 * lip_rise
        depth = float(_depth("nasolabial", c, detail))
        out_dir = sign * right
        start = t[wing] + 0.07 * e * out_dir - 0.05 * e * down
        end = t[corner] + 0.09 * e * out_dir + 0.10 * e * down
        pull = 0.5 * (start + end) + 0.07 * e * out_dir
        path = _curve(np.array([start, pull, end]))
        profile = _profile(len(path), 0.12, 0.92, 0.7)  # deepest in its middle, fading out
        add("nasolabial", path, depth * profile, 0.028 * e, out_dir, _relax(-span, detail) * profile)

    # The furrows between the brows: a short, near-vertical line beside each inner brow head, as they draw
    # together (its top a little further out than its foot).
    c = _compression(s, t, 21, 22)
    depth = float(_depth("glabella", c, detail))
    mid = 0.5 * (t[21] + t[22])
    gap = float(np.linalg.norm(t[22] - t[21]))
    for side in (-1.0, 1.0):
        foot = mid + side * 0.28 * gap * right + 0.06 * e * down
        top = foot + side * 0.03 * e * right - 0.24 * e * down
        path = lambda foot=foot, top=top, side=side: _curve(  # noqa: E731
            np.array([foot, 0.5 * (foot + top) + 0.01 * side * e * right, top]), 12)
        profile = _profile(12, 0.1, 0.9, 0.7)
        add("glabella", path, depth * profile, 0.026 * e, side * right, _relax(-c, detail) * profile)

    # The crease across the root of the nose as the brows come down towards it.
    c = _compression(s, t, (21, 22), 30)
    depth = float(_depth("nose_root", c, detail))
    root = 0.5 * (t[27] + t[28])
    path = lambda: _curve(np.array([root - 0.08 * e * right, root - 0.015 * e * down, root + 0.08 * e * right]),  # noqa: E731
                          12)
    add("nose_root", path, depth * _profile(12, 0.1, 0.9), 0.016 * e, -down)

    # Wrinkles across the sides of the nose as its root is pulled down and the upper lip up (disgust).
    c = _compression(s, t, (21, 22), 30) + 0.3 * lip_rise
    depth = float(_depth("nose", c, detail))
    for side in (-1.0, 1.0):
        slant = _unit(side * right + 0.5 * down)
        for k, f in enumerate((0.35, 0.65)):
            def path(f=f, side=side, slant=slant):
                centre = t[28] + f * (t[29] - t[28]) + side * 0.085 * e * right
                return _curve(np.array([centre - 0.055 * e * slant, centre - 0.012 * e * down,
                                        centre + 0.055 * e * slant]), 10)
            add("nose", path, depth * (1.0 - 0.25 * k) * _profile(10, 0.1, 0.9), 0.012 * e, -down)

    # The skin between brow and upper lid bunches as the brow comes down towards the eye: its shadow deepens
    # under the brow, each point as the brow above it closes on the lid (angry, disgust).
    for brow_i, lid_i in (((17, 18, 19, 20, 21), (36, 37, 70, 38, 39)), ((22, 23, 24, 25, 26), (42, 43, 72, 44, 45))):
        c = np.array([_compression(s, t, b, lid) for b, lid in zip(brow_i, lid_i)])
        sh = np.interp(_steps(14), _steps(5), _depth("brow_shadow", c, detail))
        dense = lambda brow_i=brow_i, lid_i=lid_i: _resample(  # noqa: E731
            t[list(brow_i)] + 0.4 * (t[list(lid_i)] - t[list(brow_i)]), 14)
        add("brow_shadow", dense, sh * _profile(14, 0.1, 0.9, 0.5), 0.06 * e)

    # Lines across the forehead as the brows lift: following the brows' arch, each point as deep as the brow below
    # it lifts (against the nose's root) over the forehead's height (the hairline stays).
    brow = np.vstack([t[17:22], t[22:27]])
    # each brow point's height above the nose's root in eye widths (a face that only scales or moves lifts none)
    e_s = float(np.linalg.norm(s[45] - s[36]))
    lift = (((t[27] - t[17:27]) @ down) / e - ((s[27] - s[17:27]) @ down) / max(e_s, 1e-9)) / FOREHEAD
    for k, height in enumerate((0.22, 0.38, 0.54)):
        path = brow - (height * e) * down
        path = path[1:-1] if k == 2 else path  # the top line is shorter
        c = lift[1:-1] if k == 2 else lift
        shade = _depth("forehead", c, detail) * (1.0 - 0.18 * k)
        relax = _relax(-c, detail)
        for half in (slice(0, len(path) // 2), slice(len(path) // 2, len(path))):  # one line over each brow
            p, sh, rl = path[half], shade[half], relax[half]
            dense = lambda p=p: _resample(p, 16)  # noqa: E731
            u, v = _steps(16), _steps(len(sh))
            profile = _profile(16, 0.12, 0.88, 0.5)
            add("forehead", dense, np.interp(u, v, sh) * profile, 0.013 * e, -down, np.interp(u, v, rl) * profile)
    return out


def light_direction(image: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Where the photo's light comes from across the face: the gradient of its skin's luma (a plane fitted to the
    smoothed luma at the forehead, the cheeks, beside the nose and the chin), relative to its mean, per eye width.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo.
    shape : ndarray, shape (78, 2)
        Its face's landmarks (face78).

    Returns
    -------
    ndarray, shape (2,)
        Image (x, y) direction towards the light, its length how strongly the light falls off across the face
        (0 for a face lit evenly, a shape of another scheme or a face too small); at most 1.
    """
    s = np.asarray(shape, float)
    if s.shape != (78, 2):
        return np.zeros(2)
    right = s[45] - s[36]
    e = float(np.hypot(*right))
    if e < 8:
        return np.zeros(2)
    right = right / e
    down = np.array([-right[1], right[0]])
    brow = 0.5 * (s[19] + s[24])
    pts = np.array([brow - 0.3 * e * down, s[19] - 0.25 * e * down, s[24] - 0.25 * e * down,
                    0.5 * (s[2] + s[31]), 0.5 * (s[14] + s[35]), 0.5 * (s[3] + s[48]), 0.5 * (s[13] + s[54]),
                    s[8] - 0.15 * e * down])
    h, w = image.shape[:2]
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    if inside.sum() < 5:
        return np.zeros(2)
    pts = pts[inside]
    # each point's luma averaged over a patch of a tenth of the eye width (on a copy shrunk to that scale)
    k = max(1, int(0.05 * e))
    lo = np.floor(pts.min(axis=0) - 0.1 * e).astype(int).clip(0)
    hi = np.minimum(np.ceil(pts.max(axis=0) + 0.1 * e).astype(int) + 1, [w, h])
    crop = _luma(image[lo[1]:hi[1], lo[0]:hi[0]])
    small = cv2.resize(crop, (max(1, crop.shape[1] // k), max(1, crop.shape[0] // k)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), max(0.06 * e / k, 0.5))
    q = np.clip(np.rint((pts - lo + 0.5) / k - 0.5).astype(int), 0, [small.shape[1] - 1, small.shape[0] - 1])
    y = small[q[:, 1], q[:, 0]].astype(np.float64)
    if y.mean() <= 0:
        return np.zeros(2)
    centre = pts.mean(axis=0)
    uv = np.column_stack([(pts - centre) @ right, (pts - centre) @ down]) / e
    coef = np.linalg.lstsq(np.column_stack([np.ones(len(uv)), uv]), y, rcond=None)[0]
    g = (coef[1] * right + coef[2] * down) / y.mean()
    n = float(np.hypot(*g))
    return g / n if n > 1.0 else g


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


def _resample(path: np.ndarray, n: int) -> np.ndarray:
    seg = path[1:] - path[:-1]
    d = np.empty(len(path))
    d[0] = 0.0
    np.cumsum(np.sqrt(np.add.reduce(seg * seg, axis=1)), out=d[1:])  # np.linalg.norm's own steps, fewer calls
    if d[-1] < 1e-9:
        return np.repeat(path[:1], n, axis=0)
    q = np.linspace(0.0, d[-1], n)
    out = np.empty((n, 2))
    out[:, 0] = np.interp(q, d, path[:, 0])
    out[:, 1] = np.interp(q, d, path[:, 1])
    return out


@lru_cache(maxsize=None)
def _steps(n: int) -> np.ndarray:
    """(n,) evenly spaced 0 … 1 (read-only, shared)."""
    t = np.linspace(0.0, 1.0, n)
    t.flags.writeable = False
    return t


#: Samples per pixel of path length when a path is splatted onto the pixel grid (bilinear: its mass per unit length
#: is the path's value, whatever its direction).
SPLAT_STEP = 0.5


def _splat(canvases: list[np.ndarray], origins: list, cells: list[int], paths: list[list[np.ndarray]],
           values: list[list[np.ndarray]]) -> None:
    """Add each path's values into its canvas as a line of that mass per unit length, all canvases in one pass:
    sampled every :data:`SPLAT_STEP` cells along each segment, its value interpolated, spread bilinearly.
    Canvas i's cells are ``cells[i]`` px wide, its cell (0, 0) centred on pixel ``origins[i] + (k − 1)/2`` (the
    value is the mass per cell of length)."""
    flat_paths = [q for ps in paths for q in ps]
    lengths = np.array([len(q) for q in flat_paths])
    ends = np.cumsum(lengths)
    first = np.ones(int(ends[-1]), bool)  # every point but a path's last starts a segment
    first[ends - 1] = False
    pts, vals = np.vstack(flat_paths), np.concatenate([v for vs in values for v in vs])
    g = np.repeat(np.repeat(np.arange(len(canvases)), [len(ps) for ps in paths]), lengths - 1)
    k = np.asarray(cells, float)[g]
    o = np.array([np.asarray(lo, float) for lo in origins])[g] + 0.5 * (k[:, None] - 1)
    start_of = np.flatnonzero(first)
    p = (pts[start_of] - o) / k[:, None]
    seg = (pts[start_of + 1] - pts[start_of]) / k[:, None]
    v0 = vals[start_of]
    dv = vals[start_of + 1] - v0
    length = np.hypot(seg[:, 0], seg[:, 1])
    n = np.maximum(np.ceil(length / SPLAT_STEP), 1).astype(np.int64)
    idx = np.repeat(np.arange(len(n)), n)
    t = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 0.5) / n[idx]
    x = p[idx, 0] + t * seg[idx, 0]
    y = p[idx, 1] + t * seg[idx, 1]
    mass = (v0[idx] + t * dv[idx]) * (length / n)[idx]
    shapes = np.array([c.shape for c in canvases])
    start = np.r_[0, np.cumsum(shapes[:, 0] * shapes[:, 1])]
    gi = g[idx]
    h, w = shapes[gi, 0], shapes[gi, 1]
    ix, iy = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - ix, y - iy
    ok = (ix >= 0) & (iy >= 0) & (ix + 1 < w) & (iy + 1 < h)
    ix, iy, fx, fy, mass, w, gi = ix[ok], iy[ok], fx[ok], fy[ok], mass[ok], w[ok], gi[ok]
    flat = start[gi] + iy * w + ix
    at = np.concatenate([flat, flat + 1, flat + w, flat + w + 1])
    weight = np.concatenate([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]) * np.tile(mass, 4)
    total = np.bincount(at, weight, minlength=int(start[-1])).astype(np.float32)
    for i, c in enumerate(canvases):
        c += total[start[i]:start[i + 1]].reshape(c.shape)


def _passes(fold_list: list[Fold], relax: bool) -> dict[float, tuple[list, list, float]]:
    """The lines to blur, grouped by their blur's sigma: {sigma: (paths, values, sign × amount)}."""
    groups: dict = {}
    for f in fold_list:
        values = f.relax if relax else f.shade
        if values is None or values.max() <= 0:
            continue
        if relax:
            entries = ((f.path, 1.5 * f.width, 1.0),)
        else:
            # a crease: its narrow bottom and the groove's soft walls (a shadow under a brow: the walls alone),
            # then the bulge beside it catching light
            groove = ((f.path, f.width, 1.0),) if f.kind in SOFT else (
                (f.path, f.width, 1.0 - CREASE), (f.path, max(CREASE_WIDTH * f.width, CREASE_MIN_PX), CREASE))
            entries = groove + (
                ((f.path + 2.2 * f.width * f.bulge, 2.2 * f.width, -BULGE),) if f.bulge is not None else ())
        for path, sigma, amount in entries:
            key = (round(max(sigma, 0.5), 6), amount)
            g = groups.setdefault(key, ([], []))
            g[0].append(path)
            g[1].append(np.asarray(values, np.float64) * (f.lit if amount < 0 else 1.0))
    return groups


#: A Gaussian wider than this (px) is taken on cells of an integer k px (σ / BLUR_RATIO cells of it), then
#: interpolated back: within 2 % of a line's peak of the full-resolution blur, a twentieth of its cost at 40 px.
BLUR_FULL_PX = 4.0
BLUR_RATIO = 4.0


def shade_map(fold_list: list[Fold], box: tuple[int, int, int, int], *, relax: bool = False) -> np.ndarray:
    """The shade (0 = untouched, > 0 darker, < 0 lighter) the folds cast over an image ``box`` (x0, y0, x1, y1).

    Each fold's path is a line of its shade per unit length, spread as a Gaussian groove of its width (peak: the
    shade), beside it its bulge's light; the folds of one width share one canvas and one blur.

    Parameters
    ----------
    fold_list : list of Fold
        :func:`folds`.
    box : (int, int, int, int)
        Pixels ``x0 ≤ x < x1``, ``y0 ≤ y < y1`` of the output.
    relax : bool, default False
        Instead, how much of the photo's own folds is smoothed away (each fold's ``relax`` along its path, spread
        over 1.5 widths, no bulge).

    Returns
    -------
    ndarray of float32, shape (y1 − y0, x1 − x0)
        The shade.
    """
    x0, y0, x1, y1 = box
    out = np.zeros((max(y1 - y0, 0), max(x1 - x0, 0)), np.float32)
    if out.size == 0:
        return out
    jobs = []
    for (sigma, amount), (paths, values) in _passes(fold_list, relax).items():
        pts = np.vstack(paths)
        r = int(np.ceil(3 * sigma)) + 2
        lo = np.floor(pts.min(axis=0)).astype(int) - r
        hi = np.ceil(pts.max(axis=0)).astype(int) + r + 1
        if min(hi[0], x1) <= max(lo[0], x0) or min(hi[1], y1) <= max(lo[1], y0):
            continue
        # A wide groove on cells of k px (the bilinear splat and the bilinear way back up each add a tent's k²/6 to
        # the variance), interpolated back.
        k = int(sigma // BLUR_RATIO) if sigma > BLUR_FULL_PX else 1
        k = k if k >= 2 else 1
        cells = (-(-(hi - lo) // k) + (1 if k > 1 else 0)).astype(int)
        jobs.append((sigma, amount, lo, hi, k, np.zeros((cells[1], cells[0]), np.float32), paths, values))
    if not jobs:
        return out
    _splat([j[5] for j in jobs], [j[2] for j in jobs], [j[4] for j in jobs], [j[6] for j in jobs],
           [j[7] for j in jobs])
    for sigma, amount, lo, hi, k, canvas, _, _ in jobs:
        # The paths' lines, then spread as grooves of the width: a Gaussian-blurred line of unit mass per length
        # peaks at 1/(sqrt(2π) sigma), so that is undone to keep the depth.
        sk = sigma if k == 1 else np.sqrt((sigma / k) ** 2 - 1.0 / 3.0)
        canvas = cv2.GaussianBlur(canvas, (0, 0), sk) * np.float32(amount * np.sqrt(2 * np.pi) * sk)
        if k > 1:
            canvas = cv2.resize(canvas, (canvas.shape[1] * k, canvas.shape[0] * k), interpolation=cv2.INTER_LINEAR)
        a0, b0, a1, b1 = max(lo[0], x0), max(lo[1], y0), min(hi[0], x1), min(hi[1], y1)
        out[b0 - y0:b1 - y0, a0 - x0:a1 - x0] += canvas[b0 - lo[1]:b1 - lo[1], a0 - lo[0]:a1 - lo[0]]
    return out


def _support_keep(support, box: tuple[int, int, int, int], touched: np.ndarray) -> np.ndarray | None:
    """The share of the shade kept at each ``touched`` pixel of ``box``: 1 within the support's core, down to 0 over
    its margin (None: all kept). The support's distance is evaluated only at touched pixels that may lie past the
    core: those outside its hull rasterised and eroded by what the distance's smoothing may add to it."""
    corners = np.array([[box[0], box[1]], [box[2], box[1]], [box[0], box[3]], [box[2], box[3]]], np.float64)
    if support is None or support.distance(corners).max() <= support.core:
        return None  # the core is convex: a box whose corners lie within it lies within it
    from engine.warping.face_warp import SOFT_EDGE

    h, w = touched.shape
    inside = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(inside, np.rint((support.hull - box[:2]) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    # within the hull the plain distance is ≤ 0 (≤ 1 px as rasterised); the smooth one adds at most `spread`
    spread = SOFT_EDGE * support.margin * np.log(max(len(support.hull), 1))
    erode = int(np.ceil(spread + 2.0 - support.core))
    if erode > 0:
        inside = cv2.erode(inside, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8))
    ys, xs = np.nonzero(touched & (inside == 0))
    keep = np.ones((h, w), np.float32)
    if len(ys):
        d = support.distance(np.column_stack([xs + box[0], ys + box[1]]).astype(np.float64))
        keep[ys, xs] = np.clip((support.core + support.margin - d) / max(support.margin, 1e-6), 0.0, 1.0)
    return keep


def apply_detail(image: np.ndarray, fold_list: list[Fold], origin=(0, 0), support=None) -> None:
    """Shade the folds into ``image`` (a warped skin, or a crop of one at ``origin``) in place: ``shade`` × the local
    skin's luma taken from every colour channel alike (the luma changes, the chroma and the grain stay; alpha
    untouched); where a fold relaxes, the photo's own fold there lifted towards its surroundings; only within the
    warp's ``support``.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The skin, any dtype cv2 handles (uint8/uint16/float).
    fold_list : list of Fold
        :func:`folds`, in the frame ``image`` is a crop of.
    origin : (int, int)
        Where ``image`` sits in that frame.
    support : Support, optional
        The warp's support (:class:`engine.warping.face_warp.Support`): the shade fades out over its margin, and no
        pixel beyond it changes.
    """
    if not fold_list:
        return
    h, w = image.shape[:2]
    ox, oy = int(origin[0]), int(origin[1])
    # what any fold's canvas may reach: its groove 3 widths (a relaxing one 4.5), its bulge 2.2 out and 6.6 more
    lo = np.array([ox + w, oy + h])
    hi = np.array([ox, oy])
    for f in fold_list:
        r = int(np.ceil((8.8 if f.bulge is not None else 4.5) * max(f.width, 0.5))) + 3
        lo = np.minimum(lo, np.floor(f.path.min(axis=0)).astype(int) - r)
        hi = np.maximum(hi, np.ceil(f.path.max(axis=0)).astype(int) + r + 1)
    lo, hi = np.maximum(lo, [ox, oy]), np.minimum(hi, [ox + w, oy + h])
    if (hi <= lo).any():
        return
    box = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
    shade = shade_map(fold_list, box)
    relaxing = [f for f in fold_list if f.relax is not None and f.relax.max() > 0]
    relax = shade_map(relaxing, box, relax=True) if relaxing else None
    # a shade this faint changes no pixel (a quarter of the image's last level): the Gaussians' tails are dropped
    eps = 0.25 / float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else 1e-7
    touched = np.abs(shade) > eps
    if relax is not None:
        touched |= relax > eps
    rows, cols = np.flatnonzero(touched.any(axis=1)), np.flatnonzero(touched.any(axis=0))
    if not len(rows):
        return
    # from here on only the touched pixels' box
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    sub = touched[r0:r1, c0:c1]
    keep = _support_keep(support, (box[0] + c0, box[1] + r0, box[0] + c1, box[1] + r1), sub)
    sh = np.where(sub, shade[r0:r1, c0:c1], np.float32(0))
    rl = np.where(sub, relax[r0:r1, c0:c1], np.float32(0)) if relax is not None else None
    if keep is not None:
        sh *= keep
        if rl is not None:
            rl *= keep
    tx0, ty0, tx1, ty1 = box[0] + c0 - ox, box[1] + r0 - oy, box[0] + c1 - ox, box[1] + r1 - oy
    region = image[ty0:ty1, tx0:tx1]
    # The photo's own light at each pixel: its luma, and the skin's around it (the grain averaged away; no more than
    # a little over the pixel's own, so that a dark hair in a fold is not blacked out).
    unit = float(np.iinfo(image.dtype).max) if np.issubdtype(image.dtype, np.integer) else 1.0
    widths = [f.width for f in fold_list]
    relaxed = [f.width for f in relaxing]
    sl = max(0.5 * min(widths), 0.7)
    sf = max(0.5 * min(relaxed), 0.5) if relaxed else sl
    g = int(np.ceil(4 * max(sl, sf))) + 1  # the fine blurs' reach around the touched box, within the image
    e0, f0, e1, f1 = max(ty0 - g, 0), max(tx0 - g, 0), min(ty1 + g, h), min(tx1 + g, w)
    grown = _luma(image[e0:e1, f0:f1])
    inner = (slice(ty0 - e0, ty1 - e0), slice(tx0 - f0, tx1 - f0))
    local = np.minimum(cv2.GaussianBlur(grown, (0, 0), sl)[inner], LOCAL_CAP * grown[inner])
    # A fold's shade takes that share of the local skin's light, the same amount from every channel: only the
    # luma changes (the chroma stays, so the shadow reads as deeper skin, not grey); a bulge's light adds it.
    delta = -sh * local
    if rl is not None and rl.max() > 0:
        # Where the skin stretches across a fold the photo shows, the fold's own darkness (its luma against its
        # surroundings, fine over coarse) is lifted by that share; the grain finer than the fold stays.
        fine = cv2.GaussianBlur(grown, (0, 0), sf)[inner]
        coarse = _coarse_luma(image, (tx0, ty0, tx1, ty1), 6.0 * max(relaxed))
        eps = unit / 255.0
        dark = np.clip((fine + eps) / (coarse + eps), 0.5, 1.0)
        delta += fine * (np.power(dark, -rl) - 1.0)
    _add_luma(region, delta, unit)


def _coarse_luma(image: np.ndarray, box: tuple[int, int, int, int], sigma: float) -> np.ndarray:
    """The image's luma blurred by a Gaussian of ``sigma`` px over ``box`` (x0, y0, x1, y1), from the image around it
    within the blur's reach: a wide blur taken on the image area-averaged by k (σ / BLUR_RATIO cells of it, the box
    and the bilinear way back up allowed for), interpolated back."""
    x0, y0, x1, y1 = box
    h, w = image.shape[:2]
    g = int(np.ceil(3 * sigma)) + 1
    k = int(sigma // BLUR_RATIO) if sigma > BLUR_FULL_PX else 1
    if k < 2:
        a0, b0 = max(x0 - g, 0), max(y0 - g, 0)
        around = _luma(image[b0:min(y1 + g, h), a0:min(x1 + g, w)])
        return cv2.GaussianBlur(around, (0, 0), sigma)[y0 - b0:y1 - b0, x0 - a0:x1 - a0]
    # cells of k px aligned on the box's corner, as many as the reach needs on each side and the image holds
    a0, b0 = x0 - min(-(-g // k), x0 // k) * k, y0 - min(-(-g // k), y0 // k) * k
    a1, b1 = a0 + ((min(x1 + g, w) - a0) // k) * k, b0 + ((min(y1 + g, h) - b0) // k) * k
    crop = image[b0:b1, a0:a1]
    small = _luma(cv2.resize(crop, ((a1 - a0) // k, (b1 - b0) // k), interpolation=cv2.INTER_AREA))
    small = cv2.GaussianBlur(small, (0, 0), np.sqrt(max((sigma / k) ** 2 - 1.0 / 12.0 - 1.0 / 6.0, 0.25)))
    up = cv2.resize(small, ((a1 - a0), (b1 - b0)), interpolation=cv2.INTER_LINEAR)
    out = up[y0 - b0:y1 - b0, x0 - a0:x1 - a0]
    if out.shape != (y1 - y0, x1 - x0):  # the box's far edge beyond the last whole cell: held at the edge
        out = cv2.copyMakeBorder(out, 0, y1 - y0 - out.shape[0], 0, x1 - x0 - out.shape[1], cv2.BORDER_REPLICATE)
    return out


def _luma(image: np.ndarray) -> np.ndarray:
    """float32 (H, W): the luma (Rec. 601) of a BGR(A) image, the image itself if grey (its first channel if grey
    with alpha)."""
    if image.ndim == 2:
        return image.astype(np.float32)
    if image.shape[2] < 3:
        return image[..., 0].astype(np.float32)
    if image.dtype in (np.uint8, np.uint16, np.float32):  # cv2's own (Rec. 601), to the image's last level
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        return cv2.cvtColor(image, code).astype(np.float32)
    return cv2.transform(image[..., :3].astype(np.float32), np.array([[0.114, 0.587, 0.299]], np.float32))


def _add_luma(region: np.ndarray, delta: np.ndarray, unit: float) -> None:
    """Add ``delta`` (H, W) to every colour channel of ``region`` in place (not to alpha), rounded and saturated to
    its dtype (floats kept within 0 … ``unit`` where they were)."""
    c = 1 if region.ndim == 2 else region.shape[2]
    colours = 1 if c < 3 else 3
    planes = [delta] * colours + ([np.zeros_like(delta)] * (c - colours) if c > colours else [])
    d = planes[0] if c == 1 else cv2.merge(planes)
    if np.issubdtype(region.dtype, np.integer) and region.dtype.itemsize <= 2:
        depth = {np.dtype(np.uint8): cv2.CV_8U, np.dtype(np.uint16): cv2.CV_16U, np.dtype(np.int16): cv2.CV_16S,
                 np.dtype(np.int8): cv2.CV_8S}[region.dtype]
        region[...] = cv2.add(region, d, dtype=depth).reshape(region.shape)
    else:
        out = region.astype(np.float64) + d.reshape(region.shape)
        if np.issubdtype(region.dtype, np.integer):
            info = np.iinfo(region.dtype)
            out = np.clip(np.rint(out), info.min, info.max)
        else:
            out = np.maximum(out, 0.0)
        region[...] = out.astype(region.dtype)
