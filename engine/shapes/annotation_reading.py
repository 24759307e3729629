"""Reading landmark annotations: a file or a folder of them → :class:`FaceRecord` per face, with a
:class:`ReadReport` of what was found, read and skipped (the formats: :mod:`engine.shapes.annotations`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.constants import EXPRESSIONS
from engine.errors import MienError, ParseError
from engine.shapes.landmark_formats import (LANDMARK_EXTENSIONS, MAX_SKIP_LINES, parse_csv_named, parse_labelme,
                                            parse_ljson_groups, parse_pts, read_text)

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
#: Files an annotation folder is scanned for.
ANNOTATION_EXTENSIONS = tuple(sorted(set(LANDMARK_EXTENSIONS) | {".xml"}))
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
