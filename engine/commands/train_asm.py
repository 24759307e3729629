"""``mien train-asm DATASET -o MODEL``: train an Active Shape Model on a folder of NAME.jpg + NAME.pts faces."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

HELP = "train an Active Shape Model (profiles + refinement cascade) on labelled face photos"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the train-asm options."""
    p.add_argument("dataset", type=Path, help="folder of NAME.jpg + NAME.pts (68-point files are derived to face78)")
    p.add_argument("-o", "--output", type=Path, required=True, help="model file to write (.npz)")
    p.add_argument("--scheme", default="face78", help="landmark scheme (default face78)")
    p.add_argument("--classic-only", action="store_true", help="train only the classic 1995 model (no refinement)")
    p.add_argument("--limit", type=int, default=None, help="use only the first N faces (sorted by name)")


def run(args: argparse.Namespace) -> int:
    """Train and save; prints the training time and the model's size."""
    from engine.asm import ActiveShapeModel
    from engine.dataset import labelled_images
    from engine.progress import text_progress

    from engine.errors import DatasetError
    from engine.validation import check_limit, check_output_path

    check_output_path(args.output, "model output")
    items = labelled_images(args.dataset)[: check_limit(args.limit)]
    if len(items) < 2:
        raise DatasetError(f"{args.dataset}: {len(items)} labelled photo; an ASM needs at least two")
    t0 = time.perf_counter()
    model = ActiveShapeModel.from_images(items, scheme=args.scheme, progress=text_progress("train-asm"),
                                         refine=not args.classic_only)
    model.save(args.output)
    print(f"trained on {len(items)} faces in {time.perf_counter() - t0:.1f} s; "
          f"{model.pdm.n_modes} shape modes; methods {', '.join(model.methods)}; "
          f"wrote {args.output} ({args.output.stat().st_size / 1e6:.2f} MB)")
    return 0
