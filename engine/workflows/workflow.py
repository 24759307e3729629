"""One photo through the workflow commands (``animate``, ``batch``): its pixels and metadata, its face's landmarks
(a file given or lying beside it, else the bundled ASM), and the synthesis session that renders it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from engine.errors import FitError

if TYPE_CHECKING:
    from engine.expressions.expression import ExpressionModel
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
    from engine.shapes.shapes_io import LANDMARK_EXTENSIONS, load_shape

    path = Path(path)
    if path.suffix.lower() in LANDMARK_EXTENSIONS:
        return load_shape(path, load_scheme(scheme_name))[0]
    return load_photo(path, scheme_name, asm=asm).shape


AUTO = "auto"
#: ``--from auto`` takes a recognised expression only this sure of its base; below it the photo is taken as
#: neutral: taking an expression off that is not there does as much harm as stacking one on top of another, and the
#: unsure cases are mostly near-neutral faces (CK+: confidence 0.50 on average when wrong, 0.83 when right).
AUTO_MIN_CONFIDENCE = 0.5


def resolve_source(source: str, shape: np.ndarray, model: "ExpressionModel", image: np.ndarray | None = None):
    """The expression a photo shows: ``source`` itself, or for ``"auto"`` the recognised one.

    With the photo's ``image`` (and a model on iBUG-68 / face78 landmarks) the face's appearance and shape are read
    together (:class:`engine.expressions.fusion.Fusion`); the photo is taken as neutral unless that answer is sure
    enough and the landmarks show it (:meth:`engine.expressions.fusion.FusedRecognition.taken`). Without it
    (landmarks alone, e.g. a reference shape) the shape recogniser decides, neutral when less sure than
    :data:`AUTO_MIN_CONFIDENCE`.

    Parameters
    ----------
    source : str
        An expression id, or ``"auto"``.
    shape : ndarray, shape (n, 2)
        The photo's landmarks.
    model : ExpressionModel
        Recognises the expression.
    image : ndarray, optional
        The photo (pixels the landmarks lie on).

    Returns
    -------
    tuple of (str, Recognition or FusedRecognition or None)
        The expression id taken, and the recognition behind it (None unless ``"auto"``).
    """
    if source != AUTO:
        return source, None
    from engine.constants import NEUTRAL
    from engine.expressions.recognition import Recogniser

    from engine.expressions.fusion import Fusion, supports

    if image is not None and supports(model):
        found = Fusion(Recogniser(model)).recognise(image, shape)
        return found.taken()[0], found
    found = Recogniser(model).recognise(shape)
    return (found.expression if found.confidence >= AUTO_MIN_CONFIDENCE else NEUTRAL), found


class Renderer:
    """Renders one photo to target shapes (:class:`engine.expressions.targets.Targets`: blends through the expression
    model, copied expressions, a factor per region on top) through the face-aware synthesis
    (:class:`engine.warping.synthesis.SynthesisSession`: lips and lids as seams, the mouth's inside and the eyes as
    layers), built once per photo."""

    def __init__(self, photo: Photo, model: "ExpressionModel", source: str, *, mode: str = "transfer",
                 kernel: str = "tps", regions: dict[str, float] | None = None) -> None:
        from engine.errors import ShapeError
        from engine.warping.synthesis import SynthesisSession
        from engine.expressions.targets import Targets
        from engine.shapes.validation import check_mode

        self.model, self.source, self.mode = model, source, check_mode(mode)
        try:
            self.session = SynthesisSession(photo.image, photo.shape, model, source=source, mode=mode,
                                            kernel=kernel)
        except ShapeError as exc:
            raise ShapeError(f"{photo.path}: {exc}") from None
        self.photo = photo
        self.shape = self.session.shape
        self.regions = dict(regions or {})
        self.targets = Targets(model, self.shape, source, mode)
        self.targets.weights(self.regions)  # validated now, not at the first frame

    def request(self, blend: dict[str, float] | None = None, like=None, like_strength: float = 1.0):
        """An :class:`engine.expressions.targets.Request` with this renderer's region factors.

        Parameters
        ----------
        blend : dict of str to float, or None
            Strength per base expression.
        like : Reference or None
            An expression to copy.
        like_strength : float, default 1.0
            The copy's strength.

        Returns
        -------
        Request
            The controls, with this renderer's region factors.
        """
        from engine.expressions.targets import Request

        return Request(dict(blend or {}), like, like_strength, self.regions)

    def blend_target(self, blend: dict[str, float]) -> np.ndarray:
        """The target shape of a blend, with the region factors applied.

        Parameters
        ----------
        blend : dict of str to float
            Strength per base expression.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The requested target shape.
        """
        return self.targets.shape_for(self.request(blend))

    def render(self, target: np.ndarray, *, exact: bool = True):
        """The synthesis of the photo at ``target`` (an :class:`engine.warping.synthesis.SynthesisResult`: ``image``,
        ``target_shape`` applied, ``requested_shape``).

        Parameters
        ----------
        target : ndarray, shape (n_points, 2)
            The target shape.
        exact : bool, default True
            The exact warp, or the fast preview one.

        Returns
        -------
        engine.warping.synthesis.SynthesisResult
            The rendered photo and its requested and applied shapes.
        """
        return self.session.render_shape(target, exact=exact)


def describe(found) -> str:
    """How ``--from auto`` decided, for the command's output line.

    Parameters
    ----------
    found : Recognition
        What ``--from auto`` recognised.

    Returns
    -------
    str
        E.g. ``recognised, confidence 0.93``, or why it was taken as neutral.
    """
    if hasattr(found, "taken"):  # appearance and shape fused: the decision gives its own reason
        return found.taken()[1]
    if found.confidence >= AUTO_MIN_CONFIDENCE:
        return f"recognised, confidence {found.confidence:.2f}"
    return (f"recognised {found.expression} with confidence {found.confidence:.2f} only "
            f"(< {AUTO_MIN_CONFIDENCE}), so taken as neutral")
