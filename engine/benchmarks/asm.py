"""``mien bench asm``: median ASM timings on a 1 MP photo: detection, fit after detection, pinned re-fit.

The photo is the bundled astronaut portrait (NASA, public domain) scaled to 1000×1000. The pinned re-fit is what the
GUI does on a drag release: start from the current shape, two points pinned (one moved by 6 px), no detection.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

import resources
from engine.asm import ActiveShapeModel, load_default_asm
from engine.detect import detect_face
from engine.errors import FitError
from engine.imageio import read_image

HELP = "time the ASM on a 1 MP photo: face detection, fit (sdm, classic), pinned re-fit from the current shape"


def add_arguments(p) -> None:
    """Options: repetitions and model."""
    p.add_argument("--repeat", type=int, default=15, help="timed runs of each measurement")
    p.add_argument("--model", default=None, help="ASM model (.npz); default: the bundled one")


def _median_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - t0))
    return float(np.median(times))


def run(args) -> dict:
    """Medians in milliseconds."""
    model = load_default_asm() if args.model is None else ActiveShapeModel.load(args.model)
    image = cv2.resize(read_image(resources.path("samples", "astronaut.png")), (1000, 1000),
                       interpolation=cv2.INTER_CUBIC)
    det = detect_face(image)
    if det is None:
        raise FitError("the benchmark photo's face was not detected")
    out = {"megapixels": image.shape[0] * image.shape[1] / 1e6, "detect_ms": _median_ms(lambda: detect_face(image), args.repeat)}
    for method in model.methods:
        shape = model.fit(image, det, method=method).shape
        pins = {36: tuple(shape[36]), 8: tuple(shape[8] + [0.0, 6.0])}
        out[f"fit_{method}_ms"] = _median_ms(lambda: model.fit(image, det, method=method), args.repeat)
        out[f"pinned_refit_{method}_ms"] = _median_ms(
            lambda: model.fit(image, shape, pinned=pins, method=method), args.repeat)
    return out
