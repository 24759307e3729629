"""Writing face records as annotators' tools read them: one file or a folder of one file per face, in any of
:data:`FORMATS`, photos named relative to the file written (the formats: :mod:`engine.shapes.annotations`)."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path, PurePosixPath

import numpy as np

from engine.errors import MienError
from engine.shapes.annotation_reading import FaceRecord
from engine.shapes.annotation_schemes import bundled_of_count, numeric_names, scheme_order, to_scheme
from engine.shapes.landmark_formats import MAX_POINTS, check_coordinates
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme
from engine.shapes.validation import check_shape

FORMATS = ("pts", "ljson", "labelme", "coco", "csv", "imglab")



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
    nums = numeric_names(names)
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
    pts = scheme_order(FaceRecord(flags, record.source, record.names), scheme)
    other = bundled_of_count(len(pts), scheme)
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
