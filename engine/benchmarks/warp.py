"""``mien bench warp``: median time of the fast and exact warp paths at 1 MP and 12 MP, and the fast path's error.

The field is face-like: the bundled Einstein photo's landmarks (iBUG-68 → face78) in a portrait crop (face ≈ a third
of the width) scaled to the image size, moved by an expression-like displacement (mouth corners up and out with the
cheeks and lips following smoothly, brows up). Deviations are measured against the RBF evaluated at every pixel in float64
(:meth:`~engine.warp.Warper.reference`): over the whole 1 MP image, and on a random sample of the face region's pixels at 12 MP.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from engine.scheme import LandmarkScheme, load_scheme
from engine.shapes_io import load_shape
from engine.warp import Warper, warp_image

HELP = "time the RBF warp (fast and exact paths, 1 MP and 12 MP) and the fast path's deviation from exact"
SAMPLES = Path(__file__).resolve().parents[2] / "resources" / "samples"
SIZES = {"1mp": (866, 1155), "12mp": (3000, 4000)}  # (width, height), 3:4 portrait


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options: repetitions and which sizes to run."""
    p.add_argument("--repeat", type=int, default=15, help="timed runs of the fast path (exact: a third, ≥ 3)")
    p.add_argument("--quick", action="store_true", help="1 MP only (skip the 12 MP runs)")


def face_scene(width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, source shape, target shape): the Einstein portrait at ``width``×``height`` and a smiling target."""
    scheme = load_scheme("face78")
    shape, _ = load_shape(SAMPLES / "einstein.pts", scheme)
    photo = cv2.imread(str(SAMPLES / "einstein.jpg"), cv2.IMREAD_COLOR)
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    centre, face_w = (lo + hi) / 2, hi[0] - lo[0]
    crop_w = 3.0 * face_w
    crop_h = crop_w * height / width
    x0, y0 = centre[0] - crop_w / 2, centre[1] - 0.45 * crop_h
    k = width / crop_w
    affine = np.array([[k, 0, -k * x0], [0, k, -k * y0]])
    image = cv2.warpAffine(photo, affine, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    source = shape * k - k * np.array([x0, y0])
    return image, source, expression_target(source, scheme)


def expression_target(source: np.ndarray, scheme: LandmarkScheme) -> np.ndarray:
    """A smile with raised brows: every point moves by a Gaussian bump (radius a third of the mouth width) of its
    distance to each mouth corner, the corners 5 % of the face width out and 7 % up; brows up 5 %."""
    width = source[:, 0].max() - source[:, 0].min()
    corners = source[[scheme.index("mouth_right_corner"), scheme.index("mouth_left_corner")]]
    radius = abs(corners[1, 0] - corners[0, 0]) / 3
    target = source.copy()
    for corner, push in zip(corners, ([-0.05, -0.07], [0.05, -0.07])):
        bump = np.exp(-((source - corner) ** 2).sum(axis=1) / (2 * radius ** 2))
        target += bump[:, None] * np.multiply(push, width)
    brows = np.array(scheme.groups["right_brow"] + scheme.groups["left_brow"])
    target[brows, 1] -= 0.05 * width
    return target


def _times_ms(fn, repeat: int) -> np.ndarray:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * np.array(times)


def _time(out: dict, key: str, fn, repeat: int) -> None:
    """``key_ms``: median of ``repeat`` runs; ``key_best_ms``: the fastest (closest to an idle machine)."""
    times = _times_ms(fn, repeat)
    out[f"{key}_ms"] = float(np.median(times))
    out[f"{key}_best_ms"] = float(times.min())


def _deviation(result, truth_x, truth_y, ys=None, xs=None) -> np.ndarray:
    if ys is None:
        return np.hypot(result.map_x - truth_x, result.map_y - truth_y).ravel()
    return np.hypot(result.map_x[ys, xs] - truth_x, result.map_y[ys, xs] - truth_y)


def run(args: argparse.Namespace) -> dict:
    """Run the timings and the deviation measurements; return the results."""
    repeat = max(int(args.repeat), 1)
    out: dict = {"load_average_1min": os.getloadavg()[0]}  # other jobs on this machine inflate the medians
    for label, (w, h) in SIZES.items():
        if args.quick and label != "1mp":
            continue
        image, source, target = face_scene(w, h)
        warper = Warper(image, source)
        fast = warper.warp(target)
        _time(out, f"fast_{label}", lambda: warper.warp(target), repeat if label == "1mp" else max(3, repeat // 3))
        _time(out, f"fast_{label}_oneshot", lambda: warp_image(image, source, target), max(3, repeat // 3))
        exact = warp_image(image, source, target, exact=True)
        _time(out, f"exact_{label}", lambda: warp_image(image, source, target, exact=True), max(3, repeat // 5))
        if label == "1mp":
            truth = warper.reference(target)
            tx, ty = truth.map_x, truth.map_y
            dev = _deviation(fast, tx, ty)
            out["fast_mean_dev_px"] = float(dev.mean())
            out["fast_p99_dev_px"] = float(np.percentile(dev, 99))
            out["fast_max_dev_px"] = float(dev.max())
            ring = _face_mask(source, h, w).ravel()
            out["fast_face_mean_dev_px"] = float(dev[ring].mean())
            out["fast_face_p99_dev_px"] = float(np.percentile(dev[ring], 99))
            edev = _deviation(exact, tx, ty)
            out["exact_mean_dev_px"] = float(edev.mean())
            out["exact_max_dev_px"] = float(edev.max())
            out["min_jacobian"] = float(fast.min_jacobian)
        else:
            # Per-pixel truth on samples: 200k pixels of the face region and 100k anywhere in the image.
            rng = np.random.default_rng(0)
            fy, fx = np.nonzero(_face_mask(source, h, w))
            pick = rng.choice(len(fy), size=min(len(fy), 200_000), replace=False)
            ys = np.concatenate([fy[pick], rng.integers(0, h, 100_000)])
            xs = np.concatenate([fx[pick], rng.integers(0, w, 100_000)])
            truth = warper.backward_map(target, np.column_stack([xs, ys]))
            face = np.arange(len(ys)) < len(pick)
            dev = _deviation(fast, truth[:, 0], truth[:, 1], ys, xs)
            out["fast_12mp_face_mean_dev_px"] = float(dev[face].mean())
            out["fast_12mp_mean_dev_px"] = float(dev[~face].mean())
            out["fast_12mp_p99_dev_px"] = float(np.percentile(dev[~face], 99))
            edev = _deviation(exact, truth[:, 0], truth[:, 1], ys, xs)
            out["exact_12mp_max_dev_px"] = float(edev.max())
    return out


def _face_mask(source: np.ndarray, height: int, width: int) -> np.ndarray:
    """Pixels inside the innermost fixed ring (where the warp moves anything)."""
    from engine.warp import RING_FACTORS, face_ring

    ring = face_ring(source, factor=RING_FACTORS[0])
    mask = np.zeros((height, width), dtype=np.uint8)
    cv2.fillPoly(mask, [np.rint(ring).astype(np.int32)], 1)
    return mask.astype(bool)
