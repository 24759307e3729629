"""``mien eval-expressions DATASET [--test DATASET] [--json]``: landmark NME of expression prediction per method."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "leave-one-person-out (or train/test) landmark NME of expression prediction: none, mean-delta, paper, transfer"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-expressions options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``eval-expressions`` subcommand's parser.
    """
    p.add_argument("dataset", type=Path, help="training dataset <person>/<expression>.pts")
    p.add_argument("--test", type=Path, default=None, help="separate test dataset (default: leave-one-person-out)")
    p.add_argument("--scheme", default=None, help="landmark scheme (default: the dataset's, else face78)")
    p.add_argument("--folds", type=_folds, default=None, metavar="K|loo",
                   help="cross-validation folds by person (default 10; 'loo': leave-one-person-out)")
    p.add_argument("--magnitude", action="store_true",
                   help="also print how large the transfer synthesis from neutral is against the held-out truth "
                        "(gain of the truth onto it, per region; NME at larger gains)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object (NME as fractions); "
                   "progress still goes to stderr")


def _folds(text: str):
    """``--folds``: a whole number ≥ 2, or ``loo`` (leave-one-person-out, returned as 0)."""
    if text.strip().lower() in ("loo", "leave-one-out", "leave-one-person-out"):
        return 0
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number of folds (≥ 2) or 'loo'") from None
    if k < 2:
        raise argparse.ArgumentTypeError(f"{k}: at least 2 folds (or 'loo')")
    return k


def run(args: argparse.Namespace) -> int:
    """Evaluate and print a table (or JSON).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the NME table (or one JSON object with ``--json``) on stdout, progress and warnings on stderr.

    Raises
    ------
    DatasetError
        A dataset that cannot be opened or cannot train the expression model.
    """
    from engine.shapes.dataset import Dataset
    from engine.expressions.expression_eval import DEFAULT_FOLDS, METHODS, evaluate
    from engine.progress import text_progress

    train = Dataset.open(args.dataset, args.scheme)
    test = Dataset.open(args.test, train.scheme) if args.test is not None else None
    for ds in (train, test):
        if ds is not None:
            ds.warn_problems("eval-expressions")
    folds = DEFAULT_FOLDS if args.folds is None else (None if args.folds == 0 else args.folds)
    result = evaluate(train, test, folds=folds, progress=text_progress("eval-expressions"))
    if result["unmeasured"]:
        print(f"mien eval-expressions: warning: {len(result['unmeasured'])} held-out people not measured (their "
              f"fold's training people miss an expression): {', '.join(result['unmeasured'][:10])}", file=sys.stderr)
    if args.json:
        print(json.dumps(result, sort_keys=True))
        return 0
    protocol = "train/test" if test is not None else \
        "leave-one-person-out" if folds is None or result["folds"] == len(train.labelled_people) else \
        f"{result['folds']}-fold by person"
    print(f"NME (% of outer-eye-corner distance), {protocol}, {result['n_pairs']['from_any']} pairs")
    print(f"{'':<22}" + "".join(f"{m:>12}" for m in METHODS))
    for key in ("from_neutral", "from_any"):
        print(f"{key:<22}" + "".join(f"{100 * result[key][m]:>11.2f}%" for m in METHODS))
    for e, per in result["per_expression"].items():
        row = per["from_any"]
        if row["none"] is None:
            continue
        print(f"  → {e:<18}" + "".join(f"{100 * row[m]:>11.2f}%" for m in METHODS))
    if args.magnitude:
        _print_magnitude(result["magnitude"])
    return 0


def _print_magnitude(table: dict) -> None:
    """The magnitude table: per target expression from neutral, the gain of the truth onto the synthesis."""
    print("transfer from neutral against the truth: gain Σs·r/Σs·s (1 = as large as real faces along it; "
          "per region: gain @ synthesised RMS move, % eye distance), NME at gain 1 / 1.25 / 1.5, best gain")
    for e, row in table.items():
        parts = " ".join(f"{k} {v['gain']:.2f}@{100 * v['moves']:.1f}%" for k, v in row["regions"].items()
                         if k != "all")
        nme = " / ".join(f"{100 * row['nme_at_gain'][g]:.2f}" for g in ("1", "1.25", "1.5"))
        print(f"  {e:<18} n={row['n']:<3} gain {row['gain']:.2f}  rms {row['rms_ratio']:.2f}  {parts}  "
              f"NME {nme} %  best {row['best_gain']:.2f}")
