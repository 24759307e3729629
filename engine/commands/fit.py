"""``mien fit IMAGE``: fit the landmarks with the Active Shape Model, write them and/or an overlay picture."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from engine.errors import FitError, MienError, ShapeError, warn
from engine.shapes.validation import check_output_path

HELP = "fit face landmarks to a photo with the Active Shape Model"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the fit options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``fit`` subcommand's parser.
    """
    p.add_argument("image", type=Path, help="the photo")
    p.add_argument("-o", "--output", type=Path, default=None, help="write the landmarks (.pts/.ljson/.csv)")
    p.add_argument("--scheme", default=None, metavar="NAME|FILE",
                   help="scheme of the written landmarks (default ibug68, the 68 points other tools read; face78 "
                        "for all the ASM's points)")
    p.add_argument("--show", type=Path, default=None, metavar="OUT.png", help="write the photo with the fitted points")
    p.add_argument("--init-box", default=None, metavar="x,y,w,h", help="start from this face box instead of detecting")
    p.add_argument("--model", type=Path, default=None, help="ASM model (.npz); default: the bundled one")
    p.add_argument("--method", default=None, help="sdm (default: trained refinement) or classic (Cootes 1995)")
    p.add_argument("--json", action="store_true",
                   help="print the fit as one JSON object: points, confidence, predicted NME, start, detection")


def parse_box(text: str) -> tuple[float, float, float, float]:
    """``"x,y,w,h"`` → a box with positive size.

    Parameters
    ----------
    text : str
        The ``--init-box`` value: four comma-separated numbers.

    Returns
    -------
    (float, float, float, float)
        ``(x, y, w, h)`` in pixels.

    Raises
    ------
    MienError
        Not four numbers, or a width or height that is not positive.
    """
    try:
        box = tuple(float(v) for v in text.split(","))
    except ValueError:
        box = ()
    if len(box) != 4 or box[2] <= 0 or box[3] <= 0:
        raise MienError(f"--init-box {text!r}: expected x,y,w,h with positive width and height")
    return box  # type: ignore[return-value]


def load_asm(path: Path | None):
    """The model at ``path`` or the bundled default.

    Parameters
    ----------
    path : Path or None
        An ASM model file (``--model``); None: the bundled default.

    Returns
    -------
    ActiveShapeModel
        The loaded model.

    Raises
    ------
    ModelError
        A missing, foreign, corrupt or tampered model file.
    """
    from engine.fitting.asm import ActiveShapeModel, load_default_asm

    return load_default_asm() if path is None else ActiveShapeModel.load(path)


def draw_shape(image, shape, scheme):
    """An 8-bit BGR copy of ``image`` with the scheme's contours and the points drawn on it.

    Parameters
    ----------
    image : ndarray
        The photo, any layout :func:`engine.files.imageio.to_bgr8` takes.
    shape : ndarray, shape (n_points, 2)
        Landmarks in pixels.
    scheme : LandmarkScheme
        The landmarks' scheme, whose contours are drawn.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        The picture: contours in light blue, points as red dots, both sized by the face's diagonal.
    """
    import cv2
    import numpy as np

    from engine.files.imageio import to_bgr8

    out = to_bgr8(image).copy()
    size = float(np.linalg.norm(shape.max(axis=0) - shape.min(axis=0)))  # face diagonal sets the marks' size
    width = max(1, int(round(size / 250)))
    radius = int(round(16 * max(1.0, size / 130)))  # in 1/16 px
    pts = np.round(shape * 16).astype(np.int32)  # 4 fractional bits for sub-pixel drawing
    for c in scheme.contours:
        cv2.polylines(out, [pts[list(c.indices)]], c.closed, (255, 200, 0), width, cv2.LINE_AA, shift=4)
    for p in pts:
        cv2.circle(out, (int(p[0]), int(p[1])), radius, (0, 0, 255), -1, cv2.LINE_AA, shift=4)
    return out


