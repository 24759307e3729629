"""Landmark annotations as annotators' tools write them: any supported file or folder → face records, and back.

Formats (each read and written; Mien's own convention is 0-based pixel centres, x right, y down):

=====================  =============================  ============================================================
format                 files                          on disk
=====================  =============================  ============================================================
iBUG / 300-W ``.pts``  ``NAME.pts``                   ``x y`` per point, 1-based as menpo reads them (see
                                                      :mod:`engine.shapes.landmark_formats`)
LJSON v2 and v3        ``.ljson``, ``.json``          menpo / landmarker.io: ``[y, x]``, 0-based, ``null`` missing;
                                                      v3 (menpo ≥ 0.9) holds named groups
labelme                ``.json``                      one ``point`` shape per landmark, ``label`` = the point's name
                                                      (or number); the image's top-left *corner* is 0, so the first
                                                      pixel's centre is 0.5
COCO keypoints         ``.json`` (one for many)       ``[x, y, v]``, 0-indexed pixels; v = 0 no position, 1 placed
                                                      but not seen (occluded, or derived and unconfirmed), 2 visible
CSV                    ``.csv``                       ``index,name,x,y`` or ``x,y``, 0-based
dlib imglab XML        ``.xml`` (one for many)        ``<part name x y/>`` in ``<box>``, whole 0-based pixels
=====================  =============================  ============================================================

A :class:`FaceRecord` is what a file says about one face: its points in Mien's convention, the points' names when
the file gives them, the image it names. :func:`to_scheme` brings a record into a landmark scheme: by name where the
file's names are the scheme's (or a bundled scheme it derives from), else by point count (deriving, e.g. 68 →
face78); then the layout check (:meth:`engine.shapes.scheme.LandmarkScheme.check_layout`). :func:`read_annotations`
reads a file or a folder (dataset trees ``<person>/<expression>.pts``, flat ``<person>_<expression>.pts`` folders and
flat 300-W folders of ``NAME.jpg`` + ``NAME.pts``) and reports what it found, read and skipped (:class:`ReadReport`).
"""

from __future__ import annotations

import functools
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from engine.constants import EXPRESSIONS
from engine.errors import MienError, ParseError, SchemeError, ShapeError
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme
from engine.shapes.landmark_formats import (LANDMARK_EXTENSIONS, MAX_POINTS, MAX_SKIP_LINES, check_coordinates, parse_csv_named,
                                            parse_labelme, parse_ljson_groups, parse_pts, read_text)
from engine.shapes.validation import check_nondegenerate, check_shape

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Files an annotation folder is scanned for.
ANNOTATION_EXTENSIONS = tuple(sorted(set(LANDMARK_EXTENSIONS) | {".xml"}))
FORMATS = ("pts", "ljson", "labelme", "coco", "csv", "imglab")
#: JSON objects a file may hold: counted (an upper bound, ``{`` in the text) before parsing, so a small file of
#: millions of empty objects is refused instead of taking gigabytes.
MAX_JSON_OBJECTS = 1_000_000


@dataclass(frozen=True, eq=False)
class FaceRecord:
    """One face as a file describes it.

    ``points`` are (n, 2) pixel (x, y) in Mien's convention, NaN where the file has no position; ``names`` the
    points' names when the file gives them (labelme labels, COCO keypoint names, imglab part names, CSV names);
    ``image`` the photo the file names (relative to the annotation file's folder) and ``size`` its (width, height)
    when written there; ``occluded`` marks points the file says are placed but not seen (COCO v = 1). ``key`` is
    (person, expression) when the folder layout says it (expression None: a 300-W face, no expression);
    ``origin`` the folder ``image`` is relative to (the annotation file's own), so writers can name the photo
    relative to the file they write.
    """

    points: np.ndarray
    source: str
    names: tuple[str, ...] | None = None
    image: str | None = None
    size: tuple[int, int] | None = None
    occluded: np.ndarray | None = None
    key: tuple[str, str | None] | None = None
    origin: Path | None = None  # the folder ``image`` is relative to (the annotation file's)
    edges: tuple[tuple[int, int], ...] = ()  # point pairs the file connects (a COCO skeleton), 0-based


