"""Input validation in one place: shapes, strengths, expression ids."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from engine.files.atomic import check_replaceable
from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, MAX_STRENGTH, SYNTHESIS_MODES
from engine.errors import MienError, ShapeError


def check_shape(shape, n_points: int | None = None, *, allow_nan: bool = False, what: str = "shape") -> np.ndarray:
    """Return ``shape`` as a float64 ``(n_points, 2)`` array or raise :class:`ShapeError` saying what is wrong.

    Parameters
    ----------
    shape : array_like, shape (n_points, 2)
        Landmarks, pixel (x, y).
    n_points : int, optional
        Required point count; None accepts any (at least one).
    allow_nan : bool, default False
        Accept NaN coordinates (missing points); infinities are always refused.
    what : str, default "shape"
        What the shape is, for the message.

    Returns
    -------
    ndarray of float64, shape (n_points, 2)
        A copy of ``shape``.

    Raises
    ------
    ShapeError
        Not numeric, not ``(n, 2)``, empty, the wrong point count, inf, or NaN unless allowed.
    """
    try:
        arr = np.array(shape, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"{what} is not a numeric array") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ShapeError(f"{what} must be an (n_points, 2) array of (x, y), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ShapeError(f"{what} has no points")
    if n_points is not None and arr.shape[0] != n_points:
        raise ShapeError(f"{what} has {arr.shape[0]} points, expected {n_points}")
    if np.isinf(arr).any():
        raise ShapeError(f"{what} contains infinite coordinates")
    if not allow_nan and np.isnan(arr).any():
        bad = np.flatnonzero(np.isnan(arr).any(axis=1))
        raise ShapeError(f"{what} has NaN (missing) coordinates at points {bad[:10].tolist()}")
    return arr


def check_nondegenerate(shape: np.ndarray, what: str = "shape") -> np.ndarray:
    """Raise :class:`ShapeError` if the points are (nearly) all equal or all collinear.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Landmarks.
    what : str, default "shape"
        What the shape is, for the message.

    Returns
    -------
    ndarray
        ``shape`` unchanged.

    Raises
    ------
    ShapeError
        Fewer than three points, or all points coincide or lie on one line.
    """
    if len(shape) < 3:
        raise ShapeError(f"{what} is degenerate: {len(shape)} points span no area")
    centred = shape - shape.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[0] < 1e-9:
        raise ShapeError(f"{what} is degenerate: all points coincide")
    if s[1] < 1e-6 * s[0]:
        raise ShapeError(f"{what} is degenerate: all points are collinear")
    return shape


def check_in_image(shape: np.ndarray, image_shape: tuple[int, ...], what: str = "shape") -> np.ndarray:
    """Raise :class:`ShapeError` if points lie farther outside the image than the image's own size (wrong photo).

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        Landmarks, pixel (x, y).
    image_shape : tuple of int
        The image's ``(height, width, ...)``.
    what : str, default "shape"
        What the shape is, for the message.

    Returns
    -------
    ndarray
        ``shape`` unchanged.

    Raises
    ------
    ShapeError
        A point lies more than ``max(height, width)`` outside the image.
    """
    h, w = image_shape[:2]
    margin = max(h, w)
    if (shape < -margin).any() or (shape[:, 0] > w + margin).any() or (shape[:, 1] > h + margin).any():
        raise ShapeError(f"{what} lies far outside the {w}×{h} image; are the landmarks for this photo?")
    return shape


def check_output_path(path, what: str = "output") -> Path:
    """Raise :class:`MienError` now, before any work, if ``path`` cannot be written (a folder, or under a file).

    Parameters
    ----------
    path : str or Path
        File to be written.
    what : str, default "output"
        What the file is, for the message.

    Returns
    -------
    Path
        ``path`` as a :class:`~pathlib.Path`.

    Raises
    ------
    MienError
        ``path`` is a folder, an existing read-only file, under a file, or in a folder that is not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise MienError(f"{path}: {what} path is a folder")
    check_replaceable(path)
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise MienError(f"{path}: {what} path lies under {parent}, which is a file")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise MienError(f"{path}: {what} folder {parent} is not writable")
            break
    return path


def check_limit(limit: int | None, what: str = "--limit") -> int | None:
    """A positive item count (or None for all) or :class:`MienError` (0 or a negative count selects nothing).

    Parameters
    ----------
    limit : int or None
        Item count; None means all.
    what : str, default "--limit"
        Option name, for the message.

    Returns
    -------
    int or None
        ``limit`` unchanged.

    Raises
    ------
    MienError
        ``limit`` is below 1.
    """
    if limit is not None and limit < 1:
        raise MienError(f"{what} {limit}: expected a positive number of items")
    return limit


def check_expression(expression: str) -> str:
    """Return a valid expression id or raise :class:`MienError` listing the valid ones.

    Parameters
    ----------
    expression : str
        Expression id, e.g. ``"neutral"`` or ``"happy-extreme"``.

    Returns
    -------
    str
        ``expression`` unchanged.

    Raises
    ------
    MienError
        Not one of the 13 expression ids.
    """
    return _check_choice(expression, EXPRESSIONS, "expression")


def check_strength(strength: float, *, what: str = "strength") -> float:
    """Return a finite strength in [0, MAX_STRENGTH] or raise :class:`MienError`.

    Parameters
    ----------
    strength : float
        Strength to check (anything ``float()`` accepts).
    what : str, default "strength"
        What the value is, for the message.

    Returns
    -------
    float
        The strength as a float.

    Raises
    ------
    MienError
        Not a number, not finite, or outside 0 … ``MAX_STRENGTH`` (1.5).
    """
    try:
        s = float(strength)
    except (TypeError, ValueError):
        raise MienError(f"{what} {strength!r} is not a number") from None
    if not np.isfinite(s) or s < 0 or s > MAX_STRENGTH:
        raise MienError(f"{what} {strength!r} is outside 0 … {MAX_STRENGTH}")
    return s


def check_targets(targets: Mapping[str, float]) -> dict[str, float]:
    """Validate a ``{base expression: strength}`` blend and return it as a plain dict (empty = neutral).

    Parameters
    ----------
    targets : mapping of str to float
        Base expression (``"happy"``, ``"sad"``, …) to strength.

    Returns
    -------
    dict of str to float
        The checked blend.

    Raises
    ------
    MienError
        Not a mapping, an unknown base expression or a strength out of range.
    """
    if not isinstance(targets, Mapping):
        raise MienError("targets must map base expressions (e.g. 'happy') to strengths")
    out = {}
    for name, s in targets.items():
        out[_check_choice(name, BASE_EXPRESSIONS, "base expression")] = check_strength(s, what=f"strength of {name}")
    return out


def check_mode(mode: str) -> str:
    """Return a valid synthesis mode (``transfer``, ``paper``) or raise :class:`MienError` listing them.

    Parameters
    ----------
    mode : str
        Synthesis mode name.

    Returns
    -------
    str
        ``mode`` unchanged.

    Raises
    ------
    MienError
        Not one of ``SYNTHESIS_MODES``.
    """
    return _check_choice(mode, SYNTHESIS_MODES, "synthesis mode")


def _check_choice(value, choices: tuple[str, ...], what: str):
    if value not in choices:
        raise MienError(f"unknown {what} {value!r}; expected one of: {', '.join(choices)}")
    return value
