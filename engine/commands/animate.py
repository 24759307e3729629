"""``mien animate``: the photo going from its own expression to a target one, as MP4 (H.264), WebM (VP9) or GIF."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from engine.commands._common import (add_landmark_arguments, add_model_arguments, add_target_arguments,
                                     check_source, landmarks_choice, load_model)

HELP = "animate a photo from its own expression to a target one (.mp4 H.264 / .webm VP9 / .gif)"
#: Frames kept in memory for the way back of ``--bounce`` at most (bytes of 8-bit BGR); past it they are rendered again.
BOUNCE_BUFFER_BYTES = 1 << 30


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the animate options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``animate`` subcommand's parser.
    """
    p.add_argument("image", type=Path, help="the photo")
    add_landmark_arguments(p)
    add_target_arguments(p)
    p.set_defaults(expression=None)  # happy, unless --like copies an expression instead
    add_model_arguments(p)
    p.add_argument("--frames", type=int, default=24, help="frames from the photo to the target (default 24)")
    p.add_argument("--fps", type=float, default=12.0, help="frames per second (default 12)")
    p.add_argument("--bounce", action="store_true", help="go back to the photo too (a seamless loop)")
    p.add_argument("--region", action="append", default=[], metavar="REGION=S",
                   help="strength per region on top of the expression (brows, eyes, mouth, jaw), e.g. mouth=0.5")
    p.add_argument("--like", type=Path, default=None, metavar="REF",
                   help="copy the expression of another face instead: a photo or landmark file (the animation "
                        "goes there), or a video (one output frame per video frame, each fit from the last; its "
                        "skin detail too: each frame's ratio image over its neutral frame, at --strength times "
                        "--detail, instead of the model's folds)")
    p.add_argument("--like-neutral-frame", type=int, default=None, metavar="N",
                   help="with a --like video: its neutral frame (from 0) for the detail's ratio image; default the "
                        "frame the expression recogniser finds the most neutral")
    p.add_argument("--detail", type=float, default=1.0, metavar="S",
                   help="strength of the skin detail the expression compresses into the skin (folds, furrows, "
                        "creases), 0 … 3; 0 = the warp alone (default 1)")
    p.add_argument("--codec", choices=("h264", "vp9", "mp4v"), default=None,
                   help="video codec: .mp4 defaults to h264, .webm to vp9 (what this OpenCV can write is probed)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output animation: .mp4, .webm or .gif")


