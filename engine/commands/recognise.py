"""``mien recognise SHAPE.pts|PHOTO|FOLDER [--json]``: which expression a face shows, how strongly, how surely."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from engine.commands._common import load_model

HELP = ("recognise the expression (13 classes) and its strength from landmarks, or from a photo's face and "
        "landmarks together")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the recognise options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``recognise`` subcommand's parser.
    """
    p.add_argument("inputs", nargs="+", type=Path,
                   help="landmark files (.pts/.ljson/.csv), photos (their landmarks beside them, else fitted) "
                        "or folders of either (searched recursively)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--method", choices=("transfer", "hosvd", "nearest-mean"), default="transfer",
                   help="classifier (default transfer; see engine/expressions/recognition.py)")
    p.add_argument("--fit", action="store_true", help="fit photos with the ASM even where landmarks lie beside them")
    p.add_argument("--model", type=Path, default=None, help="expression model (.npz); default: the bundled one")


def find_inputs(inputs: list[Path], skipped: list[str] | None = None) -> list[Path]:
    """Files to recognise: those given, and in folders every photo plus every landmark file without a photo.

    Parameters
    ----------
    inputs : list of Path
        Files and folders from the command line; folders are searched recursively (hidden entries and
        ``dataset.json`` left out).
    skipped : list of str, optional
        Receives one line per symlink found leading out of its folder (never read) and per folder of an earlier
        batch's outputs left out.

    Returns
    -------
    list of Path
        The files given, in order, then each folder's photos and lone landmark files, sorted.

    Raises
    ------
    MienError
        An input that is neither a file nor a folder.
    """
    from engine.errors import MienError
    from engine.files.fileio import files_under
    from engine.shapes.shapes_io import LANDMARK_EXTENSIONS
    from engine.workflows.batch import find_photos

    out: list[Path] = []
    for item in inputs:
        if item.is_file():
            out.append(item)
            continue
        if not item.is_dir():
            raise MienError(f"{item}: no such file or folder")
        photos = [p for p, _ in find_photos([item], skipped=skipped)]
        stems = {p.with_suffix("") for p in photos}
        shapes, outside = files_under(item, lambda p: p.suffix.lower() in LANDMARK_EXTENSIONS
                                      and p.name != "dataset.json")
        if skipped is not None:
            skipped += [f"{p}: a link leading out of {item}; skipped" for p in outside]
        out += sorted(photos + [p for p in shapes if p.with_suffix("") not in stems])
    return out


def run(args: argparse.Namespace) -> int:
    """Recognise every input; a file that fails gets its one-line reason and the rest go on (exit 1 then).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        0 when every input was recognised, 1 when any failed; one line per input on stdout (a JSON object each
        with ``--json``, failures included), failures on stderr otherwise.

    Raises
    ------
    MienError
        A missing input, nothing to recognise, a bad ``--model`` (``ModelError``), or the failure of a single
        file given alone.
    """
    from engine.errors import MienError, warn_some
    from engine.expressions.fusion import Fusion, supports
    from engine.expressions.recognition import Recogniser
    from engine.shapes.annotation_reading import ANNOTATION_EXTENSIONS
    from engine.shapes.shapes_io import load_shape
    from engine.workflows.workflow import load_photo

    skipped: list[str] = []
    files = find_inputs(args.inputs, skipped)
    warn_some("recognise", skipped)
    if not files:
        raise MienError("nothing to recognise in " + ", ".join(str(p) for p in args.inputs))
    model = load_model(args.model)
    rec = Recogniser(model, args.method)
    fusion = Fusion(rec) if args.method != "nearest-mean" and supports(model) else None
    single = len(files) == 1 and args.inputs[0].is_file()
    failed = 0
    for path in files:
        face = None
        try:
            if path.suffix.lower() in ANNOTATION_EXTENSIONS:  # as --landmarks reads them (imglab .xml too)
                shape, _ = load_shape(path, rec._scheme)
                result = rec.recognise(shape)
            else:  # a photo: its face's appearance read with its landmarks
                photo = load_photo(path, model.scheme, landmarks="fit" if args.fit else "auto")
                result = (rec.recognise(photo.shape) if fusion is None
                          else fusion.recognise(photo.image, photo.shape))
                face = which_face(photo) if photo.landmarks_from == "fit" else None
        except MienError as exc:
            if single:
                raise
            failed += 1
            reason = str(exc).removeprefix(f"{path}: ")
            if args.json:
                print(json.dumps({"file": str(path), "error": reason}))
            else:
                print(f"{path}: error: {reason}", file=sys.stderr)
            continue
        if args.json:
            print(json.dumps({"file": str(path), **result.as_dict(), **({"face": face} if face else {})}))
            continue
        where = "" if not face else f" [the face at {face['box']}, one of {face['faces']} found]"
        if hasattr(result, "taken"):
            taken, why = result.taken()
            print(f"{path}{where}: {result.expression} ({result.base}, strength {result.strength:.2f}, "
                  f"confidence {result.confidence:.2f}; appearance {result.appearance_base}, shape "
                  f"{result.shape.expression}; --from auto takes {taken}"
                  + ("" if taken == result.expression else f": {why}") + ")")
        else:
            print(f"{path}{where}: {result.expression} ({result.base}, strength {result.strength:.2f}, "
                  f"confidence {result.confidence:.2f})")
    return 1 if failed else 0


def which_face(photo) -> dict | None:
    """Which face a fitted photo's landmarks lie on, when the photo shows several.

    Parameters
    ----------
    photo : Photo
        A photo whose landmarks were fitted (:func:`engine.workflows.workflow.load_photo`).

    Returns
    -------
    dict or None
        ``{"box": [x, y, w, h], "faces": n}``: the landmarks' bounding box (pixels, rounded) and how many faces the
        detector finds; None when it finds one or none.
    """
    import numpy as np

    from engine.fitting.detect import detect_faces_yunet

    faces = detect_faces_yunet(photo.image)
    if len(faces) < 2:
        return None
    lo, hi = photo.shape.min(axis=0), photo.shape.max(axis=0)
    return {"box": [int(round(v)) for v in (*lo, *(hi - lo))], "faces": len(faces)}
