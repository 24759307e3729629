"""``mien eval-asm FOLDER``: NME of the ASM on labelled photos (68 iBUG points, outer-eye-corner normalised)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "evaluate the Active Shape Model on NAME.jpg + NAME.pts faces (NME, failures, detector misses, timings)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-asm options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``eval-asm`` subcommand's parser.
    """
    p.add_argument("folder", type=Path, help="folder of NAME.jpg + NAME.pts (68 iBUG points)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--model", type=Path, default=None, help="ASM model (.npz); default: the bundled one")
    p.add_argument("--method", default=None, help="sdm (default) or classic")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N faces")
    p.add_argument("--per-face", type=Path, default=None, metavar="FILE.csv",
                   help="write one CSV row per face (NME, detection, timings, start, confidence)")
    p.add_argument("--plot", type=Path, default=None, metavar="CED.png",
                   help="draw the cumulative error distribution (0…0.08 NME) as a picture")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the summary.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the summary on stdout (one ``name  value`` line each, or one JSON object with ``--json``),
        progress on stderr.

    Raises
    ------
    MienError
        A ``--plot`` extension that cannot be written, an output that may not be written, a bad ``--limit``;
        a bad ``--model`` (``ModelError``) or folder (the engine's one-line errors).
    """
    import numpy as np

    from engine.fitting.asm_eval import evaluate_faces, per_face_csv, plot_ced, summarise
    from engine.files.atomic import atomic_write_text
    from engine.commands.fit import load_asm
    from engine.errors import MienError
    from engine.files.imageio import WRITE_EXTENSIONS, write_image
    from engine.progress import text_progress
    from engine.shapes.validation import check_limit, check_output_path

    if args.plot is not None and args.plot.suffix.lower() not in WRITE_EXTENSIONS:
        raise MienError(f"{args.plot}: unsupported image format; use one of {', '.join(WRITE_EXTENSIONS)}")
    for path, what in ((args.per_face, "per-face output"), (args.plot, "plot output")):
        if path is not None:
            check_output_path(path, what)
    model = load_asm(args.model)
    # Progress goes to stderr in every mode: under --json stdout holds only the JSON object.
    scores = evaluate_faces(model, args.folder, method=args.method, limit=check_limit(args.limit),
                            progress=text_progress("eval-asm"))
    summary = summarise(scores)
    summary["method"] = args.method or model.methods[0]
    summary["detector"] = model.detector
    if args.per_face is not None:
        atomic_write_text(args.per_face, per_face_csv(scores))
    if args.plot is not None:
        write_image(args.plot, plot_ced({summary["method"]: np.array([s.nme for s in scores])}))
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        width = max(map(len, summary))
        for k, v in summary.items():
            if k == "ced":
                continue  # 81 points: in --json, or drawn by --plot
            print(f"{k:<{width}}  {v:.4f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
