"""dlib imglab XML (``dlib/tools/imglab``; the format of dlib's ``training_with_face_landmarks.xml``).

::

    <dataset><name>…</name><images>
      <image file='faces/2008_002470.jpg'>
        <box top='78' left='74' width='138' height='142'>
          <part name='00' x='55' y='141'/> …
        </box>
      </image>
    </images></dataset>

One ``<box>`` per face; its ``<part>`` elements are the landmarks, named (dlib's iBUG sets use ``00`` … ``67``).
Coordinates are whole pixels, 0-based (dlib's ``point``), the same convention as Mien's. Boxes marked
``ignore='1'`` and boxes without parts are skipped and counted.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.files.atomic import atomic_write_text
from engine.errors import ParseError, ShapeError
from engine.shapes.validation import check_shape

MAX_PARTS = 100_000


@dataclass(frozen=True, eq=False)
class ImglabFace:
    """One face box of an imglab file: its image, box (left, top, width, height), part names and points."""

    image: str
    box: tuple[float, float, float, float] | None
    names: tuple[str, ...]
    points: np.ndarray  # (n, 2)


@dataclass
class ImglabFile:
    """What an imglab file holds: the faces read and one line per box skipped."""

    faces: list[ImglabFace] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    found: int = 0  # boxes seen


def parse_imglab(text: str, source: str = "<imglab>") -> ImglabFile:
    """Parse imglab XML text; :class:`ParseError` on anything that is not such a file.

    Parameters
    ----------
    text : str
        The XML.
    source : str
        Name for messages.

    Returns
    -------
    ImglabFile
        The faces (0-based pixel (x, y) parts, in file order), the boxes seen and the boxes skipped (ignored, or
        without parts).

    Raises
    ------
    ParseError
        Not XML, a DOCTYPE or entities, not a ``<dataset><images>`` file, an image without a file, more than
        :data:`MAX_PARTS` parts, missing, non-numeric or non-finite coordinates, or repeated or empty part names.
    """
    if re.search(r"<!(ENTITY|DOCTYPE)", text, re.IGNORECASE):  # no entity expansion (billion laughs)
        raise ParseError(f"{source}: XML with a DOCTYPE or entities is refused")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ParseError(f"{source}: not XML ({exc})") from None
    if root.tag != "dataset" or root.find("images") is None:
        raise ParseError(f"{source}: not a dlib imglab file (no <dataset><images>)")
    out = ImglabFile()
    n_parts = 0
    for image in root.find("images").iter("image"):
        file = image.get("file")
        if not file:
            raise ParseError(f"{source}: an <image> without a file attribute")
        for k, box in enumerate(image.iter("box")):
            out.found += 1
            where = f"{source}: {file} box {k + 1}"
            if box.get("ignore", "0").strip() in ("1", "true"):
                out.skipped.append(f"{where}: marked ignore (skipped)")
                continue
            parts = box.findall("part")
            if not parts:
                out.skipped.append(f"{where}: a box without parts (skipped)")
                continue
            n_parts += len(parts)
            if n_parts > MAX_PARTS:
                raise ParseError(f"{source}: more than {MAX_PARTS} parts")
            try:
                names = tuple(str(p.get("name", "")).strip() for p in parts)
                points = np.array([[float(p.get("x")), float(p.get("y"))] for p in parts])
                rect = None
                if all(box.get(a) is not None for a in ("left", "top", "width", "height")):
                    rect = tuple(float(box.get(a)) for a in ("left", "top", "width", "height"))
            except (TypeError, ValueError):
                raise ParseError(f"{where}: a part or the box has a missing or non-numeric coordinate") from None
            if not np.isfinite(points).all():
                raise ParseError(f"{where}: a part is not a finite point")
            if len(set(names)) != len(names) or "" in names:
                raise ParseError(f"{where}: parts need distinct, non-empty names")
            out.faces.append(ImglabFace(str(file), rect, names, points))
    return out


def format_imglab(faces: list[ImglabFace], name: str = "Mien landmarks") -> str:
    """imglab XML text for ``faces`` (missing points are left out; the box is the points' bounding box when the
    face has none).

    Parameters
    ----------
    faces : list of ImglabFace
        Faces with one name per point, pixel (x, y), NaN for missing points.
    name : str, default "Mien landmarks"
        The dataset's ``<name>``.

    Returns
    -------
    str
        The XML text (coordinates rounded to whole pixels).

    Raises
    ------
    ShapeError
        Malformed points, not one name per point, or a face with no positioned point.
    """
    root = ET.Element("dataset")
    ET.SubElement(root, "name").text = name
    ET.SubElement(root, "comment").text = "Written by Mien: part coordinates are 0-based pixels."
    images = ET.SubElement(root, "images")
    by_file: dict[str, ET.Element] = {}
    for face in faces:
        pts = check_shape(face.points, allow_nan=True)
        if len(face.names) != len(pts):
            raise ShapeError(f"{face.image}: {len(face.names)} part names for {len(pts)} points")
        has = np.isfinite(pts).all(axis=1)
        if not has.any():
            raise ShapeError(f"{face.image}: no positioned point to write")
        if face.box is not None:
            left, top, width, height = face.box
        else:
            lo, hi = pts[has].min(axis=0), pts[has].max(axis=0)
            left, top, (width, height) = lo[0], lo[1], hi - lo
        if face.image not in by_file:
            by_file[face.image] = ET.SubElement(images, "image", file=face.image)
        box = ET.SubElement(by_file[face.image], "box", top=_num(top), left=_num(left), width=_num(width),
                            height=_num(height))
        for n, p, ok in zip(face.names, pts, has):
            if ok:
                ET.SubElement(box, "part", name=n, x=_num(p[0]), y=_num(p[1]))
    ET.indent(root)
    return "<?xml version='1.0' encoding='ISO-8859-1'?>\n" \
           "<?xml-stylesheet type='text/xsl' href='image_metadata_stylesheet.xsl'?>\n" + \
        ET.tostring(root, encoding="unicode") + "\n"


def _num(v: float) -> str:
    """A coordinate as dlib writes it: a whole number (dlib's points are integers), rounded."""
    return str(int(round(float(v))))


def write_imglab(path: str | Path, faces: list[ImglabFace]) -> None:
    """Write an imglab XML file atomically.

    Parameters
    ----------
    path : str or Path
        File to write.
    faces : list of ImglabFace
        As :func:`format_imglab`.

    Raises
    ------
    ShapeError
        As :func:`format_imglab`.
    MienError
        The file cannot be written.
    """
    atomic_write_text(path, format_imglab(faces))
