"""``mien bench asm``: median ASM timings on a 1 MP photo: detection, fit after detection, detection + fit, pinned
re-fit, and the machine's floor (one full-frame ``cv2.remap``) to compare machines by.

The photo is the bundled astronaut portrait (NASA, public domain) scaled to 1000×1000. The pinned re-fit is what the
GUI does on a drag release: start from the current shape, two points pinned (one moved by 6 px), no detection.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

import resources
from engine.fitting.asm import ActiveShapeModel, load_default_asm
from engine.fitting.asm_fitting import AsmFitter
from engine.errors import FitError
from engine.files.imageio import read_image

HELP = ("time the ASM on a 1 MP photo: face detection, fit (sdm, classic), detection + fit, pinned re-fit from the "
        "current shape, and one full-frame cv2.remap (the machine's floor)")


def add_arguments(p) -> None:
    """Options: repetitions and model.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The benchmark's sub-parser of ``mien bench``.
    """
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
    """Medians in milliseconds.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    dict
        ``megapixels``, ``detector``, ``detect_ms``; per method of the model ``fit_METHOD_ms``,
        ``detect_and_fit_METHOD_ms`` and ``pinned_refit_METHOD_ms``; ``floor_remap_ms``.

    Raises
    ------
    FitError
        The benchmark photo's face is not detected.
    ModelError
        A bad ``--model`` file.
    """
    model = load_default_asm() if args.model is None else ActiveShapeModel.load(args.model)
    image = cv2.resize(read_image(resources.path("samples", "astronaut.png")), (1000, 1000),
                       interpolation=cv2.INTER_CUBIC)
    det = AsmFitter(model).detect(image)
    if det is None:
        raise FitError("the benchmark photo's face was not detected")
    out = {"megapixels": image.shape[0] * image.shape[1] / 1e6, "detector": det.detector,
           "detect_ms": _median_ms(lambda: AsmFitter(model).detect(image), args.repeat)}
    for method in model.methods:
        fitter = AsmFitter(model, method=method)
        shape = fitter.fit_from_detection(image, det).shape
        pins = {36: tuple(shape[36]), 8: tuple(shape[8] + [0.0, 6.0])}
        out[f"fit_{method}_ms"] = _median_ms(lambda: fitter.fit_from_detection(image, det), args.repeat)
        out[f"detect_and_fit_{method}_ms"] = _median_ms(lambda: fitter.fit(image), args.repeat)
        out[f"pinned_refit_{method}_ms"] = _median_ms(lambda: fitter.refine(image, shape, pinned=pins), args.repeat)
    out["floor_remap_ms"] = _median_ms(lambda: _remap(image), args.repeat)
    return out


def _remap(image: np.ndarray) -> np.ndarray:
    """The machine's floor: one full-frame ``cv2.remap`` of the photo (identity map, bilinear)."""
    h, w = image.shape[:2]
    if _MAPS.get("shape") != (h, w):
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        _MAPS.update(shape=(h, w), x=xs, y=ys)
    return cv2.remap(image, _MAPS["x"], _MAPS["y"], cv2.INTER_LINEAR)


_MAPS: dict = {}
