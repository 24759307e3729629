"""``mien synth``: synthesise an expression on a photo and write the result (and optionally its landmarks)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, INTENSITIES, NEUTRAL, STRENGTH_OF
from engine.errors import FitError, ImageError, MienError, ShapeError, warn
from engine.shapes.validation import check_output_path

HELP = "synthesise a facial expression on a photo (same photo, new expression)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the synth options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``synth`` subcommand's parser.
    """
    p.add_argument("image", type=Path, help="the photo (any size, grey/colour, 8/16-bit)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--landmarks", type=Path, help="landmarks of the face (.pts/.ljson/.csv/labelme/COCO …; 68-point "
                     "files are derived to the model's scheme)")
    src.add_argument("--fit", action="store_true", help="fit the landmarks with the bundled Active Shape Model "
                     "(face78, mapped into the model's scheme)")
    p.add_argument("--from", dest="source", default="auto", metavar="EXPRESSION",
                   help="expression the photo shows: auto (default: recognised from the landmarks) or one of "
                        f"{', '.join(EXPRESSIONS)}")
    p.add_argument("--expression", default=None,
                   help=f"target expression: {', '.join(BASE_EXPRESSIONS)} (or BASE-moderate/-extreme), or neutral; "
                        "default happy (none with --like)")
    p.add_argument("--strength", type=float, default=None,
                   help="strength 0 (neutral) … 0.5 (moderate) … 1 (extreme) … 1.5 (exaggerated); default 1 (with "
                        "--like: of the copied expression, 1 = as the reference shows it)")
    p.add_argument("--blend", action="append", default=[], metavar="EXPR=S",
                   help="add another expression at its own strength (repeatable), e.g. surprise=0.3")
    p.add_argument("--like", type=Path, default=None, metavar="REF",
                   help="copy the expression another face shows: a photo (its landmarks beside it, else an ASM fit) "
                        "or a landmark file; its movement from its own estimated neutral, in this photo's frame")
    p.add_argument("--like-neutral", type=Path, default=None, metavar="REF0",
                   help="with a --like photo: the same person neutral (a second photo); the reference's expression "
                        "ratio image (its folds and creases, REF over REF0) is carried onto the output instead of the "
                        "model's skin detail, at --strength times --detail")
    p.add_argument("--region", action="append", default=[], metavar="REGION=S",
                   help="a factor per region on top of the expression (brows, eyes, mouth, jaw; 0 … 2, 1 = as is; "
                        "repeatable or comma-separated), e.g. mouth=0.5")
    p.add_argument("--mode", choices=("transfer", "paper"), default="transfer",
                   help="transfer: observed shape + model difference (default); paper: rebuild from the model")
    p.add_argument("--kernel", default="tps", help="RBF kernel: tps (default), gaussian, wendland")
    p.add_argument("--model", type=Path, default=None, help="expression model (.npz); default: the bundled one")
    p.add_argument("--fast", action="store_true", help="use the fast preview warp instead of the exact one")
    p.add_argument("--detail", type=float, default=1.0,
                   help="strength of the skin detail the expression compresses into the skin (folds, furrows, "
                        "forehead lines) on top of the warp: 0 = off, 1 = default, up to 3")
    p.add_argument("-o", "--output", type=Path, required=True, help="output image (.png, .jpg, .tif …)")
    p.add_argument("--save-landmarks", type=Path, default=None,
                   help="also write the landmarks the image shows (the applied target; .pts/.ljson/.csv), in the "
                        "scheme of --landmarks (else the model's)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: requested and applied landmarks, damping, fold-over, delivered ratios")


def parse_targets(expression: str, strength: float | None, blends: list[str]) -> dict[str, float]:
    """Turn ``--expression/--strength/--blend`` into a ``{base: strength}`` blend.

    Parameters
    ----------
    expression : str
        ``neutral``, a base expression, or ``BASE-moderate`` / ``BASE-extreme``.
    strength : float or None
        ``--strength``; None: 1 for a base expression, its intensity's strength (0.5, 1) for ``BASE-INTENSITY``.
    blends : list of str
        ``--blend`` values, each ``EXPRESSION=STRENGTH``.

    Returns
    -------
    dict of str to float
        Strength per base expression; empty for neutral without blends. Names and strengths are not checked
        here (:func:`engine.shapes.validation.check_targets` does).

    Raises
    ------
    MienError
        An unknown expression, a non-zero ``strength`` with neutral, a blend without ``=`` or with a strength
        that is not a number, or an expression given twice.
    """
    targets: dict[str, float] = {}
    base, _, intensity = expression.partition("-")
    if expression == NEUTRAL:
        if strength not in (None, 0.0):
            raise MienError("--strength makes no sense with --expression neutral")
    elif base in BASE_EXPRESSIONS and (not intensity or intensity in INTENSITIES):
        default = STRENGTH_OF[intensity] if intensity else 1.0
        targets[base] = default if strength is None else strength
    else:
        raise MienError(f"unknown expression {expression!r}; expected neutral or one of: {', '.join(BASE_EXPRESSIONS)}"
                        " (optionally with -moderate/-extreme)")
    for item in blends:
        name, sep, value = item.partition("=")
        if not sep:
            raise MienError(f"--blend {item!r}: expected EXPRESSION=STRENGTH, e.g. surprise=0.3")
        try:
            s = float(value)
        except ValueError:
            raise MienError(f"--blend {item!r}: strength {value!r} is not a number") from None
        if name in targets:
            raise MienError(f"--blend {item!r}: {name} is given twice")
        targets[name] = s
    return targets


