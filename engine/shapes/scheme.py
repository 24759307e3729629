"""Landmark schemes: named points, groups, contours, mirror pairs and derivation rules, loaded from JSON data.

The layout check (does a shape's point order agree with the scheme's?) is :mod:`engine.shapes.scheme_layout`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

import resources
from engine.errors import ModelError, SchemeError, reason
from engine.files.fileio import read_text
from engine.shapes.scheme_layout import LAYOUT_TOLERANCE, layout_pairs, layout_problems, side_of, sides_of
from engine.shapes.validation import check_shape

SCHEME_FORMAT = "mien-scheme"
SCHEME_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Contour:
    """An ordered run of landmark indices, open or closed; used for drawing and for profile normals."""

    name: str
    indices: tuple[int, ...]
    closed: bool


@dataclass(frozen=True)
class Derivation:
    """A linear map from another scheme's points to this scheme's: ``target = weights @ source``."""

    source: str
    weights: np.ndarray  # (n_target, n_source)
    derived: tuple[int, ...]  # target indices that are derived (not observed) points


@dataclass(frozen=True, eq=False)
class LandmarkScheme:
    """A landmark layout: names, groups, contours, mirror permutation, normalising and stable points."""

    name: str
    names: tuple[str, ...]
    groups: dict[str, tuple[int, ...]]
    contours: tuple[Contour, ...]
    mirror: tuple[int, ...] | None
    normalisation: tuple[int, int]
    stable: tuple[int, ...]
    derivations: dict[str, Derivation] = field(default_factory=dict)
    description: str = ""
    above: tuple[tuple[int, int], ...] = ()  # layout: (a, b) = point a lies above point b on an upright face

    @property
    def n_points(self) -> int:
        """Number of landmarks in the scheme."""
        return len(self.names)

    def __str__(self) -> str:
        return self.name

    def __repr__(self) -> str:
        return f"LandmarkScheme({self.name!r}, {self.n_points} points)"

    def index(self, name: str) -> int:
        """Index of the landmark called ``name``.

        Parameters
        ----------
        name : str
            Landmark name, e.g. ``"nose_tip"``.

        Returns
        -------
        int
            Its index in :attr:`names`.

        Raises
        ------
        SchemeError
            The scheme has no such landmark.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise SchemeError(f"scheme {self.name!r} has no landmark named {name!r}") from None

    @classmethod
    def from_dict(cls, data: dict) -> "LandmarkScheme":
        """Build and validate a scheme from its JSON dictionary.

        Parameters
        ----------
        data : dict
            Parsed scheme JSON (``format: "mien-scheme"``, ``format_version``, ``names``, ``normalisation``; optionally
            ``groups``, ``contours``, ``mirror``, ``stable``, ``derivations``, ``layout``, ``description``, ``name``).

        Returns
        -------
        LandmarkScheme
            The validated scheme.

        Raises
        ------
        SchemeError
            Wrong format or version, or malformed or inconsistent content (indices out of range, a mirror that is not an
            involution, derivation weights not summing to 1 …).
        """
        if not isinstance(data, dict) or data.get("format") != SCHEME_FORMAT:
            raise SchemeError("not a Mien landmark scheme (missing 'format': 'mien-scheme')")
        if data.get("format_version") != SCHEME_FORMAT_VERSION:
            raise SchemeError(
                f"scheme format version {data.get('format_version')!r} is not supported "
                f"(expected {SCHEME_FORMAT_VERSION})"
            )
        try:
            names = tuple(str(n) for n in data["names"])
            n = len(names)
            if n < 3 or len(set(names)) != n:
                raise SchemeError("a scheme needs at least 3 uniquely named points")

            def idx(seq) -> tuple[int, ...]:
                out = tuple(int(i) for i in seq)
                if any(i < 0 or i >= n for i in out):
                    raise SchemeError(f"index out of range 0..{n - 1} in {list(seq)}")
                return out

            groups = {str(k): idx(v) for k, v in data.get("groups", {}).items()}
            contours = tuple(
                Contour(str(c["name"]), idx(c["indices"]), bool(c.get("closed", False)))
                for c in data.get("contours", [])
            )
            mirror = data.get("mirror")
            if mirror is not None:
                mirror = idx(mirror)
                if len(mirror) != n or sorted(mirror) != list(range(n)):
                    raise SchemeError("'mirror' must be a permutation of all point indices")
                if any(mirror[mirror[i]] != i for i in range(n)):
                    raise SchemeError("'mirror' must be an involution (pairs swap both ways)")
            normalisation = idx(data["normalisation"])
            if len(normalisation) != 2 or normalisation[0] == normalisation[1]:
                raise SchemeError("'normalisation' must name two different points")
            stable = idx(data.get("stable", []))
            above = layout_pairs(data.get("layout", {}), names)
            if mirror is not None:
                for i, j in enumerate(mirror):
                    a, b = side_of(names[i]), side_of(names[j])
                    if i != j and a != 0 and a == b:
                        raise SchemeError(f"mirror pair {names[i]!r} ↔ {names[j]!r}: both on the same side by name")
            derivations = {}
            for source, spec in data.get("derivations", {}).items():
                rules = spec["rules"]
                n_source = int(spec.get("n_source", 1 + max(int(s) for r in rules for s, _ in r["from"])))
                weights = np.zeros((n, n_source))
                seen = set()
                for r in rules:
                    t = idx([r["index"]])[0]
                    seen.add(t)
                    for s, w in r["from"]:
                        if not 0 <= int(s) < n_source:
                            raise SchemeError(f"derivation from {source!r}: source index {s} outside 0..{n_source - 1}")
                        weights[t, int(s)] += float(w)
                if seen != set(range(n)):
                    raise SchemeError(f"derivation from {source!r} does not define every point")
                if not np.allclose(weights.sum(axis=1), 1.0):
                    raise SchemeError(f"derivation weights from {source!r} must sum to 1 per point")
                derivations[str(source)] = Derivation(str(source), weights, idx(spec.get("derived", [])))
        except SchemeError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
            raise SchemeError(f"malformed scheme: {reason(exc)}") from None
        return cls(
            name=str(data.get("name", "unnamed")),
            names=names,
            groups=groups,
            contours=contours,
            mirror=mirror,
            normalisation=(normalisation[0], normalisation[1]),
            stable=stable,
            derivations=derivations,
            description=str(data.get("description", "")),
            above=above,
        )

    def to_dict(self) -> dict:
        """The scheme as its JSON dictionary (inverse of :meth:`from_dict`)."""
        derivations = {}
        for source, d in self.derivations.items():
            rules = [
                {"index": t, "from": [[int(s), float(d.weights[t, s])] for s in np.flatnonzero(d.weights[t])]}
                for t in range(self.n_points)
            ]
            derivations[source] = {"n_source": int(d.weights.shape[1]), "rules": rules, "derived": list(d.derived)}
        return {
            "format": SCHEME_FORMAT,
            "format_version": SCHEME_FORMAT_VERSION,
            "name": self.name,
            "description": self.description,
            "names": list(self.names),
            "groups": {k: list(v) for k, v in self.groups.items()},
            "contours": [{"name": c.name, "indices": list(c.indices), "closed": c.closed} for c in self.contours],
            "mirror": None if self.mirror is None else list(self.mirror),
            "normalisation": list(self.normalisation),
            "stable": list(self.stable),
            "derivations": derivations,
            "layout": {"above": [[self.names[a], self.names[b]] for a, b in self.above]},
        }

    def derive_from(self, shape: np.ndarray, source: str | int) -> tuple[np.ndarray, np.ndarray]:
        """Map a shape of another scheme (by name or point count) into this one; returns (shape, derived mask).

        Parameters
        ----------
        shape : ndarray, shape (n_source, 2)
            Shape in the source scheme, pixel (x, y); NaN marks a missing point.
        source : str or int
            Source scheme name, or its point count.

        Returns
        -------
        shape : ndarray, shape (n_points, 2)
            The shape in this scheme; NaN where a point uses a missing source point.
        derived : ndarray of bool, shape (n_points,)
            True for points the derivation computes rather than observes.

        Raises
        ------
        SchemeError
            No derivation from ``source``.
        ShapeError
            ``shape`` has the wrong point count or infinite coordinates.
        """
        d = self._derivation(source)
        shape = check_shape(shape, d.weights.shape[1], allow_nan=True)
        out = d.weights @ np.nan_to_num(shape, nan=0.0)
        # A target point is missing if any source point it uses is missing.
        missing = (np.abs(d.weights) > 0) @ np.isnan(shape[:, 0]).astype(float) > 0
        out[missing] = np.nan
        mask = np.zeros(self.n_points, dtype=bool)
        mask[list(d.derived)] = True
        return out, mask

    def _derivation(self, source: str | int) -> Derivation:
        if isinstance(source, str):
            if source in self.derivations:
                return self.derivations[source]
        else:
            for d in self.derivations.values():
                if d.weights.shape[1] == source:
                    return d
        raise SchemeError(f"scheme {self.name!r} has no derivation from {source!r}")

    def can_derive_from(self, n_points: int) -> bool:
        """Whether shapes with ``n_points`` points can be mapped into this scheme.

        Parameters
        ----------
        n_points : int
            Point count of the other scheme.

        Returns
        -------
        bool
            True if a derivation takes shapes of that count.
        """
        return any(d.weights.shape[1] == n_points for d in self.derivations.values())

    def coerce(self, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``shape`` in this scheme (deriving from another scheme by point count) and its derived mask.

        Parameters
        ----------
        shape : ndarray, shape (n, 2)
            Shape of this scheme or of one it derives from (told apart by point count); NaN marks a missing point.

        Returns
        -------
        shape : ndarray, shape (n_points, 2)
            The shape in this scheme.
        derived : ndarray of bool, shape (n_points,)
            True for derived points (all False for a shape already in this scheme).

        Raises
        ------
        SchemeError
            No derivation takes that point count.
        """
        shape = np.asarray(shape, dtype=float)
        if shape.ndim == 2 and shape.shape[0] == self.n_points:
            return check_shape(shape, self.n_points, allow_nan=True), np.zeros(self.n_points, bool)
        if shape.ndim == 2 and self.can_derive_from(shape.shape[0]):
            return self.derive_from(shape, shape.shape[0])
        n = shape.shape[0] if shape.ndim == 2 else shape.shape
        known = [self.n_points] + [d.weights.shape[1] for d in self.derivations.values()]
        raise SchemeError(f"shape has {n} points; scheme {self.name!r} takes {' or '.join(map(str, known))}")

    def complete_shape(self, shape: np.ndarray, what: str = "shape") -> np.ndarray:
        """``shape`` as a complete ``(n_points, 2)`` array of this scheme, derived from another scheme's point count
        if need be (iBUG-68 → face78), or mapped from the bundled scheme of that count through a scheme both share
        (:meth:`shape_from`: a face78 ASM fit → face22); :class:`ShapeError` if it is malformed or has missing
        points. For arrays the program made (fits, results); files are read by name and layout
        (:func:`engine.shapes.shapes_io.load_shape`).

        Parameters
        ----------
        shape : ndarray, shape (n, 2)
            Shape of this scheme, of one it derives from, or of a bundled scheme it shares one with; pixel (x, y).
        what : str, default "shape"
            What the shape is, for the message.

        Returns
        -------
        ndarray of float64, shape (n_points, 2)
            The complete shape in this scheme.

        Raises
        ------
        ShapeError
            Malformed, with NaN (missing) points, or a point count that maps into no shape of this scheme.
        """
        arr = check_shape(shape, allow_nan=True, what=what)
        if len(arr) != self.n_points:
            if self.can_derive_from(len(arr)):
                arr = self.coerce(arr)[0]
            else:
                other = [n for n in bundled_schemes() if n != self.name and _load_bundled(n).n_points == len(arr)]
                if len(other) == 1:
                    try:
                        arr = self.shape_from(arr, _load_bundled(other[0]))[0]
                    except SchemeError:
                        pass
        return check_shape(arr, self.n_points, what=what)

    def shape_from(self, shape: np.ndarray, other: "LandmarkScheme") -> tuple[np.ndarray, np.ndarray]:
        """A shape of scheme ``other`` in this scheme: as it is (the same scheme), derived (this scheme derives
        from ``other``), or through a scheme both share (``other`` projected onto a scheme it derives from, e.g.
        face78 → iBUG-68, then derived: how a face78 ASM fit feeds a 22-point model). Returns (shape, derived).

        Parameters
        ----------
        shape : ndarray, shape (other.n_points, 2)
            Shape of scheme ``other``; NaN marks a missing point.
        other : LandmarkScheme
            The scheme ``shape`` is in.

        Returns
        -------
        shape : ndarray, shape (n_points, 2)
            The shape in this scheme.
        derived : ndarray of bool, shape (n_points,)
            True for derived points.

        Raises
        ------
        SchemeError
            Naming both schemes, when no such path exists.
        """
        if other.name == self.name and other.n_points == self.n_points:
            return check_shape(shape, self.n_points, allow_nan=True), np.zeros(self.n_points, bool)
        if other.name in self.derivations:
            return self.derive_from(shape, other.name)
        for via in other.derivations:
            if via in self.derivations or via == self.name:
                mid = other.project_to(shape, via)
                out = (check_shape(mid, self.n_points, allow_nan=True), np.zeros(self.n_points, bool)) \
                    if via == self.name else self.derive_from(mid, via)
                if np.isnan(out[0]).any() and not np.isnan(np.asarray(shape, float)).any():
                    raise SchemeError(f"{other.name!r} shapes lack points scheme {self.name!r} needs "
                                      f"(through {via!r})")
                return out
        raise SchemeError(f"cannot map {other.name!r} shapes into scheme {self.name!r}: it derives from "
                          f"{' or '.join(map(repr, self.derivations)) or 'no other scheme'}, not from {other.name!r} "
                          f"or a scheme {other.name!r} derives from")

    def project_to(self, shape: np.ndarray, source: str) -> np.ndarray:
        """Export a shape of this scheme to ``source``'s points (e.g. face78 → ibug68 drops 68–77).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Shape of this scheme; NaN allowed.
        source : str or int
            Name (or point count) of a scheme this one derives from.

        Returns
        -------
        ndarray, shape (n_source, 2)
            The source points this scheme copies one-to-one; NaN for source points it only blends.

        Raises
        ------
        SchemeError
            No derivation from ``source``.
        """
        d = self._derivation(source)
        shape = check_shape(shape, self.n_points, allow_nan=True)
        out = np.full((d.weights.shape[1], 2), np.nan)
        src = np.abs(d.weights).argmax(axis=1)  # a point copied from one source point has one weight, 1
        copied = ((d.weights != 0).sum(axis=1) == 1) & np.isclose(d.weights[np.arange(self.n_points), src], 1.0)
        out[src[copied]] = shape[copied]
        return out

    def mirror_shape(self, shape: np.ndarray, width: float) -> np.ndarray:
        """The shape of the horizontally flipped image (x → width − 1 − x, left/right labels swapped).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Shape, pixel (x, y); NaN allowed.
        width : float
            Image width in pixels.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The mirrored shape, points reordered by :attr:`mirror`.

        Raises
        ------
        SchemeError
            The scheme defines no mirror pairs.
        """
        if self.mirror is None:
            raise SchemeError(f"scheme {self.name!r} defines no mirror pairs")
        shape = check_shape(shape, self.n_points, allow_nan=True)
        flipped = shape.copy()
        flipped[:, 0] = width - 1 - flipped[:, 0]
        return flipped[list(self.mirror)]

    @property
    def sides(self) -> np.ndarray:
        """Per point the side its name gives: −1 the subject's right (``right_…``), +1 the left, 0 neither."""
        return sides_of(self.names)

    def layout_problems(self, shape: np.ndarray, tolerance: float = LAYOUT_TOLERANCE) -> list[str]:
        """Where ``shape`` contradicts the scheme's layout, one sentence each (empty: consistent).

        The face's own axes come from the shape: *across* is the mean vector from each mirror pair's right point
        to its left point (a subject's right eye is on the image's left in an ordinary photo), *down* is across
        turned by 90° (image y points down). Then every mirror pair must lie across in its named order and every
        ``above`` pair (scheme JSON ``layout.above``) down in its order, each within ``tolerance`` × the distance
        of the normalisation points. A face rotated in the image plane passes; a file in another point order, or
        mirrored, does not. Missing (NaN) points are not checked.

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Shape, pixel (x, y); NaN allowed.
        tolerance : float, default LAYOUT_TOLERANCE (0.05)
            Allowed violation, as a fraction of the normalisation points' distance.

        Returns
        -------
        list of str
            One sentence per violated relation; empty if consistent (or if a normalisation point is missing).

        Raises
        ------
        ShapeError
            ``shape`` has the wrong point count or infinite coordinates.
        """
        shape = check_shape(shape, self.n_points, allow_nan=True)
        return layout_problems(shape, self.names, self.mirror, self.normalisation, self.above, tolerance)

    def check_layout(self, shape: np.ndarray, what: str = "") -> np.ndarray:
        """``shape`` if it agrees with the scheme's layout (:meth:`layout_problems`), else :class:`SchemeError`
        naming the points (at most five) and suggesting the likely cause (``what`` qualifies the message).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Shape, pixel (x, y).
        what : str, default ""
            Qualifies the message (e.g. a file name).

        Returns
        -------
        ndarray
            ``shape`` unchanged.

        Raises
        ------
        SchemeError
            The layout is contradicted.
        """
        problems = self.layout_problems(shape)
        if problems:
            more = f" and {len(problems) - 5} more" if len(problems) > 5 else ""
            raise SchemeError(
                f"points out of place for scheme {self.name!r}{' ' + what if what else ''}: "
                f"{'; '.join(problems[:5])}{more} (another point order, left and right swapped, or a mirrored photo?)")
        return shape

    def edges(self) -> list[tuple[int, int]]:
        """The contours' segments as point index pairs (a closed contour of 3+ points also joins last to first)."""
        out = []
        for c in self.contours:
            idx = list(c.indices)
            out += list(zip(idx, idx[1:]))
            if c.closed and len(idx) > 2:
                out.append((idx[-1], idx[0]))
        return out

    def contour_of(self) -> list[tuple[Contour, int] | None]:
        """For each point, the first contour holding it and its position there (None for free points)."""
        out: list[tuple[Contour, int] | None] = [None] * self.n_points
        for c in self.contours:
            if len(c.indices) < 2:
                continue
            for k, i in enumerate(c.indices):
                if out[i] is None:
                    out[i] = (c, k)
        return out

    def normals(self, shape: np.ndarray) -> np.ndarray:
        """Unit normals per point from the scheme's contours; points on no contour get (0, 1) (vertical).

        Parameters
        ----------
        shape : ndarray, shape (n_points, 2)
            Finite shape, pixel (x, y).

        Returns
        -------
        ndarray, shape (n_points, 2)
            Unit normals (perpendicular to the chord between each point's contour neighbours).

        Raises
        ------
        ShapeError
            Wrong point count, NaN or inf.
        """
        shape = check_shape(shape, self.n_points)
        prev_idx, next_idx, on = _neighbour_table(self)
        tangent = shape[next_idx] - shape[prev_idx]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        length = np.linalg.norm(normal, axis=1)
        ok = on & (length > 1e-9)
        out = np.tile([0.0, 1.0], (self.n_points, 1))
        out[ok] = normal[ok] / length[ok, None]
        return out


@lru_cache(maxsize=32)
def _neighbour_table(scheme: LandmarkScheme) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Previous and next contour neighbour of each point, and whether it lies on a contour."""
    n = scheme.n_points
    prev_idx = np.arange(n)
    next_idx = np.arange(n)
    on = np.zeros(n, dtype=bool)
    for i, entry in enumerate(scheme.contour_of()):
        if entry is None:
            continue
        c, k = entry
        m = len(c.indices)
        if c.closed:
            prev_idx[i], next_idx[i] = c.indices[(k - 1) % m], c.indices[(k + 1) % m]
        else:
            prev_idx[i], next_idx[i] = c.indices[max(k - 1, 0)], c.indices[min(k + 1, m - 1)]
        on[i] = True
    return prev_idx, next_idx, on


def scheme_path(name: str) -> Path:
    """Path of a bundled scheme's JSON file.

    Parameters
    ----------
    name : str
        Bundled scheme name, e.g. ``"face78"``.

    Returns
    -------
    Path
        ``resources/schemes/<name>.json`` (which may not exist).
    """
    return resources.path("schemes", f"{name}.json")


@lru_cache(maxsize=None)
def _load_bundled(name: str) -> LandmarkScheme:
    return load_scheme_file(scheme_path(name))


def load_scheme(name_or_path: "str | Path | LandmarkScheme") -> LandmarkScheme:
    """Load a bundled scheme by name (``face78``, ``ibug68``, ``face22``) or a scheme JSON file by path (a scheme
    itself is returned as it is, so callers may pass what a model carries).

    Parameters
    ----------
    name_or_path : str, Path or LandmarkScheme
        A bundled scheme's name, a scheme JSON file, or a scheme.

    Returns
    -------
    LandmarkScheme
        The scheme (bundled ones are cached).

    Raises
    ------
    SchemeError
        Unknown name, or an unreadable or malformed file.
    """
    if isinstance(name_or_path, LandmarkScheme):
        return name_or_path
    p = Path(name_or_path)
    if p.suffix == ".json" or p.exists():
        return load_scheme_file(p)
    if not scheme_path(str(name_or_path)).exists():
        raise SchemeError(f"unknown landmark scheme {str(name_or_path)!r} (bundled: {', '.join(bundled_schemes())})")
    return _load_bundled(str(name_or_path))


def load_scheme_file(path: Path) -> LandmarkScheme:
    """Load a scheme JSON file.

    Parameters
    ----------
    path : Path
        Scheme JSON file.

    Returns
    -------
    LandmarkScheme
        The scheme.

    Raises
    ------
    SchemeError
        Unreadable, not JSON, or malformed.
    """
    text = read_text(path, what="scheme", error=SchemeError)  # a regular file of a sane size, UTF-8
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise SchemeError(f"{path}: not a readable scheme JSON file ({exc})") from None
    return LandmarkScheme.from_dict(data)


def bundled_schemes() -> list[str]:
    """Names of the schemes shipped in ``resources/schemes``."""
    return sorted(p.stem for p in resources.path("schemes").glob("*.json"))


def require_scheme(meta: dict, path, n_points: int) -> LandmarkScheme:
    """The bundled scheme a model's metadata names, checked to have the model's point count.

    Parameters
    ----------
    meta : dict
        A model's metadata record.
    path : str or Path
        Model file, for error messages.
    n_points : int
        The model's landmark count.

    Returns
    -------
    LandmarkScheme
        The bundled scheme named by ``meta["scheme"]``.

    Raises
    ------
    ModelError
        Unknown or unusable scheme, or one with a different point count.
    """
    try:
        scheme = load_scheme(str(meta.get("scheme")))
    except SchemeError as exc:
        raise ModelError(f"{path}: model names an unusable landmark scheme ({exc})") from None
    if scheme.n_points != n_points:
        raise ModelError(f"{path}: scheme {scheme.name!r} has {scheme.n_points} points, the model {n_points}")
    return scheme
