"""The face-aware warp: skin that is cut at the mouth and the eyes, confined to this face, checked for folds.

A face is not one elastic sheet. Opening a closed mouth cannot be done by stretching the thin strip of lip pixels
between the inner lip contours; closing an open one must not drag the teeth into the lips. So the backward map
(output pixel → source pixel) is cut along each *seam* (:class:`engine.warping.face_parts.Seam`: the inner lips, each
eye's lids):

* one thin-plate spline per side: the *upper* variant ``V0`` leaves out the lower chains of all seams, the variant
  ``V_k`` of seam k leaves out its upper chain (and the other seams' lower chains). Each side of a seam is thus
  moved by a smooth map that never sees the other side's points, and the two sides can part (or close) freely;
* per output pixel a side weight ``s_k`` picks the variant: between the seam's corners ``s_k`` is 1 above the
  middle of the target opening and 0 below (the jump lies inside the opening, which is composed, not warped); beyond
  the corners it blends smoothly over a cone widening with the distance from the corner (:data:`CONE`). The
  displacement is ``d = d0 + Σ_k (1 − s_k) (d_k − d0)``;
* all variants share their kernel centres (the target points and fixed anchors), so one kernel block serves them
  all (:class:`engine.warping.spline_variants._Variants`; the seams' outlines and side weights are
  :class:`engine.warping.seam_shapes.SeamShape`).

The map moves only this face: a window ``w`` is 1 inside the *core* — the convex hull of the source and target
points and a forehead above the brows (:data:`FOREHEAD`), grown by :data:`CORE_FACE` — and falls smoothly to 0 over
:data:`MARGIN_FACE` × face size, where fixed anchors hold the spline at zero displacement; beyond it the output is
the input, bit for bit (:meth:`FaceWarper.support`, :class:`engine.warping.support.Support`).

Fold-over is checked everywhere except inside the openings (:class:`engine.warping.fold_check.FoldCheck`): on the
map's grid cells but the seam boxes (where the map is composed per pixel), and analytically at rings of points
around every target point (the same check in every path, so that a preview and its export agree). Folds that remain are resolved where they arise: the target
points near the fold are moved back towards the source, step by step (:data:`DAMP_STEP`, within
:data:`DAMP_RADIUS` × face size); a global damping factor is the last resort, and is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike

from engine.warping.consistency import ShapeRules, inside_polygon
from engine.errors import MienError
from engine.warping.face_parts import FaceParts, Seam, face_frame
from engine.warping.fold_check import OPENING_GROW, REFINE_BELOW, STRAIN_CHECK, FoldCheck
from engine.warping.rbf import (DEFAULT_KERNEL, DEFAULT_REGULARISATION, get_kernel, solve_interpolant,
                                squared_distances)
from engine.shapes.validation import check_shape
from engine.warping.warp import (EXACT_DTYPE, BoxMap, EXACT_FACE_PX_PER_SPACING, EXACT_MAX_SPACING, FAST_SPACING,
                                 JACOBIAN_FLOOR, KERNEL_SCALE, _check_image, _Grid, _remap, _remap_layout,
                                 check_lattice, face_size, patch_pixels, refine_minimum, smoothstep)
# The warp's parts, each in its own module; named here too, where the warp's callers and tests look for them.
from engine.warping.seam_shapes import CONE, CONE_PX, SEAM_SAMPLES, SeamShape, _smooth_chains, monotone_cubic
from engine.warping.spline_variants import EVAL_CHUNK, _Variants
from engine.warping.support import (ANCHOR_POINTS, CORE_FACE, FOREHEAD, MARGIN_FACE, MARGIN_PX, SOFT_EDGE, Support,
                                    forehead_points)

#: Local damping: target points within DAMP_RADIUS × face size of a fold move back towards the source by
#: DAMP_STEP of their displacement per round (weighted by closeness), at most DAMP_ROUNDS rounds.
DAMP_RADIUS = 0.15
DAMP_STEP = 0.25
DAMP_ROUNDS = 4
#: Last resort: bisection steps of the global damping factor.
GLOBAL_STEPS = 7
#: Fast path: pixels within this radius of a target point get the grid map's error at that point taken off.
FAST_PATCH_RADIUS = 4
#: Exact path: the composite map evaluated exactly within this many node spacings of a target point.
EXACT_PATCH_CELLS = 4
#: Control points closer than this (px) merge.
MERGE_PX = 0.25


# -- results -------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FaceWarpResult(BoxMap):
    """A warped skin image and everything the warp did to get it.

    ``target_shape`` is the applied target (consistent, locally and, as a last resort, globally damped);
    ``requested_shape`` what was asked. ``foldover`` / ``min_jacobian`` / ``foldover_fraction`` describe the map
    for the consistent target before any damping; ``final_min_jacobian`` the map applied. ``keep`` (n,) is each
    point's local damping factor (1 = as asked), ``damping`` the global factor (1 unless the last resort was
    needed). The map is the identity outside ``box``; ``box_map`` holds it inside."""

    image: np.ndarray
    target_shape: np.ndarray
    requested_shape: np.ndarray
    consistent_shape: np.ndarray
    seams: tuple[SeamShape, ...]
    foldover: bool
    min_jacobian: float
    foldover_fraction: float
    final_min_jacobian: float
    final_foldover: bool
    damping: float
    keep: np.ndarray
    corrected: dict = field(default_factory=dict)
    box: tuple[int, int, int, int] = (0, 0, 0, 0)
    box_map: np.ndarray | None = field(default=None, repr=False)
    support: Support | None = field(default=None, repr=False)
    variants: _Variants | None = field(default=None, repr=False)
    origin: tuple[int, int] = (0, 0)  # where ``image`` sits in the photo (a region render is a crop)


@dataclass(frozen=True)
class Decision:
    """What a warp applies for a request, decided once (fast grid and analytic check points): the consistent
    target, each point's local damping ``keep``, the global ``damping``, and the fold diagnosis of the consistent
    target (``foldover``, ``min_jacobian``, ``foldover_fraction``) and of the applied one (``final_min_jacobian``).
    ``maps`` are the fast maps it was decided on (None for a decision carried over from another resolution)."""

    requested: np.ndarray
    consistent: np.ndarray
    corrected: dict
    applied: np.ndarray
    keep: np.ndarray
    damping: float
    foldover: bool
    min_jacobian: float
    foldover_fraction: float
    final_min_jacobian: float
    point_check: tuple | None = None
    maps: "_Maps | None" = None

    def scaled(self, scale: np.ndarray) -> "Decision":
        """The decision at another resolution: shapes mapped by ``p ↦ (p + ½) scale − ½`` (pixel centres), no maps.

        Parameters
        ----------
        scale : ndarray, shape (2,)
            The other resolution's size over this one's, per axis (x, y).

        Returns
        -------
        Decision
            The same damping and diagnosis with the shapes scaled, no maps and no point check.
        """
        def f(p):
            return (np.asarray(p) + 0.5) * scale - 0.5

        return Decision(f(self.requested), f(self.consistent), self.corrected, f(self.applied), self.keep,
                        self.damping, self.foldover, self.min_jacobian, self.foldover_fraction,
                        self.final_min_jacobian, None, None)


def _clip_box(box, width: int, height: int) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = (int(v) for v in box)
    x0, x1 = min(max(x0, 0), width), min(max(x1, 0), width)
    y0, y1 = min(max(y0, 0), height), min(max(y1, 0), height)
    if x1 <= x0 or y1 <= y0:
        raise MienError(f"region {tuple(box)} lies outside the {width}×{height} image")
    return x0, y0, x1, y1


def _intersect(a, b) -> tuple[int, int, int, int]:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = max(min(a[2], b[2]), x0), max(min(a[3], b[3]), y0)
    return x0, y0, x1, y1


# -- the warper ------------------------------------------------------------------------------------------------------

@dataclass
class _Maps:
    """One evaluation: the variants, support, seams, grid, per-pixel box map and the fold diagnosis."""

    target: np.ndarray
    variants: _Variants
    support: Support
    seams: list
    box: tuple[int, int, int, int]
    grid: _Grid
    coarse: np.ndarray  # (ny, nx, 2) composite at the nodes (absolute, image px)
    coarse_var: np.ndarray  # (ny, nx, V, 2) variant displacements at the nodes
    window: np.ndarray  # (ny, nx) window at the nodes
    sides: np.ndarray  # (ny, nx, K) side weights at the nodes
    min_jacobian: float = 1.0
    fold_fraction: float = 0.0
    folds: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    boxes: list = field(default_factory=list)
    boxed: list = field(default_factory=list)
    point_check: tuple = (float("inf"), None)

    @cached_property
    def node_stack(self) -> np.ndarray:
        """(ny, nx, 2V + 1 + K) float32 C-contiguous: variants, window and side weights at the nodes (every seam
        box upsamples from it: stacked once a frame)."""
        ny, nx = self.grid.ny, self.grid.nx
        stack = np.concatenate([self.coarse_var.reshape(ny, nx, -1), self.window[..., None], self.sides], axis=2)
        return np.ascontiguousarray(stack, dtype=np.float32)


class FaceWarper:
    """The face-aware warp of one image from one source shape to many targets (live previews cache it).

    >>> warper = FaceWarper(image, source_shape, parts)   # doctest: +SKIP
    >>> result = warper.warp(target_shape)                # doctest: +SKIP
    """

    def __init__(self, image: np.ndarray, source_shape: ArrayLike, parts: FaceParts, *,
                 kernel: str = DEFAULT_KERNEL) -> None:
        self._kernel = get_kernel(kernel)
        self.kernel = kernel
        self.image = _check_image(image)
        self.height, self.width = self.image.shape[:2]
        self.source_shape = check_shape(source_shape, parts.n_points, what="source shape")
        self.parts = parts
        self.size = face_size(self.source_shape)
        self.scale = KERNEL_SCALE.get(kernel, 1.0) * self.size
        self.seams: list[tuple[str, Seam]] = []
        if parts.mouth is not None:
            self.seams.append(("mouth", parts.mouth))
        self.seams += [(f"{e.name}_eye", e.lids) for e in parts.eyes]
        _, self.rot = face_frame(self.source_shape, parts)
        # Pupils are no control points of the skin: the eye layer carries them (their gaze is not the lids' motion).
        self.controls = np.setdiff1d(np.arange(parts.n_points), parts.pupils if self.seams else ())
        offset = self.source_shape.mean(axis=0)
        self.frame = (offset, float(np.sqrt(((self.source_shape - offset) ** 2).sum(axis=1).mean())) or 1.0)
        self.margin = max(MARGIN_PX, MARGIN_FACE * self.size)
        self.core = CORE_FACE * self.size
        self._forehead = forehead_points(self.source_shape, parts)
        self._layouts: dict = {}
        self.rules = ShapeRules(self.source_shape, parts)
        from engine.warping.consistency import delaunay

        tri = delaunay(self.source_shape)
        edges = np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1)
        self._edges = np.unique(edges, axis=0) if len(edges) else np.empty((0, 2), int)
        self._active_sets = self._actives()
        self._memo = None
        self._folds = FoldCheck(self.source_shape, self.controls, self._edges, self.size, self.width, self.height)

    # -- building blocks ------------------------------------------------------------------------------------------
    def support(self, target: np.ndarray) -> Support:
        """Where the warp to ``target`` may move pixels (hull of source, target and both foreheads + margins).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            A target shape, pixels.

        Returns
        -------
        Support
            The convex hull with the warper's core and margin.
        """
        pts = np.vstack([self.source_shape, target, self._forehead, forehead_points(target, self.parts)])
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        return Support(hull, self.core, self.margin)

    def seam_shapes(self, target: np.ndarray) -> list[SeamShape | None]:
        """Each seam as the target shows it (None where its corners coincide).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            A target shape, pixels.

        Returns
        -------
        list of SeamShape or None
            The mouth first (when the scheme has one), then each eye.
        """
        return SeamShape.many([(name, target[list(seam.upper)], target[list(seam.lower)]) for name, seam in self.seams],
                              self.rot[:, 1])

    def _actives(self) -> list[np.ndarray]:
        """Per variant, the landmarks it interpolates: V0 all controls but every seam's lower chain; V_k all but
        seam k's upper chain and the other seams' lower chains."""
        uppers = [set(seam.upper_only) for _, seam in self.seams]
        lowers = [set(seam.lower_only) for _, seam in self.seams]
        every_lower = set().union(*lowers) if lowers else set()
        actives = [[i for i in self.controls if i not in every_lower]]
        for k in range(len(self.seams)):
            leave = uppers[k] | (every_lower - lowers[k])
            actives.append([i for i in self.controls if i not in leave])
        return [np.asarray(a, dtype=int) for a in actives]

    def variants(self, target: np.ndarray, anchors: np.ndarray) -> _Variants:
        """The side variants of the backward spline (target → source) with ``anchors`` fixed: one kernel matrix
        over all centres, one bordered solve per variant over its rows (control points closer than MERGE_PX
        merge, their displacements averaged, as :meth:`engine.warping.rbf.RBFTransform.estimate` does).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            The target shape, pixels (the splines' centres with the anchors).
        anchors : ndarray, shape (k, 2)
            Points held fixed (e.g. :meth:`Support.ring`).

        Returns
        -------
        _Variants
            Weights and affine parts of every variant over the shared centres (anchors first).
        """
        n_a = len(anchors)
        centres = np.vstack([anchors, target])
        offset, norm = np.asarray(self.frame[0]), self.frame[1]
        u = (centres - offset) / norm
        disp = np.zeros((len(centres), 2))
        disp[n_a:] = (self.source_shape - target) / norm
        r2 = squared_distances(u, u)
        kmat = self._kernel.phi(r2.copy(), self.scale / norm)
        tol2 = (MERGE_PX / norm) ** 2
        n_var, n = len(self._active_sets), len(centres)
        close_all = np.triu(r2 <= tol2, 1)
        # All variants in one stacked solve: each variant's bordered system over all centres, the rows it leaves
        # out (and their columns) replaced by the identity with a zero right-hand side, so their weights are 0 and
        # the others solve exactly the variant's own system (the same equations, one LAPACK batch).
        system = np.zeros((n_var, n + 3, n + 3))
        system[:, :n, :n] = kmat
        system[:, np.arange(n), np.arange(n)] += DEFAULT_REGULARISATION
        system[:, :n, n:n + 2] = u
        system[:, :n, n + 2] = 1.0
        system[:, n:, :n] = np.swapaxes(system[:, :n, n:], 1, 2)
        rhs = np.zeros((n_var, n + 3, 2))
        any_close = bool(close_all.any())  # near-duplicate centres are rare: the rows then are the variants' own
        for v, (rows, left) in enumerate(self._variant_rows(n_a)):
            vals = disp[rows]
            close = np.argwhere(close_all[np.ix_(rows, rows)]) if any_close else ()
            if len(close):  # merge near-duplicates onto the first of each pair (their displacements averaged)
                drop = np.zeros(len(rows), bool)
                for i, j in close:
                    if not drop[i] and not drop[j]:
                        vals[i] = 0.5 * (vals[i] + vals[j])
                        drop[j] = True
                rows, vals = rows[~drop], vals[~drop]
                out = np.ones(n, bool)
                out[rows] = False
                left = np.flatnonzero(out)
            system[v, left, :] = 0.0
            system[v, :, left] = 0.0
            system[v, left, left] = 1.0
            rhs[v, rows] = vals
        sol = None
        try:
            sol = np.linalg.solve(system, rhs)
        except np.linalg.LinAlgError:
            pass
        if sol is None or not np.isfinite(sol).all():  # a singular variant: each on its own (least squares)
            sol = np.zeros((n_var, n + 3, 2))
            for v in range(n_var):
                rows = np.flatnonzero(system[v, :n, n + 2])  # the variant's own rows (the others' border is 0)
                sol[v, rows], sol[v, n:] = solve_interpolant(kmat[np.ix_(rows, rows)], u[rows], rhs[v, rows],
                                                             check_rank=False)
        weights = np.ascontiguousarray(np.moveaxis(sol[:, :n], 0, 1).reshape(n, 2 * n_var))
        affine = np.ascontiguousarray(np.moveaxis(sol[:, n:], 0, 1).reshape(3, 2 * n_var))
        return _Variants(self.kernel, centres, weights, affine, offset, norm, self.scale)

    def _variant_rows(self, n_anchors: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per variant, (its rows among ``n_anchors`` anchors + the landmarks: the anchors and its active points, the
        rows it leaves out); the same every frame for a warper, so built once per anchor count."""
        cache = self.__dict__.setdefault("_rows_cache", {})
        if n_anchors not in cache:
            n = n_anchors + self.parts.n_points
            out = []
            for active in self._active_sets:
                rows = np.concatenate([np.arange(n_anchors), n_anchors + active])
                left = np.ones(n, bool)
                left[rows] = False
                out.append((rows, np.flatnonzero(left)))
            cache[n_anchors] = out
        return cache[n_anchors]

    @staticmethod
    def _sides(seams: list, points: np.ndarray) -> np.ndarray:
        """(m, K) each seam's upper-side weight at ``points`` (1 where a seam is missing: it then uses V0)."""
        out = np.ones((len(points), max(len(seams), 1)))
        for k, seam in enumerate(seams):
            if seam is not None:
                out[:, k] = seam.side(points)
        return out[:, :len(seams)]

    @staticmethod
    def _combine(disp: np.ndarray, sides: np.ndarray) -> np.ndarray:
        """(m, 2) composite displacement ``d0 + Σ_k (1 − s_k)(d_k − d0)`` from (m, V, 2) variants and (m, K) sides."""
        coef = np.empty((len(disp), disp.shape[1]), dtype=disp.dtype)
        coef[:, 1:] = 1.0 - sides
        coef[:, 0] = 1.0 - coef[:, 1:].sum(axis=1)
        # Σ_v coef_v d_v term by term, in einsum's order (bit-identical to ``einsum("mv,mva->ma")``), but a few
        # whole-array steps: einsum over the strided views the seam boxes pass is ten times slower.
        out = coef[:, 0, None] * disp[:, 0]
        for v in range(1, disp.shape[1]):
            out += coef[:, v, None] * disp[:, v]
        return out

    def _region(self, support: Support, spacing: int) -> tuple[int, int, int, int]:
        lo, hi = support.bounds()
        x0, y0 = (int(v) for v in np.clip(np.floor(lo) - spacing, 0, [self.width, self.height]))
        x1, y1 = (int(v) for v in np.clip(np.ceil(hi) + spacing + 1, 0, [self.width, self.height]))
        if x1 <= x0 or y1 <= y0:
            return (0, 0, 0, 0)
        return x0, y0, x1, y1

    # -- evaluation ------------------------------------------------------------------------------------------------
    def backward_map(self, target_shape: ArrayLike, points: ArrayLike) -> np.ndarray:
        """The exact composite backward map for the (applied) ``target_shape`` at image ``points`` (m, 2), float64.

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        points : array_like, shape (m, 2)
            Output image points, pixels.

        Returns
        -------
        ndarray of float64, shape (m, 2)
            The source point each output point samples (no consistency rules or damping applied).

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        target = check_shape(target_shape, self.parts.n_points, what="target shape")
        support = self.support(target)
        variants = self.variants(target, support.ring())
        return self._exact(target, variants, support, self.seam_shapes(target), np.asarray(points, float).reshape(-1, 2))

    def _exact(self, target, variants: _Variants, support: Support, seams: list, pts: np.ndarray) -> np.ndarray:
        if not len(pts):
            return pts.copy()
        d = self._combine(variants.displacements(pts), self._sides(seams, pts))
        return pts + d * support.window(pts)[:, None]

    def _evaluate(self, target: np.ndarray, spacing: int, dtype=np.float32, points: tuple | None = None,
                  region: tuple[int, int, int, int] | None = None) -> _Maps:
        """Variants, support, the grid of composite node values over the support's box, and the fold check
        (``points``: the analytic check points' (min, folds) if already known — they do not depend on the grid)."""
        key = target.tobytes()
        if self._memo is not None and self._memo[0] == key:  # the same target again (the exact pass after the fast)
            support, variants, seams = self._memo[1:]
        else:
            support = self.support(target)
            variants = self.variants(target, support.ring())
            seams = self.seam_shapes(target)
            self._memo = (key, support, variants, seams)
        box = self._region(support, spacing)
        if region is not None:  # only the part shown, its nodes on the whole box's lattice (the same map values)
            part = _intersect(box, region)
            snap = lambda v, o: o + ((v - o) // spacing) * spacing  # noqa: E731
            box = _intersect(box, (snap(part[0], box[0]), snap(part[1], box[1]), part[2], part[3]))
        x0, y0, x1, y1 = box
        grid = _Grid(max(y1 - y0, 1), max(x1 - x0, 1), spacing)
        nodes = grid.nodes() + [x0, y0]
        disp = variants.displacements(nodes, dtype=dtype)
        window = support.window(nodes)
        sides = self._sides(seams, nodes)
        d = self._combine(disp.astype(np.float64), sides) * window[:, None]
        coarse = (nodes + d).astype(np.float32).reshape(grid.ny, grid.nx, 2)
        maps = _Maps(target, variants, support, seams, box, grid, coarse,
                     disp.astype(np.float32).reshape(grid.ny, grid.nx, -1, 2), window.reshape(grid.ny, grid.nx),
                     sides.astype(np.float32).reshape(grid.ny, grid.nx, -1))
        self._folds.check(maps, points)
        return maps

    def _box_pixels(self, maps: _Maps, box: tuple[int, int, int, int], own: int) -> np.ndarray:
        """(h, w, 2) float32 composite map over ``box`` around seam ``own``: the variants, window and the other
        seams' side weights upsampled bilinearly from the nodes (smooth there), this seam's side weight per pixel.

        The composite of :meth:`_combine` plane by plane (each channel a contiguous float64 plane): the same
        operations on every pixel, in the same order, so the same values; a few times fewer memory passes than over
        the interleaved channels."""
        x0, y0, x1, y1 = box
        gx0, gy0 = maps.box[:2]
        up = _upsample_part(maps.node_stack, maps.grid, (x0 - gx0, y0 - gy0, x1 - gx0, y1 - gy0))
        h, w = y1 - y0, x1 - x0
        n_var = maps.coarse_var.shape[2]
        nv2 = n_var * 2
        pts = np.empty((h * w, 2))  # the box's pixels, row by row
        pts[:, 0] = np.tile(np.arange(x0, x1, dtype=np.float64), h)
        pts[:, 1] = np.repeat(np.arange(y0, y1, dtype=np.float64), w)
        k_seams = n_var - 1
        if k_seams >= 8:  # numpy sums 8 or more terms pairwise: the interleaved path keeps its order
            flat = up.reshape(h * w, -1).astype(np.float64)
            sides = flat[:, nv2 + 1:]
            sides[:, own] = maps.seams[own].side(pts)
            d = self._combine(flat[:, :nv2].reshape(h * w, -1, 2), sides) * flat[:, nv2, None]
            return (pts + d).astype(np.float32).reshape(h, w, 2)
        # coef_k = 1 − s_k (this seam's s per pixel), coef_0 = 1 − Σ_k coef_k summed in order (as numpy's reduce
        # over fewer than 8 terms), composite = Σ_v coef_v d_v, times the window, plus the pixel.
        def plane(c: int) -> np.ndarray:  # one channel, widened in one pass from the interleaved upsampling
            return up[..., c].astype(np.float64).reshape(-1)

        coef = [1.0 - (maps.seams[own].side(pts) if k == own else plane(nv2 + 1 + k)) for k in range(k_seams)]
        total = coef[0].copy() if coef else np.zeros(h * w)
        for c in coef[1:]:
            total += c
        coef.insert(0, 1.0 - total)
        win = plane(nv2)
        out = []
        for a in range(2):
            acc = coef[0] * plane(a)
            for v in range(1, n_var):
                acc += coef[v] * plane(2 * v + a)
            acc *= win
            acc += pts[:, a]
            out.append(acc.astype(np.float32).reshape(h, w))
        return cv2.merge(out)

    # -- fold check (engine.warping.fold_check) -------------------------------------------------------------------
    def check_points(self, target_shape: ArrayLike) -> np.ndarray:
        """(m, 2) the points around the target points where every path checks the analytic Jacobian.

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.

        Returns
        -------
        ndarray, shape (m, 2)
            The target's control points and their ring lattice (:func:`engine.warping.warp.check_lattice`), inside the
            image.

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        target = check_shape(target_shape, self.parts.n_points, what="target shape")
        return self._folds.ring_points(target[self.controls])[0]

    # -- damping ----------------------------------------------------------------------------------------------------
    def _targets(self, consistent: np.ndarray, keep: np.ndarray, alpha: float = 1.0) -> np.ndarray:
        """The consistent target with each point's displacement kept by ``keep`` (and ``alpha``), made consistent
        again (scaling two partners differently could cross them)."""
        moved = self.source_shape + (alpha * keep)[:, None] * (consistent - self.source_shape)
        return self.rules.apply(moved).shape

    def _resolve(self, consistent: np.ndarray, spacing: int, dtype, *, avoid_foldover: bool, start=None):
        """(maps of the applied target, keep, global factor, first maps): damp locally near folds, then globally."""
        keep = np.ones(self.parts.n_points) if start is None else start[0].copy()
        alpha = 1.0 if start is None else start[1]
        target = self._targets(consistent, keep, alpha) if start is not None else consistent
        maps = first = self._evaluate(target, spacing, dtype)
        if not avoid_foldover:
            return maps, keep, alpha, first
        radius = DAMP_RADIUS * self.size
        for _ in range(DAMP_ROUNDS):
            if maps.min_jacobian >= JACOBIAN_FLOOR or not len(maps.folds):
                return maps, keep, alpha, first
            folds = maps.folds[:: max(1, len(maps.folds) // 256)]
            dist = np.sqrt(squared_distances(maps.target, folds)).min(axis=1)
            weight = smoothstep(np.clip(1.0 - dist / radius, 0.0, 1.0))
            if not (weight > 0).any():  # a fold far from every point: the nearest ones take it
                weight = (dist <= dist.min() + 1e-9).astype(float)
            keep = np.clip(keep - DAMP_STEP * weight, 0.0, 1.0)
            maps = self._evaluate(self._targets(consistent, keep, alpha), spacing, dtype)
        if maps.min_jacobian >= JACOBIAN_FLOOR:
            return maps, keep, alpha, first
        lo, hi, best = 0.0, alpha, None
        for _ in range(GLOBAL_STEPS):  # the last resort: one factor for the whole remaining displacement
            mid = 0.5 * (lo + hi)
            trial = self._evaluate(self._targets(consistent, keep, mid), spacing, dtype)
            if trial.min_jacobian >= JACOBIAN_FLOOR:
                lo, best = mid, trial
            else:
                hi = mid
        if best is None:
            return self._evaluate(self._targets(consistent, keep, 0.0), spacing, dtype), keep, 0.0, first
        return best, keep, lo, first

    # -- public -----------------------------------------------------------------------------------------------------
    def exact_spacing(self) -> int:
        """Node spacing of the exact path (1 px below 140 px faces, up to 4 px)."""
        return int(np.clip(self.size // EXACT_FACE_PX_PER_SPACING, 1, EXACT_MAX_SPACING))

    def warp(self, target_shape: ArrayLike, exact: bool = False, *, avoid_foldover: bool = True,
             image: np.ndarray | None = None, region: tuple[int, int, int, int] | None = None) -> FaceWarpResult:
        """Warp ``image`` (default: the warper's) so the source shape's content lands on ``target_shape``.

        The target is first made consistent (:func:`engine.warping.consistency.consistent_shape`), folds are then
        resolved locally (and globally as a last resort); ``exact`` renders with dense nodes, exact values near the
        points and bicubic resampling, else the fast path (8 px nodes, bilinear) — both decide the damping alike.
        ``region`` (x0, y0, x1, y1): render only that part of the image (the result's ``image`` is that crop).

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        exact : bool, default False
            The exact path (final renders); False: the fast path (previews).
        avoid_foldover : bool, default True
            Resolve folds by damping (locally, then globally).
        image : ndarray, optional
            An image of the warper's size to warp instead of its own.
        region : (int, int, int, int), optional
            The part to render.

        Returns
        -------
        FaceWarpResult
            The warped image and what the warp did (:meth:`decide`, :meth:`render`).

        Raises
        ------
        ShapeError
            A malformed target.
        MienError
            ``exact`` neither False nor True, or an image of another size (``ImageError`` for a bad one).
        """
        return self.render(self.decide(target_shape, avoid_foldover=avoid_foldover), exact, image=image,
                           region=region)

    def decide(self, target_shape: ArrayLike, *, avoid_foldover: bool = True) -> "Decision":
        """What the warp will apply for ``target_shape``: consistent, folds resolved (on the fast grid and the
        analytic check points, whatever the render's path, view or resolution).

        Parameters
        ----------
        target_shape : array_like, shape (n_points, 2)
            Target landmarks, pixels, one per source point.
        avoid_foldover : bool, default True
            Resolve folds by damping (locally, then globally).

        Returns
        -------
        Decision
            The requested, consistent and applied targets, the rules' corrections, the damping and the fast maps.

        Raises
        ------
        ShapeError
            Not finite ``(n_points, 2)`` points.
        """
        requested = check_shape(target_shape, self.parts.n_points, what="target shape")
        fix = self.rules.apply(requested)
        maps, keep, alpha, first = self._resolve(fix.shape, FAST_SPACING, np.float32, avoid_foldover=avoid_foldover)
        return Decision(requested, fix.shape, fix.moved, maps.target, keep, alpha, bool(first.min_jacobian <= 0),
                        first.min_jacobian, first.fold_fraction, maps.min_jacobian, maps.point_check, maps)

    def render(self, decision: "Decision", exact: bool = False, *, image: np.ndarray | None = None,
               region: tuple[int, int, int, int] | None = None) -> FaceWarpResult:
        """Render a :meth:`decide`-d target (this warper's own decision, or one scaled from another resolution's:
        a :class:`Decision` with only ``applied`` known renders as it is, unchecked).

        Parameters
        ----------
        decision : Decision
            What to apply (:meth:`decide`, or :meth:`Decision.scaled`).
        exact : bool, default False
            The exact path (dense nodes, bicubic); False: the fast path (its decided maps reused).
        image : ndarray, optional
            An image of the warper's size to warp instead of its own.
        region : (int, int, int, int), optional
            ``(x0, y0, x1, y1)``: render only that part (clipped to the image).

        Returns
        -------
        FaceWarpResult
            The warped image (the region's crop with ``region``) and the decision's diagnosis with the map applied.

        Raises
        ------
        MienError
            ``exact`` neither False nor True, or an image of another size (``ImageError`` for a bad one).
        """
        if exact not in (False, True):
            raise MienError(f"exact must be False or True, got {exact!r}")
        img = self.image if image is None else _check_image(image)
        if img.shape[:2] != self.image.shape[:2]:
            raise MienError("the image to warp must have the warper's size")
        if region is not None:
            region = _clip_box(region, self.width, self.height)
        maps = decision.maps
        points = decision.point_check if decision.point_check is not None else (float("inf"), np.empty((0, 2)))
        if exact or maps is None:  # the decided target, rendered on its own grid (a view: over its region only)
            spacing = self.exact_spacing() if exact else FAST_SPACING
            maps = self._evaluate(decision.applied, spacing, EXACT_DTYPE if exact else np.float32, points, region)
        interpolation = cv2.INTER_CUBIC if exact else cv2.INTER_LINEAR
        box = maps.box if region is None else _intersect(maps.box, region)  # the decision's maps cover the whole box
        box_map = still = None
        if box[2] > box[0] and box[3] > box[1]:
            # Assembled over the view's part only (grown so that the patches' residuals at the points just outside
            # it are sampled as in the whole box): the same pixels as the whole box's map cropped.
            g = FAST_PATCH_RADIUS + 2
            grown = box if region is None else _intersect(maps.box, (box[0] - g, box[1] - g, box[2] + g, box[3] + g))
            box_map = self._assemble(maps, exact, grown)
            if grown != box:
                sl = np.s_[box[1] - grown[1]:box[3] - grown[1], box[0] - grown[0]:box[2] - grown[0]]
                box_map = np.ascontiguousarray(box_map[sl])
            gx0, gy0 = maps.box[:2]
            still = _upsample_part(np.ascontiguousarray(maps.window[..., None], dtype=np.float32), maps.grid,
                                   (box[0] - gx0, box[1] - gy0, box[2] - gx0, box[3] - gy0))[..., 0] <= 0
        out = self._render(img, box, box_map, still, interpolation, region)
        low = min(maps.min_jacobian, decision.final_min_jacobian)
        return FaceWarpResult(out, maps.target, decision.requested, decision.consistent,
                              tuple(s for s in maps.seams if s is not None), decision.foldover, decision.min_jacobian,
                              decision.foldover_fraction, low, bool(low <= 0), decision.damping, decision.keep,
                              decision.corrected, box, box_map, maps.support, maps.variants,
                              (0, 0) if region is None else region[:2])

    def _assemble(self, maps: _Maps, exact: bool, part: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """(h, w, 2) float32 per-pixel map over ``part`` of the maps' box (default: all of it): the upsampled nodes,
        the seam boxes per pixel, and the patches around the target points (the grid's known error off, fast; the
        exact map, exact)."""
        x0, y0, x1, y1 = maps.box if part is None else part
        gx0, gy0 = maps.box[:2]
        box_map = _upsample_part(maps.coarse, maps.grid, (x0 - gx0, y0 - gy0, x1 - gx0, y1 - gy0))
        if maps.grid.spacing == 1 or not box_map.flags.writeable:  # a view of the nodes themselves: not to be changed
            box_map = box_map.copy()  # (else a crop of this call's own upsampling, written in place)
        for seam_box, k in maps.boxed:
            bx0, by0, bx1, by1 = _intersect(seam_box, (x0, y0, x1, y1))
            if bx1 > bx0 and by1 > by0:
                box_map[by0 - y0:by1 - y0, bx0 - x0:bx1 - x0] = self._box_pixels(maps, (bx0, by0, bx1, by1), k)
        pts = maps.target[self.controls]
        if exact:
            radius = EXACT_PATCH_CELLS * maps.grid.spacing
            if maps.grid.spacing > 1:
                ys, xs, weight = patch_pixels(pts, radius, self.height, self.width)
                inside = (ys >= y0) & (ys < y1) & (xs >= x0) & (xs < x1)
                ys, xs, weight = ys[inside], xs[inside], weight[inside]
                values = self._exact(maps.target, maps.variants, maps.support, maps.seams,
                                     np.column_stack([xs, ys]).astype(np.float64)).astype(np.float32)
                cur = box_map[ys - y0, xs - x0]
                box_map[ys - y0, xs - x0] = cur + weight[:, None] * (values - cur)
        else:
            ys, xs, weight, nearest = patch_pixels(pts, FAST_PATCH_RADIUS, self.height, self.width, nearest=True)
            inside = (ys >= y0) & (ys < y1) & (xs >= x0) & (xs < x1)
            ys, xs, weight, nearest = ys[inside], xs[inside], weight[inside], nearest[inside]
            grid_at = bilinear(box_map, pts - [x0, y0])
            residual = (self.source_shape[self.controls] - grid_at).astype(np.float32)
            residual[~np.isfinite(residual).all(axis=1)] = 0
            # Seam chain points sit on an opening's edge: their correction would reach across it.
            residual[self._chain_controls] = 0
            box_map[ys - y0, xs - x0] += weight[:, None] * residual[nearest]
        return box_map

    @cached_property
    def _chain_controls(self) -> np.ndarray:
        """(n_controls,) bool: the controls on a seam's upper or lower chain."""
        return np.isin(self.controls, [i for _, s in self.seams for i in s.upper_only + s.lower_only])

    def _render(self, image: np.ndarray, box, box_map: np.ndarray | None, still: np.ndarray | None,
                interpolation: int, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Remap ``box`` through ``box_map``; where ``still`` (beyond the window) the input pixels as they are; only
        ``region``'s crop of the image, if given."""
        rx0, ry0, rx1, ry1 = region if region is not None else (0, 0, self.width, self.height)
        out = image[ry0:ry1, rx0:rx1].copy()
        if box_map is None:
            return out
        x0, y0, x1, y1 = box
        key = (id(image), interpolation)
        if key not in self._layouts:
            if len(self._layouts) > 4:
                self._layouts.clear()
            self._layouts[key] = (image, _remap_layout(image, interpolation))
        src, restore = self._layouts[key][1]
        moved = restore(_remap(src, box_map, interpolation))
        still = still.reshape(moved.shape[:2])
        ix0, iy0, ix1, iy1 = max(x0, rx0), max(y0, ry0), min(x1, rx1), min(y1, ry1)  # the box may start before
        if ix1 > ix0 and iy1 > iy0:
            part = out[iy0 - ry0:iy1 - ry0, ix0 - rx0:ix1 - rx0]
            keep = ~still[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0]
            _masked_copy(part, moved[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0], keep)
        return out


def _masked_copy(dst: np.ndarray, src: np.ndarray, mask: np.ndarray) -> None:
    """``dst[mask] = src[mask]`` in place (``mask`` (h, w) bool, the images (h, w) or (h, w, c)): OpenCV's masked copy
    (~50× numpy's ``copyto(where=…)`` on a 1 MP face box), numpy's where OpenCV cannot write into ``dst``."""
    if dst.size and dst.dtype == src.dtype and dst.shape == src.shape and (dst.ndim == 2 or dst.shape[2] <= 4):
        if cv2.copyTo(src, np.ascontiguousarray(mask).view(np.uint8), dst) is dst:
            return
    np.copyto(dst, src, where=mask if dst.ndim == 2 else mask[..., None])


def _upsample_part(coarse: np.ndarray, grid: _Grid, box: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w, c) the grid's bilinear upsampling (as :meth:`_Grid.upsample`) over ``box`` (x0, y0, x1, y1, relative to
    the grid's origin) only: resize the nodes that cover it."""
    s = grid.spacing
    x0, y0, x1, y1 = box
    if s == 1:
        return coarse[y0:y1, x0:x1]
    j0 = max(0, (x0 + grid.pad) // s - 1)
    i0 = max(0, (y0 + grid.pad) // s - 1)
    j1 = min(grid.nx, (x1 + grid.pad) // s + 2)
    i1 = min(grid.ny, (y1 + grid.pad) // s + 2)
    part = np.ascontiguousarray(coarse[i0:i1, j0:j1])
    full = cv2.resize(part, ((j1 - j0) * s, (i1 - i0) * s), interpolation=cv2.INTER_LINEAR)
    if full.ndim == 2:
        full = full[..., None]
    ox, oy = x0 - s * j0 + grid.pad, y0 - s * i0 + grid.pad
    return full[oy:oy + (y1 - y0), ox:ox + (x1 - x0)]


def bilinear(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(k, c) bilinear samples of an (h, w, c) array at (k, 2) points (clamped to the array).

    Parameters
    ----------
    m : ndarray, shape (h, w, c)
        The array (any dtype; sampled in float64).
    pts : ndarray, shape (k, 2)
        (x, y) positions.

    Returns
    -------
    ndarray of float64, shape (k, c)
        The samples.
    """
    h, w = m.shape[:2]
    x = np.clip(pts[:, 0], 0, w - 1.000001)
    y = np.clip(pts[:, 1], 0, h - 1.000001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def at(yy, xx):  # gathered, then widened: the field itself may be large
        return m[yy, xx].astype(np.float64)

    return ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1)) + fy * ((1 - fx) * at(y0 + 1, x0)
                                                                             + fx * at(y0 + 1, x0 + 1)))
