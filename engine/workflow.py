"""One photo through the workflow commands (``animate``, ``batch``): its pixels and metadata, its face's landmarks
(a file given or lying beside it, else the bundled ASM), and the synthesis session that renders it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from engine.errors import FitError

if TYPE_CHECKING:
    from engine.expression import ExpressionModel
    from engine.metadata import PhotoMetadata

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
    """The landmark file with the photo's stem in the photo's folder, if there is one."""
    for ext in BESIDE_EXTENSIONS:
        candidate = photo.with_suffix(ext)
        if candidate.is_file():
            return candidate
    return None


def load_photo(path: str | Path, scheme_name: str, *, landmarks: str | Path | None = "auto") -> Photo:
    """Read ``path`` and find its face's landmarks.

    ``landmarks``: a file, ``"auto"`` (a file beside the photo, else an ASM fit) or ``"fit"`` (always fit).
    Raises the engine's one-line errors (:class:`~engine.errors.ImageError`, ``FitError``, ``ShapeError`` …).
    """
    from engine.imageio import read_image
    from engine.metadata import read_metadata
    from engine.scheme import load_scheme
    from engine.shapes_io import load_shape

    path = Path(path)
    image = read_image(path)
    scheme = load_scheme(scheme_name)
    source = landmarks_beside(path) if landmarks == "auto" else None if landmarks == "fit" else Path(landmarks)
    if source is not None:
        shape, _ = load_shape(source, scheme)
        how = "file"
    else:
        from engine.asm import load_default_asm

        try:
            shape = load_default_asm().fit(image).shape
        except FitError as exc:
            raise FitError(f"{path}: {exc}") from None
        how = "fit"
    return Photo(path, image, read_metadata(path), shape, how)


def synthesis_session(photo: Photo, model: "ExpressionModel", source: str, mode: str = "transfer",
                      kernel: str = "tps"):
    """The :class:`engine.synthesis.SynthesisSession` for a photo (its errors name the photo)."""
    from engine.errors import ShapeError
    from engine.synthesis import SynthesisSession

    try:
        return SynthesisSession(photo.image, photo.shape, model, source=source, mode=mode, kernel=kernel)
    except ShapeError as exc:
        raise ShapeError(f"{photo.path}: {exc}") from None


AUTO = "auto"


def resolve_source(source: str, shape: np.ndarray, model: "ExpressionModel"):
    """The expression a photo shows: ``source`` itself, or for ``"auto"`` the recognised one.

    Returns ``(expression id, Recognition or None)``.
    """
    if source != AUTO:
        return source, None
    from engine.recognition import Recogniser

    found = Recogniser(model).recognise(shape)
    return found.expression, found
