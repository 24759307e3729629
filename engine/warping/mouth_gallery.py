"""A gallery of real open mouths: the exemplars a synthesised mouth's inside is taken from where the photo shows none.

The bundled default (``resources/mouths/gallery.json``: three public-domain White House portraits and the astronaut
sample, with landmarks checked by eye) and, when a data set is open or given, its own photos that show an open
mouth (:meth:`MouthGallery.from_dataset`: found from their landmarks, by the gap between the inner lips).

Each exemplar is analysed once (:class:`Exemplar`, cached per file): its mouth as :class:`engine.warping.mouth.
MouthSource` sees it (teeth split into rows), the rows' edges at the middle of the mouth in its inner lips' frame,
and what matching it to a photo needs (its lips' and skin's colours; its sharpness and grain are measured at the photo's scale, by
:mod:`engine.warping.mouth_inside`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from engine.errors import MienError
from engine.warping.appearance import to_lab
from engine.warping.face_parts import FaceParts, face_frame
from engine.warping.face_warp import SeamShape
from engine.warping.mouth import MouthSource

#: The gallery file's format and version.
GALLERY_FORMAT = "mien-mouth-gallery"
GALLERY_VERSION = 1
#: A data set's photo shows an open mouth when its inner lips' mean gap is at least this share of the mouth's width.
OPEN_GAP = 0.12
#: ... and its opening is at least this many pixels high on average.
OPEN_MIN_PX = 4.0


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
    teeth: np.ndarray  # (h, w) float32: how much each pixel is tooth (its rows, softened): the colour match's weight
    upper_y: float | None  # the upper row's lower edge at the middle
    lower_y: float | None  # the lower row's upper edge at the middle
    lips_lab: np.ndarray  # (k, 3) CIELAB of its lips
    skin_lab: np.ndarray  # (m, 3) CIELAB of the skin around them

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
    a, b = shape[list(parts.normalisation)]
    face = float(np.hypot(*(b - a)))
    upper_y, lower_y = mouth.upper_y, mouth.lower_y
    teeth = mouth.seen_upper | mouth.seen_lower
    crop = mouth.pixels
    weight = cv2.GaussianBlur(teeth.astype(np.float32), (0, 0), 1.0)
    lab = to_lab(crop, 255.0)
    return Exemplar(name, mouth, seam, face, weight, upper_y, lower_y,
                    lab[mouth.lip_mask()], lab[mouth.skin_mask()])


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


