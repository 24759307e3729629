"""A gallery of real open mouths: the exemplars a synthesised mouth's inside is taken from where the photo shows none.

The bundled default (``resources/mouths/gallery.json``: three public-domain White House portraits and the astronaut
sample, with landmarks checked by eye) and, when a data set is open or given, its own photos that show an open
mouth (:meth:`MouthGallery.from_dataset`: found from their landmarks, by the gap between the inner lips).

Each exemplar is analysed once (:class:`Exemplar`, cached per file): its mouth as :class:`engine.warping.mouth.
MouthSource` sees it (teeth split into rows), the rows' edges at the middle of the mouth in its inner lips' frame,
a *plate* (its inside with the teeth taken out: the cavity, the tongue, the dark corners) and what matching it to a
photo needs (its lips' and skin's colours, the white of its teeth and eyes, its sharpness and grain).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from engine.errors import MienError
from engine.warping.appearance import edge_blur, noise_sigma, to_lab
from engine.warping.face_parts import FaceParts, face_frame
from engine.warping.face_warp import SeamShape
from engine.warping.layers import as_float
from engine.warping.mouth import MouthSource

#: The gallery file's format and version.
GALLERY_FORMAT = "mien-mouth-gallery"
GALLERY_VERSION = 1
#: A data set's photo shows an open mouth when its inner lips' mean gap is at least this share of the mouth's width.
OPEN_GAP = 0.12
#: ... and its opening is at least this many pixels high on average.
OPEN_MIN_PX = 4.0
#: Inter-tooth lines are closed in a row's alpha by this share of the mouth's width.
ROW_CLOSE = 0.03


@dataclass(frozen=True)
class GalleryEntry:
    """One exemplar photo: where its pixels and landmarks are and where it comes from."""

    name: str
    image: Path
    landmarks: Path
    shows: str = ""
    source: str = ""
    licence: str = ""


@dataclass(frozen=True)
class Exemplar:
    """An exemplar's mouth, analysed (photo-independent): what :mod:`engine.warping.mouth_inside` places in a target.

    Coordinates named ``_y`` are in its inner lips' seam frame (x from one corner to the other, y down the face)."""

    name: str
    mouth: MouthSource  # its mouth as a source photo's would be analysed (box, crop, rows)
    seam: SeamShape  # its inner lips
    face: float  # its face size (px between the scheme's normalisation points)
    plate: np.ndarray  # (h, w, C) float32 over mouth.box: the crop with the teeth taken out (inpainted)
    upper: np.ndarray  # (h, w) float32 alpha of its upper row (inter-tooth lines closed, continued under the lip)
    lower: np.ndarray  # (h, w) float32 alpha of its lower row
    teeth: np.ndarray  # (h, w) float32: how much each pixel is tooth (its rows, softened): the colour match's weight
    upper_y: float | None  # the upper row's lower edge at the middle
    lower_y: float | None  # the lower row's upper edge at the middle
    lips_lab: np.ndarray  # (k, 3) CIELAB of its lips
    skin_lab: np.ndarray  # (m, 3) CIELAB of the skin around them
    whites: dict = field(default_factory=dict)  # kind ("teeth", "sclera", "highlights") → (3,) CIELAB
    blur: float | None = None  # edge σ (px) at its own resolution
    noise: float | None = None  # grain σ at its own resolution
    peak: float = 255.0

    @property
    def middle(self) -> float:
        """The x of the mouth's middle in the seam frame."""
        return 0.5 * self.seam.length

    def lips_at(self, x: float) -> tuple[float, float]:
        """(upper, lower) inner lip y at seam-frame ``x``.

        Parameters
        ----------
        x : float
            Seam-frame x.

        Returns
        -------
        (float, float)
            The upper and lower outline's y there.
        """
        return float(np.interp(x, self.seam.xs, self.seam.yu)), float(np.interp(x, self.seam.xs, self.seam.yl))

    def rows(self) -> tuple[float, float, float]:
        """(upper row's visible height, lower row's, the gap between them) at the middle, in units of the face size:
        what :func:`engine.warping.mouth_inside.descriptor` compares with a target's.

        Returns
        -------
        (float, float, float)
            Heights ≥ 0; a missing row has height 0 (and the gap then runs to its lip).
        """
        yu, yl = self.lips_at(self.middle)
        up = 0.0 if self.upper_y is None else max(0.0, self.upper_y - yu)
        lo = 0.0 if self.lower_y is None else max(0.0, yl - self.lower_y)
        top = yu if self.upper_y is None else self.upper_y
        bottom = yl if self.lower_y is None else self.lower_y
        return up / self.face, lo / self.face, max(0.0, bottom - top) / self.face

    @property
    def aspect(self) -> float:
        """The opening's area over its length squared (its shape, scale-free)."""
        return float(self.seam.area) / max(self.seam.length, 1.0) ** 2

    @property
    def width_px(self) -> float:
        """The mouth's width (outer corners) in its own pixels: its resolution."""
        return float(self.mouth.width)


