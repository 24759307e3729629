"""Landmark file I/O: iBUG ``.pts`` (with or without header), LJSON v2 (null = missing), CSV.

Every reader returns an ``(n_points, 2)`` float64 array of pixel ``(x, y)`` with NaN for missing points and raises
:class:`~engine.errors.ParseError` (never anything else) on malformed input. Inside Mien, ``(0, 0)`` is the centre
of the top-left pixel (0-based pixel centres). iBUG ``.pts`` files count from 1 (their MATLAB origin; menpo
subtracts 1 on import and adds 1 on export): :func:`parse_pts` subtracts :data:`PTS_ORIGIN`, :func:`format_pts`
adds it back.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from engine.atomic import atomic_write_text
from engine.errors import ParseError, SchemeError, ShapeError
from engine.scheme import LandmarkScheme
from engine.validation import check_nondegenerate, check_shape

LANDMARK_EXTENSIONS = (".pts", ".ljson", ".json", ".csv")
MAX_POINTS = 100_000
MAX_FILE_BYTES = 50_000_000
#: Coordinate of the top-left pixel's centre in iBUG ``.pts`` files (1-based, as menpo reads and writes them).
PTS_ORIGIN = 1.0


def parse_pts(text: str, source: str = "<pts>") -> np.ndarray:
    """Parse iBUG ``.pts`` text (``version: 1 / n_points: N / { … }`` or bare ``x y`` lines, 1-based) into 0-based
    pixel centres."""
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
                    raise ParseError(f"{source}: bad n_points line {ln!r}") from None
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
    if np.isinf(pts).any():
        raise ParseError(f"{source}: infinite coordinate")
    if declared is not None and declared != len(pts):
        raise ParseError(f"{source}: header says {declared} points, file holds {len(pts)}")
    if len(pts) == 0:
        raise ParseError(f"{source}: no points")
    return pts - PTS_ORIGIN


def format_pts(shape: np.ndarray) -> str:
    """iBUG ``.pts`` text with header (1-based, as iBUG and menpo) for a shape of 0-based pixel centres (missing
    points are not representable)."""
    shape = check_shape(shape) + PTS_ORIGIN
    body = "\n".join(f"{x:.4f} {y:.4f}" for x, y in shape)
    return f"version: 1\nn_points: {len(shape)}\n{{\n{body}\n}}\n"


def parse_ljson(text: str, source: str = "<ljson>") -> np.ndarray:
    """Parse LJSON v2 (menpo/landmarker.io: points stored as ``[y, x]``, null for missing)."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ParseError(f"{source}: not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("version") != 2:
        raise ParseError(f"{source}: not LJSON version 2")
    lm = data.get("landmarks")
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
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p):
            raise ParseError(f"{source}: point {k} is not numeric")
        if not all(math.isfinite(v) for v in p):
            raise ParseError(f"{source}: point {k} is not finite")
        pts[k] = [p[1], p[0]]
    return pts


def format_ljson(shape: np.ndarray, scheme: LandmarkScheme | None = None) -> str:
    """LJSON v2 text for a shape (NaN → null), with the scheme's groups and contour connectivity."""
    shape = check_shape(shape, allow_nan=True)
    points = [[None, None] if np.isnan(p).any() else [float(p[1]), float(p[0])] for p in shape]
    labels, connectivity = [], []
    if scheme is not None and scheme.n_points == len(shape):
        labels = [{"label": k, "mask": list(v)} for k, v in scheme.groups.items()]
        connectivity = [list(e) for e in scheme.edges()]
    if not labels:
        labels = [{"label": "all", "mask": list(range(len(shape)))}]
    return json.dumps({"version": 2, "labels": labels,
                       "landmarks": {"points": points, "connectivity": connectivity}}, indent=1) + "\n"


def parse_csv(text: str, source: str = "<csv>") -> np.ndarray:
    """Parse CSV with one point per row, ``x,y`` (optional header row, optional leading index/name column)."""
    try:
        rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    except csv.Error as exc:
        raise ParseError(f"{source}: bad CSV ({exc})") from None
    if rows and not _numeric_row(rows[0][-2:]):
        rows = rows[1:]
    if not rows or len(rows) > MAX_POINTS:
        raise ParseError(f"{source}: CSV must hold 1 … {MAX_POINTS} point rows")
    pts = np.empty((len(rows), 2))
    for k, r in enumerate(rows):
        cells = [c.strip() for c in r]
        if len(cells) < 2:
            raise ParseError(f"{source}: row {k + 1} has fewer than two columns")
        x, y = cells[-2], cells[-1]
        if x.lower() in ("", "nan", "null") and y.lower() in ("", "nan", "null"):
            pts[k] = np.nan
            continue
        try:
            pts[k] = [float(x), float(y)]
        except ValueError:
            raise ParseError(f"{source}: row {k + 1} is not numeric: {','.join(cells)[:40]!r}") from None
        if not np.isfinite(pts[k]).all():
            raise ParseError(f"{source}: row {k + 1} is not a finite point")
    return pts


def format_csv(shape: np.ndarray, scheme: LandmarkScheme | None = None) -> str:
    """CSV text ``index,name,x,y`` (empty x,y for missing points)."""
    shape = check_shape(shape, allow_nan=True)
    names = scheme.names if scheme is not None and scheme.n_points == len(shape) else [""] * len(shape)
    out = ["index,name,x,y"]
    for i, (p, n) in enumerate(zip(shape, names)):
        out.append(f"{i},{n},," if np.isnan(p).any() else f"{i},{n},{p[0]:.4f},{p[1]:.4f}")
    return "\n".join(out) + "\n"


def _numeric_row(cells) -> bool:
    try:
        [float(c) for c in cells]
        return True
    except ValueError:
        return cells == [] or all(c.strip().lower() in ("", "nan", "null") for c in cells)


_PARSERS = {".pts": parse_pts, ".ljson": parse_ljson, ".json": parse_ljson, ".csv": parse_csv}


def read_landmarks(path: str | Path) -> np.ndarray:
    """Read a landmark file by extension (.pts, .ljson/.json, .csv); NaN marks missing points."""
    path = Path(path)
    parser = _PARSERS.get(path.suffix.lower())
    if parser is None:
        raise ParseError(f"{path}: unknown landmark format {path.suffix or '(none)'}; use .pts, .ljson or .csv")
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ParseError(f"{path}: file too large for a landmark file")
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParseError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(f"{path}: cannot read as text ({exc})") from None
    return parser(text, str(path))


def write_landmarks(path: str | Path, shape: np.ndarray, scheme: LandmarkScheme | None = None) -> None:
    """Write a landmark file atomically, format by extension."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".pts":
        text = format_pts(shape)
    elif ext in (".ljson", ".json"):
        text = format_ljson(shape, scheme)
    elif ext == ".csv":
        text = format_csv(shape, scheme)
    else:
        raise ParseError(f"{path}: unknown landmark format {ext or '(none)'}; use .pts, .ljson or .csv")
    atomic_write_text(path, text)


def load_shape(path: str | Path, scheme: LandmarkScheme, *, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read landmarks and bring them into ``scheme`` (68 → face78 derives 68–77); returns (shape, derived mask)."""
    pts = read_landmarks(path)
    try:
        shape, derived = scheme.coerce(pts)
        if not allow_missing:  # a complete shape must also span an area (all-equal or collinear files are broken)
            check_nondegenerate(check_shape(shape, scheme.n_points))
    except (SchemeError, ShapeError) as exc:
        raise type(exc)(f"{path}: {exc}") from None
    return shape, derived
