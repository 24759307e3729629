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

MAX_PARTS = 2_000_000  # dlib's 300-W training file holds 453,288 (6,666 faces of 68)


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
    skipped: list[str] = field(default_factory=list)  # the first MAX_SKIP_LINES
    found: int = 0  # boxes seen
    n_skipped: int = 0


def parse_imglab(text: str, source: str = "<imglab>") -> ImglabFile:
    """Parse imglab XML text in one streaming pass; :class:`ParseError` on anything that is not such a file.

    A ``<box>`` belongs to the ``<image>`` it is a child of (an image nested in another is its own image, and each
    box counts once), a ``<part>`` to its ``<box>``. Ignored boxes and boxes without parts are skipped (the first
    :data:`~engine.shapes.landmark_formats.MAX_SKIP_LINES` word for word, the rest counted), as are boxes with a
    coordinate beyond :data:`~engine.shapes.landmark_formats.MAX_COORDINATE`. No tree is built: work and memory
    are linear in the file, whatever its nesting.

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
    from xml.parsers import expat

    from engine.shapes.landmark_formats import MAX_SKIP_LINES, check_coordinates

    if re.search(r"<!(ENTITY|DOCTYPE)", text, re.IGNORECASE):  # no entity expansion (billion laughs)
        raise ParseError(f"{source}: XML with a DOCTYPE or entities is refused")
    out = ImglabFile()
    stack: list[str] = []  # open elements' tags
    files: list[str] = []  # open images' files, innermost last
    box_counts: list[int] = []  # boxes seen so far in each open image
    box: dict | None = None  # the open box: attributes, part names, points
    n_parts = 0
    seen_images = False

    def skip(line: str) -> None:
        out.n_skipped += 1
        if len(out.skipped) < MAX_SKIP_LINES:
            out.skipped.append(line)

    def start(tag: str, attrs: dict) -> None:
        nonlocal box, n_parts, seen_images
        parent = stack[-1] if stack else None
        if parent is None and tag != "dataset":
            raise ParseError(f"{source}: not a dlib imglab file (no <dataset><images>)")
        if tag == "images" and parent == "dataset":
            seen_images = True
        elif tag == "image" and parent in ("images", "image") and "images" in stack:
            file = attrs.get("file")
            if not file:
                raise ParseError(f"{source}: an <image> without a file attribute")
            files.append(str(file))
            box_counts.append(0)
        elif tag == "box" and parent == "image" and files:
            box_counts[-1] += 1
            box = {"attrs": attrs, "names": [], "points": [], "where": f"{source}: {files[-1]} box {box_counts[-1]}"}
        elif tag == "part" and parent == "box" and box is not None:
            n_parts += 1
            if n_parts > MAX_PARTS:
                raise ParseError(f"{source}: more than {MAX_PARTS} parts")
            try:
                box["points"].append((float(attrs.get("x")), float(attrs.get("y"))))
            except (TypeError, ValueError):
                raise ParseError(f"{box['where']}: a part has a missing or non-numeric coordinate") from None
            box["names"].append(str(attrs.get("name", "")).strip())
        stack.append(tag)

    def end(tag: str) -> None:
        nonlocal box
        stack.pop()
        parent = stack[-1] if stack else None
        if tag == "image" and parent in ("images", "image") and files and "images" in stack:
            files.pop()
            box_counts.pop()
        elif tag == "box" and parent == "image" and box is not None:
            b, box = box, None
            _finish_box(b, files[-1], out, skip, check_coordinates)

    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(text, True)
    except expat.ExpatError as exc:
        raise ParseError(f"{source}: not XML ({exc})") from None
    if not seen_images:
        raise ParseError(f"{source}: not a dlib imglab file (no <dataset><images>)")
    return out


def _finish_box(b: dict, file: str, out: "ImglabFile", skip, check_coordinates) -> None:
    """Add a closed ``<box>`` to ``out``: a face, or a line saying why it was skipped."""
    out.found += 1
    attrs, where = b["attrs"], b["where"]
    if attrs.get("ignore", "0").strip() in ("1", "true"):
        skip(f"{where}: marked ignore (skipped)")
        return
    if not b["points"]:
        skip(f"{where}: a box without parts (skipped)")
        return
    names = tuple(b["names"])
    points = np.array(b["points"], dtype=float)
    rect = None
    if all(attrs.get(a) is not None for a in ("left", "top", "width", "height")):
        try:
            rect = tuple(float(attrs[a]) for a in ("left", "top", "width", "height"))
        except ValueError:
            raise ParseError(f"{where}: the box has a non-numeric coordinate") from None
    if np.isnan(points).any():
        raise ParseError(f"{where}: a part is not a finite point")
    try:
        check_coordinates(points, where)
    except ParseError as exc:
        skip(f"{exc} (skipped)")
        return
    if len(set(names)) != len(names) or "" in names:
        raise ParseError(f"{where}: parts need distinct, non-empty names")
    out.faces.append(ImglabFace(file, rect, names, points))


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
    return "<?xml version='1.0' encoding='UTF-8'?>\n" \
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
