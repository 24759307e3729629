"""``mien eval-synthesis FOLDER``: what synthesis delivers on labelled photos, measured on the output pixels."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, NEUTRAL

HELP = ("evaluate synthesis on NAME.jpg + NAME.pts faces: delivered movement, fold-over, teeth area, iris shape and "
        "change beyond the face, measured on the outputs")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-synthesis options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``eval-synthesis`` subcommand's parser.
    """
    p.add_argument("folder", type=Path, help="folder of NAME.jpg + NAME.pts (manual landmarks)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--all", action="store_true", help="with --json, also every render's own measurements")
    p.add_argument("--model", type=Path, default=None, help="expression model (.npz); default: the bundled one")
    p.add_argument("--from", dest="source", default=NEUTRAL, metavar="EXPRESSION",
                   help=f"expression the photos show (default neutral): {', '.join(EXPRESSIONS)}")
    p.add_argument("--expressions", default=",".join(BASE_EXPRESSIONS),
                   help="comma-separated base expressions (default: all six)")
    p.add_argument("--strengths", default="1,1.5", help="comma-separated strengths (default 1,1.5)")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N photos")
    p.add_argument("--fast", action="store_true", help="measure the preview (fast) renders instead of the exports")
    p.add_argument("--judge", action="store_true",
                   help="also report, per expression, the share of outputs an independent appearance-based "
                        "recogniser (PyEmotion's network, never tuned against) reads as intended, beside the sources'")
    p.add_argument("--labels", type=Path, default=None, metavar="TSV",
                   help="by-eye labels (columns photo, expression): evaluate only the photos labelled as --from, "
                        "e.g. tests/data/helen-test-expressions.tsv")
    p.add_argument("--detail", type=float, default=1.0,
                   help="strength of the skin detail (creases, folds) on top of the warp; 0 = the warp alone")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the summary.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the per-expression table (or one JSON object with ``--json``) on stdout, progress on stderr.

    Raises
    ------
    MienError
        An unknown base expression in ``--expressions``, ``--strengths`` that are not numbers or out of range,
        nothing to evaluate, a bad ``--from``, ``--limit`` or ``--detail``, unreadable ``--labels``
        (``DatasetError``); a bad ``--model`` (``ModelError``).
    """
    from engine.commands.synth import _load_model
    from engine.errors import MienError
    from engine.progress import text_progress
    from engine.warping.synthesis_eval import evaluate_synthesis, scores_as_rows, summarise
    from engine.shapes.validation import check_expression, check_limit, check_strength

    expressions = tuple(e.strip() for e in args.expressions.split(",") if e.strip())
    for e in expressions:
        if e not in BASE_EXPRESSIONS:
            raise MienError(f"--expressions: unknown base expression {e!r}; expected: {', '.join(BASE_EXPRESSIONS)}")
    try:
        strengths = tuple(check_strength(float(v)) for v in args.strengths.split(",") if v.strip())
    except ValueError:
        raise MienError(f"--strengths {args.strengths!r}: expected numbers, e.g. 1,1.5") from None
    if not expressions or not strengths:
        raise MienError("nothing to evaluate: give at least one expression and one strength")
    check_expression(args.source)
    photos = None
    if args.labels is not None:
        from engine.warping.judge_eval import read_photo_labels

        photos = {name for name, e in read_photo_labels(args.labels).items() if e == args.source}
    from engine.warping.skin_detail import check_detail

    scores = evaluate_synthesis(args.folder, model=_load_model(args.model), source=args.source,
                                expressions=expressions, strengths=strengths, limit=check_limit(args.limit),
                                exact=not args.fast, judge=args.judge, photos=photos,
                                detail=check_detail(args.detail), progress=text_progress("eval-synthesis"))
    summary = summarise(scores)
    if args.judge:
        from engine.warping.judge_eval import judge_table

        summary["judge"] = judge_table(scores)
    if args.json:
        if args.all:
            summary["renders_scored"] = scores_as_rows(scores)
        print(json.dumps(summary, sort_keys=True))
        return 0
    print(f"{summary['photos']} photos, {summary['renders']} renders (from {args.source})")
    head = f"{'expression':<14}{'delivered med/p10':>18}{'folds':>7}{'damped':>8}{'teeth area':>12}" \
           f"{'iris aspect':>13}{'mouth flat':>12}{'sclera dE':>11}{'ring dL':>9}{'seam':>6}{'ΔE':>6}{'outside':>9}{'ms':>8}"
    print(head)
    for key, v in summary["per_expression"].items():
        d = v["delivered"]
        teeth = f"{v['teeth_area_ratio']['median']:.2f}" if v["teeth_area_ratio"] else "—"
        iris = f"{100 * v['iris_aspect_change']['median']:.1f}%" if v["iris_aspect_change"] else "—"
        flat = f"{100 * v['mouth_flat']['median']:.1f}%" if v["mouth_flat"] else "—"
        sclera = f"{v['sclera_delta_e']['median']:.1f}" if v.get("sclera_delta_e") else "—"
        ring = f"{v['iris_ring_drop']['median']:.1f}" if v.get("iris_ring_drop") else "—"
        seam = f"{v['mouth_seam']['median']:.2f}" if v.get("mouth_seam") else "—"
        de = f"{v['mouth_colour']['median']:.1f}" if v.get("mouth_colour") else "—"
        print(f"{key:<14}{d.get('median', float('nan')):>9.3f}/{d.get('p10', float('nan')):<8.3f}"
              f"{v['foldover_photos']:>7}{v['damped_photos']:>8}{teeth:>12}{iris:>13}{flat:>12}{sclera:>11}{ring:>9}"
              f"{seam:>6}{de:>6}"
              f"{v['outside_change']:>9.0f}{v['ms'].get('median', 0):>8.0f}")
    if args.judge:
        _print_judge(summary["judge"])
    print("targets met (strength 1): " + ", ".join(f"{k} {'yes' if ok else ('—' if ok is None else 'NO')}"
                                                    for k, ok in summary["targets_met"].items()))
    return 0


def _print_judge(table: dict) -> None:
    """The judge's table: per expression and strength, outputs read as intended beside the sources read so."""
    src = table["sources"]
    print(f"independent judge (PyEmotion), {src['n']} sources read as: "
          + ", ".join(f"{c} {v:.2f}" for c, v in src.items() if c != "n"))
    print(f"{'expression':<14}{'read as intended':>18}{'sources read so':>17}{'n':>6}")
    for key, v in table.items():
        if key != "sources":
            print(f"{key:<14}{v['read']:>18.2f}{v['sources']:>17.2f}{v['n']:>6}")
