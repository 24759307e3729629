"""Backward maps over a box of the image and how they are applied: the grid of map nodes that ``cv2.resize``
upsamples exactly, feathered patches of pixels around control points, :class:`BoxMap` (a result's map, the identity
outside its box), and ``cv2.remap`` in the layout it is fastest on, for every pixel type it takes."""

from __future__ import annotations

from functools import cached_property, lru_cache

import cv2
import numpy as np

from engine.errors import ImageError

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


@lru_cache(maxsize=32)
def _patch_offsets(radius: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x offsets, y offsets, owner) of :func:`patch_pixels`' square of side 2 radius + 1 around each of ``n`` points
    (read-only, shared: they depend on the radius and the number of points only)."""
    off = np.arange(-radius, radius + 1)
    ox, oy = np.meshgrid(off, off)
    ox, oy = ox.ravel(), oy.ravel()
    owner = np.repeat(np.arange(n), off.size ** 2)
    for a in (ox, oy, owner):
        a.flags.writeable = False
    return ox, oy, owner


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
    ox, oy, owner = _patch_offsets(int(radius), len(points))
    base = np.rint(points).astype(np.intp)
    xs = (base[:, 0:1] + ox).ravel()
    ys = (base[:, 1:2] + oy).ravel()
    dist = np.hypot(xs - points[owner, 0], ys - points[owner, 1])
    ok = np.flatnonzero((xs >= lo[0]) & (xs <= hi[0]) & (ys >= lo[1]) & (ys <= hi[1]) & (dist < radius))
    # Rasterise into the points' bounding box: each pixel's distance to its nearest point (an unbuffered minimum, no
    # sort), then the nearest point's index written by the entries at that minimum in order (numpy assigns repeated
    # indices in order: of equal distances the last point wins, as a stable sort by falling distance had it).
    shape = (hi[1] - lo[1] + 1, hi[0] - lo[0] + 1)
    flat = (ys[ok] - lo[1]) * shape[1] + (xs[ok] - lo[0])
    d = dist[ok]
    box_d = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(box_d, flat, d)
    by = np.flatnonzero(np.isfinite(box_d))
    t = 1.0 - box_d[by] / radius
    weight = smoothstep(t).astype(np.float32)
    out = (by // shape[1] + lo[1], by % shape[1] + lo[0], weight)
    if nearest:
        win = d == box_d[flat]
        box_i = np.empty(shape[0] * shape[1], dtype=np.intp)
        box_i[flat[win]] = owner[ok[win]]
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