def run(args: argparse.Namespace) -> int:
    """Check the output first, then render every frame and write the animation atomically.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; the written file's name, frame count, size and codec on stdout.

    Raises
    ------
    MienError
        An output that is not .mp4, .webm or .gif or that is one of the inputs (the photo, the reference; unless
        ``--force``), ``--codec`` with a GIF, ``--frames`` outside 2 … 10000, ``--fps`` outside [0.01, 240] (a GIF:
        50), a bad ``--from``, ``--region``, ``--strength``, ``--detail`` or target, ``--expression`` with
        ``--like``, a video reference with no frames; the engine's own errors (``ImageError``, ``FitError``,
        ``ModelError`` …) for the photo, reference and model.
    """
    from engine.files.atomic import check_not_input, note_input
    from engine.workflows.animation import ANIMATION_EXTENSIONS, check_fps, choose_codec, gif_palette, write_animation
    from engine.commands.synth import parse_targets
    from engine.errors import MienError
    from engine.files.imageio import to_bgr8
    from engine.progress import text_progress
    from engine.shapes.validation import check_output_path, check_targets
    from engine.workflows.workflow import Renderer, describe, load_photo, resolve_source

    ext = args.output.suffix.lower()
    if ext not in ANIMATION_EXTENSIONS:
        raise MienError(f"{args.output}: unsupported animation format; use .mp4, .webm or .gif")
    if ext == ".gif" and args.codec is not None:
        raise MienError("--codec applies to .mp4 / .webm, not to a GIF")
    codec = choose_codec(args.output, args.codec) if ext != ".gif" else None  # says now if H.264 is not to be had
    check_output_path(args.output, "animation output")
    for given in (args.image, args.like, getattr(args, "landmarks", None)):  # read later; never the output
        if given is not None:
            note_input(given)
    check_not_input(args.output)  # -o the photo or its --like video: refused now, not after every frame
    if not 2 <= args.frames <= 10_000:
        raise MienError(f"--frames must be between 2 and 10000, got {args.frames}")
    check_fps(args.fps, ext)
    check_source(args.source)
    from engine.warping.skin_detail import check_detail

    detail = check_detail(args.detail)
    from engine.expressions.regions import parse_regions

    regions = parse_regions(args.region)
    from engine.workflows.animation import VIDEO_INPUT_EXTENSIONS

    video = args.like is not None and args.like.suffix.lower() in VIDEO_INPUT_EXTENSIONS
    if args.like_neutral_frame is not None and not video:
        raise MienError("--like-neutral-frame N names the neutral frame of a --like video")
    if args.like is None:
        targets = check_targets(parse_targets(args.expression or "happy", args.strength, args.blend))
    else:  # as in synth: --strength is the copy's, --blend adds expressions on top of it
        from engine.constants import NEUTRAL
        from engine.shapes.validation import check_strength

        if args.expression is not None:
            raise MienError("--like copies the reference's expression instead of --expression; add expressions on "
                            "top with --blend EXPR=S, set the copy's strength with --strength")
        like_strength = 1.0 if args.strength is None else check_strength(args.strength, what="--strength")
        targets = check_targets(parse_targets(NEUTRAL, None, args.blend))
    model = load_model(args.model)
    photo = load_photo(args.image, model.scheme, landmarks=landmarks_choice(args))
    source, found = resolve_source(args.source, photo.shape, model, photo.image)
    # a video reference brings its own detail (its ratio images): the model's folds are left out then
    renderer = Renderer(photo, model, source, mode=args.mode, kernel=args.kernel, regions=regions,
                        detail=0.0 if video else detail)
    tracked: list = []
    if args.like is None:
        shapes = renderer.targets.frames(renderer.request(targets), args.frames)
    else:
        keep = video and detail * like_strength > 0  # the frames are kept (grey) only for the detail
        shapes = like_targets(renderer, args.like, args.frames, like_strength, targets,
                              tracked=tracked if keep else None)
    skin = None
    if tracked:
        from engine.shapes.scheme import load_scheme
        from engine.warping.face_parts import FaceParts
        from engine.workflows.video_detail import VideoDetail, most_neutral_frame

        frames, ref_shapes, first = tracked
        neutral = args.like_neutral_frame
        if neutral is None:
            neutral = most_neutral_frame(model, frames, ref_shapes)
            print(f"mien animate: {args.like.name}: frame {neutral} taken as its neutral frame "
                  f"(--like-neutral-frame N to choose)", file=sys.stderr)
        skin = VideoDetail(frames, ref_shapes, neutral, FaceParts.from_scheme(load_scheme(model.scheme)),
                           detail * like_strength)
    elif video and args.like_neutral_frame is not None and not 0 <= args.like_neutral_frame < len(shapes):
        raise MienError(f"--like-neutral-frame {args.like_neutral_frame}: the video has frames 0 … {len(shapes) - 1}")
    progress = text_progress("rendering", sys.stderr)
    h, w = photo.image.shape[:2]
    n = len(shapes)
    # The way back (--bounce) shows the frames again: kept while they fit in BOUNCE_BUFFER_BYTES, else rendered anew
    # (10000 frames of a 1 MP photo would be 30 GB).
    keep = args.bounce and (n - 2) * h * w * 3 <= BOUNCE_BUFFER_BYTES
    total = n + (max(n - 2, 0) if args.bounce and not keep else 0)
    done = 0

    def render(k: int):
        nonlocal done
        result = renderer.render(shapes[k], exact=not args.fast)
        if skin is not None:
            skin.apply(result, k)
        frame = to_bgr8(result.image)
        done += 1
        progress(done, total, f"frame {done}/{total}")
        return frame

    ends = {k: render(k) for k in sorted({0, n - 1})} if ext == ".gif" else {}  # a GIF's palette: from its ends
    palette = gif_palette([ends[0], ends[n - 1]]) if ends else None

    def frames():
        kept = []
        for k in range(n):
            frame = ends.pop(k) if k in ends else render(k)
            if keep and 0 < k < n - 1:
                kept.append(frame)
            yield frame
        if args.bounce:  # the way back shows the same frames again, without the ends
            yield from reversed(kept) if keep else (render(k) for k in range(n - 2, 0, -1))

    n = write_animation(args.output, frames(), args.fps, codec, palette=palette)
    note = ""
    if codec is not None and (w % 2 or h % 2):
        note = f", padded to {w + w % 2}×{h + h % 2} (video needs even sides)"
    if found is not None:  # a diagnostic: stdout keeps the result alone
        print(f"mien animate: the photo taken as {source} ({describe(found)}; --from to override)", file=sys.stderr)
    print(f"wrote {args.output} ({n} frames, {w}×{h}{note}, {codec or 'GIF'})")
    return 0


