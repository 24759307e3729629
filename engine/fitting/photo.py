"""A photo read for synthesis and its face's landmarks: a landmark file given, or one lying beside the photo (same
stem), else a fit with the bundled ASM; and a reference face's landmarks (a landmark file, or such a photo)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from engine.errors import FitError

if TYPE_CHECKING:
    from engine.files.metadata import PhotoMetadata

#: Landmark files looked for beside a photo (same stem), in this order.
BESIDE_EXTENSIONS = (".pts", ".ljson", ".csv")


@dataclass(frozen=True)
class Photo:
    """A photo read for synthesis: pixels (EXIF orientation applied), metadata to keep, the face's landmarks in the
    expression model's scheme, and where those came from (``"file"`` or ``"fit"``)."""

    path: Path
    image: np.ndarray
    metadata: "PhotoMetadata"
    shape: np.ndarray
    landmarks_from: str


def landmarks_beside(photo: Path) -> Path | None:
    """The landmark file with the photo's stem in the photo's folder, if there is one.

    Parameters
    ----------
    photo : Path
        The photo.

    Returns
    -------
    Path or None
        ``NAME.pts`` (or another landmark format) beside it; None when there is none.
    """
    for ext in BESIDE_EXTENSIONS:
        candidate = photo.with_suffix(ext)
        if candidate.is_file():
            return candidate
    return None


def load_photo(path: str | Path, scheme_name: str, *, landmarks: str | Path | None = "auto", asm=None) -> Photo:
    """Read ``path`` and find its face's landmarks.

    ``landmarks``: a file, ``"auto"`` (a file beside the photo, else an ASM fit) or ``"fit"`` (always fit).

    Parameters
    ----------
    path : str or Path
        The photo.
    scheme_name : str
        The scheme the landmarks are wanted in (the expression model's).
    landmarks : str, Path or None, default "auto"
        A landmark file, ``"auto"`` or ``"fit"``.
    asm : ActiveShapeModel or None
        The ASM to fit with; None: the bundled one.

    Returns
    -------
    Photo
        The pixels (upright), the metadata to keep, the landmarks and where they came from.

    Raises
    ------
    MienError
        The engine's one-line errors (:class:`~engine.errors.ImageError`, ``FitError``, ``ShapeError`` …).
    """
    from engine.files.imageio import read_image
    from engine.files.metadata import read_metadata
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    path = Path(path)
    image = read_image(path)
    scheme = load_scheme(scheme_name)
    source = landmarks_beside(path) if landmarks == "auto" else None if landmarks == "fit" else Path(landmarks)
    if source is not None:
        shape, _ = load_shape(source, scheme)
        how = "file"
    else:
        from engine.fitting.asm_fitting import fit_face

        try:
            shape = fit_face(image, asm).shape
        except FitError as exc:
            raise FitError(f"{path}: {exc}") from None
        how = "fit"
    return Photo(path, image, read_metadata(path), shape, how)


def reference_shape(path: str | Path, scheme_name: str, *, asm=None) -> np.ndarray:
    """The face shape of a reference: a landmark file, or a photo (its landmarks beside it, else a fit with
    ``asm``, by default the bundled ASM).

    Parameters
    ----------
    path : str or Path
        A landmark file or a photo.
    scheme_name : str
        The scheme the landmarks are wanted in.
    asm : ActiveShapeModel or None
        The ASM to fit a photo with; None: the bundled one.

    Returns
    -------
    ndarray, shape (n_points, 2)
        The reference face's landmarks in its own image.
    """
    from engine.shapes.scheme import load_scheme
    from engine.shapes.annotation_reading import ANNOTATION_EXTENSIONS
    from engine.shapes.shapes_io import load_shape

    path = Path(path)
    if path.suffix.lower() in ANNOTATION_EXTENSIONS:  # every one-face file --landmarks reads (imglab .xml too)
        return load_shape(path, load_scheme(scheme_name))[0]
    return load_photo(path, scheme_name, asm=asm).shape
