"""``mien bench warp``: median time of the face-aware warp (fast and exact paths, 1 MP and 12 MP), of a whole export
at 12 MP, and the paths' deviation from the exact map.

The field is face-like: the bundled Einstein photo's landmarks (iBUG-68 → face78) in a portrait crop (face ≈ a third
of the width) scaled to the image size, moved by an expression-like displacement (mouth corners up and out with the
cheeks and lips following smoothly, brows up, the jaw dropped so that the mouth opens: the seams are exercised).
Deviations are measured against the composite map evaluated exactly
(:meth:`engine.warping.face_warp.FaceWarper.backward_map`, float64) on a random sample of the support's pixels away from
the openings (inside them the map jumps, and they are composed, not warped). The machine's floor — one full-frame 1 MP
bilinear ``cv2.remap`` — is measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numpy as np

from engine.shapes.scheme import LandmarkScheme, load_scheme
from engine.shapes.shapes_io import load_shape

HELP = "time the face-aware warp (fast and exact paths, 1 MP and 12 MP, a 12 MP export) and its deviation from exact"
SAMPLES = Path(__file__).resolve().parents[2] / "resources" / "samples"
SIZES = {"1mp": (866, 1155), "12mp": (3000, 4000)}  # (width, height), 3:4 portrait
#: Pixels sampled for the deviations.
SAMPLE_PX = 200_000


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options: repetitions and which sizes to run.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The benchmark's sub-parser of ``mien bench``.
    """
    p.add_argument("--repeat", type=int, default=15, help="timed runs of the fast path (exact: a fifth, ≥ 3)")
    p.add_argument("--quick", action="store_true", help="1 MP only (skip the 12 MP runs)")


