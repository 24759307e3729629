"""An expression model's learnt skin detail: each expression's mean ratio image (Liu, Shan & Zhang 2001) in the
model's frame — a raster on which the model's mean shape lies at a fixed size — learnt by ``mien train-expressions``
from a dataset with photos (:func:`engine.warping.learnt_detail.learn_skin_ratios`), carried in the model file as an
optional block (``skin_ratio`` arrays and a ``skin_ratio`` record with its own format version). A model without it
reads and synthesises exactly as before (its folds come from the warp's strain, :mod:`engine.warping.skin_detail`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.errors import ModelError

#: Version of the ``skin_ratio`` block a model file carries (read: this one; absent: no learnt detail).
SKIN_RATIO_VERSION = 1
#: The ratios' range (as :data:`engine.warping.ratio_image.RATIO_RANGE` clips each person's ratio).
RATIO_LIMITS = (0.5, 2.0)


@dataclass(frozen=True, eq=False)
class SkinRatios:
    """Mean expression ratio images in the model's frame.

    ``ratios[k]`` is expression ``expressions[k]``'s mean ratio (1 where nothing changes) over a raster whose
    landmarks are ``shape`` (the model's mean shape at the raster's scale, pixels); ``people[k]`` people gave it.
    """

    expressions: tuple[str, ...]
    ratios: np.ndarray  # (k, H, W) float32
    shape: np.ndarray  # (n_points, 2) raster pixels
    people: tuple[int, ...]

    def ratio(self, expression: str) -> np.ndarray | None:
        """The mean ratio of ``expression``, or None where none was learnt.

        Parameters
        ----------
        expression : str
            An expression id.

        Returns
        -------
        ndarray of float32, shape (H, W), or None
            The ratio over the raster (1 where nothing changes).
        """
        if expression not in self.expressions:
            return None
        return self.ratios[self.expressions.index(expression)]

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The block as it is saved: its JSON record and its arrays.

        Returns
        -------
        tuple of (dict, dict of str to ndarray)
            ``{"version", "expressions", "people"}`` and ``{"skin_ratio", "skin_ratio_shape"}``.
        """
        record = {"version": SKIN_RATIO_VERSION, "expressions": list(self.expressions), "people": list(self.people)}
        return record, {"skin_ratio": self.ratios.astype(np.float32), "skin_ratio_shape": self.shape.astype(float)}

    @classmethod
    def from_record(cls, meta: dict, arrays: dict, path, n_points: int, known: tuple[str, ...]) -> "SkinRatios | None":
        """Read the block back from a model file's metadata and arrays; None when the model has none.

        Parameters
        ----------
        meta : dict
            The model's metadata (its ``skin_ratio`` record, if any).
        arrays : dict of str to ndarray
            The model's arrays.
        path : str or Path
            The file (named in errors).
        n_points : int
            The model's points.
        known : tuple of str
            The expressions the model knows.

        Returns
        -------
        SkinRatios or None
            The block; None for a model saved without one.

        Raises
        ------
        ModelError
            A block of another version, or one whose arrays are missing, misshapen or out of range.
        """
        record = meta.get("skin_ratio")
        if record is None and "skin_ratio" not in arrays and "skin_ratio_shape" not in arrays:
            return None
        if not isinstance(record, dict) or record.get("version") != SKIN_RATIO_VERSION:
            version = record.get("version") if isinstance(record, dict) else None
            raise ModelError(f"{path}: learnt skin detail of format version {version!r}; this Mien reads version "
                             f"{SKIN_RATIO_VERSION} (retrain with `mien train-expressions`)")
        try:
            expressions = tuple(str(e) for e in record["expressions"])
            people = tuple(int(p) for p in record["people"])
            ratios = np.asarray(arrays["skin_ratio"])
            shape = np.asarray(arrays["skin_ratio_shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: malformed learnt skin detail (missing {exc})") from None
        bad = None
        if ratios.ndim != 3 or ratios.shape[0] != len(expressions) or ratios.dtype.kind != "f":
            bad = f"ratios of shape {ratios.shape} for {len(expressions)} expressions"
        elif shape.shape != (n_points, 2) or not np.isfinite(shape).all():
            bad = f"raster landmarks of shape {shape.shape}, the model has {n_points} points"
        elif len(people) != len(expressions) or min(people, default=1) < 1:
            bad = "people per expression"
        elif len(set(expressions)) != len(expressions) or not set(expressions) <= set(known) - {"neutral"}:
            bad = f"expressions {list(expressions)} the model does not know"
        elif not np.isfinite(ratios).all() or ratios.min(initial=1) < RATIO_LIMITS[0] or \
                ratios.max(initial=1) > RATIO_LIMITS[1]:
            bad = "ratios outside 0.5 … 2"
        if bad:
            raise ModelError(f"{path}: corrupt learnt skin detail ({bad})")
        return cls(expressions, ratios.astype(np.float32), shape.astype(float), people)
