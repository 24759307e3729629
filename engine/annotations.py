"""Landmark annotations as annotators' tools write them: any supported file or folder → face records, and back.

Formats (each read and written; Mien's own convention is 0-based pixel centres, x right, y down):

=====================  =============================  ============================================================
format                 files                          on disk
=====================  =============================  ============================================================
iBUG / 300-W ``.pts``  ``NAME.pts``                   ``x y`` per point, 1-based as menpo reads them (see
                                                      :mod:`engine.shapes_io`)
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
face78); then the layout check (:meth:`engine.scheme.LandmarkScheme.check_layout`). :func:`read_annotations` reads
a file or a folder (dataset trees ``<person>/<expression>.pts``, flat ``<person>_<expression>.pts`` folders and flat
300-W folders of ``NAME.jpg`` + ``NAME.pts``) and reports what it found, read and skipped (:class:`ReadReport`).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.constants import EXPRESSIONS
from engine.errors import MienError, ParseError, SchemeError, ShapeError
from engine.scheme import LandmarkScheme, bundled_schemes, load_scheme
from engine.shapes_io import (LANDMARK_EXTENSIONS, check_in_scheme, parse_csv_named, parse_labelme, parse_ljson_groups,
                              parse_pts, read_text)
from engine.validation import check_nondegenerate, check_shape

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Files an annotation folder is scanned for.
ANNOTATION_EXTENSIONS = tuple(sorted(set(LANDMARK_EXTENSIONS) | {".xml"}))
FORMATS = ("pts", "ljson", "labelme", "coco", "csv", "imglab")


@dataclass(frozen=True, eq=False)
class FaceRecord:
    """One face as a file describes it.

    ``points`` are (n, 2) pixel (x, y) in Mien's convention, NaN where the file has no position; ``names`` the
    points' names when the file gives them (labelme labels, COCO keypoint names, imglab part names, CSV names);
    ``image`` the photo the file names (relative to the annotation file's folder) and ``size`` its (width, height)
    when written there; ``occluded`` marks points the file says are placed but not seen (COCO v = 1). ``key`` is
    (person, expression) when the folder layout says it (expression None: a 300-W face, no expression).
    """

    points: np.ndarray
    source: str
    names: tuple[str, ...] | None = None
    image: str | None = None
    size: tuple[int, int] | None = None
    occluded: np.ndarray | None = None
    key: tuple[str, str | None] | None = None


@dataclass
class ReadReport:
    """What reading annotations found: faces read, and one line per annotation or file skipped (with the reason)."""

    records: list[FaceRecord] = field(default_factory=list)
    found: int = 0  # annotations seen (faces, files that could be one)
    skipped: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """``found N, read R, skipped S`` in words."""
        return f"found {self.found} annotation(s), read {len(self.records)}, skipped {len(self.skipped)}"

    def extend(self, other: "ReadReport") -> None:
        """Add another report's records, counts and skips."""
        self.records += other.records
        self.found += other.found
        self.skipped += other.skipped


# ----------------------------------------------------------------------------------------------------------------
# Reading files


def sniff_json(data) -> str:
    """Which JSON format a parsed document is: ``ljson``, ``labelme`` or ``coco`` (or :class:`ParseError`)."""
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
    if ext == ".pts":
        report.found = 1
        report.records.append(FaceRecord(parse_pts(text, src), src))
    elif ext == ".csv":
        report.found = 1
        pts, names = parse_csv_named(text, src)
        report.records.append(FaceRecord(pts, src, names))
    elif ext == ".xml":
        from engine.imglab import parse_imglab

        parsed = parse_imglab(text, src)
        report.found, report.skipped = parsed.found, list(parsed.skipped)
        report.records += [FaceRecord(f.points, f"{src}: {f.image}", f.names, f.image) for f in parsed.faces]
    elif ext in (".json", ".ljson"):
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ParseError(f"{src}: not JSON ({exc})") from None
        try:
            kind = sniff_json(data)
        except ParseError as exc:
            raise ParseError(f"{src}: {exc}") from None
        if kind == "ljson":
            groups = parse_ljson_groups(data, src)
            report.found = 1
            name, pts = next(iter(groups.items()))
            report.records.append(FaceRecord(pts, src if len(groups) == 1 else f"{src}: group {name}"))
            report.skipped += [f"{src}: group {g!r}: another annotation of the same face (only the first group, "
                               f"{name!r}, is read)" for g in list(groups)[1:]]
        elif kind == "labelme":
            face = parse_labelme(data, src)
            report.found = 1
            report.skipped += face.skipped
            report.records.append(FaceRecord(face.points, src, face.names, face.image, face.size))
        else:
            from engine.coco import parse_coco

            parsed = parse_coco(data, src)
            report.found, report.skipped = parsed.found, list(parsed.skipped)
            report.records += [FaceRecord(it.shape, f"{src}: {it.file_name}", names, it.file_name,
                                          (it.width, it.height) if it.width and it.height else None,
                                          ~it.visible & np.isfinite(it.shape).all(axis=1))
                               for it, names in zip(parsed.items, parsed.names)]
    return report


def read_annotations(path: str | Path) -> ReadReport:
    """Every face in an annotation file, or in a folder of them, with the report of what was found and skipped.

    A folder may be a dataset tree (``<person>/<expression>.<ext>``), a flat folder of
    ``<person>_<expression>.<ext>``, or a flat 300-W folder (``NAME.jpg`` + ``NAME.pts``: person ``NAME``, no
    expression); multi-face files (COCO, imglab) anywhere in it are read too. Unreadable files are skipped and
    listed, never fatal; hidden files and folders (``.mien``) are not read.
    """
    path = Path(path)
    if not path.is_dir():
        return read_file(path)
    report = ReadReport()
    root = path.resolve()
    for f in sorted(path.rglob("*")):
        rel = f.relative_to(path)
        if any(part.startswith(".") for part in rel.parts) or f.suffix.lower() not in ANNOTATION_EXTENSIONS:
            continue
        if f.is_symlink() and root not in f.resolve().parents:
            report.found += 1
            report.skipped.append(f"{f}: a link leading outside {path} (skipped)")
            continue
        if not f.is_file() or f.name == "dataset.json":
            continue
        try:
            got = read_file(f)
        except MienError as exc:
            report.found += 1
            report.skipped.append(f"{f}: {_strip(str(exc), f)} (skipped)")
            continue
        key = _key_of(rel)
        if len(got.records) == 1 and key is not None:
            r = got.records[0]
            got.records = [FaceRecord(r.points, r.source, r.names, r.image or _image_beside(f), r.size, r.occluded,
                                      key)]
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
    """Point numbers from names like ``00`` … ``67`` or ``1`` … ``68`` (0-based if a ``0`` is among them), else None."""
    if not names or not all(re.fullmatch(r"\d{1,6}", n.strip()) for n in names):
        return None
    nums = np.array([int(n) for n in names])
    return nums if nums.min() == 0 else nums - 1


def to_scheme(record: FaceRecord, scheme: LandmarkScheme, *, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``record``'s points in ``scheme``: (shape (n, 2), derived mask (n,)).

    By name when the file names its points with the scheme's names (missing names are missing points), or with
    those of a bundled scheme ``scheme`` derives from (placed there, then derived); by number when the names are
    point numbers; else by point count (:meth:`LandmarkScheme.coerce`). Names the scheme does not know are refused,
    naming them. The result must agree with the scheme's layout; a complete shape (``allow_missing=False``) must
    have every point and span an area.

    Raises
    ------
    SchemeError, ShapeError
        Saying which points or names are wrong, prefixed by the record's source.
    """
    try:
        pts = _placed(record, scheme)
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
    if len(names) in (scheme.n_points, *[d.weights.shape[1] for d in scheme.derivations.values()]) and \
            not set(names) & set(scheme.names):
        return pts  # names of the annotator's own (CVAT "1".."n", "p1" …) for every point: by order
    unknown = [n for n in names if n not in scheme.names]
    raise SchemeError(f"point names not in scheme {scheme.name!r}: {', '.join(map(repr, unknown[:8]))}"
                      f"{' …' if len(unknown) > 8 else ''}")


def _sources(scheme: LandmarkScheme) -> list[LandmarkScheme]:
    """The bundled schemes ``scheme`` derives from."""
    bundled = set(bundled_schemes())
    return [load_scheme(d.source) for d in scheme.derivations.values() if d.source in bundled]
