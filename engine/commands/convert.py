"""``mien convert IN OUT [--scheme NAME|FILE] [--format F] [--skip-incomplete]``: landmark annotations from one
format into another.

IN is any annotation file (.pts, LJSON v2/v3, labelme, COCO keypoints, CSV, dlib imglab XML) or a folder of them
(dataset trees ``<person>/<expression>.pts``, flat ``<person>_<expression>`` folders, flat 300-W folders of
``NAME.jpg`` + ``NAME.pts``). OUT is a file (one face, or every face in one COCO / imglab file) or a folder (one
file per face, named as in IN). The points keep the input's scheme (placed by their names or numbers; in file
order only where the file names none, and then said) unless ``--scheme`` names one: then they are placed by name
(or count), checked against its layout, and derived points are marked (COCO v = 1, unconfirmed). Photos are named
relative to the file written. What was found, read and skipped goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from engine.errors import MienError

HELP = "convert landmark annotations between formats (.pts, LJSON, labelme, COCO, CSV, dlib XML), files or folders"
#: Skipped items named on stderr; the rest are counted in one line.
SKIP_LINES_SHOWN = 10
FILE_FORMATS = {".pts": "pts", ".ljson": "ljson", ".csv": "csv", ".xml": "imglab"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Register the convert options.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``convert`` subcommand's parser.
    """
    p.add_argument("input", type=Path, help="annotation file or folder")
    p.add_argument("output", type=Path, help="output file (one face, or all faces as COCO .json / imglab .xml) or "
                   "folder (one file per face)")
    p.add_argument("--scheme", default=None, metavar="NAME|FILE",
                   help="write the points in this scheme (bundled name or scheme .json; default: as the input "
                        "has them)")
    p.add_argument("--skip-incomplete", action="store_true",
                   help="into a folder of .pts: skip (and name) faces with missing points and write the others, "
                        "instead of refusing the run")
    p.add_argument("--format", dest="fmt", default=None,
                   choices=("pts", "ljson", "labelme", "coco", "csv", "imglab"),
                   help="output format (default: by OUT's extension; .json is COCO for several faces, else LJSON; "
                        "a folder gets .pts)")


def run(args: argparse.Namespace) -> int:
    """Read, convert, write every output or none.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`.

    Returns
    -------
    int
        Exit code 0; what was read and skipped on stderr, the files written on stdout.

    Raises
    ------
    MienError
        An unknown ``--scheme``, an input that does not exist or yields no landmarks, an output file that may not
        be written, or what :func:`engine.shapes.annotation_writing.convert` refuses (no format for OUT, several faces for a
        one-face format, mixed point counts …).
    """
    from engine.shapes.annotation_reading import read_annotations
    from engine.shapes.annotation_writing import convert
    from engine.shapes.scheme import load_scheme
    from engine.shapes.validation import check_output_path

    scheme = load_scheme(args.scheme) if args.scheme is not None else None
    if not args.input.exists():
        raise MienError(f"{args.input}: no such file or folder")
    to_folder = args.output.is_dir() or (args.output.suffix == "" and not args.output.exists())
    if not to_folder:
        check_output_path(args.output, "output")
    report = read_annotations(args.input)
    print(f"mien convert: {args.input}: {report.summary()}", file=sys.stderr)
    for line in report.skipped[:SKIP_LINES_SHOWN]:
        print(f"mien convert: skipped: {line}", file=sys.stderr)
    if report.n_skipped > SKIP_LINES_SHOWN:
        print(f"mien convert: skipped: … and {report.n_skipped - SKIP_LINES_SHOWN} more", file=sys.stderr)
    if not report.records:
        raise MienError(f"{args.input}: no landmarks read; nothing to convert")
    written = convert(report.records, args.output, scheme=scheme, fmt=args.fmt, folder=to_folder,
                      base=args.input if args.input.is_dir() else args.input.parent,
                      warn=lambda line: print(f"mien convert: note: {line}", file=sys.stderr),
                      skip_incomplete=args.skip_incomplete, unannotated=report.unannotated)
    print(f"wrote {len(written)} file(s) for {len(report.records)} face(s) to {args.output}")
    return 0
