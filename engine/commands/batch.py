"""``mien batch``: fit and render every photo of folders under several expressions, on a process pool or Dask."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from engine.commands._common import add_landmark_arguments, add_model_arguments

HELP = "synthesise expressions on every photo of a folder (process pool or Dask; resumable)"
#: Not one all-or-nothing transaction: a batch is resumable by design, each photo's outputs are written atomically as
#: it finishes and stay when another photo fails (exit 1), as do the manifest and failures.tsv that resuming reads.
ATOMIC_OUTPUTS = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the batch options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``batch`` subcommand's parser.
    """
    p.add_argument("photos", nargs="+", type=Path, help="photos and/or folders of photos (searched recursively)")
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="output folder: OUT/<sub-folder>/<stem>_<expression><ext>, the input's layout kept")
    p.add_argument("--expressions", default=None,
                   help="outputs per photo, comma-separated; '+' blends: happy=1,surprise=0.8,happy=0.5+sad=0.3, "
                        "happy-moderate, neutral, all (default happy=1; none with --like)")
    p.add_argument("--like", action="append", default=[], type=Path, metavar="REF",
                   help="one more output per photo copying REF's expression (a photo, its landmarks beside it or "
                        "fitted, or a landmark file): OUT/<stem>_like-<REF stem><ext>; repeatable")
    p.add_argument("--like-strength", type=float, default=1.0, metavar="S",
                   help="strength of every copied expression (default 1: as the reference shows it)")
    p.add_argument("--region", action="append", default=[], metavar="REGION=S",
                   help="strength per region on top of the expressions (brows, eyes, mouth, jaw), e.g. mouth=0.5")
    add_landmark_arguments(p, per_photo=True)
    add_model_arguments(p)
    p.add_argument("--detail", type=float, default=1.0, metavar="S",
                   help="strength of the skin detail the expressions compress into the skin (folds, furrows, "
                        "creases), 0 … 3; 0 = the warp alone (default 1)")
    p.add_argument("--format", choices=("png", "jpg", "tif", "webp"), default=None,
                   help="output format (default: each photo's own, which keeps JPEGs small and their EXIF)")
    p.add_argument("--save-landmarks", action="store_true", help="also write each output's landmarks (.pts)")
    p.add_argument("--workers", type=int, default=None,
                   help=f"worker processes (default: the {os.cpu_count()} cores); 1 runs in this process")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on a Dask cluster instead (pip install 'mien[dask]'; workers need the same paths)")
    p.add_argument("--overwrite", action="store_true",
                   help="redo every photo (default: resume, skipping photos whose outputs all exist)")


def run(args: argparse.Namespace) -> int:
    """Plan, skip what is finished, process the rest, list the failures; 1 if any photo failed.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        0 when every photo was rendered (or already done), 1 when any failed (listed on stderr and in
        ``failures.tsv``), 130 when interrupted (finished photos stay; running again resumes).

    Raises
    ------
    MienError
        Bad ``--expressions``, ``--region``, ``--from``, ``--detail`` or targets, an output that exists and is not a folder,
        ``--workers`` below 1, an input folder that is (inside) the output folder, no photos found, a
        ``--scheduler`` that is malformed, unreachable, silent or no Dask scheduler (said before anything is written
        into the output folder), or (without ``--overwrite``) a manifest of other settings in the output folder; a
        bad ``--model`` (``ModelError``) before any photo is processed. ``--workers`` above the cores is capped
        there (a warning).
    """
    from engine.workflows.batch import BatchSettings, parse_expressions, plan
    from engine.errors import MienError, warn_some
    from engine.commands._common import check_source
    from engine.shapes.validation import check_targets

    from engine.expressions.regions import parse_regions

    from engine.workflows.batch import like_outputs
    from engine.shapes.validation import check_strength
    from engine.warping.skin_detail import check_detail

    outputs = parse_expressions(args.expressions or "happy=1") if args.expressions or not args.like else []
    likes = like_outputs(args.like, check_strength(args.like_strength, what="--like-strength"))
    regions = parse_regions(args.region)
    for _, blend in outputs:
        check_targets(blend)
    check_source(args.source)
    if args.output.exists() and not args.output.is_dir():
        raise MienError(f"{args.output}: exists and is not a folder")
    if args.workers is not None and args.workers < 1:
        raise MienError(f"--workers must be at least 1, got {args.workers}")
    if args.model is not None:
        from engine.commands._common import load_model

        load_model(args.model)  # a bad model is one error now, not one per photo
    if likes:
        from engine.commands._common import load_model
        from engine.expressions.targets import Reference

        reference_model = load_model(args.model)
        for _, ref in likes:  # a reference that cannot be read is one error now, not one per photo
            Reference.from_file(reference_model, ref)
    settings = BatchSettings.build(outputs, source=args.source, mode=args.mode, kernel=args.kernel,
                                   exact=not args.fast, landmarks="fit" if args.fit else "auto",
                                   model=str(args.model.resolve()) if args.model else None,
                                   format=f".{args.format}" if args.format else None,
                                   save_landmarks=args.save_landmarks, regions=tuple(regions.items()),
                                   likes=likes, like_strength=float(args.like_strength),
                                   detail=check_detail(args.detail))
    out = args.output.resolve()
    for given in args.photos:  # its photos would all be left out as outputs
        real = given.resolve()
        if real == out or out in real.parents:
            where = "is the" if real == out else "is inside the" if given.is_dir() else "lies in the"
            raise MienError(f"{given}: {where} output folder {args.output}, whose files are never taken as "
                            "photos; choose an output folder that does not hold the photos")
    skipped: list[str] = []
    jobs = plan(args.photos, args.output, settings, skipped)
    warn_some("batch", skipped)
    if not jobs:
        raise MienError(f"no photos ({', '.join(e for e in ('.jpg', '.png', '.tif', '.webp', '.bmp'))}) in "
                        + ", ".join(str(p) for p in args.photos))
    client = None
    if args.scheduler:  # before anything is written into the output folder: a failed connection leaves nothing
        from engine.workflows.batch_dask import connect_dask

        client = connect_dask(args.scheduler)
    try:
        return _execute(args, jobs, settings, client)
    finally:
        if client is not None:
            client.close()


