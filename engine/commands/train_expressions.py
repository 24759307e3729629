"""``mien train-expressions DATASET -o MODEL.npz``: train the HOSVD expression model on a ``<person>/<expression>``
set."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train the expression model (HOSVD of person × expression × shape) from a <person>/<expression>.pts dataset"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the train-expressions options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``train-expressions`` subcommand's parser.
    """
    p.add_argument("dataset", type=Path, help="dataset folder <person>/<expression>.pts (68-point files derive face78)")
    p.add_argument("-o", "--output", type=Path, required=True, help="model file to write (.npz)")
    p.add_argument("--scheme", default=None, help="landmark scheme (default: the dataset's, else face78)")
    p.add_argument("--person-rank", type=int, default=None, help="rank of the person mode of the HOSVD")
    p.add_argument("--regularisation", type=float, default=None,
                   help="fix λ of the person-vector prior instead of cross-validating it")


def run(args: argparse.Namespace) -> int:
    """Train, save atomically and print a one-line summary.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the summary line on stdout (and a second one for the skin detail learnt from the dataset's
        photos, where it has a neutral photo and another of the same person), progress and dataset warnings on
        stderr.

    Raises
    ------
    MienError
        An output that may not be written, or bad ``--person-rank`` or ``--regularisation`` values.
    DatasetError
        A dataset that cannot be opened or cannot train the model.
    """
    from engine.shapes.dataset import Dataset
    from engine.expressions.expression import ExpressionModel
    from engine.progress import text_progress

    from engine.shapes.validation import check_output_path

    check_output_path(args.output, "model output")
    dataset = Dataset.open(args.dataset, args.scheme)
    dataset.warn_problems("train-expressions")
    options = {}
    if args.person_rank is not None:
        options["person_rank"] = args.person_rank
    if args.regularisation is not None:
        options["regularisation"] = args.regularisation
    model = ExpressionModel.from_dataset(dataset, progress=text_progress("train-expressions"), **options)
    from dataclasses import replace

    from engine.warping.learnt_detail import learn_skin_ratios

    skin = learn_skin_ratios(model, dataset, progress=text_progress("train-expressions"))
    if skin is not None:  # photos beside the landmarks: the expressions' skin detail, learnt
        model = replace(model, skin=skin)
    model.save(args.output)
    n_cells = model.imputed.size
    print(f"{args.output}: {model.scheme.name} expression model over {', '.join(model.expressions)}; "
          f"{len(model.people)} people, "
          f"{int(model.imputed.sum())}/{n_cells} cells imputed, λ(paper) = {model.regularisation['paper']:g}, "
          f"deviation scale = {model.regularisation['deviation_scale']:g}, {args.output.stat().st_size / 1e6:.2f} MB")
    if skin is not None:
        learnt = ", ".join(f"{e} ({n})" for e, n in zip(skin.expressions, skin.people))
        print(f"{args.output}: skin detail learnt from photos (people per expression): {learnt}")
    return 0
