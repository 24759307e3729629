"""Head yaw taken out of a face's landmarks before its expression is read from them.

A head turned left or right moves every point sideways by an amount that grows with its depth (the nose tip most,
the ear-side jaw least) and foreshortens the far half of the face: to the shape recogniser, trained on CK+'s frontal
faces, a turned head looks like a mouth pulled to one side. The yaw model is learnt from real, mostly unposed faces
(helen-train's 870 manual 68-point shapes, completed to face78): each shape is moved by a similarity on the stable
points (nose bridge, eye corners) onto their mean (its outer eye corners level, one unit apart), the yaw is indicated by how far the nose tip lies beside the
middle of the outer eye corners (in eye-corner distances, ``u``), and every coordinate's dependence on ``u`` and
``u²`` (``β``, ``γ``, least squares: the sideways shift of depth, and the foreshortening of either turn) is the
displacement a turn brings. Frontalising is ``x - u β - u² γ`` in that frame, mapped back into the photo: a frontal
face (``u = 0``) is left as it is. Measured on helen-train's 870 faces (no labels needed): in the quarter turned most
(``|u|`` ≥ 0.13) the shape recogniser read 49 % as neutral or happy before, 64 % after, against 72 % in the most
frontal quarter (``u`` linear only: 49 %); on its 143 faces labelled by eye, shape-only happy 67 → 68 %, neutral 78
→ 81 %. Roll and scale need nothing here (the recogniser's model frame is similarity-aligned).

The model is a Mien model file (``resources/models/yaw-face78.npz``, kind ``"yaw"``), rebuilt by :func:`fit_yaw`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from engine.errors import ModelError

KIND = "yaw"
SCHEME = "face78"
#: Indices (iBUG / face78) of the nose tip and the outer eye corners that indicate the yaw.
NOSE_TIP, OUTER_EYE = 30, (36, 45)


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares similarity ``x ↦ R x + t`` taking points ``src`` to ``dst``.

    Parameters
    ----------
    src, dst : ndarray, shape (n, 2)
        Corresponding points.

    Returns
    -------
    tuple of (ndarray (2, 2), ndarray (2,))
        ``R`` (rotation times scale) and ``t``.
    """
    ms, md = src.mean(0), dst.mean(0)
    s, d = src - ms, dst - md
    n = max(float((s ** 2).sum()), 1e-12)
    a = float((s * d).sum()) / n
    b = float((s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]).sum()) / n
    r = np.array([[a, -b], [b, a]])
    return r, md - r @ ms


def yaw_indicator(x: np.ndarray) -> float:
    """How far the nose tip lies beside the middle of the outer eye corners, in eye-corner distances.

    Parameters
    ----------
    x : ndarray, shape (n ≥ 46, 2)
        Landmarks in the iBUG layout (first 68).

    Returns
    -------
    float
        Positive when the nose tip lies towards the image's right.
    """
    a, b = x[OUTER_EYE[0]], x[OUTER_EYE[1]]
    return float((x[NOSE_TIP, 0] - (a[0] + b[0]) / 2.0) / max(float(np.linalg.norm(b - a)), 1e-9))


