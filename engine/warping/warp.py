"""Image warping by RBF transforms: move the picture content at a source shape to a target shape.

The warp is a backward map (output pixel → input pixel): an :class:`~engine.warping.rbf.RBFTransform` fitted from the
target points to the source points, plus fixed control points (anchors) on the image border and on three rings around
the face so the background stays put. Beyond the outer ring the map is within ~0.1 px of the identity; it tapers to
exactly the identity at the edge of the *face box* (the outer ring's bounding box + a margin), and the pixels beyond are
copied untouched. Inside the box the map is evaluated on a regular grid of nodes, upsampled bilinearly with
``cv2.resize`` (nodes placed so the upsampling is exact linear interpolation, no edge clamping) and applied with one
``cv2.remap`` of the box (border: replicate).

* fast path (``exact=False``): nodes every :data:`FAST_SPACING` px, float32, the anchors' kernel columns cached;
  around each target point the map is corrected by its (known) error at that point, feathered over
  :data:`FAST_PATCH_RADIUS` px; bilinear image resampling — live previews;
* exact path (``exact=True``): nodes every 1–4 px (by face size, :meth:`Warper.exact_spacing`), the RBF itself
  (float64) at every pixel within :data:`EXACT_PATCH_CELLS` node spacings of a target point, bicubic image
  resampling — final renders. Measured within 0.035 px of the RBF at every pixel on face-like fields
  (``mien bench warp``: ``exact_max_dev_px``; the test suite checks ≤ 0.05 px);
* :meth:`Warper.reference`: the RBF evaluated at every pixel (float64, chunked) — the reference the other two are
  measured against, slow at 12 MP.

The Jacobian determinant of the map is checked on the grid and, analytically, at the same check points around the
target points in every path (:meth:`Warper.check_points`: the fast grid alone misses folds a few px from them);
where it is ≤ 0 the map folds over (content would be mirrored and duplicated). The result reports it, and by
default the displacement is damped (the target moved back towards the source by a factor found by bisection) until
the Jacobian stays above :data:`JACOBIAN_FLOOR` — the exact path takes the fast path's factor and only lowers it if
its dense grid still finds a fold, so a preview is damped as its export is.

For live previews, :class:`Warper` keeps the image (as BGRA if BGR: OpenCV's bilinear remap is ~3× faster on 4
channels than on 3), the source shape, the anchors, the face box, the fast grid and the anchors' kernel columns on
it, so each new target costs one small linear solve, one kernel block for the shape points, a resize and a remap of
the box.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike

from engine.errors import ImageError, MienError, ShapeError
from engine.warping.rbf import DEFAULT_KERNEL, RBFTransform, distance_factors, get_kernel, squared_distances
from engine.shapes.validation import check_shape

#: Grid spacing (px) of the fast path's map nodes.
FAST_SPACING = 8
#: The exact path's node spacing is face size / EXACT_FACE_PX_PER_SPACING px (1 … EXACT_MAX_SPACING), the RBF in
#: EXACT_DTYPE there (float32 is within 0.003 px of float64 on face-like fields; the patches stay float64).
EXACT_FACE_PX_PER_SPACING = 140
EXACT_MAX_SPACING = 4
EXACT_DTYPE = np.float32
#: The face box (with anchors): the outer ring's bounding box plus a margin of max(BOX_MARGIN_PX, BOX_MARGIN_FACE ×
#: face size) over which the displacement (≤ 0.1–0.25 px out there) tapers smoothly to 0; beyond it the warp is
#: the identity and the pixels are copied, so grids, resizes and remaps cover the box only.
BOX_MARGIN_PX = 32
BOX_MARGIN_FACE = 0.1
#: Points per chunk when evaluating the RBF on many nodes (keeps the kernel block in cache).
EVAL_CHUNK = 2048
#: Fast path: pixels within this radius (px) of a target point get the grid map's error at that point taken off,
#: feathered: the kernels are least smooth at their centres, where bilinear interpolation of the map errs most.
FAST_PATCH_RADIUS = 4
#: Exact path: the RBF itself at every pixel within this many face-region node spacings of a target point.
EXACT_PATCH_CELLS = 4
#: Control points closer than this (px) are merged (their sources averaged); closer but distinct ones make the map
#: steep there, which the Jacobian check catches.
MERGE_PX = 0.25
#: After damping, the map's Jacobian determinant stays at least this (1 = area-preserving, ≤ 0 = fold-over).
JACOBIAN_FLOOR = 0.1
#: Bisection steps when damping a folding displacement (precision 2⁻ⁿ of the displacement).
DAMPING_STEPS = 7
#: Fold-over check points, shared by every path so that preview and export damp alike: around each target point,
#: CHECK_DIRECTIONS points on rings at these fractions of the face size (at least CHECK_MIN_PX px apart; snapped to
#: a lattice of that step, so that neighbouring points' rings share their check points), then
#: CHECK_REFINE rounds around the CHECK_WORST lowest Jacobians, each at half the previous step. Folds that the grids
#: miss start there: the kernels are least smooth at their centres, and damped folds sit a few px from them.
CHECK_RINGS = (0.02, 0.04, 0.06, 0.08, 0.1)
CHECK_DIRECTIONS = 6
CHECK_MIN_PX = 1.0
CHECK_WORST = 12
CHECK_REFINE = 3
#: The check's kernel block in float32: about twice as fast, within ~3e-4 of float64 (far below JACOBIAN_FLOOR).
CHECK_DTYPE = np.float32
#: Border anchors per image side, corners included.
BORDER_ANCHORS_PER_SIDE = 5
#: The rings of fixed points around the face: points per ring, default size relative to the face's extent, and the
#: sizes used — three rings, because one ring pinned at zero displacement lets the field bulge out between its points
#: (up to the face's own displacement), three keep it below ~0.1 px.
RING_POINTS = 24
RING_FACTOR = 1.6
RING_FACTORS = (1.5, 1.8, 2.2)
#: Gaussian σ and Wendland support radius as fractions of the face size (√ of its bounding-box area).
KERNEL_SCALE = {"gaussian": 0.1, "wendland": 0.8}  # Gaussian σ ≥ 0.15 folds on smiles (ill-conditioned)
#: Pixel types cv2.remap handles directly.
_REMAP_DTYPES = (np.uint8, np.uint16, np.int16, np.float32, np.float64)


class BoxMap:
    """The backward map of a warp result that is the identity outside ``box`` (x0, y0, x1, y1) and ``box_map``
    (y1−y0, x1−x0, 2) float32 inside it (mixed into result dataclasses that have those fields and ``image``)."""

    @cached_property
    def map(self) -> np.ndarray:
        """(H, W, 2) float32 backward map: output pixel → input (x, y) (a region render's ``image`` is a crop at
        ``origin``: its map covers that crop)."""
        h, w = self.image.shape[:2]
        ox, oy = getattr(self, "origin", (0, 0))
        return self.map_region((ox, oy, ox + w, oy + h))

    def map_region(self, box: tuple[int, int, int, int]) -> np.ndarray:
        """(h, w, 2) float32 backward map over an image ``box`` (x0, y0, x1, y1), without building the whole map.

        Parameters
        ----------
        box : (x0, y0, x1, y1) of int
            Image pixels ``x0 ≤ x < x1``, ``y0 ≤ y < y1`` (may reach beyond the warp's own box).

        Returns
        -------
        ndarray of float32, shape (y1 − y0, x1 − x0, 2)
            The input (x, y) each output pixel samples: the warp's map where it overlaps ``box_map``'s box, the
            pixel's own coordinates elsewhere.
        """
        x0, y0, x1, y1 = box
        gx, gy = np.meshgrid(np.arange(x0, x1, dtype=np.float32), np.arange(y0, y1, dtype=np.float32))
        out = np.dstack([gx, gy])
        if self.box_map is not None:
            bx0, by0, bx1, by1 = self.box
            ix0, iy0, ix1, iy1 = max(x0, bx0), max(y0, by0), min(x1, bx1), min(y1, by1)
            if ix1 > ix0 and iy1 > iy0:
                out[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0] = self.box_map[iy0 - by0:iy1 - by0, ix0 - bx0:ix1 - bx0]
        return out

    @property
    def map_x(self) -> np.ndarray:
        """(H, W) float32: the input x each output pixel samples."""
        return self.map[..., 0]

    @property
    def map_y(self) -> np.ndarray:
        """(H, W) float32: the input y each output pixel samples."""
        return self.map[..., 1]


@dataclass(frozen=True)
class WarpResult(BoxMap):
    """A warped image with the fold-over diagnosis of the map that produced it.

    ``foldover``, ``foldover_fraction`` (share of the image whose map cells have Jacobian ≤ 0) and ``min_jacobian``
    describe the map for the requested target; ``damping`` is the factor the displacement was scaled by to avoid the
    fold-over (1 = the target as asked) and ``final_min_jacobian`` the Jacobian of the map actually applied.
    The map is the identity outside ``box`` (x0, y0, x1, y1); ``box_map`` (y1−y0, x1−x0, 2) float32 holds it inside,
    and ``map_x``/``map_y`` (H, W) float32 give, for each output pixel, the input pixel it samples (built on demand).
    """

    image: np.ndarray
    foldover: bool
    min_jacobian: float
    foldover_fraction: float
    damping: float = 1.0
    final_min_jacobian: float = float("nan")
    target_shape: np.ndarray | None = field(default=None, repr=False)
    transform: RBFTransform | None = field(default=None, repr=False)
    box: tuple[int, int, int, int] = (0, 0, 0, 0)
    box_map: np.ndarray | None = field(default=None, repr=False)

def warp_image(image: np.ndarray, source_shape: ArrayLike, target_shape: ArrayLike, *, kernel: str = DEFAULT_KERNEL,
               exact: bool = False, anchors: bool = True, avoid_foldover: bool = True) -> WarpResult:
    """Warp ``image`` so that the content at ``source_shape`` (n, 2) moves to ``target_shape`` (n, 2).

    ``exact``: False (fast grid) or True (dense grid, final quality); :meth:`Warper.reference` evaluates the RBF at
    every pixel.
    ``anchors``: fix the image border and rings around the face (and leave the image beyond the face box as it is).
    Works for grey, BGR, BGRA (any channel count), uint8/uint16/int16/float32/float64 images of any size; the result
    has the input's shape and dtype.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo; uint8, uint16, int16, float32 or float64, at most 32766 px a side.
    source_shape : array_like, shape (n, 2)
        Landmarks in ``image`` (pixels, (x, y)); at least one.
    target_shape : array_like, shape (n, 2)
        Where each source landmark's content should land.
    kernel : str, default DEFAULT_KERNEL ("tps")
        RBF kernel, one of :data:`engine.warping.rbf.KERNELS`.
    exact : bool, default False
        False: the fast grid (previews); True: the dense grid and bicubic resampling (final renders).
    anchors : bool, default True
        Fix the image border and rings around the face (and leave the image beyond the face box as it is).
    avoid_foldover : bool, default True
        Where the map would fold over, damp the displacement until its Jacobian stays ≥ :data:`JACOBIAN_FLOOR`.

    Returns
    -------
    WarpResult
        The warped image (the input's shape and dtype), the fold-over diagnosis, the damping applied and the map.

    Raises
    ------
    ImageError
        Not a numpy array, not (H, W) or (H, W, C), an unsupported pixel type, or too large.
    ShapeError
        A shape that is not finite ``(n, 2)`` points, no source points, or a target with another point count.
    MienError
        An unknown kernel, or ``exact`` neither False nor True.
    """
    return Warper(image, source_shape, kernel=kernel, anchors=anchors, precompute=False).warp(
        target_shape, exact=exact, avoid_foldover=avoid_foldover)


def border_anchors(height: int, width: int) -> np.ndarray:
    """Fixed points along the image border (corners included), (k, 2): BORDER_ANCHORS_PER_SIDE per side.

    Parameters
    ----------
    height, width : int
        Image size in pixels.

    Returns
    -------
    ndarray, shape (k, 2)
        Distinct (x, y) points evenly spaced on the border pixels' centres, sorted; k = 16 for 5 per side.
    """
    xs = np.linspace(0.0, width - 1.0, BORDER_ANCHORS_PER_SIDE)
    ys = np.linspace(0.0, height - 1.0, BORDER_ANCHORS_PER_SIDE)
    top = np.column_stack([xs, np.zeros_like(xs)])
    bottom = np.column_stack([xs, np.full_like(xs, height - 1.0)])
    left = np.column_stack([np.zeros_like(ys[1:-1]), ys[1:-1]])
    right = np.column_stack([np.full_like(ys[1:-1], width - 1.0), ys[1:-1]])
    return np.unique(np.vstack([top, bottom, left, right]), axis=0)


def face_ring(shape: np.ndarray, factor: float | None = None) -> np.ndarray:
    """Fixed points on an ellipse around the shape: ``factor`` × its bounding box's half-size, raised and taller
    by a fifth (the face78 shape stops at the brows; the forehead moves with them).

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks (pixels, (x, y)).
    factor : float, optional
        Ring size relative to the bounding box's half-size (each half-size at least 1 px); default
        :data:`RING_FACTOR`.

    Returns
    -------
    ndarray, shape (RING_POINTS, 2)
        Points evenly spaced in angle on the ellipse.
    """
    factor = RING_FACTOR if factor is None else factor
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    half = np.maximum((hi - lo) / 2, 1.0)
    centre = (lo + hi) / 2 - [0.0, 0.2 * half[1]]
    t = np.linspace(0.0, 2 * np.pi, RING_POINTS, endpoint=False)
    return np.column_stack([np.cos(t), np.sin(t)]) * (factor * half * [1.0, 1.2]) + centre


def anchor_points(height: int, width: int, source_shape: np.ndarray) -> np.ndarray:
    """The fixed control points of a warp of a ``height``×``width`` image: border anchors and the face rings.

    Parameters
    ----------
    height, width : int
        Image size in pixels.
    source_shape : ndarray, shape (n, 2)
        The face's landmarks (pixels, (x, y)), around which the rings go.

    Returns
    -------
    ndarray, shape (k, 2)
        :func:`border_anchors`, then one :func:`face_ring` per factor of :data:`RING_FACTORS`.
    """
    return np.vstack([border_anchors(height, width)] + [face_ring(source_shape, factor=f) for f in RING_FACTORS])


def face_size(shape: np.ndarray) -> float:
    """√ of the shape's bounding-box area (px), at least 1.

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks (pixels, (x, y)).

    Returns
    -------
    float
        ``√(width · height)`` of the bounding box, each side counted as at least 1 px.
    """
    extent = shape.max(axis=0) - shape.min(axis=0)
    return float(max(np.sqrt(max(extent[0], 1.0) * max(extent[1], 1.0)), 1.0))


class _Grid:
    """Map nodes every ``spacing`` px placed so ``cv2.resize`` by ``spacing`` is linear interpolation on the image.

    ``cv2.resize`` puts source sample j at destination ``(j + ½)·s − ½``; with a ``pad = s // 2`` px margin cropped
    off, node j sits at image coordinate ``j·s + (s − 1)/2 − pad`` ≤ 0 for j = 0, and the last node lies beyond
    the last pixel, so every pixel is interpolated between nodes, never clamped.
    """

    def __init__(self, height: int, width: int, spacing: int):
        self.height, self.width, self.spacing = height, width, int(spacing)
        s = self.spacing
        self.pad = s // 2
        first = (s - 1) / 2 - self.pad
        self.nx = int(np.ceil((width - 1 - first) / s)) + 1
        self.ny = int(np.ceil((height - 1 - first) / s)) + 1
        self.xs = first + s * np.arange(self.nx)
        self.ys = first + s * np.arange(self.ny)

    def sample(self, coarse: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a node map (ny, nx, 2) at image points (n, 2), as the upsampling does."""
        fx = np.clip((points[:, 0] - self.xs[0]) / self.spacing, 0, self.nx - 1 - 1e-9)
        fy = np.clip((points[:, 1] - self.ys[0]) / self.spacing, 0, self.ny - 1 - 1e-9)
        ix, iy = fx.astype(int), fy.astype(int)
        ix1, iy1 = np.minimum(ix + 1, self.nx - 1), np.minimum(iy + 1, self.ny - 1)
        tx, ty = (fx - ix)[:, None], (fy - iy)[:, None]
        c = coarse.astype(np.float64)
        return ((1 - ty) * ((1 - tx) * c[iy, ix] + tx * c[iy, ix1]) + ty * ((1 - tx) * c[iy1, ix] + tx * c[iy1, ix1]))

    def nodes(self) -> np.ndarray:
        """(ny·nx, 2) node coordinates, row-major."""
        gx, gy = np.meshgrid(self.xs, self.ys)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def upsample(self, coarse: np.ndarray) -> np.ndarray:
        """(ny, nx, 2) float32 map at the nodes → (H, W, 2) float32 map at every pixel (a view into the resize)."""
        s = self.spacing
        if s == 1:
            return coarse[: self.height, : self.width]
        full = cv2.resize(coarse, (self.nx * s, self.ny * s), interpolation=cv2.INTER_LINEAR)
        return full[self.pad: self.pad + self.height, self.pad: self.pad + self.width]


def smoothstep(t: np.ndarray | float) -> np.ndarray | float:
    """``3t² − 2t³``: 0 at t = 0, 1 at t = 1, flat at both ends (``t`` in [0, 1]; scalar or array).

    Parameters
    ----------
    t : float or ndarray
        Values in [0, 1] (not clipped here).

    Returns
    -------
    float or ndarray
        ``t² (3 − 2t)``, of ``t``'s shape.
    """
    return t * t * (3.0 - 2.0 * t)


def jacobian_determinants(tform: RBFTransform, points: np.ndarray) -> np.ndarray:
    """(m,) analytic Jacobian determinants of ``tform`` at ``points`` (m, 2): ``Σ g_i (u − c_i) w_iᵀ`` as one
    product ``g @ [w, c_x w, c_y w]`` (no (m, n) difference arrays), then the affine part and the identity.

    Parameters
    ----------
    tform : RBFTransform
        The map ``x ↦ x + d(x)``.
    points : ndarray, shape (m, 2)
        Where to evaluate it (pixels, (x, y)).

    Returns
    -------
    ndarray of float64, shape (m,)
        ``det ∂(map)/∂x`` at each point (kernel block in :data:`CHECK_DTYPE`); ≤ 0 where the map folds over.
    """
    c = tform.normalised(tform.centres)
    u = tform.normalised(points)
    g = get_kernel(tform.kernel).dphi(squared_distances(u, c, CHECK_DTYPE), tform.scale / tform.norm)  # (m, n)
    w = tform.weights
    prod = (g @ np.hstack([w, c[:, :1] * w, c[:, 1:] * w]).astype(CHECK_DTYPE)).astype(np.float64)  # (m, 6)
    a = tform.affine
    j00 = u[:, 0] * prod[:, 0] - prod[:, 2] + a[0, 0] + 1.0  # ∂x'/∂x
    j01 = u[:, 1] * prod[:, 0] - prod[:, 4] + a[1, 0]  # ∂x'/∂y
    j10 = u[:, 0] * prod[:, 1] - prod[:, 3] + a[0, 1]  # ∂y'/∂x
    j11 = u[:, 1] * prod[:, 1] - prod[:, 5] + a[1, 1] + 1.0
    return j00 * j11 - j01 * j10


def jacobian_stats(coarse: np.ndarray, spacing: float) -> tuple[float, float]:
    """(min Jacobian determinant, fraction of cells ≤ 0) of a map sampled on a grid (ny, nx, 2), per cell.

    Parameters
    ----------
    coarse : ndarray, shape (ny, nx, 2)
        Map values (absolute (x, y)) at grid nodes.
    spacing : float
        Distance between neighbouring nodes in pixels.

    Returns
    -------
    min_jacobian : float
        Smallest finite-difference Jacobian determinant over the grid's cells; 1.0 for a grid under 2 × 2 nodes.
    foldover_fraction : float
        Fraction of the cells whose determinant is ≤ 0 (0.0 for a grid under 2 × 2 nodes).
    """
    if coarse.shape[0] < 2 or coarse.shape[1] < 2:
        return 1.0, 0.0
    m = coarse.astype(np.float64)
    dx = np.diff(m, axis=1) / spacing  # (ny, nx-1, 2)
    dy = np.diff(m, axis=0) / spacing  # (ny-1, nx, 2)
    dx = 0.5 * (dx[1:] + dx[:-1])  # per cell
    dy = 0.5 * (dy[:, 1:] + dy[:, :-1])
    det = dx[..., 0] * dy[..., 1] - dy[..., 0] * dx[..., 1]
    return float(det.min()), float((det <= 0).mean())


@dataclass(frozen=True)
class _Region:
    """Where a warp moves pixels: the box (x0, y0, x1, y1) and which of its sides taper the displacement to 0
    over ``margin`` px (sides on the image border do not: the border anchors hold them)."""

    box: tuple[int, int, int, int]
    taper: tuple[bool, bool, bool, bool]  # left, top, right, bottom
    margin: float

    def window(self, points: np.ndarray) -> np.ndarray | None:
        """(n,) smooth weights in [0, 1] at image points (1 in the box's core), or None if nothing tapers."""
        if not any(self.taper) or self.margin <= 0:
            return None
        x0, y0, x1, y1 = self.box
        w = np.ones(len(points))
        dists = (points[:, 0] - x0, points[:, 1] - y0, x1 - 1 - points[:, 0], y1 - 1 - points[:, 1])
        for tapered, d in zip(self.taper, dists):
            if tapered:
                t = np.clip(d / self.margin, 0.0, 1.0)
                w *= smoothstep(t)
        return w

    def core_contains(self, points: np.ndarray, inset: float) -> bool:
        """Whether all points lie in the untapered core of the box, ``inset`` px away from its edges."""
        x0, y0, x1, y1 = self.box
        lo = np.array([x0 + inset + self.margin * self.taper[0], y0 + inset + self.margin * self.taper[1]])
        hi = np.array([x1 - 1 - inset - self.margin * self.taper[2], y1 - 1 - inset - self.margin * self.taper[3]])
        return bool(((points >= lo) & (points <= hi)).all())


@dataclass(frozen=True)
class _NodeCache:
    """The fast path's grid of map nodes over the face box, with everything that does not depend on the target:
    normalised node coordinates, [u, v, |u|², 1] rows, the fixed anchors' kernel columns, the taper window."""

    grid: _Grid
    u: np.ndarray
    left: np.ndarray
    cols: np.ndarray | None
    base: np.ndarray
    window: np.ndarray | None


@dataclass(frozen=True)
class _Patches:
    ys: np.ndarray
    xs: np.ndarray
    weight: np.ndarray
    values: np.ndarray  # the map's values there, or (additive) corrections to add
    additive: bool = False


@dataclass(frozen=True)
class _Maps:
    tform: RBFTransform
    region: _Region
    grid: _Grid
    coarse: np.ndarray  # (ny, nx, 2) map at the grid's nodes (grid placed at the box's origin)
    patches: _Patches | None
    min_jacobian: float
    foldover_fraction: float


class Warper:
    """Reusable warp of one image from one source shape to many targets (live previews).

    Caches what does not depend on the target: the image in the layout ``cv2.remap`` handles fastest, the anchors,
    the face box, the fast grid's nodes over it with the anchors' kernel columns (float32), the normalised frame.

    >>> warper = Warper(image, source_shape)            # doctest: +SKIP
    >>> result = warper.warp(target_shape)             # doctest: +SKIP
    """

    def __init__(self, image: np.ndarray, source_shape, *, kernel: str = DEFAULT_KERNEL, anchors: bool = True,
                 precompute: bool = True):
        self._kernel = get_kernel(kernel)
        self.image = _check_image(image)
        self.height, self.width = self.image.shape[:2]
        self.source_shape = check_shape(source_shape, what="source shape")
        if len(self.source_shape) == 0:
            raise ShapeError("source shape has no points")
        self.kernel = kernel
        self.anchors = anchors
        self.fixed_points = anchor_points(self.height, self.width, self.source_shape) if anchors else np.empty((0, 2))
        size = face_size(self.source_shape)
        self.scale = KERNEL_SCALE.get(kernel, 1.0) * size
        every = np.vstack([self.fixed_points, self.source_shape])
        offset = every.mean(axis=0)
        self.frame = (offset, float(np.sqrt(((every - offset) ** 2).sum(axis=1).mean())) or 1.0)
        self._whole = _Region((0, 0, self.width, self.height), (False,) * 4, 0.0)
        self._face = self._face_region() if anchors else self._whole
        self._layouts: dict[int, tuple] = {}
        self._fast: _NodeCache | None = None
        if precompute:
            self._prepare_fast()

    def _face_region(self) -> _Region:
        """The outer ring's bounding box plus a margin in which the (tiny) displacement tapers to 0."""
        pts = np.vstack([self.source_shape, face_ring(self.source_shape, factor=RING_FACTORS[-1])])
        margin = max(BOX_MARGIN_PX, BOX_MARGIN_FACE * face_size(self.source_shape))
        lo = np.floor(pts.min(axis=0) - margin)
        hi = np.ceil(pts.max(axis=0) + margin) + 1
        x0, y0 = (int(v) for v in np.clip(lo, 0, [self.width, self.height]))
        x1, y1 = (int(v) for v in np.clip(hi, 0, [self.width, self.height]))
        if x1 <= x0 or y1 <= y0:
            return self._whole
        taper = (x0 > 0, y0 > 0, x1 < self.width, y1 < self.height)
        return _Region((x0, y0, x1, y1), taper, margin)

    def _region(self, target: np.ndarray, inset: float) -> _Region:
        """The face box if the target stays in its core, else the whole image (no taper)."""
        if self._face is not self._whole and self._face.core_contains(target, inset):
            return self._face
        return self._whole

    # -- maps at grid nodes -------------------------------------------------------------------------------------
    def _prepare_fast(self) -> _NodeCache:
        """The fast path's cached grid over the face box (built once)."""
        if self._fast is not None:
            return self._fast
        self._layouts.setdefault(cv2.INTER_LINEAR, _remap_layout(self.image, cv2.INTER_LINEAR))
        x0, y0, x1, y1 = self._face.box
        grid = _Grid(y1 - y0, x1 - x0, FAST_SPACING)
        offset_n, norm = self.frame
        nodes = grid.nodes() + [x0, y0]
        u = (nodes - offset_n) / norm
        fixed_u = (self.fixed_points - offset_n) / norm
        cols = self._kernel.phi(squared_distances(u, fixed_u, np.float32), self.scale / norm) if len(fixed_u) else None
        left, _ = distance_factors(u, np.empty((0, 2)), np.float32)  # [u, v, |u|², 1]: r² to new centres, one product
        window = self._face.window(nodes)
        self._fast = _NodeCache(grid, u.astype(np.float32), left, cols,
                                nodes.astype(np.float32).reshape(grid.ny, grid.nx, 2),
                                None if window is None else window.astype(np.float32)[:, None])
        return self._fast

    def _cached_map(self, tform: RBFTransform, cache: _NodeCache) -> np.ndarray:
        """(ny, nx, 2) float32 absolute map at the cached grid's nodes."""
        n_fixed = len(self.fixed_points)
        idx = tform.source_index
        fixed_sel, new_sel = idx < n_fixed, idx >= n_fixed
        w = tform.weights.astype(np.float32)
        disp = cache.u @ tform.affine[:2].astype(np.float32)
        disp += tform.affine[2].astype(np.float32)
        if fixed_sel.any():
            if fixed_sel.sum() == n_fixed:
                disp += cache.cols @ w[fixed_sel]
            else:
                disp += cache.cols[:, idx[fixed_sel]] @ w[fixed_sel]
        if new_sel.any():
            _, right = distance_factors(np.empty((0, 2)), tform.normalised(tform.centres[new_sel]), np.float32)
            r2 = cache.left @ right  # the kernels clamp r² ≥ 0 themselves
            disp += self._kernel.phi(r2, tform.scale / tform.norm) @ w[new_sel]
        disp *= np.float32(tform.norm)
        if cache.window is not None:
            disp *= cache.window
        return cache.base + disp.reshape(cache.base.shape)

    def _grid_map(self, tform: RBFTransform, region: _Region, spacing: int, dtype=np.float64):
        """(grid, (ny, nx, 2) float32 absolute map) over ``region``'s box, the RBF evaluated at every node."""
        x0, y0, x1, y1 = region.box
        grid = _Grid(y1 - y0, x1 - x0, spacing)
        nodes = grid.nodes() + [x0, y0]
        disp = tform.displacement(nodes, dtype=dtype, chunk=EVAL_CHUNK)
        window = region.window(nodes)
        if window is not None:
            disp *= window[:, None].astype(disp.dtype)
        return grid, (nodes + disp).astype(np.float32).reshape(grid.ny, grid.nx, 2)

    def _patches(self, tform: RBFTransform, target: np.ndarray, radius: int) -> _Patches:
        """The RBF evaluated exactly (float64) at the pixels within ``radius`` of each target point (where the
        kernels are least smooth and the grid's bilinear interpolation errs most), with feathering weights."""
        ys, xs, weight = patch_pixels(target, radius, self.height, self.width)
        pts = np.column_stack([xs, ys]).astype(np.float64)
        values = (pts + tform.displacement(pts, chunk=EVAL_CHUNK)).astype(np.float32)
        return _Patches(ys, xs, weight, values)

    def _residual_patches(self, grid: _Grid, coarse: np.ndarray, origin, target: np.ndarray) -> _Patches:
        """Feathered corrections around each target point by the grid map's error *at* that point, which needs no
        kernel evaluation: the RBF sends each target point to its source point exactly."""
        ys, xs, weight, nearest = patch_pixels(target, FAST_PATCH_RADIUS, self.height, self.width, nearest=True)
        residual = (self.source_shape - grid.sample(coarse, target - origin)).astype(np.float32)  # (n, 2)
        return _Patches(ys, xs, weight, residual[nearest], additive=True)

    def exact_spacing(self) -> int:
        """Node spacing of the exact path: bilinear error grows as spacing² / face size, so larger faces afford
        sparser nodes (1 px below 140 px faces, 4 px from 560 px; ≤ 0.035 px on face-like fields)."""
        return int(np.clip(face_size(self.source_shape) // EXACT_FACE_PX_PER_SPACING, 1, EXACT_MAX_SPACING))

    def _evaluate(self, target: np.ndarray, quality: str, *, trial: bool = False) -> _Maps:
        """The maps for one target: the grid over the region that moves, patches and the Jacobian diagnosis.
        A ``trial`` (a damping step, where only "Jacobian ≥ JACOBIAN_FLOOR or not" counts) has no patches
        (:meth:`_with_patches` adds them to the one kept) and skips the point check once the grid failed."""
        tform = self.transform(target)
        if quality == "fast":
            region = self._region(target, FAST_PATCH_RADIUS + FAST_SPACING)
            if region is self._face:
                cache = self._prepare_fast()
                grid, coarse = cache.grid, self._cached_map(tform, cache)
            else:  # a target point left the face box: dense nodes over the whole image (not cached)
                grid, coarse = self._grid_map(tform, region, FAST_SPACING)
        else:
            spacing = 1 if quality == "pixel" else self.exact_spacing()
            region = self._region(target, (EXACT_PATCH_CELLS + 1) * spacing)
            grid, coarse = self._grid_map(tform, region, spacing, np.float64 if spacing == 1 else EXACT_DTYPE)
        min_jac, fraction = jacobian_stats(coarse, grid.spacing)
        fraction *= grid.height * grid.width / (self.height * self.width)
        if not (trial and min_jac < JACOBIAN_FLOOR):
            # Folds that start next to a control point, between grid nodes: the same analytic check in every path.
            min_jac = min(min_jac, self._check_jacobian(tform, target))
        maps = _Maps(tform, region, grid, coarse, None, min_jac, fraction)
        return maps if trial else self._with_patches(maps, target, quality)

    def _with_patches(self, maps: _Maps, target: np.ndarray, quality: str) -> _Maps:
        """``maps`` with the patches around the target points: the grid map's known error taken off (fast path),
        or the RBF itself near them (exact path; none where the grid is every pixel)."""
        if quality == "fast":
            patches = self._residual_patches(maps.grid, maps.coarse, maps.region.box[:2], target)
        elif maps.grid.spacing == 1:
            patches = None
        else:
            patches = self._patches(maps.tform, target, EXACT_PATCH_CELLS * maps.grid.spacing)
        return replace(maps, patches=patches)

    def check_points(self, target_shape: ArrayLike) -> np.ndarray:
        """(m, 2) points where every path checks the analytic Jacobian for fold-over: each target point and
        rings around it (:data:`CHECK_RINGS`, snapped to a lattice of the rings' step), inside the image.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.

        Returns
        -------
        ndarray of float64, shape (m, 2)
            The target points and their ring lattice points, those outside the image dropped.

        Raises
        ------
        ShapeError
            Not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        target = check_shape(target_shape, len(self.source_shape), what="target shape")
        return self._check_offsets(target)[0]

    def _check_offsets(self, target: np.ndarray) -> tuple[np.ndarray, float]:
        """(check points inside the image, the rings' step in px)."""
        pts, step = check_lattice(target, face_size(self.source_shape))
        return self._inside(pts), step

    def _inside(self, pts: np.ndarray) -> np.ndarray:
        return pts[(pts[:, 0] >= 0) & (pts[:, 0] <= self.width - 1) & (pts[:, 1] >= 0) & (pts[:, 1] <= self.height - 1)]

    def _check_jacobian(self, tform: RBFTransform, target: np.ndarray) -> float:
        """Min analytic Jacobian determinant at the check points, refined around the lowest ones (the same for
        every path: it depends on the transform and target only)."""
        pts, step = self._check_offsets(target)
        if not len(pts):
            return float("inf")
        _, det = refine_minimum(pts, lambda p: jacobian_determinants(tform, p), step, self._inside)
        return float(det.min())

    def _assemble(self, maps: _Maps) -> np.ndarray:
        """(box height, box width, 2) float32 per-pixel map over the region's box."""
        box_map = maps.grid.upsample(maps.coarse)
        p = maps.patches
        if p is not None and len(p.xs):
            x0, y0 = maps.region.box[:2]
            ys, xs = p.ys - y0, p.xs - x0
            inside = (ys >= 0) & (ys < box_map.shape[0]) & (xs >= 0) & (xs < box_map.shape[1])
            ys, xs, weight, values = ys[inside], xs[inside], p.weight[inside, None], p.values[inside]
            if p.additive:
                box_map[ys, xs] += weight * values
            else:
                grid_values = box_map[ys, xs]
                box_map[ys, xs] = grid_values + weight * (values - grid_values)
        return box_map

    # -- public -----------------------------------------------------------------------------------------------------
    def transform(self, target_shape: ArrayLike) -> RBFTransform:
        """The backward transform (target → source) for ``target_shape``, anchors included.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.

        Returns
        -------
        RBFTransform
            Maps the anchors to themselves and each target point to its source point.

        Raises
        ------
        ShapeError
            Not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        target = check_shape(target_shape, len(self.source_shape), what="target shape")
        return self._fit(target, self.source_shape)

    def forward(self, target_shape: ArrayLike) -> RBFTransform:
        """The forward transform (source → target) with the same anchors and kernel, e.g. to draw a deformed grid.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.

        Returns
        -------
        RBFTransform
            Maps the anchors to themselves and each source point to its target point.

        Raises
        ------
        ShapeError
            Not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        target = check_shape(target_shape, len(self.source_shape), what="target shape")
        return self._fit(self.source_shape, target)

    def _fit(self, src: np.ndarray, dst: np.ndarray) -> RBFTransform:
        """RBF from ``src`` to ``dst`` shape points, the fixed anchors mapped to themselves (listed first)."""
        return RBFTransform.estimate(np.vstack([self.fixed_points, src]), np.vstack([self.fixed_points, dst]),
                                     kernel=self.kernel, scale=self.scale, frame=self.frame,
                                     merge_tolerance=MERGE_PX / self.frame[1])

    def _damp(self, target: np.ndarray, quality: str, hi: float) -> tuple[_Maps, float]:
        """The maps and factor α ∈ [0, hi] of the largest damped target ``source + α (target − source)`` (by
        bisection) whose Jacobian stays ≥ JACOBIAN_FLOOR; α = 0 (the picture as it is) if none does."""
        def damped(alpha: float) -> np.ndarray:
            return self.source_shape + alpha * (target - self.source_shape)

        lo, best = 0.0, None
        top = self._evaluate(damped(hi), quality, trial=True) if hi < 1.0 else None
        if top is not None and top.min_jacobian >= JACOBIAN_FLOOR:
            return self._with_patches(top, damped(hi), quality), hi
        for _ in range(DAMPING_STEPS):
            mid = 0.5 * (lo + hi)
            trial = self._evaluate(damped(mid), quality, trial=True)
            if trial.min_jacobian >= JACOBIAN_FLOOR:
                lo, best = mid, trial
            else:
                hi = mid
        if best is None:
            return self._evaluate(self.source_shape, quality), 0.0
        return self._with_patches(best, damped(lo), quality), lo

    def backward_map(self, target_shape: ArrayLike, points: ArrayLike) -> np.ndarray:
        """The exact backward map for ``target_shape`` at image ``points`` (n, 2): the input point each samples
        (the RBF, tapered to the identity at the face box's edge), float64 — what :meth:`reference` renders.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.
        points : array_like, shape (m, 2)
            Output image points (pixels, (x, y)).

        Returns
        -------
        ndarray of float64, shape (m, 2)
            The input point each output point samples (no fold-over damping).

        Raises
        ------
        ShapeError
            ``target_shape`` not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        target = check_shape(target_shape, len(self.source_shape), what="target shape")
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        region = self._region(target, EXACT_PATCH_CELLS + 1)
        disp = self.transform(target).displacement(pts, chunk=EVAL_CHUNK)
        window = region.window(pts)
        return pts + (disp if window is None else disp * window[:, None])

    def warp(self, target_shape: ArrayLike, exact: bool = False, *, avoid_foldover: bool = True) -> WarpResult:
        """Warp the image so the source shape's content lands on ``target_shape``; see :func:`warp_image`.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.
        exact : bool, default False
            False: the fast grid (previews); True: the dense grid and bicubic resampling (final renders).
        avoid_foldover : bool, default True
            Where the map would fold over, damp the displacement until its Jacobian stays ≥ :data:`JACOBIAN_FLOOR`.

        Returns
        -------
        WarpResult
            The warped image, the fold-over diagnosis, the damping applied and the map.

        Raises
        ------
        MienError
            ``exact`` is neither False nor True.
        ShapeError
            ``target_shape`` not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        if exact not in (False, True):
            raise MienError(f"exact must be False or True, got {exact!r}")
        return self._warp(target_shape, "exact" if exact else "fast", avoid_foldover)

    def reference(self, target_shape: ArrayLike, *, avoid_foldover: bool = True) -> WarpResult:
        """The reference render: the RBF evaluated at every pixel (float64), bicubic resampling — what the fast and
        exact paths are measured against; slow on large photos.

        Parameters
        ----------
        target_shape : array_like, shape (n, 2)
            Target landmarks (pixels), as many as the source shape.
        avoid_foldover : bool, default True
            Where the map would fold over, damp the displacement until its Jacobian stays ≥ :data:`JACOBIAN_FLOOR`.

        Returns
        -------
        WarpResult
            The warped image, the fold-over diagnosis, the damping applied and the map.

        Raises
        ------
        ShapeError
            ``target_shape`` not finite ``(n, 2)`` points, or another point count than the source shape.
        """
        return self._warp(target_shape, "pixel", avoid_foldover)

    def _warp(self, target_shape: ArrayLike, quality: str, avoid_foldover: bool) -> WarpResult:
        target = check_shape(target_shape, len(self.source_shape), what="target shape")
        maps = self._evaluate(target, quality)
        asked, used, damping = maps, target, 1.0
        if avoid_foldover and maps.min_jacobian <= 0:
            hi = 1.0
            if quality != "fast":
                # Bisect on the cheap fast grid first (the preview's damping); the dense maps then only confirm it
                # (or, should the dense grid find a fold the check points missed, refine below it).
                _, hi = self._damp(target, "fast", 1.0)
            best, damping = self._damp(target, quality, hi)
            maps = best
            used = self.source_shape + damping * (target - self.source_shape)
        box_map = self._assemble(maps)
        interpolation = cv2.INTER_LINEAR if quality == "fast" else cv2.INTER_CUBIC
        if interpolation not in self._layouts:
            self._layouts[interpolation] = _remap_layout(self.image, interpolation)
        src, restore = self._layouts[interpolation]
        moved = restore(_remap(src, box_map, interpolation))
        x0, y0, x1, y1 = maps.region.box
        if (x0, y0, x1, y1) == (0, 0, self.width, self.height):
            image = moved
        else:  # beyond the face box the map is the identity: the pixels stay as they are
            image = self.image.copy()
            image[y0:y1, x0:x1] = moved
        return WarpResult(image, bool(asked.min_jacobian <= 0), asked.min_jacobian, asked.foldover_fraction, damping,
                          maps.min_jacobian, used, maps.tform, maps.region.box, box_map)


def check_lattice(points: np.ndarray, size: float) -> tuple[np.ndarray, float]:
    """(m, 2) fold-over check points for a map whose control points are ``points``, and their step (px): the points
    and rings around each (:data:`CHECK_RINGS` × ``size``, :data:`CHECK_DIRECTIONS` each), snapped to a lattice of
    the rings' step (neighbouring points' rings overlap; each lattice point is kept once). Folds that grids miss
    start there: the kernels are least smooth at their centres, and damped folds sit a few px from them.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Control points of the map (pixels, (x, y)).
    size : float
        Face size in pixels (:func:`face_size`); the rings' radii are fractions of it.

    Returns
    -------
    points : ndarray of float64, shape (m, 2)
        ``points`` themselves, then the lattice points of their rings (not clipped to any image).
    step : float
        The lattice step in pixels: ``max(CHECK_MIN_PX, CHECK_RINGS[0] · size)``.
    """
    step = max(CHECK_MIN_PX, CHECK_RINGS[0] * size)
    radii = np.maximum(np.asarray(CHECK_RINGS) * size, step * np.arange(1, len(CHECK_RINGS) + 1))
    t = np.linspace(0.0, 2 * np.pi, CHECK_DIRECTIONS, endpoint=False)
    ring = np.column_stack([np.cos(t), np.sin(t)])
    offsets = np.vstack([r * ring for r in radii])
    rings = (points[:, None, :] + offsets[None]).reshape(-1, 2)
    cells = np.rint(rings / step).astype(np.int64)
    lo = cells.min(axis=0)
    span = int(cells[:, 0].max() - lo[0]) + 1
    keys = np.unique((cells[:, 1] - lo[1]) * span + (cells[:, 0] - lo[0]))  # one sort of integers
    lattice = (np.column_stack([keys % span, keys // span]) + lo) * step
    return np.vstack([points, lattice]).astype(np.float64), step


def refine_minimum(pts: np.ndarray, evaluate, step: float, keep=None,
                   below: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """(every point evaluated, its value): ``evaluate(pts)``, then — if the lowest value is under ``below`` —
    CHECK_REFINE rounds, each around the CHECK_WORST lowest values so far on a ring of half the previous step
    (``keep`` filters new points, e.g. to the image).

    Parameters
    ----------
    pts : ndarray, shape (m, 2)
        Points to evaluate first.
    evaluate : callable
        ``evaluate(points (k, 2)) -> (k,)`` values, e.g. Jacobian determinants.
    step : float
        Spacing of ``pts`` in pixels; the first refining ring has radius ``step / 2``.
    keep : callable, optional
        ``keep(points (k, 2)) -> (k', 2)``: the new points worth evaluating; default all.
    below : float, default inf
        Refine only if the lowest first value is under this.

    Returns
    -------
    points : ndarray, shape (M, 2)
        Every point evaluated, ``pts`` first.
    values : ndarray, shape (M,)
        Its value.
    """
    det = evaluate(pts)
    if not len(det) or det.min() >= below:
        return pts, det
    t = np.linspace(0.0, 2 * np.pi, CHECK_DIRECTIONS, endpoint=False) + np.pi / CHECK_DIRECTIONS
    ring = np.column_stack([np.cos(t), np.sin(t)])
    seen_pts, seen_det = [pts], [det]
    for _ in range(CHECK_REFINE):
        step /= 2
        worst = np.argpartition(det, CHECK_WORST)[:CHECK_WORST] if len(det) > CHECK_WORST else slice(None)
        around = (pts[worst][:, None, :] + step * ring[None]).reshape(-1, 2)
        if keep is not None:
            around = keep(around)
        if not len(around):
            break
        new = evaluate(around)
        pts, det = np.vstack([pts[worst], around]), np.concatenate([det[worst], new])
        seen_pts.append(around)
        seen_det.append(new)
    return np.vstack(seen_pts), np.concatenate(seen_det)


def patch_pixels(points: np.ndarray, radius: int, height: int, width: int, *,
                 nearest: bool = False) -> tuple[np.ndarray, ...]:
    """(ys, xs, weight) of the image pixels within ``radius`` of any of ``points``, each once, weight 1 at a point
    falling smoothly to 0 at distance ``radius`` (smoothstep of the distance to the nearest point); with
    ``nearest``, also the index of that nearest point per pixel.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Centres (pixels, (x, y)).
    radius : int
        Patch radius in pixels; ≤ 0 gives no pixels.
    height, width : int
        Image size: pixels outside it are left out.
    nearest : bool, default False
        Also return the index of each pixel's nearest point.

    Returns
    -------
    tuple of ndarray
        ``(ys, xs, weight)`` (intp, intp, float32), one entry per pixel closer than ``radius`` to a point, plus
        ``nearest_index`` (intp) with ``nearest``; all empty if there is none.
    """
    empty = np.empty(0, dtype=np.intp)
    none = (empty, empty, np.empty(0, dtype=np.float32)) + ((empty,) if nearest else ())
    if radius <= 0 or len(points) == 0:
        return none
    lo = np.maximum(np.floor(points.min(axis=0)) - radius, 0).astype(int)
    hi = np.minimum(np.ceil(points.max(axis=0)) + radius, [width - 1, height - 1]).astype(int)
    if (hi < lo).any():
        return none
    off = np.arange(-radius, radius + 1)
    ox, oy = np.meshgrid(off, off)
    base = np.rint(points).astype(np.intp)
    xs = (base[:, 0:1] + ox.ravel()).ravel()
    ys = (base[:, 1:2] + oy.ravel()).ravel()
    n_off = off.size ** 2
    owner = np.repeat(np.arange(len(points)), n_off)
    dist = np.hypot(xs - points[owner, 0], ys - points[owner, 1])
    ok = np.flatnonzero((xs >= lo[0]) & (xs <= hi[0]) & (ys >= lo[1]) & (ys <= hi[1]) & (dist < radius))
    # Rasterise into the points' bounding box, nearest point last so that its write wins (numpy assigns
    # repeated indices in order), then keep the pixels written.
    ok = ok[np.argsort(-dist[ok], kind="stable")]
    shape = (hi[1] - lo[1] + 1, hi[0] - lo[0] + 1)
    flat = (ys[ok] - lo[1]) * shape[1] + (xs[ok] - lo[0])
    box_d = np.full(shape[0] * shape[1], np.inf)
    box_d[flat] = dist[ok]
    by = np.flatnonzero(np.isfinite(box_d))
    t = 1.0 - box_d[by] / radius
    weight = smoothstep(t).astype(np.float32)
    out = (by // shape[1] + lo[1], by % shape[1] + lo[0], weight)
    if nearest:
        box_i = np.empty(shape[0] * shape[1], dtype=np.intp)
        box_i[flat] = owner[ok]
        out += (box_i[by],)
    return out


def _check_image(image) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ImageError(f"image must be a numpy array, got {type(image).__name__}")
    if image.ndim not in (2, 3) or image.shape[0] < 1 or image.shape[1] < 1 or (image.ndim == 3 and image.shape[2] < 1):
        raise ImageError(f"image must be (H, W) or (H, W, C) with H, W, C ≥ 1, got shape {image.shape}")
    if image.dtype.type not in _REMAP_DTYPES:
        raise ImageError(f"unsupported pixel type {image.dtype}; expected uint8, uint16, int16, float32 or float64")
    if image.shape[0] >= 32767 or image.shape[1] >= 32767:
        raise ImageError(f"image {image.shape[1]}×{image.shape[0]} too large to warp (max 32766 px a side)")
    return image


def _remap_layout(image: np.ndarray, interpolation: int):
    """The image in the layout cv2.remap is fastest on, and a function turning a remapped result back."""
    if image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8 and interpolation == cv2.INTER_LINEAR:
        # OpenCV's bilinear remap has SIMD paths for 1 and 4 channels, not 3: BGRA is ~3× faster, conversions
        # included (not so for bicubic, where BGR is faster).
        return cv2.cvtColor(image, cv2.COLOR_BGR2BGRA), lambda out: cv2.cvtColor(out, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0]), lambda out: out[:, :, None]
    return np.ascontiguousarray(image), lambda out: out


def _remap(image: np.ndarray, full_map: np.ndarray, interpolation: int) -> np.ndarray:
    if image.ndim == 3 and image.shape[2] > 4:
        return np.dstack([_remap(image[:, :, k:k + 4], full_map, interpolation) for k in range(0, image.shape[2], 4)])
    src = np.ascontiguousarray(image)
    out = cv2.remap(src, full_map, None, interpolation, borderMode=cv2.BORDER_REPLICATE)
    if image.ndim == 3 and out.ndim == 2:
        out = out[:, :, None]
    return out