def face_scene(width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, source shape, target shape): the Einstein portrait at ``width``×``height`` and a smiling target.

    Parameters
    ----------
    width, height : int
        Image size in pixels.

    Returns
    -------
    image : ndarray of uint8, shape (height, width, 3)
        The portrait crop (face about a third of the width), borders reflected.
    source : ndarray, shape (78, 2)
        Its face78 landmarks in the image.
    target : ndarray, shape (78, 2)
        :func:`expression_target` of them.
    """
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
    distance to each mouth corner, the corners 5 % of the face width out and 7 % up; brows up 5 %.

    Parameters
    ----------
    source : ndarray, shape (n_points, 2)
        The face's landmarks, pixels.
    scheme : LandmarkScheme
        Their scheme; needs ``mouth_right_corner``, ``mouth_left_corner``, the brow and jaw groups.

    Returns
    -------
    ndarray, shape (n_points, 2)
        The target: also the lower lips and chin 6 % of the face width down and the jaw with them, most at its
        middle.
    """
    width = source[:, 0].max() - source[:, 0].min()
    corners = source[[scheme.index("mouth_right_corner"), scheme.index("mouth_left_corner")]]
    radius = abs(corners[1, 0] - corners[0, 0]) / 3
    target = source.copy()
    for corner, push in zip(corners, ([-0.05, -0.07], [0.05, -0.07])):
        bump = np.exp(-((source - corner) ** 2).sum(axis=1) / (2 * radius ** 2))
        target += bump[:, None] * np.multiply(push, width)
    brows = np.array(scheme.groups["right_brow"] + scheme.groups["left_brow"])
    target[brows, 1] -= 0.05 * width
    # The jaw drops by 6 % of the face width: the lower lips and the chin go down, the mouth opens.
    lower = [scheme.index(n) for n in scheme.names if n.startswith(("lower_lip_", "chin"))]
    jaw = np.array(scheme.groups["jaw"])
    target[lower, 1] += 0.06 * width
    target[jaw, 1] += 0.06 * width * np.clip(1.0 - np.abs(np.arange(len(jaw)) - len(jaw) // 2) / (len(jaw) / 2), 0, 1)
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


def remap_floor_ms(repeat: int = 15) -> float:
    """This machine's floor: median time of one full-frame 1 MP (1024²) bilinear ``cv2.remap`` of a BGR image.

    Parameters
    ----------
    repeat : int, default 15
        Timed runs.

    Returns
    -------
    float
        The median in milliseconds.
    """
    return float(np.median(_times_ms(floor_remap(), repeat)))


def floor_remap():
    """A callable doing one floor remap (:func:`remap_floor_ms`'s), to interleave with the timed runs.

    Returns
    -------
    callable
        No arguments; one full-frame 1 MP bilinear ``cv2.remap`` of a random BGR image.
    """
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (1024, 1024, 3), dtype=np.uint8)
    gx, gy = np.meshgrid(np.arange(1024, dtype=np.float32) + 0.3, np.arange(1024, dtype=np.float32) + 0.2)
    return lambda: cv2.remap(img, gx, gy, cv2.INTER_LINEAR)


def time_beside_floor(out: dict, key: str, fn, repeat: int, floor_key: str = "remap_1mp_floor_ms") -> None:
    """Time ``fn`` as :func:`_time` does, each run right after a floor remap (the second of two: with its data in the
    caches, as a floor measured on its own), so that a machine whose load changes during the run gives the floor of
    the same moments: ``key_ms``, ``key_best_ms``, ``floor_key`` (the
    median of the interleaved floors) and ``key_floors`` (``key_ms`` over it).

    Parameters
    ----------
    out : dict
        Results, updated.
    key : str
        Name of the timing.
    fn : callable
        What to time (no arguments).
    repeat : int
        Timed runs.
    floor_key : str, default "remap_1mp_floor_ms"
        Where the interleaved floor goes.
    """
    floor = floor_remap()
    times, floors = [], []
    for _ in range(repeat):
        floor()  # warms the floor's image and maps up again (the timed run before evicted them from the caches)
        floors.append(float(_times_ms(floor, 1)[0]))
        times.append(float(_times_ms(fn, 1)[0]))
    out[f"{key}_ms"] = float(np.median(times))
    out[f"{key}_best_ms"] = float(min(times))
    out[floor_key] = float(np.median(floors))
    out[f"{key}_floors"] = out[f"{key}_ms"] / out[floor_key]


def machine() -> dict:
    """What a timing depends on besides the code: the 1-minute load average and the BLAS threads.

    Returns
    -------
    dict
        ``load_average_1min``, ``cpus``, ``blas_threads`` (``OPENBLAS_NUM_THREADS`` as the process runs with it; the
        engine sets 1 unless told otherwise).
    """
    return {"load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count(),
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default")}


def _samples(result, warper, n: int, rng) -> np.ndarray:
    """(m, 2) integer pixels of the support's box, away (≥ 3 px) from every opening."""
    x0, y0, x1, y1 = result.box
    pts = np.column_stack([rng.integers(x0, x1, n), rng.integers(y0, y1, n)]).astype(np.float64)
    keep = np.ones(len(pts), bool)
    for seam in result.seams:
        keep &= ~seam.contains(pts, 3.0)
    return pts[keep]


def _deviation(result, pts: np.ndarray, truth: np.ndarray) -> np.ndarray:
    x0, y0 = result.box[:2]
    got = result.box_map[pts[:, 1].astype(int) - y0, pts[:, 0].astype(int) - x0]
    return np.hypot(got[:, 0] - truth[:, 0], got[:, 1] - truth[:, 1])


def run(args: argparse.Namespace) -> dict:
    """Run the timings and the deviation measurements; return the results.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    dict
        Load average, BLAS threads, ``remap_1mp_floor_ms``; per size the fast and exact medians and bests (``_ms``,
        ``_best_ms``; the fast 1 MP runs each after a floor remap: ``fast_1mp_floor_ms``, ``fast_1mp_floors``), the 12 MP export's, the deviations from the exact map (fast mean and p99, exact max and mean,
        px), the final minimum Jacobian and the damping.
    """
    from engine.warping.face_parts import FaceParts
    from engine.warping.face_warp import FaceWarper
    from engine.warping.synthesis import SynthesisSession

    repeat = max(int(args.repeat), 1)
    out: dict = {**machine(), "remap_1mp_floor_ms": remap_floor_ms()}
    parts = FaceParts.from_scheme(load_scheme("face78"))
    rng = np.random.default_rng(0)
    for label, (w, h) in SIZES.items():
        if args.quick and label != "1mp":
            continue
        image, source, target = face_scene(w, h)
        warper = FaceWarper(image, source, parts)
        fast = warper.warp(target)
        exact = warper.warp(target, exact=True)
        runs = repeat if label == "1mp" else max(3, repeat // 3)
        if label == "1mp":  # beside the floor of the same moments (fast_1mp_floors: the ratio)
            time_beside_floor(out, "fast_1mp", lambda: warper.warp(target), runs, "fast_1mp_floor_ms")
        else:
            _time(out, f"fast_{label}", lambda: warper.warp(target), runs)
        _time(out, f"exact_{label}", lambda: warper.warp(target, exact=True), max(3, repeat // 5))
        if label == "12mp":  # the whole export: session (mouth and eyes analysed) + exact render with the layers
            session = SynthesisSession(image, source)
            _time(out, "export_12mp", lambda: session.render_shape(target, exact=True), 3)
        truth_pts = _samples(exact, warper, SAMPLE_PX, rng)
        truth = warper.backward_map(exact.target_shape, truth_pts)
        edev = _deviation(exact, truth_pts, truth)
        fpts = truth_pts[(truth_pts[:, 0] >= fast.box[0]) & (truth_pts[:, 0] < fast.box[2])
                         & (truth_pts[:, 1] >= fast.box[1]) & (truth_pts[:, 1] < fast.box[3])]
        fdev = _deviation(fast, fpts, warper.backward_map(fast.target_shape, fpts))
        suffix = "" if label == "1mp" else "_12mp"
        out[f"fast{suffix}_mean_dev_px"] = float(fdev.mean())
        out[f"fast{suffix}_p99_dev_px"] = float(np.percentile(fdev, 99))
        out[f"exact{suffix}_max_dev_px"] = float(edev.max())
        out[f"exact{suffix}_mean_dev_px"] = float(edev.mean())
        out[f"min_jacobian{suffix}"] = float(exact.final_min_jacobian)
        out[f"damping{suffix}"] = float(exact.damping)
    out["load_average_1min_end"] = os.getloadavg()[0]
    return out