@dataclass(frozen=True)
class YawModel:
    """The mean frame ``mean`` (n, 2) and the displacements ``beta``, ``gamma`` (n, 2) per ``u`` and ``u²``.

    Attributes
    ----------
    mean : ndarray, shape (n, 2)
        Mean of the similarity-aligned shapes.
    beta : ndarray, shape (n, 2)
        Displacement of each point per unit of :func:`yaw_indicator` ``u``, in the mean's frame.
    gamma : ndarray, shape (n, 2)
        Displacement of each point per unit of ``u²``.
    stable : tuple of int
        The points the similarity is fitted on.
    """

    mean: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    stable: tuple[int, ...]

    def frontalise(self, shape: np.ndarray) -> np.ndarray:
        """``shape`` with the displacement its yaw brings taken out (image frame, same points).

        Parameters
        ----------
        shape : ndarray, shape (n, 2)
            Complete shape in this model's scheme, pixel (x, y).

        Returns
        -------
        ndarray, shape (n, 2)
            The frontalised shape, pixel (x, y).
        """
        s = np.asarray(shape, float)
        if s.shape != self.mean.shape:
            raise ValueError(f"expected a {self.mean.shape} shape, got {s.shape}")
        idx = list(self.stable)
        r, t = similarity(s[idx], self.mean[idx])
        x = s @ r.T + t
        u = yaw_indicator(x)
        x = x - u * self.beta - u * u * self.gamma
        return (x - t) @ np.linalg.inv(r).T

    def save(self, path: str | Path) -> None:
        """Write the model (atomic; a Mien model of kind ``"yaw"``).

        Parameters
        ----------
        path : str or Path
            Target ``.npz``.
        """
        from engine.files.model_io import save_model

        save_model(path, KIND, {"scheme": SCHEME, "stable": list(self.stable)},
                   {"mean": self.mean, "beta": self.beta, "gamma": self.gamma})

    @classmethod
    def load(cls, path: str | Path) -> "YawModel":
        """Read a model written by :meth:`save`.

        Parameters
        ----------
        path : str or Path
            The ``.npz``.

        Returns
        -------
        YawModel
            The model.

        Raises
        ------
        ModelError
            A missing, foreign or malformed file.
        """
        from engine.files.model_io import load_model

        meta, arrays = load_model(path, KIND, scheme=SCHEME, members=("mean", "beta", "gamma"))
        mean, beta, gamma = (np.asarray(arrays.get(k, np.zeros(0)), float) for k in ("mean", "beta", "gamma"))
        stable = tuple(int(i) for i in meta.get("stable", ()))
        if mean.ndim != 2 or mean.shape[1] != 2 or beta.shape != mean.shape or gamma.shape != mean.shape \
                or len(stable) < 2 or not all(0 <= i < len(mean) for i in stable) \
                or not all(np.isfinite(a).all() for a in (mean, beta, gamma)):
            raise ModelError(f"{path}: not a valid yaw model")
        return cls(mean, beta, gamma, stable)


def _upright(x: np.ndarray) -> np.ndarray:
    """``x`` turned and scaled so its outer eye corners lie level, one unit apart, about the origin (the frame the
    yaw indicator is read in must not be tilted, or roll would pass for yaw)."""
    a, b = x[OUTER_EYE[0]], x[OUTER_EYE[1]]
    v = b - a
    n = float(np.hypot(*v))
    c, s = v / n ** 2
    r = np.array([[c, s], [-s, c]])  # turns v onto (1, 0), divides by |v|
    return (x - (a + b) / 2.0) @ r.T


def fit_yaw(shapes) -> YawModel:
    """Learn the yaw model from complete face78 shapes of real faces (image frame).

    Parameters
    ----------
    shapes : sequence of ndarray, each (78, 2)
        Shapes (e.g. helen-train's, completed from 68 points).

    Returns
    -------
    YawModel
        Mean frame and displacements per ``u`` and ``u²``.
    """
    from engine.shapes.scheme import load_scheme

    stable = tuple(load_scheme(SCHEME).stable)
    idx = list(stable)
    x = np.array(shapes, float)
    ref = _upright(x[0])
    for _ in range(4):  # generalised Procrustes on the stable points (similarity), a few rounds suffice
        aligned = np.array([s @ r.T + t for s in x for r, t in [similarity(s[idx], ref[idx])]])
        ref = _upright(aligned.mean(0))
    aligned = np.array([s @ r.T + t for s in x for r, t in [similarity(s[idx], ref[idx])]])
    u = np.array([yaw_indicator(a) for a in aligned])
    d = (aligned - ref).reshape(len(x), -1)
    design = np.column_stack([u, u * u, np.ones_like(u)])
    coef, *_ = np.linalg.lstsq(design, d, rcond=None)
    return YawModel(ref, coef[0].reshape(-1, 2), coef[1].reshape(-1, 2), stable)


@lru_cache(maxsize=1)
def bundled_yaw() -> YawModel:
    """The bundled yaw model (``resources/models/yaw-face78.npz``, learnt on helen-train; loaded once).

    Returns
    -------
    YawModel
        The model.

    Raises
    ------
    ModelError
        The file is missing or unreadable.
    """
    import resources

    return YawModel.load(resources.path("models", "yaw-face78.npz"))


def fit_yaw_folder(folder: str | Path) -> YawModel:
    """:func:`fit_yaw` on every ``.pts`` file of a folder (68 or 78 points; 68 are completed to face78).

    Parameters
    ----------
    folder : str or Path
        E.g. ``../shared/data/faces/helen-train``.

    Returns
    -------
    YawModel
        The model (rebuild the bundled one with ``fit_yaw_folder(...).save("resources/models/yaw-face78.npz")``).
    """
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import read_landmarks

    scheme = load_scheme(SCHEME)
    return fit_yaw([scheme.complete_shape(read_landmarks(p), str(p)) for p in sorted(Path(folder).glob("*.pts"))])
