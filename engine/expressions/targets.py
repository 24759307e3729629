"""What a synthesis is asked to show, as a target shape: a blend of the model's expressions, an expression copied
from another face, and a factor per face region on top.

A :class:`Request` is those controls; :class:`Targets` (one per photo, source expression and mode) turns requests
into target shapes in the photo's pixel frame, for ``mien synth``, ``animate``, ``batch`` and the GUI's previews
alike. Movements add up as displacements from the photo's estimated neutral shape: the blend's target, plus the
copied expression's displacement (:func:`engine.expressions.copy_expression.copy_expression` at the strength asked minus
the same at strength 0, so a copy at strength 0 adds nothing), and then every landmark's movement away from the photo is
scaled by its region's factor (:func:`engine.expressions.regions.region_weights`: blended smoothly across region
borders).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from engine.errors import MienError

if TYPE_CHECKING:
    from engine.expressions.copy_expression import FaceExpression
    from engine.expressions.expression import ExpressionModel


@dataclass(frozen=True, eq=False)
class Reference:
    """An expression to copy: a face split into its estimated neutral shape and its expression (model frame), and
    a name for it (e.g. the file it came from). Compared by identity: a reference is one face read once."""

    face: "FaceExpression"
    name: str = ""
    recognition: Any = None  # engine.expressions.recognition.Recognition when the source was recognised ("auto")

    @classmethod
    def from_shape(cls, model: "ExpressionModel", shape: np.ndarray, *, source: str = "auto",
                   name: str = "", image: np.ndarray | None = None) -> "Reference":
        """The reference face with landmarks ``shape`` (image frame) showing ``source`` (``"auto"``: recognised).

        Parameters
        ----------
        model : ExpressionModel
            The expression model (its scheme, or one that derives to it).
        shape : ndarray, shape (n_points, 2)
            Landmarks of the reference face in its own image.
        source : str, default "auto"
            The expression the reference shows, or ``"auto"`` (recognised).
        name : str, default ""
            What to call it (shown by the GUI, written in records).
        image : ndarray, optional
            The reference's photo, which ``shape`` lies on: ``"auto"`` then reads its face's appearance too.

        Returns
        -------
        Reference
            The face split into its estimated neutral shape and its expression.
        """
        from engine.expressions.copy_expression import face_expression, model_frame
        from engine.expressions.source import resolve_source

        if image is not None and source == "auto":
            from engine.shapes.scheme import load_scheme

            full = load_scheme(model.scheme).complete_shape(shape, "reference shape")
            source, found = resolve_source(source, full, model, image)
        else:
            source, found = resolve_source(source, model_frame(model, shape)[0], model)
        return cls(face_expression(model, shape, source), name, found)

    @classmethod
    def from_file(cls, model: "ExpressionModel", path: str | Path, *, source: str = "auto",
                  asm=None) -> "Reference":
        """The reference face of a landmark file, or of a photo (its landmarks beside it, else a fit with ``asm``,
        by default the bundled ASM).

        Parameters
        ----------
        model : ExpressionModel
            The expression model the reference is read with.
        path : str or Path
            A landmark file or a photo.
        source : str, default "auto"
            The expression the reference shows, or ``"auto"`` (recognised).
        asm : ActiveShapeModel or None
            The ASM that fits a photo without landmarks beside it (None: the bundled one).

        Returns
        -------
        Reference
            Named after the file.

        Raises
        ------
        MienError
            For a video (that is an animation's reference), or a file that cannot be read as a face.
        """
        from engine.errors import ShapeError
        from engine.files.imageio import VIDEO_INPUT_EXTENSIONS
        from engine.fitting.photo import reference_shape

        path = Path(path)
        if path.suffix.lower() in VIDEO_INPUT_EXTENSIONS:
            raise MienError(f"{path}: a video drives an animation, one frame per video frame (mien animate PHOTO "
                            f"--like {path.name} -o OUT.webm); copy a still from a photo or a landmark file")
        shape = reference_shape(path, model.scheme, asm=asm)
        image = _photo_of(path) if source == "auto" else None
        try:
            return cls.from_shape(model, shape, source=source, name=path.name, image=image)
        except ShapeError as exc:
            raise ShapeError(f"{path}: {exc}") from None

    @property
    def source(self) -> str:
        """The expression the reference face was taken to show (its neutral estimated from it)."""
        return self.face.source


def _photo_of(path: Path) -> np.ndarray | None:
    """The pixels of a reference: the photo itself, or the photo beside a landmark file (same stem); None if there
    is none or it cannot be read (the landmarks alone are read then)."""
    from engine.errors import ImageError
    from engine.files.imageio import read_image
    from engine.shapes.dataset import IMAGE_EXTENSIONS

    candidates = [path] if path.suffix.lower() in IMAGE_EXTENSIONS else [
        path.with_suffix(ext) for ext in IMAGE_EXTENSIONS + tuple(e.upper() for e in IMAGE_EXTENSIONS)]
    for photo in candidates:
        if photo.is_file():
            try:
                return read_image(photo)
            except ImageError:
                return None
    return None


@dataclass(frozen=True)
class Request:
    """The controls of one synthesis: ``blend`` {base expression: strength}, an expression ``like`` copied at
    ``like_strength`` (1 = as the reference shows it), and ``regions`` {region: factor} on top (1 = as is)."""

    blend: Mapping[str, float] = field(default_factory=dict)
    like: Reference | None = None
    like_strength: float = 1.0
    regions: Mapping[str, float] = field(default_factory=dict)

    def at(self, t: float, source_blend: Mapping[str, float]) -> "Request":
        """The request a fraction ``t`` of the way from the photo as it is (``source_blend``, no copy: t = 0) to
        this one (t = 1); region factors stay as they are (they scale movements, and t = 0 moves nothing).

        Parameters
        ----------
        t : float
            0 (the photo as it is) … 1 (this request).
        source_blend : mapping of str to float
            The blend that reproduces the photo's own expression (:func:`engine.expressions.blends.source_blend`).

        Returns
        -------
        Request
            Each strength and the copy's strength moved linearly.
        """
        from engine.expressions.blends import blend_between

        return replace(self, blend=blend_between(source_blend, self.blend, t), like_strength=t * self.like_strength)


class Targets:
    """Target shapes for one photo's face (``shape``, showing ``source``) under :class:`Request` s.

    Parameters
    ----------
    model : the expression model
    shape : (n_points, 2) the photo's landmarks, complete in the model's scheme
    source : the expression the photo shows (an expression id, not ``"auto"``)
    mode : ``"transfer"`` or ``"paper"`` (how the model builds a blend's target)
    """

    def __init__(self, model: "ExpressionModel", shape: np.ndarray, source: str, mode: str = "transfer") -> None:
        from engine.shapes.scheme import load_scheme

        self.model, self.source, self.mode = model, source, mode
        self.shape = np.asarray(shape, dtype=float)
        self.scheme = load_scheme(model.scheme)
        self._photo_face = None
        self._copy_base: np.ndarray | None = None
        self._weights: dict[tuple, np.ndarray] = {}

    def _photo(self) -> "FaceExpression":
        if self._photo_face is None:
            from engine.expressions.copy_expression import face_expression

            self._photo_face = face_expression(self.model, self.shape, self.source)
        return self._photo_face

    def weights(self, regions: Mapping[str, float]) -> np.ndarray | None:
        """The movement factor per landmark for ``regions`` (cached per set of factors).

        Parameters
        ----------
        regions : mapping of str to float
            Factor per region (brows, eyes, mouth, jaw; 0 … 2).

        Returns
        -------
        ndarray, shape (n_points,), or None
            The factors blended across region borders; None when every factor is 1.

        Raises
        ------
        MienError
            For an unknown region or a factor out of range.
        """
        from engine.expressions.regions import MAX_REGION_STRENGTH, REGIONS, region_weights

        if not regions or all(float(v) == 1.0 for v in regions.values()):
            return None
        for name, v in regions.items():
            if name not in REGIONS:
                raise MienError(f"unknown region {name!r}; expected one of {', '.join(REGIONS)}")
            if not (np.isfinite(v) and 0.0 <= v <= MAX_REGION_STRENGTH):
                raise MienError(f"region {name}: factor {v!r} outside 0 … {MAX_REGION_STRENGTH}")
        key = tuple(sorted((k, float(v)) for k, v in regions.items()))
        if key not in self._weights:
            self._weights[key] = region_weights(self.scheme, self.model.reference, dict(key))
        return self._weights[key]

    def copied(self, reference: Reference, strength: float) -> np.ndarray:
        """The copied expression's displacement on this photo.

        Parameters
        ----------
        reference : Reference
            The face whose expression is copied.
        strength : float
            1 = as the reference shows it; 0 adds nothing.

        Returns
        -------
        ndarray, shape (n_points, 2)
            Displacement in the photo's pixel frame.
        """
        from engine.expressions.copy_expression import copy_expression

        photo = self._photo()
        if self._copy_base is None:
            self._copy_base = copy_expression(self.model, photo, photo, strength=0.0)
        if strength == 0:
            return np.zeros_like(self.shape)
        return copy_expression(self.model, photo, reference.face, strength=strength) - self._copy_base

    def shape_for(self, request: Request) -> np.ndarray:
        """The target shape (n_points, 2) of ``request`` in the photo's frame.

        Parameters
        ----------
        request : Request
            The blend, copied expression and region factors.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The requested target (the warp may still make it consistent or hold it back).
        """
        target = self.model.target_shape(self.shape, self.source, dict(request.blend), mode=self.mode)
        if request.like is not None:
            target = target + self.copied(request.like, request.like_strength)
        w = self.weights(request.regions)
        if w is not None:
            from engine.expressions.regions import apply_regions

            target = apply_regions(self.shape, target, w)
        return target

    def frames(self, request: Request, n_frames: int) -> list[np.ndarray]:
        """Target shapes of ``n_frames`` frames from the photo as it is (frame 0 *is* the photo's shape) to
        ``request``: each expression's strength and the copy's move linearly (so the way to an extreme passes the
        moderate shape); where the model does not rebuild the photo's own expression exactly (``paper`` mode),
        the difference fades out over the frames.

        Parameters
        ----------
        request : Request
            The last frame's controls.
        n_frames : int
            At least 2.

        Returns
        -------
        list of ndarray, shape (n_points, 2)
            One target shape per frame.
        """
        from engine.expressions.blends import source_blend

        if n_frames < 2:
            raise MienError(f"an animation needs at least 2 frames, got {n_frames}")
        start = source_blend(self.source)
        ts = np.linspace(0.0, 1.0, n_frames)
        shapes = [self.shape_for(request.at(float(t), start)) for t in ts]
        residual = shapes[0] - self.shape
        return [s - (1.0 - t) * residual for s, t in zip(shapes, ts)]


def render_request(session, request: Request, *, exact: bool = True, view=None, targets: Targets | None = None):
    """Render ``request`` on a :class:`engine.warping.synthesis.SynthesisSession` (its photo, shape, source and mode).

    Parameters
    ----------
    session : engine.warping.synthesis.SynthesisSession
        The synthesis session of the photo.
    request : Request
        The blend, copied expression and region factors.
    exact : bool, default True
        The exact warp (final renders) or the fast one (previews).
    view : engine.warping.synthesis.View or None
        Only the part of the photo a preview shows, at the resolution shown; None: the whole photo.
    targets : Targets or None
        The session's targets, when the caller keeps one (else built here).

    Returns
    -------
    engine.warping.synthesis.SynthesisResult
        The rendered photo with the requested and applied shapes.
    """
    if targets is None:
        targets = Targets(session.model, session.shape, session.source, session.mode)
    return session.render_shape(targets.shape_for(request), exact=exact, view=view)