@dataclass
class ReadReport:
    """What reading annotations found: faces read, and one line per annotation or file skipped (with the reason)."""

    records: list[FaceRecord] = field(default_factory=list)
    found: int = 0  # annotations seen (faces, files that could be one)
    skipped: list[str] = field(default_factory=list)  # the first MAX_SKIP_LINES or so, word for word
    n_skipped: int = 0  # all skipped, listed or not
    #: Photos a file lists without a face (COCO images without annotations): (origin, file name, width, height).
    unannotated: list[tuple[Path, str, int, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.n_skipped = max(self.n_skipped, len(self.skipped))

    def skip(self, line: str, count: int = 1) -> None:
        """Note a skipped item (its line kept while fewer than :data:`MAX_SKIP_LINES` are).

        Parameters
        ----------
        line : str
            Why, naming the item.
        count : int, default 1
            Items this line stands for.
        """
        self.n_skipped += count
        if len(self.skipped) < MAX_SKIP_LINES:
            self.skipped.append(line)

    def summary(self) -> str:
        """``found N, read R, skipped S`` in words."""
        return f"found {self.found} annotation(s), read {len(self.records)}, skipped {self.n_skipped}"

    def extend(self, other: "ReadReport") -> None:
        """Add another report's records, counts and skips.

        Parameters
        ----------
        other : ReadReport
            Report to append (this one is changed in place).
        """
        self.records += other.records
        self.unannotated += other.unannotated
        self.found += other.found
        self.skipped += other.skipped[:max(0, MAX_SKIP_LINES - len(self.skipped))]
        self.n_skipped += other.n_skipped


# ----------------------------------------------------------------------------------------------------------------
# Reading files


def sniff_json(data) -> str:
    """Which JSON format a parsed document is: ``ljson``, ``labelme`` or ``coco`` (or :class:`ParseError`).

    Parameters
    ----------
    data : object
        A parsed JSON document.

    Returns
    -------
    str
        ``"ljson"``, ``"labelme"`` or ``"coco"``.

    Raises
    ------
    ParseError
        None of the three.
    """
    if isinstance(data, dict):
        if data.get("version") in (1, 2, 3) and ("landmarks" in data or "groups" in data):
            return "ljson"
        if isinstance(data.get("shapes"), list) and ("imagePath" in data or "imageHeight" in data):
            return "labelme"
        if isinstance(data.get("annotations"), list) and isinstance(data.get("images"), list):
            return "coco"
    raise ParseError("JSON that is neither LJSON (version 2/3), labelme (shapes, imagePath) nor COCO "
                     "(images, annotations)")


def read_file(path: str | Path) -> ReadReport:
    """Every face an annotation file holds (one for .pts, .csv, LJSON and labelme; many for COCO and imglab).

    Parameters
    ----------
    path : str or Path
        The file; its format comes from its extension and, for JSON, its content.

    Returns
    -------
    ReadReport
        The faces, how many annotations were seen and which were skipped, and why.
    """
    path = Path(path)
    ext = path.suffix.lower()
    src = str(path)
    if ext not in ANNOTATION_EXTENSIONS:
        raise ParseError(f"{src}: unknown landmark format {ext or '(none)'}; use one of "
                         f"{', '.join(ANNOTATION_EXTENSIONS)}")
    text = read_text(path)
    report = ReadReport()
    origin = path.parent
    if ext == ".pts":
        report.found = 1
        report.records.append(FaceRecord(parse_pts(text, src), src, origin=origin))
    elif ext == ".csv":
        report.found = 1
        pts, names = parse_csv_named(text, src)
        report.records.append(FaceRecord(pts, src, names, origin=origin))
    elif ext == ".xml":
        from engine.shapes.imglab import parse_imglab

        parsed = parse_imglab(text, src)
        report.found, report.skipped, report.n_skipped = parsed.found, list(parsed.skipped), parsed.n_skipped
        report.records += [FaceRecord(f.points, f"{src}: {f.image}", f.names, f.image, origin=origin)
                           for f in parsed.faces]
    elif ext in (".json", ".ljson"):
        objects = text.count("{")
        if objects > MAX_JSON_OBJECTS:
            raise ParseError(f"{src}: about {objects} JSON objects, more than the {MAX_JSON_OBJECTS} an annotation "
                             "file may hold")
        try:
            data = json.loads(text)
        except (ValueError, RecursionError) as exc:  # also an integer of more than 4300 digits
            raise ParseError(f"{src}: not JSON ({exc})") from None
        try:
            kind = sniff_json(data)
        except ParseError as exc:
            raise ParseError(f"{src}: {exc}") from None
        if kind == "ljson":
            groups = parse_ljson_groups(data, src)
            report.found = 1
            name, pts = next(iter(groups.items()))
            report.records.append(FaceRecord(pts, src if len(groups) == 1 else f"{src}: group {name}", origin=origin))
            for g in list(groups)[1:]:
                report.skip(f"{src}: group {g!r}: another annotation of the same face (only the first group, "
                            f"{name!r}, is read)")
        elif kind == "labelme":
            faces = parse_labelme(data, src)
            report.found = len(faces)
            for line in faces[0].skipped:
                report.skip(line)
            report.records += [FaceRecord(f.points, src if len(faces) == 1 else f"{src}: group {f.group}", f.names,
                                          f.image, f.size, origin=origin) for f in faces]
        else:
            from engine.shapes.coco import parse_coco

            parsed = parse_coco(data, src)
            report.found, report.skipped, report.n_skipped = parsed.found, list(parsed.skipped), parsed.n_skipped
            report.records += [FaceRecord(it.shape, f"{src}: {it.file_name}", names, it.file_name,
                                          (it.width, it.height) if it.width and it.height else None,
                                          ~it.visible & np.isfinite(it.shape).all(axis=1), origin=origin,
                                          edges=edges)
                               for it, names, edges in zip(parsed.items, parsed.names, parsed.skeletons)]
            report.unannotated += [(origin, *im) for im in parsed.unannotated]
    return report


def read_annotations(path: str | Path) -> ReadReport:
    """Every face in an annotation file, or in a folder of them, with the report of what was found and skipped.

    A folder may be a dataset tree (``<person>/<expression>.<ext>``), a flat folder of
    ``<person>_<expression>.<ext>``, or a flat 300-W folder (``NAME.jpg`` + ``NAME.pts``: person ``NAME``, no
    expression); multi-face files (COCO, imglab) anywhere in it are read too. Unreadable files are skipped and
    listed, never fatal; hidden files and folders (``.mien``) are not read.

    Parameters
    ----------
    path : str or Path
        An annotation file, or a folder of them.

    Returns
    -------
    ReadReport
        The faces (with their (person, expression) key where the folder layout gives one), the count seen and the
        skipped files with reasons.

    Raises
    ------
    ParseError
        ``path`` is a single file that cannot be read (files in a folder are skipped instead).
    """
    path = Path(path)
    if not path.is_dir():
        got = read_file(path)
        if len(got.records) == 1 and got.records[0].image is None:
            r = got.records[0]
            got.records = [FaceRecord(r.points, r.source, r.names, _image_beside(path), r.size, r.occluded, r.key,
                                      r.origin, r.edges)]
        return got
    report = ReadReport()
    root = path.resolve()
    for f in sorted(path.rglob("*")):
        rel = f.relative_to(path)
        if any(part.startswith(".") for part in rel.parts) or f.suffix.lower() not in ANNOTATION_EXTENSIONS:
            continue
        if f.is_symlink() and root not in f.resolve().parents:
            report.found += 1
            report.skip(f"{f}: a link leading outside {path} (skipped)")
            continue
        if not f.is_file() or f.name == "dataset.json":
            continue
        try:
            got = read_file(f)
        except MienError as exc:
            report.found += 1
            report.skip(f"{f}: {_strip(str(exc), f)} (skipped)")
            continue
        key = _key_of(rel)
        if len(got.records) == 1 and key is not None:
            r = got.records[0]
            got.records = [FaceRecord(r.points, r.source, r.names, r.image or _image_beside(f), r.size, r.occluded,
                                      key, r.origin, r.edges)]
        report.extend(got)
    return report


def _strip(message: str, f: Path) -> str:
    """A message without its leading ``file:`` (the report names the file itself)."""
    prefix = f"{f}: "
    return message[len(prefix):] if message.startswith(prefix) else message


def _key_of(rel: Path) -> tuple[str, str | None] | None:
    """(person, expression) from a path inside an annotation folder; expression None for a 300-W ``NAME.pts``."""
    if rel.suffix.lower() == ".xml":
        return None
    stem = rel.stem
    if len(rel.parts) >= 2 and stem in EXPRESSIONS:
        return rel.parts[-2], stem
    for e in sorted(EXPRESSIONS, key=len, reverse=True):
        if stem.endswith("_" + e) and len(stem) > len(e) + 1:
            return stem[: -len(e) - 1], e
    return stem, None


def _image_beside(f: Path) -> str | None:
    """The photo of the same stem beside an annotation file (its name), if any."""
    for ext in IMAGE_EXTENSIONS:
        for cand in (f.with_suffix(ext), f.with_suffix(ext.upper())):
            if cand.is_file():
                return cand.name
    return None


# ----------------------------------------------------------------------------------------------------------------
# Into a scheme


def _numeric_names(names: tuple[str, ...]) -> np.ndarray | None:
    """Point numbers from names like ``00`` … ``67`` or ``1`` … ``68`` (0-based if a ``0`` is among them), or None."""
    if not names or not all(re.fullmatch(r"\d{1,6}", n.strip()) for n in names):
        return None
    nums = np.array([int(n) for n in names])
    return nums if nums.min() == 0 else nums - 1


def to_scheme(record: FaceRecord, scheme: LandmarkScheme, *,
              allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``record``'s points in ``scheme``: (shape (n, 2), derived mask (n,)).

    By name when the file names its points with the scheme's names (missing names are missing points), or with
    those of a bundled scheme ``scheme`` derives from (placed there, then derived); by number when the names are
    point numbers; else by point count (:meth:`LandmarkScheme.coerce`). Names the scheme does not know are refused,
    naming them. The result must agree with the scheme's layout; a complete shape (``allow_missing=False``) must
    have every point and span an area.

    Parameters
    ----------
    record : FaceRecord
        A face as read from a file.
    scheme : LandmarkScheme
        The scheme to bring it into.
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
    SchemeError, ShapeError
        Saying which points or names are wrong, prefixed by the record's source.
    """
    try:
        pts = _placed(record, scheme)
        other = _bundled_of_count(len(pts), scheme)
        if other is not None:  # e.g. 78 face78 points into iBUG-68 or face22: through the scheme both share
            other.check_layout(pts, f"(read as {other.name})")
            shape, derived = scheme.shape_from(pts, other)
        else:
            shape, derived = scheme.coerce(pts)
        if not allow_missing:
            check_nondegenerate(check_shape(shape, scheme.n_points))
        check_in_scheme(pts, scheme)
        scheme.check_layout(shape)
    except (SchemeError, ShapeError) as exc:
        raise type(exc)(f"{record.source}: {exc}") from None
    return shape, derived


def _placed(record: FaceRecord, scheme: LandmarkScheme) -> np.ndarray:
    """The record's points ordered as ``scheme`` (or a bundled source scheme of it) expects them."""
    pts = check_shape(record.points, allow_nan=True, what="points")
    names = record.names
    if not names or all(not n for n in names):
        return pts
    nums = _numeric_names(names)
    if nums is not None:
        n = int(nums.max()) + 1
        if nums.min() < 0 or len(set(nums.tolist())) != len(nums):
            raise SchemeError(f"point numbers {', '.join(names[:5])} … are neither 0- nor 1-based and distinct")
        out = np.full((n, 2), np.nan)
        out[nums] = pts
        return out
    for target in [scheme] + _sources(scheme):
        known = set(target.names)
        if set(names) <= known:
            out = np.full((target.n_points, 2), np.nan)
            for n, p in zip(names, pts):
                out[target.index(n)] = p
            return out
    if set(scheme.names) <= set(names):  # a scheme of fewer points, named among the file's (face78 → iBUG-68)
        where = {n: i for i, n in enumerate(names)}
        return pts[[where[n] for n in scheme.names]]
    if len(names) in (scheme.n_points, *[d.weights.shape[1] for d in scheme.derivations.values()]) and \
            not set(names) & set(scheme.names):
        return pts  # names of the annotator's own (CVAT "1".."n", "p1" …) for every point: by order
    unknown = [n for n in names if n not in scheme.names]
    raise SchemeError(f"point names not in scheme {scheme.name!r}: {', '.join(map(repr, unknown[:8]))}"
                      f"{' …' if len(unknown) > 8 else ''}")


def check_in_scheme(points: np.ndarray, scheme: LandmarkScheme) -> None:
    """Check the layout of ``points`` in the bundled scheme they are written in, if not ``scheme`` itself (e.g. a
    68-point file read into face22 is checked as iBUG-68 first: every point of it counts, not only those kept).

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Points as a file holds them.
    scheme : LandmarkScheme
        The scheme they are read into.

    Raises
    ------
    SchemeError
        The points contradict the layout of the bundled scheme of their point count.
    """
    if len(points) == scheme.n_points:
        return
    for d in scheme.derivations.values():
        if d.weights.shape[1] == len(points) and d.source in bundled_schemes():
            source = load_scheme(d.source)
            if source.n_points == len(points):
                source.check_layout(points, f"(read as {d.source})")
            return


def _bundled_of_count(n: int, scheme: LandmarkScheme) -> LandmarkScheme | None:
    """The bundled scheme of ``n`` points when ``n`` is neither ``scheme``'s count nor one it derives from, and
    ``scheme`` relates to it (:meth:`LandmarkScheme.shape_from`), else None."""
    if n == scheme.n_points or scheme.can_derive_from(n):
        return None
    found = [load_scheme(b) for b in bundled_schemes() if b != scheme.name and load_scheme(b).n_points == n]
    if len(found) != 1:
        return None
    other = found[0]
    related = other.name in scheme.derivations or any(v in scheme.derivations or v == scheme.name
                                                       for v in other.derivations)
    return other if related else None


def _sources(scheme: LandmarkScheme) -> list[LandmarkScheme]:
    """The bundled schemes ``scheme`` derives from."""
    bundled = set(bundled_schemes())
    return [load_scheme(d.source) for d in scheme.derivations.values() if d.source in bundled]


# ----------------------------------------------------------------------------------------------------------------
# Writing


def generic_scheme(names, n_points: int, edges=()) -> LandmarkScheme:
    """A bare scheme naming ``n_points`` points (the record's names, else their numbers): what writers need to label
    points when no scheme was asked for.

    Parameters
    ----------
    names : sequence of str or None
        Point names; used only if there are ``n_points`` of them.
    n_points : int
        Number of points.
    edges : sequence of (int, int), optional
        Point pairs to connect (a COCO file's skeleton, 0-based), one two-point contour each.

    Returns
    -------
    LandmarkScheme
        A scheme named ``"points"`` with those names (else ``"0"``, ``"1"`` …), no groups or mirror, the edges as
        contours.
    """
    from engine.shapes.scheme import Contour

    names = tuple(names) if names is not None and len(names) == n_points else tuple(str(i) for i in range(n_points))
    contours = tuple(Contour(f"edge{k}", (int(a), int(b)), False) for k, (a, b) in enumerate(edges)
                     if 0 <= a < n_points and 0 <= b < n_points and a != b)
    return LandmarkScheme(name="points", names=names, groups={}, contours=contours, mirror=None,
                          normalisation=(0, min(1, n_points - 1)), stable=())


def _out_stem(record: FaceRecord) -> str:
    """The relative output path (without extension) of a record: its folder key, else its image's path without
    extension (``.`` and a root left out; the name alone for a photo outside the file's folder), else its file's
    stem."""
    if record.key is not None:
        person, expression = record.key
        return f"{person}/{expression}" if expression else person
    if record.image:
        parts = [p for p in PurePosixPath(record.image.replace("\\", "/")).parts if p not in ("/", ".")]
        if ".." in parts:  # a photo outside the annotation file's folder: its name alone
            parts = parts[-1:] if parts[-1] != ".." else []
        if parts and PurePosixPath(parts[-1]).stem not in ("", "."):
            return PurePosixPath(*parts[:-1], PurePosixPath(parts[-1]).stem).as_posix()
    return Path(record.source.split(": ")[0]).stem or "face"


def _placement(record: FaceRecord) -> tuple[np.ndarray, LandmarkScheme | None, str | None]:
    """Without a scheme asked for: where each output point comes from in ``record`` (index, −1 = missing), the
    bundled scheme the points are then in (None: the record's own names), and a note when nothing named the points.

    By number when the names are point numbers (``00`` … ``67``, ``1`` … ``68``), by name when they are a bundled
    scheme's names, else in file order (the file's own names kept, or, for unnamed points, a bundled scheme of that
    point count named, in file order: the note says so).
    """
    n = len(record.points)
    names = record.names if record.names and any(record.names) else None
    if names is None:
        found = _bundled_names_of(n)
        return np.arange(n), load_scheme(found[0]) if len(found) == 1 else None, \
            f"points in file order (the file names none){f', read as {found[0]}' if len(found) == 1 else ''}"
    nums = _numeric_names(names)
    if nums is not None and nums.min() >= 0 and len(set(nums.tolist())) == len(nums) and nums.max() < MAX_POINTS:
        index = np.full(int(nums.max()) + 1, -1)
        index[nums] = np.arange(n)
        found = _bundled_names_of(len(index))
        return index, load_scheme(found[0]) if len(found) == 1 else None, None
    for sch in _bundled():
        if set(names) <= set(sch.names):
            index = np.full(sch.n_points, -1)
            index[[sch.index(nm) for nm in names]] = np.arange(n)
            return index, sch, None
    return np.arange(n), None, None


@functools.lru_cache(maxsize=1)
def _bundled() -> tuple[LandmarkScheme, ...]:
    """The bundled schemes, loaded once (they are data that ships with Mien), fewest points first (names that
    iBUG-68 and face78 share are placed in iBUG-68)."""
    return tuple(sorted((load_scheme(b) for b in bundled_schemes()), key=lambda s: s.n_points))


def _bundled_names_of(n: int) -> list[str]:
    """Names of the bundled schemes of ``n`` points."""
    return [s.name for s in _bundled() if s.n_points == n]


def _take(values: np.ndarray, index: np.ndarray, fill) -> np.ndarray:
    """``values[index]`` with ``fill`` where ``index`` is −1."""
    out = values[np.maximum(index, 0)].copy()
    out[index < 0] = fill
    return out


def _occluded_in(record: FaceRecord, scheme: LandmarkScheme) -> np.ndarray:
    """The record's occluded flags (COCO v = 1) carried into ``scheme`` as its points are (:func:`to_scheme`):
    placed by name or number, through a derivation where one is needed (a derived point is never occluded: it is
    marked derived instead)."""
    if record.occluded is None or not np.any(record.occluded):
        return np.zeros(scheme.n_points, bool)
    flags = np.repeat(np.asarray(record.occluded, float)[:, None], 2, axis=1)
    flags[np.isnan(record.points).any(axis=1)] = np.nan
    pts = _placed(FaceRecord(flags, record.source, record.names), scheme)
    other = _bundled_of_count(len(pts), scheme)
    shape, derived = scheme.shape_from(pts, other) if other is not None else scheme.coerce(pts)
    return (np.nan_to_num(shape[:, 0]) > 0.5) & ~derived


def _image_for(record: FaceRecord, folder: Path) -> str | None:
    """The record's image named relative to ``folder`` (where the file naming it is written), as dlib, labelme and
    COCO loaders look for it; absolute names stay absolute."""
    if not record.image:
        return None
    if record.origin is None or PurePosixPath(record.image).is_absolute() or Path(record.image).is_absolute():
        return record.image
    return Path(os.path.relpath(os.path.abspath(record.origin / record.image), os.path.abspath(folder))).as_posix()


def dlib_part_names(n_points: int) -> tuple[str, ...]:
    """Part names for an imglab file: the point numbers zero-padded (``00`` … ``67``), as dlib's own files have them.

    dlib numbers a shape predictor's parts in the sorted order of their names, so names must sort as the points do
    (``0`` … ``67`` or iBUG's names do not: ``10`` sorts before ``2``).

    Parameters
    ----------
    n_points : int
        Number of points.

    Returns
    -------
    tuple of str
        ``n_points`` names whose string order is their numeric order.
    """
    width = max(2, len(str(n_points - 1)))
    return tuple(f"{i:0{width}d}" for i in range(n_points))


def convert(records: list[FaceRecord], out: str | Path, *, scheme: LandmarkScheme | None = None, fmt: str | None = None,
            folder: bool = False, base: str | Path | None = None, warn=None,
            skip_incomplete: bool = False, unannotated=()) -> list[Path]:
    """Write ``records`` to ``out`` — one file, or a folder of one file per face — and return the files written.

    Points are placed by name or number where the records have them (:func:`to_scheme` with ``scheme``, else by
    the names' numbers or a bundled scheme's names), in file order only where they have none (and ``warn`` says
    so). Photos are named relative to the file written (as dlib, labelme and COCO loaders resolve them); labelme
    and COCO get the photo's size, read from the photo when the record lacks it (``warn`` names a face whose photo
    is not found).

    Parameters
    ----------
    records : list of FaceRecord
        The faces to write (e.g. :attr:`ReadReport.records`).
    out : path
        The output file, or folder when ``folder``.
    scheme : LandmarkScheme, optional
        Write the points in this scheme (placed by name or count, layout-checked, derived points marked: COCO
        v = 1); default: as each record names or numbers them.
    fmt : str, optional
        One of :data:`FORMATS`; default by ``out``'s extension (``.json``: COCO for several faces, else LJSON;
        a folder: ``pts``).
    folder : bool
        ``out`` is a folder: one file per face, at ``<person>/<expression>``, ``<name>`` or the image's stem
        (``~2``, ``~3`` … for further faces of one name).
    base : path, optional
        Where records without an ``origin`` have their images (to read their sizes).
    warn : callable, optional
        Called with one line per note (points in file order, photos not found, faces skipped), a few lines each.
    skip_incomplete : bool, default False
        Into a folder of ``.pts``: skip the faces with missing points (``warn`` names them) and write the others,
        instead of refusing the whole run.
    unannotated : sequence of (Path, str, int, int), optional
        Photos without faces (:attr:`ReadReport.unannotated`) that a COCO output lists too, as COCO files do.

    Returns
    -------
    list of Path
        Every file written; on any error none is left (written ones are removed) and the error is raised.

    Raises
    ------
    MienError
        No format for ``out``, several faces for a one-face format, COCO/imglab into a folder or with mixed point
        counts, missing points in ``.pts``, coordinates beyond ±1e7 px, an output name outside ``out``, or a write
        that fails.
    SchemeError, ShapeError
        Points that do not fit ``scheme``.
    """
    from engine.files.atomic import atomic_write_text
    from engine.files.fileio import inside
    from engine.shapes.coco import CocoItem, coco_keypoints
    from engine.shapes.imglab import ImglabFace, format_imglab
    from engine.shapes.landmark_formats import format_csv, format_labelme, format_ljson, format_pts

    out = Path(out)
    notes: dict[str, int] = {}
    faces = []
    for r in records:
        check_coordinates(r.points, r.source)
        if scheme is not None:
            shape, derived = to_scheme(r, scheme, allow_missing=True)
            target, occluded = scheme, _occluded_in(r, scheme)
            if not r.names or not any(r.names):
                notes["points in file order (the file names none)"] = notes.get(
                    "points in file order (the file names none)", 0) + 1
        else:
            index, bundled, note = _placement(r)
            shape = _take(check_shape(r.points, allow_nan=True, what=f"{r.source}: points"), index, np.nan)
            derived = np.zeros(len(shape), bool)
            occluded = np.zeros(len(shape), bool) if r.occluded is None else \
                _take(np.asarray(r.occluded, bool), index, False)
            own = len(index) == len(r.points) and (index == np.arange(len(index))).all()  # the file's own order
            target = bundled if bundled is not None else \
                generic_scheme(r.names if own else None, len(shape), r.edges if own else ())
            if note:
                notes[note] = notes.get(note, 0) + 1
        faces.append((r, shape, derived, occluded, target))
    if folder:
        fmt = fmt or "pts"
        if fmt in ("coco", "imglab"):
            raise MienError(f"{fmt} holds many faces in one file: give OUT as a file (.json / .xml), not a folder")
    else:
        ext = out.suffix.lower()
        fmt = fmt or {".pts": "pts", ".ljson": "ljson", ".csv": "csv", ".xml": "imglab"}.get(ext) or \
            ("coco" if ext == ".json" and len(faces) > 1 else "ljson" if ext == ".json" else None)
        if fmt is None:
            raise MienError(f"{out}: no format for {ext or 'a name without extension'}; use .pts, .ljson, .json, "
                            f".csv or .xml, or --format")
        if fmt not in ("coco", "imglab") and len(faces) != 1:
            raise MienError(f"{len(faces)} faces do not fit one {fmt} file: write them to a folder, or to one "
                            f"COCO .json / imglab .xml file")
    no_photo: list[str] = []
    incomplete: list[str] = []

    def size_of(r: FaceRecord) -> tuple[int, int]:
        if r.size:
            return r.size
        got = _image_size(r.origin if r.origin is not None else base, r.image)
        if got == (0, 0):
            no_photo.append(r.image or r.source)
        return got

    texts: dict[Path, str] = {}
    if fmt in ("coco", "imglab"):
        counts = {len(f[1]) for f in faces}
        if len(counts) > 1:
            raise MienError(f"the faces have {' and '.join(map(str, sorted(counts)))} points; one {fmt} file needs one "
                            f"scheme: give --scheme")
        here = out.parent
        if fmt == "coco":
            items = [CocoItem(_image_for(r, here) or _out_stem(r), *size_of(r), shape, ~(derived | occluded))
                     for r, shape, derived, occluded, _ in faces]
            empty = [(_image_for(FaceRecord(np.zeros((1, 2)), "", image=name, origin=origin), here) or name, w, h)
                     for origin, name, w, h in unannotated]
            texts[out] = json.dumps(coco_keypoints(items, faces[0][4], empty), indent=1, allow_nan=False) + "\n"
        else:
            for r, *_ in faces:
                if not r.image or _image_size(r.origin if r.origin is not None else base, r.image) == (0, 0):
                    no_photo.append(r.image or r.source)
            texts[out] = format_imglab([ImglabFace(_image_for(r, here) or _out_stem(r), None,
                                                   dlib_part_names(len(shape)), shape)
                                        for r, shape, _, _, _ in faces])
    else:
        ext = {"pts": ".pts", "ljson": ".ljson", "csv": ".csv", "labelme": ".json"}[fmt]
        last: dict[Path, int] = {}  # the last ~k given to each name: renaming stays linear
        folders: dict[str, Path] = {}  # each output folder checked once (names are clean: no "..", no root)
        for r, shape, derived, occluded, target in faces:
            if folder:
                stem = PurePosixPath(_out_stem(r) + ext)
                where = str(stem.parent)
                if where not in folders:
                    folders[where] = inside(out, where, what="output name")
                path = inside(folders[where], stem.name, what="output name") if stem.name.startswith(".") or \
                    (folders[where] / stem.name).is_symlink() else folders[where] / stem.name
            else:
                path = out
            if path in texts:  # another face of one image
                first, k = path, last.get(path, 1)
                while path in texts:
                    k += 1
                    path = first.with_name(f"{first.stem}~{k}{ext}")
                last[first] = k
            if fmt == "pts":
                if np.isnan(shape).any():
                    if skip_incomplete and folder:
                        incomplete.append(r.source)
                        continue
                    raise MienError(f"{r.source}: has missing points, which .pts cannot hold; use --format ljson, "
                                    f"or --skip-incomplete to write the other faces")
                texts[path] = format_pts(shape)
            elif fmt == "ljson":
                texts[path] = format_ljson(shape, target)
            elif fmt == "csv":
                texts[path] = format_csv(shape, target)
            else:
                texts[path] = format_labelme(shape, target.names, _image_for(r, path.parent),
                                             size_of(r) if r.image else r.size)
    if not texts:
        raise MienError(f"none of the {len(faces)} face(s) could be written: all have missing points, which .pts "
                        "cannot hold; use --format ljson")
    if warn is not None:
        for note, n in notes.items():
            warn(f"{note}: {n} face(s)")
        if no_photo:
            warn(f"no photo found for {len(no_photo)} face(s) (e.g. {', '.join(map(repr, no_photo[:3]))}): "
                 f"{'the file names the image without a size' if fmt != 'imglab' else 'dlib will not find it'}")
        if incomplete:
            warn(f"skipped {len(incomplete)} face(s) with missing points, which .pts cannot hold: "
                 f"{', '.join(incomplete[:5])}{' …' if len(incomplete) > 5 else ''}")
    written: list[Path] = []
    try:
        for path, text in texts.items():
            atomic_write_text(path, text)  # makes the folders it needs (and a rolled-back run removes them)
            written.append(path)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return written


def _image_size(base, image: str | None) -> tuple[int, int]:
    """(width, height) of a record's image found under ``base``, or (0, 0) when there is none to read."""
    if base is None or not image:
        return 0, 0
    from engine.files.fileio import inside
    from engine.files.imageio import read_image

    try:
        h, w = read_image(inside(base, image, what="photo")).shape[:2]  # as shown (EXIF orientation applied)
    except MienError:
        return 0, 0
    return int(w), int(h)


# ----------------------------------------------------------------------------------------------------------------
# For importers and exporters (the GUI's)


def record_key(record: FaceRecord) -> tuple[str, str | None] | None:
    """(person, expression or None) of a record: from the folder layout, else from its image's name
    (``alice_happy-extreme.jpg`` → alice, happy-extreme; ``bob.jpg`` → bob, None); None if neither says.

    Parameters
    ----------
    record : FaceRecord
        A face as read.

    Returns
    -------
    (str, str or None) or None
        (person, expression) — expression None for a face without one — or None if nothing says.
    """
    if record.key is not None:
        return record.key
    if record.image:
        return _key_of(Path(Path(record.image).name))
    return None


def placed_points(record: FaceRecord, scheme: LandmarkScheme) -> np.ndarray:
    """A record's points ordered as ``scheme`` (or the bundled scheme it derives from: a 68-point record stays 68
    points, so its derived points stay derivable), after checking they fit the scheme (:func:`to_scheme`; missing
    points allowed).

    Parameters
    ----------
    record : FaceRecord
        A face as read.
    scheme : LandmarkScheme
        The scheme it is for.

    Returns
    -------
    ndarray, shape (n, 2)
        Pixel (x, y) in ``scheme``'s order or its bundled source scheme's; NaN for missing points.

    Raises
    ------
    SchemeError, ShapeError
        As :func:`to_scheme`.
    """
    to_scheme(record, scheme, allow_missing=True)
    return _placed(record, scheme)


def labelled_scheme_shape(points: np.ndarray, unconfirmed: np.ndarray,
                          scheme: LandmarkScheme) -> tuple[np.ndarray, LandmarkScheme]:
    """The scheme a labelling is in, for export: ``scheme``, or the bundled scheme it derives from when every
    derived point is still unconfirmed (a 68-point file read into face78 goes out as its 68 iBUG points).

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The shape in ``scheme``, pixel (x, y) (NaN = no position).
    unconfirmed : ndarray of bool, shape (n,)
        Points derived or suggested and not confirmed by the user.
    scheme : LandmarkScheme
        The scheme the labelling is in.

    Returns
    -------
    shape : ndarray, shape (n_out, 2)
        The points to write (projected onto the source scheme when that one is chosen).
    scheme : LandmarkScheme
        The scheme to write them in.
    """
    points = check_shape(points, scheme.n_points, allow_nan=True)
    unconfirmed = np.asarray(unconfirmed, bool)
    bundled = set(bundled_schemes())
    for d in scheme.derivations.values():
        derived = list(d.derived)
        if not derived or d.source not in bundled:
            continue
        open_ = unconfirmed[derived] | np.isnan(points[derived]).any(axis=1)
        if open_.all():
            return scheme.project_to(points, d.source), load_scheme(d.source)
    return points, scheme
