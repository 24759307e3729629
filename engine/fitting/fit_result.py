"""What a landmark fit returns: the final shape with its whole history (every level / stage and iteration), the
start it came from, and how sure the fitter is of it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from engine.fitting.detect import FaceDetection


@dataclass(frozen=True)
class FitStep:
    """One step of a fit: pyramid level (classic) or regression stage (sdm), iteration (0 = the start)."""

    level: int
    iteration: int
    shape: np.ndarray  # (n_points, 2) image pixels
    b: np.ndarray  # PDM parameters
    n_moved: int  # points that moved more than half a frame pixel


@dataclass(frozen=True)
class FitResult:
    """Outcome of a fitter's ``fit_from_…`` call.

    ``start`` names the start kept (``"points"``: the detector's five points, ``"box"``, ``"eyes"``, ``"shape"``,
    ``"seeds"``: points placed by the user; ``"mirrored "`` prefixed when the fit ran on the mirrored photo).
    ``confidence`` is the model's estimate, learnt on held-out faces, that the fit succeeded (NME ≤ 10 %), and
    ``predicted_nme`` its estimate of the error; both NaN when the model has no confidence model. ``warning`` says
    why the fit is probably wrong, after the other starts were tried; ``alternatives`` are the fits from the other
    starts, best first.
    """

    shape: np.ndarray  # (n_points, 2) image pixels
    quality: np.ndarray  # (n_points,) profile Mahalanobis distance per profile element (lower = better)
    history: tuple[FitStep, ...]  # history[0] is the start
    init_shape: np.ndarray
    detection: FaceDetection | None
    converged: tuple[bool, ...]  # per level (classic) or stage (sdm)
    method: str = "sdm"
    start: str = "shape"
    confidence: float = float("nan")
    predicted_nme: float = float("nan")
    warning: str | None = None
    alternatives: tuple["FitResult", ...] = field(default=(), repr=False)

    @property
    def probably_wrong(self) -> bool:
        """Whether the fitter judged this fit more likely failed than not (and said why in ``warning``)."""
        return self.warning is not None
