"""``mien animate``: the photo going from its own expression to a target one, as MP4 (H.264), WebM (VP9) or GIF."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from engine.commands._common import (add_landmark_arguments, add_model_arguments, add_target_arguments,
                                     check_source, landmarks_choice, load_model)

HELP = "animate a photo from its own expression to a target one (.mp4 H.264 / .webm VP9 / .gif)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the animate options."""
    p.add_argument("image", type=Path, help="the photo")
    add_landmark_arguments(p)
    add_target_arguments(p)
    add_model_arguments(p)
    p.add_argument("--frames", type=int, default=24, help="frames from the photo to the target (default 24)")
    p.add_argument("--fps", type=float, default=12.0, help="frames per second (default 12)")
    p.add_argument("--bounce", action="store_true", help="go back to the photo too (a seamless loop)")
    p.add_argument("--codec", choices=("h264", "vp9", "mp4v"), default=None,
                   help="video codec: .mp4 defaults to h264, .webm to vp9 (what this OpenCV can write is probed)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output animation: .mp4, .webm or .gif")


def run(args: argparse.Namespace) -> int:
    """Check the output first, then render every frame and write the animation atomically."""
    from engine.animation import ANIMATION_EXTENSIONS, animation_blends, choose_codec, write_animation
    from engine.commands.synth import parse_targets
    from engine.errors import MienError
    from engine.imageio import to_bgr8
    from engine.progress import text_progress
    from engine.validation import check_output_path, check_targets
    from engine.workflow import load_photo, resolve_source, synthesis_session

    ext = args.output.suffix.lower()
    if ext not in ANIMATION_EXTENSIONS:
        raise MienError(f"{args.output}: unsupported animation format; use .mp4, .webm or .gif")
    if ext == ".gif" and args.codec is not None:
        raise MienError("--codec applies to .mp4 / .webm, not to a GIF")
    codec = choose_codec(args.output, args.codec) if ext != ".gif" else None  # says now if H.264 is not to be had
    check_output_path(args.output, "animation output")
    if not 2 <= args.frames <= 10_000:
        raise MienError(f"--frames must be between 2 and 10000, got {args.frames}")
    if not 0 < args.fps <= 240:
        raise MienError(f"--fps must be in (0, 240], got {args.fps}")
    check_source(args.source)
    targets = check_targets(parse_targets(args.expression, args.strength, args.blend))
    model = load_model(args.model)
    photo = load_photo(args.image, model.scheme, landmarks=landmarks_choice(args))
    source, found = resolve_source(args.source, photo.shape, model)
    session = synthesis_session(photo, model, source, args.mode, args.kernel)
    blends = animation_blends(source, targets, args.frames)
    progress = text_progress("rendering", sys.stderr)

    def frames():
        rendered = []
        for k, blend in enumerate(blends):
            frame = to_bgr8(session.render(blend, exact=not args.fast).image)
            if args.bounce:
                rendered.append(frame)
            yield frame
            progress(k + 1, len(blends), f"frame {k + 1}/{len(blends)}")
        yield from rendered[-2:0:-1]  # the way back shows the same frames again

    n = write_animation(args.output, frames(), args.fps, codec)
    h, w = photo.image.shape[:2]
    note = ""
    if codec is not None and (w % 2 or h % 2):
        note = f", padded to {w + w % 2}×{h + h % 2} (video needs even sides)"
    if found is not None:
        note += f"; the photo taken as {source}: recognised, confidence {found.confidence:.2f}, --from to override"
    print(f"wrote {args.output} ({n} frames, {w}×{h}{note}, {codec or 'GIF'})")
    return 0
