"""The one-face landmark formats, text in and text out: iBUG ``.pts`` (with or without header), LJSON v2 and v3
(null = missing), labelme JSON (point shapes by label, one face per ``group_id``), CSV. Files of many faces are
:mod:`engine.shapes.coco` and :mod:`engine.shapes.imglab`; reading any of them as face records, and placing named
points in a scheme, is :mod:`engine.shapes.annotations`; the one-face file API (read, load into a scheme, write)
is :mod:`engine.shapes.shapes_io`.

Every parser returns ``(n_points, 2)`` float64 pixel ``(x, y)`` in Mien's convention (0-based pixel centres:
``(0, 0)`` is the centre of the top-left pixel) with NaN for missing points and raises
:class:`~engine.errors.ParseError` (never anything else) on malformed input. iBUG ``.pts`` files count from 1 (their
MATLAB origin; menpo subtracts 1 on import and adds 1 on export): :func:`parse_pts` subtracts :data:`PTS_ORIGIN`,
:func:`format_pts` adds it back.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.errors import ParseError, ShapeError
from engine.files import fileio
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.validation import check_shape

LANDMARK_EXTENSIONS = (".pts", ".ljson", ".json", ".csv")
MAX_POINTS = 100_000
MAX_FILE_BYTES = 50_000_000
#: Coordinates beyond ±this many pixels are refused: no photo is that large, and beyond it writers overflow (whole
#: pixels in imglab XML, bounding boxes in COCO that become ``Infinity``).
MAX_COORDINATE = 1e7
#: Skipped items a report keeps word for word; the rest are counted (a file of millions of empty annotations must
#: not make millions of lines).
MAX_SKIP_LINES = 100
#: Coordinate of the top-left pixel's centre in iBUG ``.pts`` files (1-based, as menpo reads and writes them).
PTS_ORIGIN = 1.0


def check_coordinates(points: np.ndarray, source: str) -> np.ndarray:
    """``points`` if every finite coordinate lies within ±:data:`MAX_COORDINATE` px, else :class:`ParseError`
    naming the first point beyond.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Pixel (x, y); NaN for missing points.
    source : str
        Name used in the message.

    Returns
    -------
    ndarray
        ``points`` unchanged.

    Raises
    ------
    ParseError
        A coordinate that is infinite or beyond the bound.
    """
    pts = np.asarray(points, dtype=float)
    bad = np.isinf(pts) | (np.abs(np.nan_to_num(pts)) > MAX_COORDINATE)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        if np.isinf(pts[k, j]):
            raise ParseError(f"{source}: point {k} has an infinite coordinate")
        raise ParseError(f"{source}: point {k} has coordinate {pts[k, j]:.3g}, beyond ±{MAX_COORDINATE:.0e} px "
                         "(no photo is that large)")
    return points


def parse_pts(text: str, source: str = "<pts>") -> np.ndarray:
    """Parse iBUG ``.pts`` text (``version: 1 / n_points: N / { … }`` or bare ``x y`` lines, 1-based) into 0-based
    pixel centres.

    Parameters
    ----------
    text : str
        Content of a ``.pts`` file.
    source : str, default "<pts>"
        Name used in error messages.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Pixel (x, y), 0-based (the file's values minus :data:`PTS_ORIGIN`).

    Raises
    ------
    ParseError
        Malformed header or point lines, a count that disagrees with ``n_points``, inf, no points or more than
        :data:`MAX_POINTS`.
    """
    lines = [ln.strip() for ln in text.replace("\r", "\n").split("\n")]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    declared = None
    if lines and lines[0].lower().startswith("version"):
        body_start = None
        for k, ln in enumerate(lines):
            low = ln.lower()
            if low.startswith("n_points"):
                try:
                    declared = int(ln.split(":", 1)[1])
                except (IndexError, ValueError):
                    raise ParseError(f"{source}: bad n_points line {ln[:40]!r}") from None
                if declared < 0 or declared > MAX_POINTS:
                    raise ParseError(f"{source}: n_points {declared} out of range")
            if ln == "{":
                body_start = k + 1
                break
        if body_start is None:
            raise ParseError(f"{source}: header without '{{'")
        try:
            end = lines.index("}", body_start)
        except ValueError:
            raise ParseError(f"{source}: missing closing '}}'") from None
        body = lines[body_start:end]
    else:
        body = [ln for ln in lines if ln not in ("{", "}")]
    if len(body) > MAX_POINTS:
        raise ParseError(f"{source}: more than {MAX_POINTS} points")
    pts = np.empty((len(body), 2))
    for k, ln in enumerate(body):
        parts = ln.replace(",", " ").split()
        if len(parts) != 2:
            raise ParseError(f"{source}: point line {k + 1} {ln[:40]!r} does not hold two numbers")
        try:
            pts[k] = [float(parts[0]), float(parts[1])]
        except ValueError:
            raise ParseError(f"{source}: point line {k + 1} {ln[:40]!r} is not numeric") from None
    check_coordinates(pts, source)
    if declared is not None and declared != len(pts):
        raise ParseError(f"{source}: header says {declared} points, file holds {len(pts)}")
    if len(pts) == 0:
        raise ParseError(f"{source}: no points")
    return pts - PTS_ORIGIN


def format_pts(shape: np.ndarray) -> str:
    """iBUG ``.pts`` text with header (1-based, as iBUG and menpo) for a shape of 0-based pixel centres (missing
    points are not representable).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Pixel (x, y), 0-based, finite.

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    ShapeError
        NaN or malformed ``shape``.
    """
    shape = check_shape(shape) + PTS_ORIGIN
    body = "\n".join(f"{x:.4f} {y:.4f}" for x, y in shape)
    return f"version: 1\nn_points: {len(shape)}\n{{\n{body}\n}}\n"


def parse_ljson(text: str, source: str = "<ljson>") -> np.ndarray:
    """Parse LJSON v2 or v3 (menpo / landmarker.io: points stored as ``[y, x]``, 0-based, null for missing); of a
    v3 file with several groups, the first.

    Parameters
    ----------
    text : str
        Content of an LJSON file.
    source : str, default "<ljson>"
        Name used in error messages.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Pixel (x, y), NaN for null points.

    Raises
    ------
    ParseError
        Not JSON, not LJSON v2/v3, or malformed points.
    """
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:  # also an integer of more than 4300 digits
        raise ParseError(f"{source}: not JSON ({exc})") from None
    return next(iter(parse_ljson_groups(data, source).values()))


def parse_ljson_groups(data, source: str = "<ljson>") -> dict[str, np.ndarray]:
    """The landmark groups of a parsed LJSON document: v2 as one group ``"LJSON"`` (menpo's name for it), v3's
    ``groups`` by name (menpo ≥ 0.9 writes v3: ``{"version": 3, "groups": {NAME: {"landmarks": {"points": …}}}}``).

    Parameters
    ----------
    data : object
        A parsed JSON document.
    source : str, default "<ljson>"
        Name used in error messages.

    Returns
    -------
    dict of str to ndarray
        Group name to ``(n_points, 2)`` pixel (x, y), NaN for null points.

    Raises
    ------
    ParseError
        Not LJSON v2/v3, no groups, more than 1000 groups, or malformed points.
    """
    if not isinstance(data, dict) or data.get("version") not in (2, 3):
        raise ParseError(f"{source}: not LJSON version 2 or 3")
    if data["version"] == 2:
        return {"LJSON": _ljson_points(data, source)}
    groups = data.get("groups")
    if not isinstance(groups, dict) or not groups:
        raise ParseError(f"{source}: LJSON v3 without groups")
    if len(groups) > 1000:
        raise ParseError(f"{source}: LJSON v3 with more than 1000 groups")
    return {str(k): _ljson_points(g, f"{source}: group {k!r}") for k, g in groups.items()}


def _ljson_points(group, source: str) -> np.ndarray:
    """``group["landmarks"]["points"]`` of an LJSON v2 document or v3 group, as (x, y)."""
    lm = group.get("landmarks") if isinstance(group, dict) else None
    if not isinstance(lm, dict) or not isinstance(lm.get("points"), list):
        raise ParseError(f"{source}: LJSON without landmarks.points")
    raw = lm["points"]
    if not raw or len(raw) > MAX_POINTS:
        raise ParseError(f"{source}: LJSON must hold 1 … {MAX_POINTS} points")
    pts = np.empty((len(raw), 2))
    for k, p in enumerate(raw):
        if not isinstance(p, list) or len(p) != 2:
            raise ParseError(f"{source}: point {k} is not a [y, x] pair")
        if p[0] is None or p[1] is None:
            pts[k] = np.nan
            continue
        pts[k] = [_number(p[1], source, k), _number(p[0], source, k)]
    return check_coordinates(pts, source)


def _number(v, source: str, k) -> float:
    """A JSON number as a finite float, or :class:`ParseError` (booleans, strings, 400-digit integers refused)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParseError(f"{source}: point {k} is not numeric")
    try:
        f = float(v)
    except OverflowError:
        raise ParseError(f"{source}: point {k} is out of range") from None
    if not math.isfinite(f):
        raise ParseError(f"{source}: point {k} is not finite")
    return f


def format_ljson(shape: np.ndarray, scheme: LandmarkScheme | None = None, *, version: int = 3) -> str:
    """LJSON text for a shape (NaN → null, ``[y, x]``, 0-based), with the scheme's groups and contour connectivity:
    v3 as menpo ≥ 0.9 writes it (one group, named after the scheme), or v2.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Pixel (x, y); NaN for missing points.
    scheme : LandmarkScheme, optional
        Supplies groups, connectivity and the v3 group name when it has ``len(shape)`` points; None: one group
        ``"all"`` named ``"LJSON"``.
    version : int, default 3
        LJSON version, 2 or 3.

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    ParseError
        ``version`` is neither 2 nor 3.
    """
    shape = check_shape(shape, allow_nan=True)
    points = [[None, None] if np.isnan(p).any() else [float(p[1]), float(p[0])] for p in shape]
    labels, connectivity = [], []
    if scheme is not None and scheme.n_points == len(shape):
        labels = [{"label": k, "mask": list(v)} for k, v in scheme.groups.items()]
        connectivity = [list(e) for e in scheme.edges()]
    if not labels:
        labels = [{"label": "all", "mask": list(range(len(shape)))}]
    group = {"labels": labels, "landmarks": {"points": points, "connectivity": connectivity}}
    if version == 2:
        return json.dumps({"version": 2, **group}, indent=1) + "\n"
    if version != 3:
        raise ParseError(f"LJSON version {version!r} is not written; use 2 or 3")
    name = scheme.name if scheme is not None and scheme.n_points == len(shape) else "LJSON"
    return json.dumps({"version": 3, "groups": {name: group}}, indent=1) + "\n"


@dataclass(frozen=True, eq=False)
class LabelmeFace:
    """One face of a labelme file (its point shapes of one ``group_id``): their labels (point names), positions,
    the group, the image the file names and its size, and what was skipped (other shape types, repeated labels)."""

    names: tuple[str, ...]
    points: np.ndarray
    image: str | None
    size: tuple[int, int] | None
    skipped: list[str]
    group: int | str | None = None


#: labelme's coordinates start at the image's top-left corner (Qt canvas): the first pixel's centre is (0.5, 0.5).
LABELME_OFFSET = 0.5


def parse_labelme(data, source: str = "<labelme>") -> list[LabelmeFace]:
    """The faces of a parsed labelme document: its ``point`` shapes, one landmark each, named by their ``label``,
    one face per ``group_id`` (labelme's way of telling instances apart; shapes without one form one face).

    Shapes of other types (polygons, rectangles …) and labels repeated within a face are skipped and listed.
    Coordinates move by −0.5 px into Mien's convention (labelme measures from the image corner).

    Parameters
    ----------
    data : object
        A parsed labelme JSON document.
    source : str, default "<labelme>"
        Name used in error messages.

    Returns
    -------
    list of LabelmeFace
        Per face (in the order of their first shapes): names, ``(n, 2)`` pixel (x, y) points, the image path and
        size if given, the skipped shapes (all with the first face) and the ``group_id``.

    Raises
    ------
    ParseError
        Not labelme, a malformed or unlabelled point shape, or no point shapes.
    """
    if not isinstance(data, dict) or not isinstance(data.get("shapes"), list):
        raise ParseError(f"{source}: not a labelme file (no 'shapes' list)")
    shapes = data["shapes"]
    if len(shapes) > MAX_POINTS:
        raise ParseError(f"{source}: more than {MAX_POINTS} shapes")
    groups: dict[object, tuple[list, list, set]] = {}
    skipped: list[str] = []
    for k, sh in enumerate(shapes):
        if not isinstance(sh, dict):
            raise ParseError(f"{source}: shape {k} is not an object")
        label = str(sh.get("label", "")).strip()
        kind = sh.get("shape_type") or "polygon"  # labelme's default shape type
        if kind != "point":
            skipped.append(f"{source}: shape {k} ({label or 'no label'}): a {kind}, not a point (skipped)")
            continue
        p = sh.get("points")
        if not isinstance(p, list) or len(p) != 1 or not isinstance(p[0], list) or len(p[0]) != 2:
            raise ParseError(f"{source}: point shape {k} ({label}) does not hold one [x, y] point")
        if not label:
            raise ParseError(f"{source}: point shape {k} has no label (the label names the landmark)")
        gid = sh.get("group_id")
        if not isinstance(gid, (int, str)) or isinstance(gid, bool):
            gid = None
        names, pts, seen = groups.setdefault(gid, ([], [], set()))
        if label in seen:
            skipped.append(f"{source}: shape {k}: label {label!r} repeated"
                           f"{'' if gid is None else f' in group {gid}'} (the first one is kept)")
            continue
        seen.add(label)
        names.append(label)
        pts.append([_number(p[0][0], source, label) - LABELME_OFFSET, _number(p[0][1], source, label) - LABELME_OFFSET])
    if not groups:
        raise ParseError(f"{source}: labelme file without point shapes ({len(shapes)} other shapes)")
    size = None
    w, h = data.get("imageWidth"), data.get("imageHeight")
    if isinstance(w, int) and isinstance(h, int) and not isinstance(w, bool) and w > 0 and h > 0:
        size = (w, h)
    image = data.get("imagePath")
    image = str(image) if image else None
    return [LabelmeFace(tuple(names), check_coordinates(np.array(pts, dtype=float), source), image, size,
                        skipped if k == 0 else [], gid)
            for k, (gid, (names, pts, _)) in enumerate(groups.items())]


def format_labelme(shape: np.ndarray, names, image: str | None = None,
                   size: tuple[int, int] | None = None) -> str:
    """labelme JSON for a shape: one ``point`` shape per positioned landmark, labelled by ``names``
    (missing points are left out; +0.5 px into labelme's corner-origin coordinates).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Pixel (x, y); NaN for missing points.
    names : sequence of str
        One label per point.
    image : str, optional
        ``imagePath`` to record.
    size : (int, int), optional
        The image's (width, height).

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    ShapeError
        Malformed ``shape``, or not one name per point.
    """
    shape = check_shape(shape, allow_nan=True)
    names = list(names)
    if len(names) != len(shape):
        raise ShapeError(f"{len(names)} names for {len(shape)} points")
    shapes = [{"label": str(n), "points": [[float(x) + LABELME_OFFSET, float(y) + LABELME_OFFSET]], "group_id": None,
               "description": "", "shape_type": "point", "flags": {}, "mask": None}
              for n, (x, y) in zip(names, shape) if np.isfinite([x, y]).all()]
    doc = {"version": "5.5.0", "flags": {}, "shapes": shapes, "imagePath": image or "", "imageData": None,
           "imageHeight": None if size is None else int(size[1]), "imageWidth": None if size is None else int(size[0])}
    return json.dumps(doc, indent=2) + "\n"


def parse_csv(text: str, source: str = "<csv>") -> np.ndarray:
    """Parse CSV with one point per row, ``x,y`` (optional header row, optional leading index/name column).

    Parameters
    ----------
    text : str
        Content of a CSV file.
    source : str, default "<csv>"
        Name used in error messages.

    Returns
    -------
    ndarray, shape (n_points, 2)
        Pixel (x, y); NaN for rows with empty, ``nan`` or ``null`` cells.

    Raises
    ------
    ParseError
        Bad CSV, no or too many rows, short or non-numeric rows, or three numeric columns without a header.
    """
    try:
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    except csv.Error as exc:
        raise ParseError(f"{source}: bad CSV ({exc})") from None
    cx, cy = -2, -1  # x and y: the last two columns (after an optional index/name column) …
    if rows and not _numeric_row(rows[0][-2:]):
        header = [c.strip().lower() for c in rows[0]]
        if "x" in header and "y" in header:  # … or the columns the header names (x,y,z files keep x and y)
            cx, cy = header.index("x"), header.index("y")
        rows = rows[1:]
    elif rows and len(rows[0]) >= 3 and _numeric_row(rows[0][:3]) and not _is_index_column(rows):  # x,y,z?
        raise ParseError(f"{source}: {len(rows[0])} numeric columns and no header: name the x and y columns "
                         "(a first row 'x,y,…')")
    if not rows or len(rows) > MAX_POINTS:
        raise ParseError(f"{source}: CSV must hold 1 … {MAX_POINTS} point rows")
    pts = np.empty((len(rows), 2))
    for k, r in enumerate(rows):
        cells = [c.strip() for c in r]
        if len(cells) < 2 or len(cells) <= max(cx, cy):
            raise ParseError(f"{source}: row {k + 1} has fewer than {max(2, max(cx, cy) + 1)} columns")
        x, y = cells[cx], cells[cy]
        if x.lower() in ("", "nan", "null") and y.lower() in ("", "nan", "null"):
            pts[k] = np.nan
            continue
        try:
            pts[k] = [float(x), float(y)]
        except ValueError:
            raise ParseError(f"{source}: row {k + 1} is not numeric: {','.join(cells)[:40]!r}") from None
        if not np.isfinite(pts[k]).all():
            raise ParseError(f"{source}: row {k + 1} is not a finite point")
    return check_coordinates(pts, source)


def parse_csv_named(text: str, source: str = "<csv>") -> tuple[np.ndarray, tuple[str, ...] | None]:
    """:func:`parse_csv` and the point names of a ``index,name,x,y`` file (None when it has no name column).

    Parameters
    ----------
    text : str
        Content of a CSV file.
    source : str, default "<csv>"
        Name used in error messages.

    Returns
    -------
    points : ndarray, shape (n_points, 2)
        As :func:`parse_csv`.
    names : tuple of str or None
        The ``name`` column, else the ``index`` column (point numbers); None if neither is there with distinct,
        non-empty values.

    Raises
    ------
    ParseError
        As :func:`parse_csv`.
    """
    pts = parse_csv(text, source)
    try:
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    except csv.Error as exc:
        raise ParseError(f"{source}: bad CSV ({exc})") from None
    header = [c.strip().lower() for c in rows[0]] if rows and not _numeric_row(rows[0][-2:]) else None
    if header is None:
        return pts, None
    for col_name in ("name", "index"):  # the points' names, else their numbers
        if col_name in header:
            col = header.index(col_name)
            names = tuple(r[col].strip() if len(r) > col else "" for r in rows[1:])
            if all(names) and len(set(names)) == len(names) and \
                    (col_name == "name" or all(n.isdigit() for n in names)):
                return pts, names
    return pts, None


def format_csv(shape: np.ndarray, scheme: LandmarkScheme | None = None) -> str:
    """CSV text ``index,name,x,y`` (empty x,y for missing points).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Pixel (x, y); NaN for missing points.
    scheme : LandmarkScheme, optional
        Fills the name column when it has ``len(shape)`` points; None leaves it empty.

    Returns
    -------
    str
        The file's text, with header.
    """
    shape = check_shape(shape, allow_nan=True)
    names = scheme.names if scheme is not None and scheme.n_points == len(shape) else [""] * len(shape)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")  # quotes names with commas, quotes or line breaks
    w.writerow(["index", "name", "x", "y"])
    for i, (p, n) in enumerate(zip(shape, names)):
        w.writerow([i, n, "", ""] if np.isnan(p).any() else [i, n, f"{p[0]:.4f}", f"{p[1]:.4f}"])
    return buf.getvalue()


def _is_index_column(rows) -> bool:
    """Whether the first column counts the rows (0, 1, 2 … or 1, 2, 3 …), as an index column does."""
    try:
        first = [int(r[0]) for r in rows]
    except ValueError:
        return False
    return first in (list(range(len(rows))), list(range(1, len(rows) + 1)))


def _numeric_row(cells) -> bool:
    try:
        [float(c) for c in cells]
        return True
    except ValueError:
        return cells == [] or all(c.strip().lower() in ("", "nan", "null") for c in cells)


def read_text(path: str | Path) -> str:
    """A landmark or annotation file's text (UTF-8, BOM allowed), at most :data:`MAX_FILE_BYTES`; else ParseError.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    str
        Its text.

    Raises
    ------
    ParseError
        Missing, special, too large or not UTF-8.
    """
    return fileio.read_text(path, max_bytes=MAX_FILE_BYTES, what="landmark", error=ParseError)  # regular files only