def _row_alpha(row: np.ndarray, width: float) -> np.ndarray:
    """A row's alpha: its teeth with the dark lines between them closed, a pixel grown, softened."""
    if not row.any():
        return np.zeros(row.shape, np.float32)
    k = 2 * max(1, int(round(ROW_CLOSE * width / 2))) + 1
    closed = cv2.morphologyEx(row.astype(np.uint8), cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                                                                 (k, k)))
    grown = cv2.dilate(closed, np.ones((3, 3), np.uint8))
    return cv2.GaussianBlur(grown.astype(np.float32), (0, 0), 0.7)


def analyse(name: str, image: np.ndarray, shape: np.ndarray, parts: FaceParts) -> Exemplar | None:
    """Analyse one exemplar photo's mouth (:class:`Exemplar`); None where it shows no opening to take from.

    Parameters
    ----------
    name : str
        The exemplar's name.
    image : ndarray, shape (H, W) or (H, W, C)
        Its photo.
    shape : ndarray, shape (n_points, 2)
        Its landmarks in ``parts``' scheme.
    parts : FaceParts
        The scheme's parts (needs inner and outer lips).

    Returns
    -------
    Exemplar or None
        The analysis; None without a mouth seam or with an opening under :data:`OPEN_MIN_PX` high on average.
    """
    if parts.mouth is None or parts.outer_lips is None:
        return None
    _, rot = face_frame(shape, parts)
    down = rot[:, 1]
    mouth = MouthSource.from_photo(image, shape, parts, down)
    seam = mouth.seam
    if seam is None or seam.area < OPEN_MIN_PX * seam.length:
        return None
    lo = np.array(mouth.box[:2])
    a, b = shape[list(parts.normalisation)]
    face = float(np.hypot(*(b - a)))
    upper_y, lower_y = mouth.upper_y, mouth.lower_y
    teeth = mouth.seen_upper | mouth.seen_lower
    crop = mouth.pixels
    # The plate: the opening with its teeth taken out, so that what is stretched into a target's opening is the
    # cavity, the tongue and the dark corners, never a stretched tooth.
    gone = cv2.dilate(teeth.astype(np.uint8), np.ones((5, 5), np.uint8))
    plate = np.dstack([cv2.inpaint(np.ascontiguousarray(crop[..., c]), gone, max(3.0, 0.03 * mouth.width),
                                   cv2.INPAINT_TELEA) for c in range(crop.shape[2])]).astype(np.float32)
    # The upper row goes on under its lip (the same teeth continued), so that a target lip lifting higher than this
    # exemplar's shows teeth, not the plate.
    upper_row = mouth.seen_upper
    up_alpha = _row_alpha(upper_row, mouth.width)
    if upper_row.sum() >= 12:
        up_alpha = np.maximum(up_alpha, cv2.GaussianBlur(mouth.upper_teeth, (0, 0), 0.7))
    low_alpha = _row_alpha(mouth.seen_lower, mouth.width)
    weight = cv2.GaussianBlur(teeth.astype(np.float32), (0, 0), 1.0)
    peak = 255.0 if image.dtype == np.uint8 or crop.max() <= 255 else float(np.iinfo(image.dtype).max) \
        if np.issubdtype(image.dtype, np.integer) else 1.0
    lab = to_lab(crop, peak)
    lips = mouth.lip_mask()
    skin = mouth.skin_mask()
    whites = white_reference(image, shape, parts, mouth, peak)
    region = np.ones(crop.shape[:2], bool)
    return Exemplar(name, mouth, seam, face, plate, up_alpha, low_alpha, weight, upper_y, lower_y, lab[lips],
                    lab[skin], whites, edge_blur(crop, region), noise_sigma(crop, skin), peak)