def run(args: argparse.Namespace) -> int:
    """Validate everything, synthesise, then write outputs atomically (nothing is written on error).

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; ``wrote OUTPUT`` (or one JSON object with ``--json``) on stdout, warnings about what was
        not delivered and the recognised source expression on stderr.

    Raises
    ------
    MienError
        Bad targets, regions or ``--like`` use, an unsupported output extension, an output that may not be
        written, or an expression the model does not know; the engine's one-line errors (``ImageError``,
        ``ShapeError``, ``FitError``, ``ModelError`` …) naming the photo or landmark file they concern.
    """
    from engine.files.imageio import WRITE_EXTENSIONS, read_image, write_image
    from engine.shapes.shapes_io import LANDMARK_EXTENSIONS, load_shape, write_landmarks
    from engine.expressions.regions import parse_regions
    from engine.shapes.validation import check_targets

    regions = parse_regions(args.region)
    check_like(args.like, args.expression)
    if args.like_neutral is not None and (args.like is None or args.like.suffix.lower() in LANDMARK_EXTENSIONS
                                          or args.like_neutral.suffix.lower() in LANDMARK_EXTENSIONS):
        raise MienError("--like-neutral REF0.jpg needs --like REF.jpg: two photos of the reference, expressive and "
                        "neutral (their ratio image is the expression's detail)")
    like_strength = 1.0
    if args.like is not None:  # --strength is the copy's; --blend adds expressions on top of it
        from engine.shapes.validation import check_strength

        like_strength = 1.0 if args.strength is None else check_strength(args.strength, what="--strength")
        targets = check_targets(parse_targets(NEUTRAL, None, args.blend))
    else:
        targets = check_targets(parse_targets(args.expression or "happy", args.strength, args.blend))
    if args.output.suffix.lower() not in WRITE_EXTENSIONS:
        raise MienError(f"{args.output}: unsupported output format; use one of {', '.join(WRITE_EXTENSIONS)}")
    if args.save_landmarks is not None and args.save_landmarks.suffix.lower() not in LANDMARK_EXTENSIONS:
        raise MienError(f"{args.save_landmarks}: unsupported landmark format; use .pts, .ljson or .csv")
    check_output_path(args.output, "image output")
    from engine.warping.skin_detail import check_detail

    detail = check_detail(args.detail)
    if args.save_landmarks is not None:
        check_output_path(args.save_landmarks, "landmark output")
    model = _load_model(args.model)
    check_known(model, args.expression or NEUTRAL, targets, args.source)
    image = read_image(args.image)
    scheme = model.scheme
    if args.fit:
        from engine.fitting.asm_fitting import fit_face

        try:
            shape = fit_face(image).shape
        except FitError as exc:
            raise FitError(f"{args.image}: {exc}") from None
    else:
        shape, _ = load_shape(args.landmarks, scheme)
    from engine.expressions.source import describe, resolve_source

    try:
        source, found = resolve_source(args.source, shape, model, image)
    except ShapeError as exc:
        raise ShapeError(f"{args.landmarks or args.image}: {exc}") from None
    like = None
    if args.like is not None:
        from engine.expressions.targets import Reference

        if args.like_neutral is None:
            like = Reference.from_file(model, args.like)
        else:  # the reference's own landmarks are needed again for its ratio image: read them once
            from engine.workflows.workflow import reference_shape

            like_shape = reference_shape(args.like, scheme)
            neutral_shape = reference_shape(args.like_neutral, scheme)
            try:
                like = Reference.from_shape(model, like_shape, name=args.like.name)
            except ShapeError as exc:
                raise ShapeError(f"{args.like}: {exc}") from None
    try:
        result = render(image, shape, model, source, targets, like=like, like_strength=like_strength,
                        regions=regions, mode=args.mode, kernel=args.kernel, exact=not args.fast,
                        detail=0.0 if args.like_neutral is not None else detail)
    except ShapeError as exc:  # the shape does not suit this photo: name both files
        raise ShapeError(f"{args.landmarks or args.image} on {args.image}: {exc}") from None
    except ImageError as exc:  # the photo cannot be warped (e.g. a side over 32766 px): name it
        raise ImageError(f"{args.image}: {exc}") from None
    if args.like_neutral is not None:  # the reference's own folds instead of the model's
        from engine.shapes.scheme import load_scheme
        from engine.warping.face_parts import FaceParts
        from engine.warping.ratio_image import transfer

        transfer(result, read_image(args.like), like_shape, read_image(args.like_neutral), neutral_shape,
                 FaceParts.from_scheme(load_scheme(scheme)), detail * like_strength)
    from engine.files.metadata import read_metadata

    landmarks = None
    if args.save_landmarks is not None:  # settled before anything is written: both outputs or neither
        landmarks = landmark_output(result.target_shape, scheme, args.landmarks)
    write_image(args.output, result.image, metadata=read_metadata(args.image))
    if landmarks is not None:
        out, out_scheme, warning = landmarks
        try:
            write_landmarks(args.save_landmarks, out, out_scheme)
        except BaseException:
            args.output.unlink(missing_ok=True)  # the image alone is not this run's output
            raise
        if warning:
            warn("synth", warning)
    for line in warnings(result):
        warn("synth", line)
    if found is not None:  # a diagnostic, like the warnings: stdout keeps the result alone
        print(f"mien synth: the photo taken as {source} ({describe(found)}; --from to override)", file=sys.stderr)
    if like is not None and like.recognition is not None:
        print(f"mien synth: the reference {args.like.name} taken as {like.source} ({describe(like.recognition)}), "
              "its expression measured from that", file=sys.stderr)
    if args.json:
        record = {"output": str(args.output), "expression": targets, "source": source, **result.summary()}
        if found is not None:
            record["source_confidence"] = round(float(found.confidence), 4)
            record["recognition"] = found.as_dict()  # the fused answer, both readings, why auto took what it took
        if like is not None:
            record["like"] = {"file": str(args.like), "source": like.source, "strength": like_strength}
        if regions:
            record["regions"] = regions
        if args.save_landmarks is not None:
            record["landmarks_output"] = str(args.save_landmarks)
        print(json.dumps(record))
    else:
        print(f"wrote {args.output}")
    return 0


