"""COCO keypoints annotation files: one ``face`` category whose keypoints are a scheme's landmarks.

Keypoints are flat ``[x1, y1, v1, x2, y2, v2, …]`` with visibility ``v`` = 0 (no position; x = y = 0),
1 (positioned but occluded) or 2 (visible), as the COCO format defines. The skeleton lists the scheme's
contour edges with 1-based keypoint indices.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.atomic import atomic_write_text
from engine.errors import ParseError, ShapeError
from engine.fileio import read_text
from engine.scheme import LandmarkScheme
from engine.validation import check_shape

CATEGORY_ID = 1


@dataclass(frozen=True, eq=False)
class CocoItem:
    """One annotated image: its file name, size, landmarks ``(n, 2)`` (NaN = none) and per-point visibility."""

    file_name: str
    width: int
    height: int
    shape: np.ndarray
    visible: np.ndarray | None = None  # (n,) bool; None = all positioned points visible


def skeleton(scheme: LandmarkScheme) -> list[list[int]]:
    """The scheme's contour edges as 1-based keypoint index pairs."""
    return [[a + 1, b + 1] for a, b in scheme.edges()]


def coco_keypoints(items: list[CocoItem], scheme: LandmarkScheme) -> dict:
    """The COCO keypoints document for ``items`` (one annotation per image)."""
    images, annotations = [], []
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
        images.append({"id": k, "file_name": item.file_name, **size})
        annotations.append({
            "id": k, "image_id": k, "category_id": CATEGORY_ID, "iscrowd": 0,
            "keypoints": [float(x) if j < 2 else int(x) for row in flat for j, x in enumerate(row)],
            "num_keypoints": int(has.sum()), "bbox": bbox, "area": bbox[2] * bbox[3],
        })
    category = {"id": CATEGORY_ID, "name": "face", "supercategory": "person",
                "keypoints": list(scheme.names), "skeleton": skeleton(scheme)}
    return {"info": {"description": f"Mien landmarks, scheme {scheme.name}"},
            "images": images, "annotations": annotations, "categories": [category]}


def write_coco(path: str | Path, items: list[CocoItem], scheme: LandmarkScheme) -> None:
    """Write a COCO keypoints JSON file atomically."""
    atomic_write_text(path, json.dumps(coco_keypoints(items, scheme), indent=1) + "\n")


def read_coco(path: str | Path) -> list[CocoItem]:
    """Read the face annotations of a COCO keypoints file (v = 0 → NaN), one item per annotation."""
    path = Path(path)
    try:
        data = json.loads(read_text(path, what="COCO keypoints", error=ParseError))  # a regular file, size-capped
        images = {im["id"]: im for im in data["images"]}
        out = []
        for ann in data["annotations"]:
            kp = np.asarray(ann["keypoints"], dtype=float).reshape(-1, 3)
            im = images[ann["image_id"]]
            shape = kp[:, :2].copy()
            shape[kp[:, 2] == 0] = np.nan
            out.append(CocoItem(str(im["file_name"]), int(im["width"]), int(im["height"]), shape, kp[:, 2] == 2))
        return out
    except FileNotFoundError:
        raise ParseError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ParseError(f"{path}: not a COCO keypoints file ({exc!r})") from None