def white_reference(image: np.ndarray, shape: np.ndarray, parts: FaceParts, mouth: MouthSource | None,
                    peak: float) -> dict:
    """What is white in a photo, by kind (CIELAB medians): its teeth (where it shows at least a few dozen pixels of
    them), its sclera (each eye's opening less the iris, its lighter half) and its face's highlights (the lightest
    tenth inside the landmarks' hull, a last resort: skin's own colour weighs in). Two photos' whites of the same
    kind tell how their light and white balance differ, whatever their skin.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        The photo.
    shape : ndarray, shape (n_points, 2)
        Its landmarks.
    parts : FaceParts
        The scheme's parts.
    mouth : MouthSource or None
        Its mouth's analysis (its teeth).
    peak : float
        The photo's white value.

    Returns
    -------
    dict of str to ndarray
        ``"teeth"``, ``"sclera"``, ``"highlights"`` → (3,) float32 CIELAB, for the kinds the photo shows.
    """
    from engine.warping.eyes import IRIS_DEFAULT

    out = {}
    if mouth is not None and (mouth.seen_upper | mouth.seen_lower).sum() >= 30:
        lab = to_lab(mouth.pixels, peak)
        teeth = mouth.seen_upper | mouth.seen_lower
        light = lab[..., 0]
        lit = teeth & (light >= np.median(light[teeth]))  # the lit half: shadowed side teeth are not the white
        out["teeth"] = np.median(lab[lit], axis=0).astype(np.float32)
    sclera = []
    _, rot = face_frame(shape, parts)
    for eye in parts.eyes:
        seam = SeamShape.from_points(eye.name, shape[list(eye.lids.upper)], shape[list(eye.lids.lower)], rot[:, 1])
        if seam is None or seam.area < 4:
            continue
        box = seam.box(image.shape, 1)
        if box is None:
            continue
        inside = cv2.erode((seam.opening_mask(box) > 0.5).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if eye.pupil is not None:
            ys, xs = np.mgrid[box[1]:box[3], box[0]:box[2]]
            p = shape[eye.pupil]
            inside &= np.hypot(xs - p[0], ys - p[1]) > 1.3 * IRIS_DEFAULT * seam.length + 1.0
        if inside.sum() < 4:
            continue
        lab = to_lab(as_float(image[box[1]:box[3], box[0]:box[2]]), peak)
        light = lab[..., 0]
        sclera.append(lab[inside & (light >= np.percentile(light[inside], 50))])
    if sclera and sum(len(x) for x in sclera) >= 8:
        out["sclera"] = np.median(np.vstack(sclera), axis=0).astype(np.float32)
    hull = cv2.convexHull(shape.astype(np.float32)).reshape(-1, 2)
    lo = np.floor(hull.min(axis=0)).astype(int).clip(0)
    hi = np.ceil(hull.max(axis=0)).astype(int) + 1
    crop = as_float(image[lo[1]:hi[1], lo[0]:hi[0]])
    if crop.size:
        mask = np.zeros(crop.shape[:2], np.uint8)
        cv2.fillPoly(mask, [np.rint(hull - lo).astype(np.int32)], 1)
        if mask.sum() >= 20:
            lab = to_lab(crop, peak)
            light = lab[..., 0]
            inside = mask > 0
            out["highlights"] = np.median(lab[inside & (light >= np.percentile(light[inside], 90))],
                                          axis=0).astype(np.float32)
    return out


# -- the gallery ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MouthGallery:
    """The exemplars a photo's mouth may take its inside from: entries, analysed on first use (cached per file)."""

    entries: tuple[GalleryEntry, ...]

    def __len__(self) -> int:
        return len(self.entries)

    def __add__(self, other: "MouthGallery") -> "MouthGallery":
        seen = {e.image.resolve() for e in self.entries}
        return MouthGallery(self.entries + tuple(e for e in other.entries if e.image.resolve() not in seen))

    def without(self, image: str | Path) -> "MouthGallery":
        """The gallery less the exemplar whose photo is ``image`` (a photo is never its own exemplar).

        Parameters
        ----------
        image : str or Path
            A photo's path.

        Returns
        -------
        MouthGallery
            The other entries.
        """
        p = Path(image).resolve()
        return MouthGallery(tuple(e for e in self.entries if e.image.resolve() != p))

    @classmethod
    def from_file(cls, path: str | Path, root: str | Path | None = None) -> "MouthGallery":
        """Read a gallery file (``resources/mouths/gallery.json``'s format).

        Parameters
        ----------
        path : str or Path
            The JSON file.
        root : str or Path, optional
            The folder its paths are relative to (and must stay inside); None: the file's parent's parent (the
            bundled gallery's paths are relative to ``resources/``).

        Returns
        -------
        MouthGallery
            Its entries.

        Raises
        ------
        MienError
            Unreadable or not a gallery file, a wrong version, a path that leaves ``root`` or an entry without a
            name, image or landmarks.
        """
        path = Path(path)
        root = Path(root) if root is not None else path.resolve().parent.parent
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MienError(f"{path}: cannot read the mouth gallery ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != GALLERY_FORMAT:
            raise MienError(f"{path}: not a mouth gallery file (format {GALLERY_FORMAT!r})")
        if data.get("format_version") != GALLERY_VERSION:
            raise MienError(f"{path}: mouth gallery version {data.get('format_version')!r}, expected {GALLERY_VERSION}")
        out = []
        base = root.resolve()
        for k, item in enumerate(data.get("exemplars") or []):
            if not isinstance(item, dict) or not all(isinstance(item.get(f), str) and item.get(f)
                                                     for f in ("name", "image", "landmarks")):
                raise MienError(f"{path}: exemplar {k} needs a name, an image and landmarks")
            files = []
            for f in ("image", "landmarks"):
                p = (base / item[f]).resolve()
                if base not in p.parents:
                    raise MienError(f"{path}: exemplar {item['name']!r}: {item[f]!r} is outside {base}")
                files.append(p)
            out.append(GalleryEntry(item["name"], files[0], files[1], str(item.get("shows", "")),
                                    str(item.get("source", "")), str(item.get("licence", ""))))
        return cls(tuple(out))

    @classmethod
    def from_dataset(cls, folder: str | Path, *, min_gap: float = OPEN_GAP) -> "MouthGallery":
        """The photos of a labelled data set that show an open mouth: inner lips apart by at least ``min_gap`` of
        the mouth's width on average (and :data:`OPEN_MIN_PX`), found from their landmarks alone.

        Parameters
        ----------
        folder : str or Path
            A folder of ``NAME.<image>`` + ``NAME.<landmarks>`` pairs (any scheme with inner lips, or 68 points).
        min_gap : float, default OPEN_GAP
            The mean inner-lip gap over the mouth's width (corner to corner) that counts as open.

        Returns
        -------
        MouthGallery
            One entry per open mouth, named ``dataset:NAME``; empty when none is open (a file that cannot be read
            is skipped).

        Raises
        ------
        DatasetError
            Not a folder, or no labelled photos in it.
        """
        from engine.shapes.dataset import labelled_images
        from engine.shapes.scheme import load_scheme
        from engine.shapes.shapes_io import load_shape

        scheme = load_scheme("face78")
        parts = FaceParts.from_scheme(scheme)
        out = []
        for item in labelled_images(folder):
            try:
                shape, _ = load_shape(item.landmarks, scheme)
            except MienError:
                continue
            share, px = inner_lip_gap(shape, parts)
            if share >= min_gap and px >= OPEN_MIN_PX:
                out.append(GalleryEntry(f"dataset:{item.name}", Path(item.image), Path(item.landmarks),
                                        "an open mouth of the data set", str(folder), ""))
        return cls(tuple(out))

    def exemplars(self) -> list[Exemplar]:
        """Every entry analysed (cached per file and its modification time); entries that cannot be read or show
        no opening are left out.

        Returns
        -------
        list of Exemplar
            In the gallery's order.
        """
        out = []
        for e in self.entries:
            try:
                stamp = (os.stat(e.image).st_mtime_ns, os.stat(e.landmarks).st_mtime_ns)
            except OSError:
                continue
            ex = _load(e.name, str(e.image), str(e.landmarks), stamp)
            if ex is not None:
                out.append(ex)
        return out


def inner_lip_gap(shape: np.ndarray, parts: FaceParts) -> tuple[float, float]:
    """(mean gap between the inner lips over the mouth's width, mean gap in px): how open a mouth is, from its
    landmarks.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Landmarks in ``parts``' scheme.
    parts : FaceParts
        Needs the mouth seam.

    Returns
    -------
    (float, float)
        The opening's mean height (its area over its length) over the mouth's width (outer corners), and that
        mean height in px; (0, 0) without a mouth seam or with coinciding corners.
    """
    if parts.mouth is None:
        return 0.0, 0.0
    _, rot = face_frame(shape, parts)
    seam = SeamShape.from_points("mouth", shape[list(parts.mouth.upper)], shape[list(parts.mouth.lower)], rot[:, 1])
    if seam is None:
        return 0.0, 0.0
    width = seam.length
    if parts.outer_lips is not None:
        outer = shape[list(parts.outer_lips.polygon)]
        width = float(np.ptp(outer @ seam.axes[:, 0]))
    mean = float(seam.area) / max(seam.length, 1e-6)
    return mean / max(width, 1e-6), mean


@lru_cache(maxsize=64)
def _load(name: str, image: str, landmarks: str, stamp) -> Exemplar | None:
    """One exemplar read and analysed (cached: ``stamp`` is the files' modification times)."""
    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    try:
        img = read_image(image)
        scheme = load_scheme("face78")
        shape, _ = load_shape(landmarks, scheme)
    except MienError:
        return None
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return analyse(name, img, shape, FaceParts.from_scheme(scheme))


@lru_cache(maxsize=1)
def default_gallery() -> MouthGallery:
    """The bundled gallery (``resources/mouths/gallery.json``).

    Returns
    -------
    MouthGallery
        Its entries (three White House portraits and the astronaut).

    Raises
    ------
    MienError
        The bundled file is missing or corrupt.
    """
    import resources

    return MouthGallery.from_file(resources.path("mouths", "gallery.json"), resources.path())


