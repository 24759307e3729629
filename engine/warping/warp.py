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

The parts it is built from: the anchors and face rings (:mod:`engine.warping.anchors`), the fold-over checks
(:mod:`engine.warping.folds`), the node grids, patches and remapping (:mod:`engine.warping.remapping`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike

from engine.errors import MienError, ShapeError
from engine.shapes.validation import check_shape
from engine.warping.anchors import RING_FACTORS, anchor_points, face_ring, face_size
from engine.warping.folds import JACOBIAN_FLOOR, check_lattice, jacobian_determinants, jacobian_stats, refine_minimum
from engine.warping.rbf import DEFAULT_KERNEL, RBFTransform, distance_factors, get_kernel, squared_distances
from engine.warping.remapping import BoxMap, _check_image, _Grid, _remap, _remap_layout, patch_pixels, smoothstep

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
#: Bisection steps when damping a folding displacement (precision 2⁻ⁿ of the displacement).
DAMPING_STEPS = 7
#: Gaussian σ and Wendland support radius as fractions of the face size (√ of its bounding-box area).
KERNEL_SCALE = {"gaussian": 0.1, "wendland": 0.8}  # Gaussian σ ≥ 0.15 folds on smiles (ill-conditioned)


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