def check_like(like: Path | None, expression: str | None) -> None:
    """Refuse, before any work, what ``--like`` cannot do: a video (that is an animation) or ``--expression``
    beside it (the copy is the expression; ``--blend`` adds others on top).

    Parameters
    ----------
    like : Path or None
        The ``--like`` reference; None: nothing to check.
    expression : str or None
        ``--expression`` as given (None when absent).

    Raises
    ------
    MienError
        ``like`` is a video, or ``expression`` is given with it.
    """
    if like is None:
        return
    from engine.files.imageio import VIDEO_INPUT_EXTENSIONS

    if like.suffix.lower() in VIDEO_INPUT_EXTENSIONS:
        raise MienError(f"--like {like}: a video drives an animation, one frame per video frame; synth writes one "
                        f"image. Use: mien animate PHOTO --like {like} -o OUT.webm (or .gif)")
    if expression is not None:
        raise MienError("--like copies the reference's expression instead of --expression; add expressions on top "
                        "with --blend EXPR=S, set the copy's strength with --strength")


def render(image, shape, model, source: str, targets: dict[str, float], *, like=None, like_strength: float = 1.0,
           regions: dict[str, float] | None = None, mode: str = "transfer", kernel: str = "tps", exact: bool = True,
           detail: float = 1.0):
    """The synthesis of ``image`` (landmarks ``shape`` showing ``source``): the blend ``targets``, plus the
    expression copied from ``like`` (an :class:`engine.expressions.targets.Reference`) at ``like_strength``, region
    factors on top (an :class:`engine.warping.synthesis.SynthesisResult`).

    Parameters
    ----------
    image : ndarray
        The photo.
    shape : ndarray, shape (n_points, 2)
        Its landmarks in the model's scheme, pixels.
    model : ExpressionModel
        The expression model.
    source : str
        The expression the photo shows.
    targets : dict of str to float
        Strength per base expression.
    like : engine.expressions.targets.Reference, optional
        A face whose expression is copied.
    like_strength : float, default 1.0
        Strength of the copied expression.
    regions : dict of str to float, optional
        Factor per region (brows, eyes, mouth, jaw) on top of the expression.
    mode : str, default "transfer"
        ``"transfer"`` or ``"paper"``.
    kernel : str, default "tps"
        RBF kernel of the warp.
    exact : bool, default True
        The exact warp (False: the fast preview warp).
    detail : float, default 1.0
        Strength of the skin detail (:mod:`engine.warping.skin_detail`); 0: the warp alone.

    Returns
    -------
    SynthesisResult
        The synthesised image with its target shape and warp diagnosis.
    """
    from engine.warping.synthesis import SynthesisSession
    from engine.expressions.targets import Request, render_request

    session = SynthesisSession(image, shape, model, source=source, mode=mode, kernel=kernel, detail=detail)
    return render_request(session, Request(targets, like, like_strength, regions or {}), exact=exact)


