"""``mien eval-recognition DATASET [--folds K] [--json]``: expression recognition accuracy by person folds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "leave-one-person-out accuracy of expression recognition (13-way, 7-way) beside a nearest-mean baseline"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-recognition options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``eval-recognition`` subcommand's parser.
    """
    p.add_argument("dataset", type=Path, help="labelled dataset <person>/<expression>.pts (e.g. CK+)")
    p.add_argument("--folds", type=int, default=None, help="K folds by person (default: leave one person out)")
    p.add_argument("--scheme", default=None, help="landmark scheme (default: the dataset's, else face78)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print a table (or JSON).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the accuracy table (or one JSON object with ``--json``) on stdout.

    Raises
    ------
    DatasetError
        A dataset that cannot be opened, or one with fewer than three people to train on.
    """
    from engine.shapes.dataset import Dataset
    from engine.progress import text_progress
    from engine.expressions.recognition_eval import evaluate

    ds = Dataset.open(args.dataset, args.scheme)
    ds.warn_problems("eval-recognition")
    ds.check_trainable(min_people=3)
    tensor, observed, people = ds.shape_tensor()
    result = evaluate(tensor, observed, ds.scheme, people, folds=args.folds,
                      progress=None if args.json else text_progress("eval-recognition"))
    if args.json:
        print(json.dumps(result, sort_keys=True))
        return 0
    protocol = "leave-one-person-out" if args.folds is None else f"{result['n_folds']} folds by person"
    print(f"expression recognition, {protocol}: {result['n_shapes']} shapes of {result['n_people']} people")
    print(f"{'method':<14}{'13-way':>9}{'7-way':>9}{'strength MAE':>14}{'confidence (right / wrong)':>30}")
    for meth, r in result["methods"].items():
        conf = f"{r['confidence_when_right_7'] or 0:.2f} / {r['confidence_when_wrong_7'] or 0:.2f}"
        mae = "" if r["strength_mae"] is None else f"{r['strength_mae']:.2f}"
        print(f"{meth:<14}{100 * r['accuracy_13']:>8.1f}%{100 * r['accuracy_7']:>8.1f}%{mae:>14}{conf:>30}")
    print(f"chance (13-way): {100 * result['chance_13']:.1f}%")
    return 0
