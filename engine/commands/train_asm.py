"""``mien train-asm DATASET -o MODEL``: train an Active Shape Model on a folder of NAME.jpg + NAME.pts faces."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

HELP = "train an Active Shape Model (profiles + refinement cascade) on labelled face photos"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the train-asm options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``train-asm`` subcommand's parser.
    """
    p.add_argument("dataset", type=Path, help="folder of NAME.jpg + NAME.pts (68-point files are derived to face78)")
    p.add_argument("-o", "--output", type=Path, required=True, help="model file to write (.npz)")
    p.add_argument("--scheme", default="face78", help="landmark scheme (default face78)")
    p.add_argument("--classic-only", action="store_true", help="train only the classic 1995 model (no refinement)")
    p.add_argument("--limit", type=int, default=None, help="use only the first N faces (sorted by name)")
    p.add_argument("--augment", default="", metavar="KINDS",
                   help="also train the cascade on augmented copies: comma-separated rotate,scale,blur,contrast,jpeg")
    p.add_argument("--n-augmented", type=int, default=1, metavar="N", help="augmented copies per face (with --augment)")
    p.add_argument("--calibrate", type=float, default=0.15, metavar="FRACTION",
                   help="faces held out of a calibration cascade to learn the fit confidence (0: no confidence); "
                        "below 100 faces the confidence learns from cross-validated fits of every face instead")


def run(args: argparse.Namespace) -> int:
    """Train and save; prints the training time and the model's size.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; one summary line on stdout, progress on stderr.

    Raises
    ------
    MienError
        An output that may not be written, an unknown ``--augment`` kind, ``--n-augmented`` below 0,
        ``--calibrate`` outside [0, 1), or a bad ``--limit``.
    DatasetError
        Fewer than two labelled photos.
    """
    from engine.fitting.asm_training import train_asm
    from engine.shapes.dataset import labelled_images
    from engine.progress import text_progress

    from engine.errors import DatasetError, MienError
    from engine.shapes.validation import check_limit, check_output_path

    from engine.fitting.asm_training import AUGMENTATIONS

    check_output_path(args.output, "model output")
    kinds = tuple(k.strip() for k in args.augment.split(",") if k.strip())
    unknown = [k for k in kinds if k not in AUGMENTATIONS]
    if unknown:
        raise MienError(f"--augment: unknown {', '.join(unknown)}; use {', '.join(AUGMENTATIONS)}")
    if args.n_augmented < 0 or not 0 <= args.calibrate < 1:
        raise MienError("--n-augmented must be ≥ 0 and --calibrate in [0, 1)")
    items = labelled_images(args.dataset)[: check_limit(args.limit)]
    if len(items) < 2:
        raise DatasetError(f"{args.dataset}: {len(items)} labelled photo; an ASM needs at least two")
    t0, c0 = time.perf_counter(), time.process_time()
    model = train_asm(items, scheme=args.scheme, progress=text_progress("train-asm"), refine=not args.classic_only,
                      augment=kinds, n_augmented=args.n_augmented if kinds else 0, calibrate=args.calibrate)
    model.save(args.output)
    print(f"trained on {len(items)} faces in {time.perf_counter() - t0:.1f} s ({time.process_time() - c0:.1f} s CPU); "
          f"{model.pdm.n_modes} shape modes; methods {', '.join(model.methods)}; "
          f"confidence {_confidence_words(model)}; "
          f"wrote {args.output} ({args.output.stat().st_size / 1e6:.2f} MB)")
    return 0


def _confidence_words(model) -> str:
    """What the model's confidence rests on, for the summary line."""
    conf = model.confidence
    if conf is None:
        return "none"
    return conf.support.describe() if conf.support is not None else "learnt (no support recorded)"