#: Regions delivered below this share of the requested movement are named in a warning.
DELIVERED_WARNING = 0.95


def warnings(result) -> list[str]:
    """One line per thing the synthesis did not deliver as asked: a global damping factor, points held back near a
    fold, regions delivered below DELIVERED_WARNING, a map that still folds.

    Parameters
    ----------
    result : SynthesisResult
        A synthesis (:func:`render`).

    Returns
    -------
    list of str
        The warning lines, empty when everything was delivered as asked.
    """
    out = []
    w = result.warp
    if result.damping < 1:
        out.append(f"the whole expression was damped to {result.damping:.0%} of its movement (global factor "
                   f"{result.damping:.3f}) to keep the warp from folding")
    held = [i for i, k in enumerate(w.keep) if k < 1]
    if held:
        out.append(f"{len(held)} points near a fold were held back, down to {min(w.keep):.0%} of their movement")
    low = {k: v for k, v in result.delivered.items() if v < DELIVERED_WARNING}
    if low:
        out.append("delivered less than asked: " + ", ".join(f"{k} {v:.0%}" for k, v in sorted(low.items())))
    if result.foldover:
        out.append(f"the warp still folds over (min Jacobian {w.final_min_jacobian:.3f})")
    return out


def check_known(model, expression: str, targets: dict[str, float], source: str) -> None:
    """Refuse, before any work, an expression the model does not know (it knows its data set's).

    Parameters
    ----------
    model : ExpressionModel
        The expression model.
    expression : str
        The target expression as given (``BASE``, ``BASE-INTENSITY`` or neutral).
    targets : dict of str to float
        The blend (:func:`parse_targets`).
    source : str
        ``--from``: ``auto`` or an expression id.

    Raises
    ------
    MienError
        A base expression the model lacks, an intensity it has no shapes for, or a source it was not trained on.
    """
    for base in targets:
        if base not in model.bases:
            raise MienError(f"the model knows no {base!r} expression; it knows "
                            f"{', '.join(model.bases)} and neutral (trained on {', '.join(model.expressions)})")
    base, _, intensity = expression.partition("-")
    if intensity and expression not in model.expressions:
        known = model.intensities(base)
        raise MienError(f"the model has no {expression} shapes (it knows {base}-{known[0]}); "
                        f"--expression {base} --strength S interpolates from neutral")
    if source != "auto":
        model.check_expression(source, "--from expression")


def landmark_output(target, scheme, landmarks: Path | None):
    """(shape, scheme, warning) to write for ``--save-landmarks``: in the scheme of the input landmark file when
    the model's shape maps back to it (68 in, face78 model: 68 out), else in the model's scheme (and say why).

    Parameters
    ----------
    target : ndarray, shape (n_points, 2)
        The applied target shape in the model's scheme.
    scheme : LandmarkScheme
        The model's scheme.
    landmarks : Path or None
        The ``--landmarks`` input file (None with ``--fit``).

    Returns
    -------
    shape : ndarray
        The landmarks to write.
    scheme : LandmarkScheme
        Their scheme.
    warning : str or None
        Why the landmarks are written in the model's scheme instead of the input's; None when they are not.
    """
    import numpy as np

    from engine.errors import SchemeError
    from engine.shapes.scheme import bundled_schemes, load_scheme
    from engine.shapes.shapes_io import read_landmarks

    if landmarks is None:
        return target, scheme, None
    n_in = len(read_landmarks(landmarks))
    if n_in == scheme.n_points:
        return target, scheme, None
    for name in bundled_schemes():
        other = load_scheme(name)
        if other.n_points == n_in:
            try:
                out = other.shape_from(target, scheme)[0]
            except SchemeError:
                break
            if np.isfinite(out).all():
                return out, other, None
    return target, scheme, (f"{landmarks} has {n_in} points; the {scheme.name} model's {scheme.n_points} do not map "
                            f"back to them, so the landmarks are written in {scheme.name}")


def _load_model(path: Path | None):
    from engine.expressions.expression import ExpressionModel, load_default_expression_model

    return load_default_expression_model() if path is None else ExpressionModel.load(path)