def _execute(args: argparse.Namespace, jobs, settings, client) -> int:
    """Record the settings in the output folder, then process what is not finished (on ``client`` if given)."""
    from engine.errors import warn
    from engine.workflows.batch import BatchProgress, check_manifest, write_failures
    from engine.workflows.batch_dask import run_dask
    from engine.workflows.batch_local import run_local

    args.output.mkdir(parents=True, exist_ok=True)
    check_manifest(args.output, settings, overwrite=args.overwrite)
    if args.overwrite:
        for job in jobs:
            for f in (*job.outputs, *job.landmark_outputs):
                f.unlink(missing_ok=True)
    todo = [j for j in jobs if not j.done()]
    skipped = len(jobs) - len(todo)
    cores = os.cpu_count() or 1
    workers = args.workers or cores
    if workers > cores and todo:  # each worker holds a model and a photo: 1000 of them on 2 cores only thrash
        warn("batch", f"--workers {workers}: capped at the {cores} cores here")
        workers = cores
    where = f"Dask at {args.scheduler}" if client is not None else \
        f"{min(workers, max(len(todo), 1))} worker process(es)"
    print(f"mien batch: {len(jobs)} photos × {len(settings.labels())} outputs; {skipped} already done, "
          f"{len(todo)} to do on {where}", file=sys.stderr)
    progress = BatchProgress(len(todo))
    try:
        if client is not None:
            results = run_dask(todo, settings, client, progress)
        else:
            results = run_local(todo, settings, workers, progress)
    except KeyboardInterrupt:
        print(f"\nmien batch: interrupted after {progress.done} photos; run the same command again to resume",
              file=sys.stderr)
        return 130
    failed = [r for r in results if not r.ok]
    report = write_failures(args.output, results)
    fitted = sum(r.landmarks_from == "fit" for r in results)
    if settings.source == "auto" and len(results) > len(failed):
        from collections import Counter

        seen = Counter(r.source for r in results if r.ok)
        print("recognised sources: " + ", ".join(f"{e} {n}" for e, n in seen.most_common()), file=sys.stderr)
    print(f"done: {len(results) - len(failed)} photos rendered ({fitted} fitted by the ASM), {len(failed)} failed, "
          f"{skipped} skipped as finished; outputs in {args.output}")
    if failed:
        print(f"failed ({len(failed)}; also in {report}):", file=sys.stderr)
        for r in sorted(failed, key=lambda r: str(r.photo)):
            reason = str(r.error).removeprefix(f"{r.photo}: ")
            print(f"  {r.photo}: {reason}", file=sys.stderr)
        return 1
    return 0
