"""One-face landmark files: read one (:func:`read_landmarks`), bring it into a scheme (:func:`load_shape`), write one
(:func:`write_landmarks`).

Any format :func:`engine.shapes.annotations.read_file` reads is accepted where the file holds exactly one face
(.pts, LJSON v2/v3, labelme, .csv, and COCO or imglab files of one face); the formats' own parsers and writers are
in :mod:`engine.shapes.landmark_formats`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from engine.errors import ParseError
from engine.files.atomic import atomic_write_text
from engine.shapes.annotation_reading import FaceRecord, read_file
from engine.shapes.annotation_schemes import to_scheme
from engine.shapes.landmark_formats import (LANDMARK_EXTENSIONS, format_csv, format_labelme, format_ljson,
                                            format_pts)
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.validation import check_shape

__all__ = ["LANDMARK_EXTENSIONS", "load_shape", "read_landmarks", "write_landmarks"]


def read_landmarks(path: str | Path) -> np.ndarray:
    """The points of a one-face landmark file, in the file's order; NaN marks missing points.

    Any format :func:`engine.shapes.annotations.read_file` reads (.pts, LJSON v2/v3, labelme, .csv, and COCO or imglab
    files holding exactly one face); :func:`load_shape` also places named points (labelme, COCO) by name.

    Parameters
    ----------
    path : str or Path
        A one-face landmark file.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Pixel (x, y), 0-based.

    Raises
    ------
    ParseError
        Unreadable, malformed, or not exactly one face.
    """
    return _one_record(path).points


def _one_record(path: str | Path) -> FaceRecord:
    report = read_file(path)
    if len(report.records) != 1:
        raise ParseError(f"{path}: holds {len(report.records)} faces, not one (mien convert splits such files)")
    return report.records[0]


def write_landmarks(path: str | Path, shape: np.ndarray, scheme: LandmarkScheme | None = None, *,
                    fmt: str | None = None, image: str | None = None, size: tuple[int, int] | None = None) -> None:
    """Write a one-face landmark file atomically: format ``fmt`` (``pts``, ``ljson``, ``labelme``, ``csv``) or by
    extension (.pts, .ljson/.json → LJSON v3, .csv). labelme files name the points by the scheme's names (or their
    numbers) and may name the ``image`` and its ``size``.

    Parameters
    ----------
    path : str or Path
        File to write.
    shape : ndarray, shape (n_points, 2)
        Pixel (x, y), 0-based; NaN for missing points (not in ``.pts``).
    scheme : LandmarkScheme, optional
        Supplies names and groups (LJSON, CSV, labelme) when it has ``len(shape)`` points.
    fmt : str, optional
        ``"pts"``, ``"ljson"``, ``"labelme"`` or ``"csv"``; None: by extension.
    image : str, optional
        labelme only: the ``imagePath`` to record.
    size : (int, int), optional
        labelme only: the image's (width, height).

    Raises
    ------
    ParseError
        Unknown format.
    ShapeError
        Malformed ``shape`` (or NaN in a ``.pts``).
    MienError
        The file cannot be written.
    """
    path = Path(path)
    ext = path.suffix.lower()
    fmt = fmt or {".pts": "pts", ".ljson": "ljson", ".json": "ljson", ".csv": "csv"}.get(ext)
    if fmt == "pts":
        text = format_pts(shape)
    elif fmt == "ljson":
        text = format_ljson(shape, scheme)
    elif fmt == "csv":
        text = format_csv(shape, scheme)
    elif fmt == "labelme":
        n = len(check_shape(shape, allow_nan=True))
        names = scheme.names if scheme is not None and scheme.n_points == n else [str(i) for i in range(n)]
        text = format_labelme(shape, names, image, size)
    else:
        raise ParseError(f"{path}: unknown landmark format {fmt or ext or '(none)'}; use .pts, .ljson or .csv")
    atomic_write_text(path, text)


def load_shape(path: str | Path, scheme: LandmarkScheme, *, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read a one-face landmark file into ``scheme`` (68 → face78 derives 68–77, named points by name); returns
    (shape, derived mask).

    The points must sit where the scheme's names say (:meth:`LandmarkScheme.check_layout`; a derived shape is also
    checked in the scheme it comes from when that one is bundled): a file in another point order with the right
    count is refused, naming the points, instead of being taken by its count.

    Parameters
    ----------
    path : str or Path
        A one-face landmark file.
    scheme : LandmarkScheme
        The scheme to bring the points into.
    allow_missing : bool, default False
        Accept missing (NaN) points; otherwise the shape must be complete and span an area.

    Returns
    -------
    shape : ndarray, shape (scheme.n_points, 2)
        Pixel (x, y); NaN for missing points.
    derived : ndarray of bool, shape (scheme.n_points,)
        True for points derived rather than read.

    Raises
    ------
    ParseError
        Unreadable, malformed, or not exactly one face.
    SchemeError, ShapeError
        Points that do not fit ``scheme`` (count, names, layout, missing or degenerate points).
    """
    return to_scheme(_one_record(path), scheme, allow_missing=allow_missing)