def run(args: argparse.Namespace) -> int:
    """Fit, then write the outputs (nothing written on error).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the fit as JSON with ``--json``, else the points as ``x y`` lines when nothing is written;
        a doubtful fit's warning on stderr.

    Raises
    ------
    MienError
        An unsupported output extension, an output that may not be written, or a bad ``--init-box``.
    FitError, ShapeError
        The fit failed (the photo named in the message).
    """
    from engine.fitting.asm_fitting import AsmFitter
    from engine.files.imageio import WRITE_EXTENSIONS, read_image, write_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import LANDMARK_EXTENSIONS, write_landmarks

    if args.output is not None and args.output.suffix.lower() not in LANDMARK_EXTENSIONS:
        raise MienError(f"{args.output}: unsupported landmark format; use .pts, .ljson or .csv")
    if args.show is not None and args.show.suffix.lower() not in WRITE_EXTENSIONS:
        raise MienError(f"{args.show}: unsupported image format; use one of {', '.join(WRITE_EXTENSIONS)}")
    for path, what in ((args.output, "landmark output"), (args.show, "picture output")):
        if path is not None:
            check_output_path(path, what)
    box = parse_box(args.init_box) if args.init_box else None
    model = load_asm(args.model)
    image = read_image(args.image)
    try:
        fitter = AsmFitter(model, method=args.method)
        result = fitter.fit(image) if box is None else fitter.fit_from_bb(image, box)
    except (FitError, ShapeError) as exc:
        raise type(exc)(f"{args.image}: {exc}") from None
    scheme = load_scheme(model.scheme)
    if args.output is not None:
        write_landmarks(args.output, *output_shape(result.shape, scheme, args.scheme))
    if args.show is not None:
        write_image(args.show, draw_shape(image, result.shape, scheme))
    if result.warning is not None:
        warn("fit", f"{args.image}: {result.warning}")
    if args.json:
        print(json.dumps(fit_record(result, fitter.method), sort_keys=True))
    elif args.output is None and args.show is None:
        for x, y in result.shape:
            print(f"{x:.3f} {y:.3f}")
    return 0


def output_shape(shape, scheme, asked: str | None):
    """(shape, scheme) to write: in ``asked``, else iBUG-68 when the fit's scheme derives from it, else as fitted.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        The fitted landmarks.
    scheme : LandmarkScheme
        Their scheme.
    asked : str or None
        The ``--scheme`` value (a bundled name or a scheme file), or None.

    Returns
    -------
    shape : ndarray
        The landmarks in the output scheme.
    scheme : LandmarkScheme
        The output scheme.
    """
    from engine.shapes.scheme import load_scheme

    out = load_scheme(asked) if asked else load_scheme("ibug68") if "ibug68" in scheme.derivations else scheme
    return out.shape_from(shape, scheme)[0], out


def fit_record(result, method: str) -> dict:
    """A fit as JSON-ready data: points (0-based pixel centres), confidence, predicted NME, start and detection.

    Parameters
    ----------
    result : FitResult
        The fit.
    method : str
        The fitter's method (``"sdm"`` or ``"classic"``).

    Returns
    -------
    dict
        ``points``, ``confidence``, ``predicted_nme`` (None where NaN), ``probably_wrong``, ``warning``,
        ``start``, ``method`` and ``detection`` (detector, box, angle, score, points; None without a detection).
    """
    import math

    def num(v):
        return None if v is None or not math.isfinite(v) else round(float(v), 6)

    det = result.detection
    return {
        "points": [[round(float(x), 3), round(float(y), 3)] for x, y in result.shape],
        "confidence": num(result.confidence), "predicted_nme": num(result.predicted_nme),
        "probably_wrong": result.probably_wrong, "warning": result.warning, "start": result.start,
        "method": method,
        "detection": None if det is None else {
            "detector": det.detector, "box": [round(float(v), 2) for v in det.box], "angle": round(det.angle, 5),
            "score": num(det.score),
            "points": None if det.points is None else [[round(x, 2), round(y, 2)] for x, y in det.points]},
    }
