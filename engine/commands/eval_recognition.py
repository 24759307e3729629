"""``mien eval-recognition DATASET [--folds K] [--json]``: expression recognition accuracy by person folds;
``mien eval-recognition --photos FOLDER --labels FILE [--json]``: the photo recogniser (appearance and shape fused) on
photos labelled by eye."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = ("leave-one-person-out accuracy of expression recognition (13-way, 7-way) beside a nearest-mean baseline, "
        "or the photo recogniser's accuracy on labelled photos (--photos, --labels)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the eval-recognition options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``eval-recognition`` subcommand's parser.
    """
    p.add_argument("dataset", type=Path, nargs="?", default=None,
                   help="labelled dataset <person>/<expression>.pts (e.g. CK+)")
    p.add_argument("--photos", type=Path, default=None,
                   help="folder of photos (landmarks beside them, else fitted) to recognise with --labels")
    p.add_argument("--labels", type=Path, default=None,
                   help="tab-separated labels of --photos: columns photo, expression (e.g. tests/data/"
                        "helen-test-expressions.tsv)")
    p.add_argument("--model", type=Path, default=None, help="expression model for --photos (default: the bundled one)")
    p.add_argument("--fit", action="store_true",
                   help="with --photos: fit every photo with the ASM even where landmarks lie beside it")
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
    from engine.errors import MienError
    from engine.shapes.dataset import Dataset
    from engine.progress import text_progress
    from engine.expressions.recognition_eval import evaluate

    if (args.photos is None) != (args.labels is None):
        raise MienError("--photos and --labels go together")
    if args.photos is not None:
        if args.dataset is not None:
            raise MienError("give either a CK+-style DATASET or --photos with --labels, not both")
        return run_photos(args)
    if args.dataset is None:
        raise MienError("give a labelled DATASET (e.g. CK+), or --photos FOLDER --labels FILE")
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


def run_photos(args: argparse.Namespace) -> int:
    """Recognise every labelled photo (fused appearance and shape) and print per-class accuracy beside each reader
    alone, the confident mistakes and what ``--from auto`` takes; photos that fail are named and left out.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments` (``photos``, ``labels``, ``model``, ``fit``, ``json``).

    Returns
    -------
    int
        0; a table (or one JSON object with ``--json``) on stdout.

    Raises
    ------
    MienError
        A folder that is missing, labels that cannot be read, or no labelled photo that could be recognised.
    """
    import sys

    from engine.commands._common import load_model
    from engine.errors import MienError
    from engine.expressions.fusion import Fusion
    from engine.expressions.recognition import Recogniser
    from engine.expressions.recognition_eval import SURE, read_photo_labels, summarise_photos
    from engine.progress import text_progress
    from engine.workflows.workflow import load_photo

    if not args.photos.is_dir():
        raise MienError(f"{args.photos}: no such folder")
    labels = read_photo_labels(args.labels)
    model = load_model(args.model)
    fusion = Fusion(Recogniser(model))
    truth, results, failed = [], [], []
    progress = None if args.json else text_progress("eval-recognition")
    for k, (name, label) in enumerate(labels.items()):
        try:
            photo = load_photo(args.photos / name, model.scheme, landmarks="fit" if args.fit else "auto")
            results.append(fusion.recognise(photo.image, photo.shape))
            truth.append(label)
        except MienError as exc:
            failed.append(name)
            print(f"eval-recognition: {name}: {str(exc).removeprefix(str(args.photos / name) + ': ')}",
                  file=sys.stderr)
        if progress is not None:
            progress(k + 1, len(labels), name)
    if not results:
        raise MienError(f"{args.labels}: none of its photos could be recognised in {args.photos}")
    summary = {**summarise_photos(truth, results), "failed": failed}
    if args.json:
        print(json.dumps(summary, sort_keys=True))
        return 0
    print(f"expression recognition on {summary['n_photos']} labelled photos in {args.photos}"
          + (" (landmarks fitted)" if args.fit else "")
          + (f" ({len(failed)} could not be read)" if failed else ""))
    print(f"{'label':<10}{'photos':>7}{'fused':>8}{'appearance':>12}{'shape':>8}{'auto takes':>12}")
    for c, r in summary["per_class"].items():
        print(f"{c:<10}{r['n']:>7}{100 * r['fused']:>7.1f}%{100 * r['appearance']:>11.1f}%{100 * r['shape']:>7.1f}%"
              f"{100 * r['auto']:>11.1f}%")
    print(f"fused accuracy {100 * summary['accuracy']:.1f}%; wrong with confidence >= {SURE}: "
          f"{summary['wrong_sure']}; auto takes an expression the photo does not show: "
          f"{summary['auto_wrong_expression']} (on neutral photos {summary['auto_non_neutral_on_neutral']})")
    return 0