def like_targets(renderer, ref: Path, n_frames: int, strength: float, blend: dict[str, float] | None = None,
                 tracked: list | None = None):
    """Target shapes copying ``ref``'s expression (``blend`` on top): a still (photo or landmarks) gives
    ``n_frames`` from the photo to the copy; a video gives one per video frame, each frame's fit started from the
    previous frame's face (:func:`engine.workflows.tracking.track_faces`).

    Parameters
    ----------
    renderer : engine.workflows.workflow.Renderer
        The photo's renderer (its model, source expression and regions).
    ref : Path
        The reference face: a photo or landmark file, or a video (by its extension).
    n_frames : int
        Frames from the photo to the copy, for a still reference.
    strength : float
        Strength of the copied expression.
    blend : dict of str to float, optional
        Expressions added on top of the copy (``--blend``); None: none.
    tracked : list, optional
        For a video: filled with the video's grey frames, their landmarks and the reference's first
        :class:`~engine.expressions.copy_expression.FaceExpression` (its fitted neutral), for its skin detail.

    Returns
    -------
    list of ndarray, shape (n_points, 2)
        One target shape per output frame, in the photo's pixels.

    Raises
    ------
    FitError
        The reference face cannot be fitted (named in the message).
    MienError
        A video with no frames.
    """
    from engine.workflows.animation import VIDEO_INPUT_EXTENSIONS, read_video_frames
    from engine.expressions.copy_expression import with_neutral
    from engine.errors import FitError, MienError
    from engine.expressions.targets import Reference
    from engine.workflows.workflow import reference_shape

    model = renderer.model
    if ref.suffix.lower() not in VIDEO_INPUT_EXTENSIONS:
        like = Reference.from_shape(model, reference_shape(ref, model.scheme), name=ref.name)
        return renderer.targets.frames(renderer.request(blend, like=like, like_strength=strength), n_frames)
    from engine.fitting.asm import load_default_asm
    from engine.fitting.asm_fitting import AsmFitter
    from engine.workflows.tracking import track_faces

    import numpy as np

    fitter = AsmFitter(load_default_asm())
    out, first, redetected = [], None, 0
    frames, shapes = [], []
    try:
        for tracked_frame in track_faces(_kept(read_video_frames(ref), frames, tracked is not None), fitter):
            shape = tracked_frame.shape
            shapes.append(np.asarray(shape, float))
            if first is None:  # the reference person's neutral shape, estimated once, from the first frame
                first = Reference.from_shape(model, shape, name=ref.name).face
            else:
                redetected += tracked_frame.start == "detector"
            face = Reference(with_neutral(model, shape, first), f"{ref.name} frame {tracked_frame.index}")
            out.append(renderer.targets.shape_for(renderer.request(blend, like=face, like_strength=strength)))
    except FitError as exc:
        raise FitError(f"{ref}: {exc}") from None
    if not out:
        raise MienError(f"{ref}: the video has no frames")
    if redetected:
        print(f"mien animate: {ref.name}: the face was lost and found again by the detector in {redetected} of "
              f"{len(out)} frames", file=sys.stderr)
    if tracked is not None:
        tracked[:] = [frames, shapes, first]
    return out


def _kept(frames, into: list, keep: bool):
    """``frames`` passed on, each also appended to ``into`` (grey, :func:`engine.workflows.video_detail.grey`) when
    ``keep``."""
    from engine.workflows.video_detail import grey

    for f in frames:
        if keep:
            into.append(grey(f))
        yield f
