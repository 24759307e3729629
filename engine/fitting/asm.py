"""The Active Shape Model itself (data, no algorithm): a point distribution model, the normalised face frame,
grey-level profile models (Cootes 1995), an optional trained regression cascade (supervised descent on HOG-like
descriptors) and the detection → start maps, saved as a versioned ``.npz`` and checked on load.

Training lives in :mod:`engine.fitting.asm_training` (``train_asm(items)``), fitting in
:mod:`engine.fitting.asm_fitting` (``AsmFitter(model).fit(image)``), results in :mod:`engine.fitting.fit_result`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import resources
from engine.fitting.confidence import ConfidenceModel
from engine.constants import DEFAULT_SCHEME, PDM_CLAMP_SIGMAS
from engine.errors import ModelError
from engine.fitting.frame import FaceFrame
from engine.files.model_io import load_model, meta_info, require, save_model
from engine.shapes.pdm import PointDistributionModel
from engine.fitting.profiles import ProfileModel
from engine.fitting.refine import CascadeRegressor
from engine.shapes.scheme import LandmarkScheme, load_scheme
from engine.fitting.starts import StartModel

KIND = "asm"
#: Version of the ASM's own record inside the model format (``meta["asm_version"]``; files without one are 1).
#: 2: a confidence model may carry its support (how many fits of how many faces, how well it ranks them); one
#: loaded from a version-1 file has none and is saved without.
ASM_VERSION = 2
#: Weight of a pinned point relative to the others in the PDM fit.
PIN_WEIGHT = 10.0
#: Prior weight on ``b`` (× 1/λ) in the weighted PDM fit with pinned points, in model-frame units. Weight and prior
#: were chosen on a helen-train hold-out: pinning the 3 worst points of a fit to the truth brings the other points'
#: NME from 4.48 % to 3.91 % (weight 200 and a negligible prior made it 6.7 %: the pins dictated the whole shape).
PIN_PRIOR = 1e-4
#: Bounds a loaded model's values must respect (a tampered file must not make OpenCV allocate gigabytes).
MAX_FRAME_SIDE = 2048
MIN_FRAME_SIDE = 16
MAX_LEVELS = 6
MAX_HALF_LENGTH = 64


def constrain_shapes(pdm: PointDistributionModel, shapes: np.ndarray, weights: np.ndarray | None = None, *,
                     n_iter: int = 3, sigmas: float = PDM_CLAMP_SIGMAS, prior: float = PIN_PRIOR) -> tuple[np.ndarray, np.ndarray]:
    """Batch PDM constraint of ``(N, n, 2)`` shapes (:meth:`PointDistributionModel.fit` with the ASM's iterations
    and prior); returns (shapes, b (N, k)).

    Parameters
    ----------
    pdm : PointDistributionModel
        The shape model.
    shapes : ndarray, shape (N, n_points, 2)
        Shapes in any frame.
    weights : ndarray, shape (n_points,), optional
        Per-point weights (a weighted fit with the prior); None: an unweighted projection.
    n_iter : int, default 3
        Pose / parameter alternations.
    sigmas : float, default PDM_CLAMP_SIGMAS (3)
        Clamp of each ``b_j`` in standard deviations.
    prior : float, default PIN_PRIOR
        Weight of the prior on ``b`` in a weighted fit.

    Returns
    -------
    shapes : ndarray, shape (N, n_points, 2)
        The constrained shapes, in the input frame.
    b : ndarray, shape (N, n_modes)
        Their clamped parameters.

    Raises
    ------
    ShapeError
        Shapes that are not finite ``(N, n_points, 2)`` or are degenerate.
    """
    fit = pdm.fit(shapes, weights, n_iter=n_iter, sigmas=sigmas, prior=prior)
    return fit.shape, fit.b


def on_contour(sch: LandmarkScheme) -> np.ndarray:
    """Which points lie on a contour (searched along its normal); the others (pupils) search in 2-D.

    Parameters
    ----------
    sch : LandmarkScheme
        The landmark scheme.

    Returns
    -------
    ndarray of bool, shape (n_points,)
        True for the points on a contour.
    """
    on = np.zeros(sch.n_points, bool)
    for entry_i, entry in enumerate(sch.contour_of()):
        on[entry_i] = entry is not None
    return on


@dataclass(frozen=True, eq=False)
class ActiveShapeModel:
    """A trained ASM: shape model, face frame, profile models, optional refinement cascade, detection → start maps."""

    scheme: str
    pdm: PointDistributionModel
    frame: FaceFrame
    profiles: ProfileModel
    refiner: CascadeRegressor | None
    starts: StartModel
    info: dict
    confidence: ConfidenceModel | None = None  # how sure a fit is of itself (learnt on held-out faces)

    @property
    def n_points(self) -> int:
        """Number of landmarks."""
        return self.pdm.n_points

    @property
    def n_levels(self) -> int:
        """Number of pyramid levels of the classic search."""
        return self.profiles.n_levels

    @property
    def methods(self) -> tuple[str, ...]:
        """Fitting methods this model supports, the default first."""
        return ("sdm", "classic") if self.refiner is not None else ("classic",)

    @property
    def detector(self) -> str:
        """The face detector whose boxes the model's default box → start map was learnt from."""
        return self.starts.box_detector

    def centre_box(self, image_shape: tuple[int, ...]) -> tuple[float, float, float, float]:
        """The face box typical of the training photos, placed in an image of this size (detector-miss fallback).

        Parameters
        ----------
        image_shape : tuple of int
            The image's shape, ``(H, W, …)``.

        Returns
        -------
        (float, float, float, float)
            A square box ``(x, y, w, h)`` in pixels.
        """
        return self.starts.centre_box(image_shape)

    # ---------------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Save as a versioned ``.npz`` model (no pickle).

        Parameters
        ----------
        path : str or Path
            The model file to write (atomically).
        """
        arrays = {**self.pdm.to_arrays("pdm_"), **self.profiles.to_arrays("prof_"), **self.starts.to_arrays(),
                  "reference": self.frame.reference, "frame_size": np.array(self.frame.size, np.int32)}
        if self.refiner is not None:
            arrays.update(self.refiner.to_arrays("sdm_"))
        if self.confidence is not None:
            arrays.update(self.confidence.to_arrays("conf_"))
        meta = {"scheme": self.scheme, "n_points": self.n_points, "refined": self.refiner is not None,
                "info": self.info, "asm_version": ASM_VERSION, **self.starts.meta()}
        save_model(path, KIND, meta, arrays)

    @classmethod
    def load(cls, path: str | Path, scheme: str | None = None) -> "ActiveShapeModel":
        """Load a model saved by :meth:`save`, checking every value a fit depends on (one-line ModelError).

        Parameters
        ----------
        path : str or Path
            The model file.
        scheme : str, optional
            The scheme the model must have; None accepts any.

        Returns
        -------
        ActiveShapeModel
            The model.

        Raises
        ------
        ModelError
            A missing, foreign, pickled, corrupt or tampered file, another scheme, an ASM version newer than
            :data:`ASM_VERSION`, or values out of range (frame size, pyramid levels, profile length, cascade layout,
            confidence model and its support).
        """
        meta, arrays = load_model(path, KIND, scheme=scheme)
        version = meta.get("asm_version", 1)
        if version not in range(1, ASM_VERSION + 1) or isinstance(version, bool):
            raise ModelError(f"{path}: ASM version {version!r}; this Mien reads versions 1 to {ASM_VERSION}")
        pdm = PointDistributionModel.from_arrays(arrays, meta, path, "pdm_")
        n = pdm.n_points
        frame = _load_frame(arrays, path, n)
        profiles = ProfileModel.from_arrays(arrays, path, "prof_")
        if profiles.mean.shape[1] != n:
            raise ModelError(f"{path}: profile models are for {profiles.mean.shape[1]} points, the PDM for {n}")
        if not 1 <= profiles.half_length <= MAX_HALF_LENGTH or not 1 <= profiles.n_levels <= MAX_LEVELS:
            raise ModelError(f"{path}: profile half-length {profiles.half_length} / {profiles.n_levels} levels out "
                             f"of range (1…{MAX_HALF_LENGTH} / 1…{MAX_LEVELS})")
        if min(frame.size) / 2 ** (profiles.n_levels - 1) < 8:
            raise ModelError(f"{path}: {profiles.n_levels} pyramid levels leave less than 8 px of a "
                             f"{frame.size[0]}×{frame.size[1]} frame")
        refiner = CascadeRegressor.from_arrays(arrays, n, path, "sdm_") if meta.get("refined") else None
        if refiner is not None and int(refiner.cells.max()) > min(frame.size):
            raise ModelError(f"{path}: refinement cells of up to {int(refiner.cells.max())} px do not fit a "
                             f"{frame.size[0]}×{frame.size[1]} frame")
        try:
            sch = load_scheme(str(meta.get("scheme")))
        except Exception as exc:  # noqa: BLE001 - any scheme problem makes the model unusable
            raise ModelError(f"{path}: unknown scheme {meta.get('scheme')!r} ({exc})") from None
        if sch.n_points != n:
            raise ModelError(f"{path}: scheme {sch.name!r} has {sch.n_points} points, the model {n}")
        starts = StartModel.from_arrays(arrays, meta, path)
        if starts.points_regression is not None and starts.points_regression.shape_mean.shape[0] != n:
            raise ModelError(f"{path}: the five-point start regression is for "
                             f"{starts.points_regression.shape_mean.shape[0]} points, the PDM for {n}")
        return cls(sch.name, pdm, frame, profiles, refiner, starts, meta_info(meta, path),
                   ConfidenceModel.from_arrays(arrays, path, "conf_"))


def _load_frame(arrays: dict, path, n: int) -> FaceFrame:
    """The face frame of a model file, its size and reference shape checked."""
    reference = require(arrays, path, "reference", (n, 2))
    size = require(arrays, path, "frame_size", (2,))
    if size.dtype.kind not in "iu" or not (MIN_FRAME_SIDE <= size).all() or not (size <= MAX_FRAME_SIDE).all():
        raise ModelError(f"{path}: face frame size {size.tolist()} out of range (integers "
                         f"{MIN_FRAME_SIDE}…{MAX_FRAME_SIDE} px)")
    if reference.dtype.kind != "f" or (reference < 0).any() or (reference > size).any():
        raise ModelError(f"{path}: reference shape lies outside its {size[0]}×{size[1]} frame")
    return FaceFrame(np.asarray(reference, float), (int(size[0]), int(size[1])))


# ----------------------------------------------------------------------------------------------------------------

def default_model_path() -> Path:
    """The bundled default model: ``resources/models/asm-face78.npz``."""
    return resources.path("models", "asm-face78.npz")


@lru_cache(maxsize=1)
def load_default_asm() -> ActiveShapeModel:
    """The bundled default ASM (cached)."""
    path = default_model_path()
    if not path.exists():
        raise ModelError(f"{path}: the default ASM is missing (train it with `mien train-asm DATASET -o {path}`)")
    return ActiveShapeModel.load(path, DEFAULT_SCHEME)
