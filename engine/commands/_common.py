"""Options shared by the workflow commands (``animate``, ``batch``): where the landmarks come from, which
expression to render and with which model."""

from __future__ import annotations

import argparse
from pathlib import Path

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS


def add_landmark_arguments(p: argparse.ArgumentParser, *, per_photo: bool = False) -> None:
    """``--landmarks FILE`` / ``--fit``; neither means a landmark file beside the photo, else an ASM fit.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser; gets a mutually exclusive group.
    per_photo : bool, default False
        A command over many photos: ``--fit`` alone (no ``--landmarks``), help saying that each photo's own
        ``PHOTO.pts`` is used where there is one.
    """
    g = p.add_mutually_exclusive_group()
    if not per_photo:
        g.add_argument("--landmarks", type=Path, default=None,
                       help="landmarks of the face (.pts/.ljson/.csv); default: PHOTO.pts beside it, else --fit")
    g.add_argument("--fit", action="store_true",
                   help="always fit the landmarks with the bundled Active Shape Model"
                        + (" (default: PHOTO.pts beside each photo where there is one)" if per_photo else ""))


def landmarks_choice(args: argparse.Namespace) -> str | Path:
    """What :func:`engine.workflows.workflow.load_photo` takes: a file, ``"fit"`` or ``"auto"``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`add_landmark_arguments` (``landmarks`` may be absent).

    Returns
    -------
    str or Path
        The ``--landmarks`` file if given, else ``"fit"`` with ``--fit``, else ``"auto"``.
    """
    if getattr(args, "landmarks", None) is not None:
        return args.landmarks
    return "fit" if args.fit else "auto"


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--from``, ``--mode``, ``--kernel``, ``--model``, ``--fast``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    p.add_argument("--from", dest="source", default="auto", metavar="EXPRESSION",
                   help="expression the photo shows: auto (default: recognised from the landmarks, "
                        f"`mien recognise`) or one of {', '.join(EXPRESSIONS)}")
    p.add_argument("--mode", choices=("transfer", "paper"), default="transfer",
                   help="transfer: observed shape + model difference (default); paper: rebuild from the model")
    p.add_argument("--kernel", default="tps", help="RBF kernel: tps (default), gaussian, wendland")
    p.add_argument("--model", type=Path, default=None, help="expression model (.npz); default: the bundled one")
    p.add_argument("--fast", action="store_true", help="use the fast preview warp instead of the exact one")


def add_target_arguments(p: argparse.ArgumentParser) -> None:
    """``--expression``, ``--strength``, ``--blend`` as ``mien synth`` has them.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    p.add_argument("--expression", default="happy",
                   help=f"target expression: {', '.join(BASE_EXPRESSIONS)} (or BASE-moderate/-extreme), or neutral")
    p.add_argument("--strength", type=float, default=None,
                   help="strength 0 (neutral) … 0.5 (moderate) … 1 (extreme) … 1.5 (exaggerated); default 1")
    p.add_argument("--blend", action="append", default=[], metavar="EXPR=S",
                   help="add another expression at its own strength (repeatable), e.g. surprise=0.3")


def load_model(path: Path | None):
    """The expression model at ``path``, or the bundled one.

    Parameters
    ----------
    path : Path or None
        An expression model file (``--model``); None: the bundled default.

    Returns
    -------
    ExpressionModel
        The loaded model.

    Raises
    ------
    ModelError
        Missing, foreign, corrupt, tampered or inconsistent file.
    """
    from engine.expressions.expression import ExpressionModel, load_default_expression_model

    return load_default_expression_model() if path is None else ExpressionModel.load(path)


def check_source(source: str) -> str:
    """``auto`` or a valid expression id.

    Parameters
    ----------
    source : str
        The ``--from`` value.

    Returns
    -------
    str
        ``"auto"``, or the expression id as :func:`engine.shapes.validation.check_expression` returns it.

    Raises
    ------
    MienError
        Neither ``auto`` nor one of the 13 expression ids.
    """
    from engine.shapes.validation import check_expression

    return source if source == "auto" else check_expression(source)
