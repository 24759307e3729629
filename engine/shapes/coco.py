"""COCO keypoints annotation files: one ``face`` category whose keypoints are a scheme's landmarks.

Keypoints are flat ``[x1, y1, v1, x2, y2, v2, …]`` with visibility ``v`` = 0 (no position; x = y = 0),
1 (positioned but not visible: occluded, or a derived point nobody confirmed) or 2 (visible), as the COCO format
defines, in 0-indexed pixels (Mien's own convention). The skeleton lists the scheme's contour edges with 1-based
keypoint indices. Reading keeps the keypoint annotations and counts the rest (CVAT exports boxes and polygons
beside its skeletons).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.files.atomic import atomic_write_text
from engine.errors import ParseError, ShapeError, reason
from engine.files.fileio import read_text
from engine.shapes.scheme import LandmarkScheme
from engine.shapes.validation import check_shape

CATEGORY_ID = 1


@dataclass(frozen=True, eq=False)
class CocoItem:
    """One annotated image: its file name, size, landmarks ``(n, 2)`` (NaN = none) and per-point visibility."""

    file_name: str
    width: int
    height: int
    shape: np.ndarray
    visible: np.ndarray | None = None  # (n,) bool; None = all positioned points visible


#: The per-keypoint OKS sigma Mien documents for face landmarks in ``COCOeval`` (its 17 defaults are the body's):
#: every landmark as precise as COCO's eyes (σ = 0.025, the smallest body sigma), so a 200 px face scores an error
#: of 5 px at OKS 0.88 and 10 px at 0.61. A choice for comparing fits, not a measured annotator spread.
FACE_OKS_SIGMA = 0.025


def oks_sigmas(n_points: int) -> np.ndarray:
    """Per-keypoint sigmas for ``COCOeval(…, iouType="keypoints")`` on face landmarks: set
    ``evaluator.params.kpt_oks_sigmas = oks_sigmas(68)`` (pycocotools' 17 body sigmas fail on 68 points).

    Parameters
    ----------
    n_points : int
        Keypoints per face.

    Returns
    -------
    ndarray, shape (n_points,)
        :data:`FACE_OKS_SIGMA` for every point.
    """
    return np.full(int(n_points), FACE_OKS_SIGMA)


def skeleton(scheme: LandmarkScheme) -> list[list[int]]:
    """The scheme's contour edges as 1-based keypoint index pairs.

    Parameters
    ----------
    scheme : LandmarkScheme
        The landmark scheme.

    Returns
    -------
    list of [int, int]
        One pair per contour edge.
    """
    return [[a + 1, b + 1] for a, b in scheme.edges()]


def coco_keypoints(items: list[CocoItem], scheme: LandmarkScheme,
                   unannotated: list[tuple[str, int, int]] = ()) -> dict:
    """The COCO keypoints document for ``items``: one annotation per item, one image entry per file name.

    Parameters
    ----------
    items : list of CocoItem
        Images with ``(scheme.n_points, 2)`` pixel (x, y) shapes, NaN for points without a position.
    scheme : LandmarkScheme
        Names the keypoints and gives the skeleton.
    unannotated : list of (str, int, int), optional
        Images without faces to list too: (file_name, width, height).

    Returns
    -------
    dict
        JSON-serialisable document with ``images``, ``annotations`` (bbox of the placed points) and one ``face``
        category.

    Raises
    ------
    ShapeError
        A shape with the wrong point count or inf, visibility flags not one per point, or a size that is not whole.
    """
    images, annotations = [], []
    image_ids: dict[str, int] = {}  # one image entry per photo, however many faces it shows
    for k, item in enumerate(items, start=1):
        shape = check_shape(item.shape, scheme.n_points, allow_nan=True)
        has = np.isfinite(shape).all(axis=1)
        vis = np.ones(len(shape), bool) if item.visible is None else np.asarray(item.visible, bool)
        if vis.shape != (len(shape),):
            raise ShapeError(f"{item.file_name}: {vis.size} visibility flags for {len(shape)} points")
        try:
            size = {"width": int(item.width), "height": int(item.height)}
        except (TypeError, ValueError):
            raise ShapeError(f"{item.file_name}: image size {item.width!r}×{item.height!r} is not whole numbers") from None
        v = np.where(has, np.where(vis, 2, 1), 0)
        flat = np.column_stack([np.where(has, shape[:, 0], 0.0), np.where(has, shape[:, 1], 0.0), v])
        if has.any():
            lo, hi = shape[has].min(axis=0), shape[has].max(axis=0)
            bbox = [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]
        else:
            bbox = [0.0, 0.0, 0.0, 0.0]
        if item.file_name not in image_ids:
            image_ids[item.file_name] = len(images) + 1
            images.append({"id": image_ids[item.file_name], "file_name": item.file_name, **size})
        annotations.append({
            "id": k, "image_id": image_ids[item.file_name], "category_id": CATEGORY_ID, "iscrowd": 0,
            "keypoints": [float(x) if j < 2 else int(x) for row in flat for j, x in enumerate(row)],
            "num_keypoints": int(has.sum()), "bbox": bbox, "area": bbox[2] * bbox[3],
        })
    for file_name, width, height in unannotated:
        if file_name not in image_ids:
            image_ids[file_name] = len(images) + 1
            images.append({"id": image_ids[file_name], "file_name": file_name, "width": int(width),
                           "height": int(height)})
    category = {"id": CATEGORY_ID, "name": "face", "supercategory": "person",
                "keypoints": list(scheme.names), "skeleton": skeleton(scheme)}
    return {"info": {"description": f"Mien landmarks, scheme {scheme.name}"},
            "images": images, "annotations": annotations, "categories": [category]}


def write_coco(path: str | Path, items: list[CocoItem], scheme: LandmarkScheme) -> None:
    """Write a COCO keypoints JSON file atomically.

    Parameters
    ----------
    path : str or Path
        File to write.
    items : list of CocoItem
        As :func:`coco_keypoints`.
    scheme : LandmarkScheme
        As :func:`coco_keypoints`.

    Raises
    ------
    ShapeError
        As :func:`coco_keypoints`.
    MienError
        The file cannot be written.
    """
    atomic_write_text(path, json.dumps(coco_keypoints(items, scheme), indent=1) + "\n")


@dataclass
class CocoFile:
    """The keypoint annotations of a COCO file: one item per annotation read (with its category's keypoint names),
    how many annotations there were, and one line per annotation skipped."""

    items: list[CocoItem] = field(default_factory=list)
    names: list[tuple[str, ...]] = field(default_factory=list)
    found: int = 0
    skipped: list[str] = field(default_factory=list)  # the first MAX_SKIP_LINES
    n_skipped: int = 0
    skeletons: list[tuple[tuple[int, int], ...]] = field(default_factory=list)  # per item, 0-based point pairs
    unannotated: list[tuple[str, int, int]] = field(default_factory=list)  # (file_name, width, height)


def parse_coco(data, source: str = "<coco>") -> CocoFile:
    """The keypoint annotations of a parsed COCO document (v = 0 → NaN; v = 1 → placed, not visible).

    Annotations without keypoints (CVAT writes boxes, polygons … beside its skeletons), with no keypoint placed, or
    with a coordinate beyond :data:`~engine.shapes.landmark_formats.MAX_COORDINATE` are skipped and listed (the
    first :data:`~engine.shapes.landmark_formats.MAX_SKIP_LINES` word for word, the rest counted); an annotation
    whose keypoints do not match its category, or that names an image the file lacks, is an error.

    Parameters
    ----------
    data : object
        A parsed COCO JSON document.
    source : str, default "<coco>"
        Name used in messages.

    Returns
    -------
    CocoFile
        Items (``(n, 2)`` pixel (x, y), NaN for v = 0; ``visible`` for v = 2), their keypoint names, the annotation
        count and the skipped annotations.

    Raises
    ------
    ParseError
        Not a COCO keypoints document, keypoints that disagree with their category or are not finite, or an
        unknown image id; the message says which key or entry, in words.
    """
    from engine.shapes.landmark_formats import MAX_SKIP_LINES, check_coordinates

    if not isinstance(data, dict):
        raise ParseError(f"{source}: not a COCO keypoints file (not a JSON object)")
    for key in ("images", "annotations"):
        if not isinstance(data.get(key), list):
            raise ParseError(f"{source}: not a COCO keypoints file ('{key}' is {'missing' if key not in data else 'not a list'})")
    cats_raw = data.get("categories", [])
    if not isinstance(cats_raw, list):
        raise ParseError(f"{source}: 'categories' is not a list")
    images: dict = {}
    for k, im in enumerate(data["images"]):
        if not isinstance(im, dict):
            raise ParseError(f"{source}: image entry {k} is not an object")
        if "id" not in im or "file_name" not in im:
            raise ParseError(f"{source}: image entry {k} lacks {'id' if 'id' not in im else 'file_name'}")
        if not isinstance(im["id"], (int, str)) or isinstance(im["id"], bool):
            raise ParseError(f"{source}: image entry {k} has an id that is neither a number nor a string")
        images[im["id"]] = im
    cats = {}
    for k, c in enumerate(cats_raw):
        if not isinstance(c, dict) or not isinstance(c.get("id"), (int, str)):
            raise ParseError(f"{source}: category entry {k} is not an object with an id")
        if not isinstance(c.get("keypoints", []), list):
            raise ParseError(f"{source}: category {c['id']!r}: 'keypoints' is not a list of names")
        cats[c["id"]] = c
    anns = data["annotations"]
    out = CocoFile(found=len(anns))
    n_skipped = 0
    annotated: set = set()

    def skip(line: str) -> None:
        nonlocal n_skipped
        n_skipped += 1
        if len(out.skipped) < MAX_SKIP_LINES:
            out.skipped.append(line)

    for k, ann in enumerate(anns):
        if not isinstance(ann, dict):
            raise ParseError(f"{source}: annotation entry {k} is not an object")
        ident = ann.get("id", k)
        where = f"{source}: annotation {ident if isinstance(ident, (int, str)) else k}"
        cid = ann.get("category_id")
        cat = cats.get(cid) if isinstance(cid, (int, str)) else None
        if "keypoints" not in ann:
            what = "bbox" if "bbox" in ann else "segmentation" if "segmentation" in ann else "annotation"
            skip(f"{where}: a {what} without keypoints (skipped)")
            continue
        raw = ann["keypoints"]
        if not isinstance(raw, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw):
            raise ParseError(f"{where}: 'keypoints' is not a list of numbers")
        if len(raw) % 3:
            raise ParseError(f"{where}: {len(raw)} keypoint values, not a multiple of 3 (x, y, v per point)")
        try:
            kp = np.asarray(raw, dtype=float).reshape(-1, 3)
        except OverflowError:
            kp = np.full((len(raw) // 3, 3), np.inf)
        names = tuple(str(n) for n in cat.get("keypoints", [])) if cat is not None else ()
        if names and len(names) != len(kp):
            raise ParseError(f"{where}: {len(kp)} keypoints, its category names {len(names)}")
        if not (kp[:, 2] > 0).any():
            skip(f"{where}: no keypoint placed (skipped)")
            continue
        if "image_id" not in ann:
            raise ParseError(f"{where}: no image_id")
        image_id = ann["image_id"]
        if not isinstance(image_id, (int, str)) or isinstance(image_id, bool) or image_id not in images:
            raise ParseError(f"{where}: names image {str(image_id)[:40]!r}, not among the COCO file's images")
        im = images[image_id]
        shape = kp[:, :2].copy()
        shape[kp[:, 2] <= 0] = np.nan
        try:
            check_coordinates(shape, where)
        except ParseError as exc:
            skip(f"{exc} (skipped)")
            continue
        out.items.append(CocoItem(str(im["file_name"]), _whole(im.get("width"), where), _whole(im.get("height"), where),
                                  shape, kp[:, 2] >= 2))
        out.names.append(names or tuple(str(i) for i in range(len(kp))))
        out.skeletons.append(_skeleton_of(cat, len(kp)))
        annotated.add(image_id)
    out.n_skipped = n_skipped
    out.unannotated = [(str(im["file_name"]), _whole(im.get("width"), f"{source}: image {i!r}"),
                        _whole(im.get("height"), f"{source}: image {i!r}"))
                       for i, im in images.items() if i not in annotated]
    return out


def _skeleton_of(cat, n: int) -> tuple[tuple[int, int], ...]:
    """A category's ``skeleton`` (1-based keypoint pairs) as 0-based pairs; pairs out of range are left out."""
    raw = cat.get("skeleton") if isinstance(cat, dict) else None
    if not isinstance(raw, list):
        return ()
    return tuple((int(e[0]) - 1, int(e[1]) - 1) for e in raw
                 if isinstance(e, list) and len(e) == 2 and all(isinstance(v, int) and 1 <= v <= n for v in e))


def _whole(v, where: str) -> int:
    """An image's width or height as an int (0 when absent), or :class:`ParseError`."""
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1e7 or v != int(v):
        raise ParseError(f"{where}: its image's width or height {str(v)[:20]!r} is not a whole number of pixels")
    return int(v)


def read_coco(path: str | Path) -> list[CocoItem]:
    """Read the keypoint annotations of a COCO file (v = 0 → NaN), one item per annotation; non-keypoint
    annotations are skipped (see :func:`parse_coco` for the list of what was skipped).

    Parameters
    ----------
    path : str or Path
        A COCO keypoints JSON file.

    Returns
    -------
    list of CocoItem
        One per keypoint annotation read.

    Raises
    ------
    ParseError
        Unreadable, not JSON, or as :func:`parse_coco`.
    """
    path = Path(path)
    try:
        data = json.loads(read_text(path, what="COCO keypoints", error=ParseError))  # a regular file, size-capped
    except (ValueError, RecursionError) as exc:  # also an integer of more than 4300 digits
        raise ParseError(f"{path}: not a COCO keypoints file ({reason(exc)})") from None
    return parse_coco(data, str(path)).items
