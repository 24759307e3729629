"""``mien eval-asm FOLDER``: NME of the ASM on labelled photos (68 iBUG points, outer-eye-corner normalised)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "evaluate the Active Shape Model on NAME.jpg + NAME.pts faces (NME, failures, detector misses, timings)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-asm options."""
    p.add_argument("folder", type=Path, help="folder of NAME.jpg + NAME.pts (68 iBUG points)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--model", type=Path, default=None, help="ASM model (.npz); default: the bundled one")
    p.add_argument("--method", default=None, help="sdm (default) or classic")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N faces")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the summary."""
    from engine.asm_eval import evaluate_faces, summarise
    from engine.commands.fit import load_asm
    from engine.progress import text_progress

    from engine.validation import check_limit

    model = load_asm(args.model)
    scores = evaluate_faces(model, args.folder, method=args.method, limit=check_limit(args.limit),
                            progress=None if args.json else text_progress("eval-asm"))
    summary = summarise(scores)
    summary["method"] = args.method or model.methods[0]
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        width = max(map(len, summary))
        for k, v in summary.items():
            print(f"{k:<{width}}  {v:.4f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
