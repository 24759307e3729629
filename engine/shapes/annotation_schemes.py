"""Face records into a landmark scheme: points placed by name, number or count (deriving where the scheme derives
from the file's), checked against the layout; and the scheme a labelling goes out in."""

from __future__ import annotations

import re

import numpy as np

from engine.errors import SchemeError, ShapeError
from engine.shapes.annotation_reading import FaceRecord
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme
from engine.shapes.validation import check_nondegenerate, check_shape



def numeric_names(names: tuple[str, ...]) -> np.ndarray | None:
    """Point numbers from names like ``00`` … ``67`` or ``1`` … ``68`` (0-based if a ``0`` is among them).

    Parameters
    ----------
    names : tuple of str
        A file's point names.

    Returns
    -------
    ndarray of int or None
        0-based point numbers, or None when the names are not all numbers.
    """
    if not names or not all(re.fullmatch(r"\d{1,6}", n.strip()) for n in names):
        return None
    nums = np.array([int(n) for n in names])
    return nums if nums.min() == 0 else nums - 1


def to_scheme(record: FaceRecord, scheme: LandmarkScheme, *,
              allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``record``'s points in ``scheme``: (shape (n, 2), derived mask (n,)).

    By name when the file names its points with the scheme's names (missing names are missing points), or with
    those of a bundled scheme ``scheme`` derives from (placed there, then derived); by number when the names are
    point numbers; else by point count (:meth:`LandmarkScheme.coerce`). Names the scheme does not know are refused,
    naming them. The result must agree with the scheme's layout; a complete shape (``allow_missing=False``) must
    have every point and span an area.

    Parameters
    ----------
    record : FaceRecord
        A face as read from a file.
    scheme : LandmarkScheme
        The scheme to bring it into.
    allow_missing : bool, default False
        Accept missing (NaN) points; otherwise the shape must be complete and span an area.

    Returns
    -------
    shape : ndarray, shape (scheme.n_points, 2)
        Pixel (x, y); NaN for missing points.
    derived : ndarray of bool, shape (scheme.n_points,)
        True for points derived rather than read.

    Raises
    ------
    SchemeError, ShapeError
        Saying which points or names are wrong, prefixed by the record's source.
    """
    try:
        pts = scheme_order(record, scheme)
        other = bundled_of_count(len(pts), scheme)
        if other is not None:  # e.g. 78 face78 points into iBUG-68 or face22: through the scheme both share
            other.check_layout(pts, f"(read as {other.name})")
            shape, derived = scheme.shape_from(pts, other)
        else:
            shape, derived = scheme.coerce(pts)
        if not allow_missing:
            check_nondegenerate(check_shape(shape, scheme.n_points))
        check_in_scheme(pts, scheme)
        scheme.check_layout(shape)
    except (SchemeError, ShapeError) as exc:
        raise type(exc)(f"{record.source}: {exc}") from None
    return shape, derived


def scheme_order(record: FaceRecord, scheme: LandmarkScheme) -> np.ndarray:
    """The record's points ordered as ``scheme`` (or a bundled source scheme of it) expects them.

    Parameters
    ----------
    record : FaceRecord
        A face as read.
    scheme : LandmarkScheme
        The scheme it goes into.

    Returns
    -------
    ndarray, shape (n, 2)
        The points by name or number where the file gives them (NaN where missing), else in file order.

    Raises
    ------
    SchemeError
        Point numbers neither 0- nor 1-based, or names the scheme does not know.
    """
    pts = check_shape(record.points, allow_nan=True, what="points")
    names = record.names
    if not names or all(not n for n in names):
        return pts
    nums = numeric_names(names)
    if nums is not None:
        n = int(nums.max()) + 1
        if nums.min() < 0 or len(set(nums.tolist())) != len(nums):
            raise SchemeError(f"point numbers {', '.join(names[:5])} … are neither 0- nor 1-based and distinct")
        out = np.full((n, 2), np.nan)
        out[nums] = pts
        return out
    for target in [scheme] + _sources(scheme):
        known = set(target.names)
        if set(names) <= known:
            out = np.full((target.n_points, 2), np.nan)
            for n, p in zip(names, pts):
                out[target.index(n)] = p
            return out
    if set(scheme.names) <= set(names):  # a scheme of fewer points, named among the file's (face78 → iBUG-68)
        where = {n: i for i, n in enumerate(names)}
        return pts[[where[n] for n in scheme.names]]
    if len(names) in (scheme.n_points, *[d.weights.shape[1] for d in scheme.derivations.values()]) and \
            not set(names) & set(scheme.names):
        return pts  # names of the annotator's own (CVAT "1".."n", "p1" …) for every point: by order
    unknown = [n for n in names if n not in scheme.names]
    raise SchemeError(f"point names not in scheme {scheme.name!r}: {', '.join(map(repr, unknown[:8]))}"
                      f"{' …' if len(unknown) > 8 else ''}")


def check_in_scheme(points: np.ndarray, scheme: LandmarkScheme) -> None:
    """Check the layout of ``points`` in the bundled scheme they are written in, if not ``scheme`` itself (e.g. a
    68-point file read into face22 is checked as iBUG-68 first: every point of it counts, not only those kept).

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Points as a file holds them.
    scheme : LandmarkScheme
        The scheme they are read into.

    Raises
    ------
    SchemeError
        The points contradict the layout of the bundled scheme of their point count.
    """
    if len(points) == scheme.n_points:
        return
    for d in scheme.derivations.values():
        if d.weights.shape[1] == len(points) and d.source in bundled_schemes():
            source = load_scheme(d.source)
            if source.n_points == len(points):
                source.check_layout(points, f"(read as {d.source})")
            return


def bundled_of_count(n: int, scheme: LandmarkScheme) -> LandmarkScheme | None:
    """The bundled scheme of ``n`` points when ``n`` is neither ``scheme``'s count nor one it derives from, and
    ``scheme`` relates to it (:meth:`LandmarkScheme.shape_from`).

    Parameters
    ----------
    n : int
        A file's point count.
    scheme : LandmarkScheme
        The scheme the points go into.

    Returns
    -------
    LandmarkScheme or None
        That bundled scheme, or None.
    """
    if n == scheme.n_points or scheme.can_derive_from(n):
        return None
    found = [load_scheme(b) for b in bundled_schemes() if b != scheme.name and load_scheme(b).n_points == n]
    if len(found) != 1:
        return None
    other = found[0]
    related = other.name in scheme.derivations or any(v in scheme.derivations or v == scheme.name
                                                       for v in other.derivations)
    return other if related else None


def _sources(scheme: LandmarkScheme) -> list[LandmarkScheme]:
    """The bundled schemes ``scheme`` derives from."""
    bundled = set(bundled_schemes())
    return [load_scheme(d.source) for d in scheme.derivations.values() if d.source in bundled]


def placed_points(record: FaceRecord, scheme: LandmarkScheme) -> np.ndarray:
    """A record's points ordered as ``scheme`` (or the bundled scheme it derives from: a 68-point record stays 68
    points, so its derived points stay derivable), after checking they fit the scheme (:func:`to_scheme`; missing
    points allowed).

    Parameters
    ----------
    record : FaceRecord
        A face as read.
    scheme : LandmarkScheme
        The scheme it is for.

    Returns
    -------
    ndarray, shape (n, 2)
        Pixel (x, y) in ``scheme``'s order or its bundled source scheme's; NaN for missing points.

    Raises
    ------
    SchemeError, ShapeError
        As :func:`to_scheme`.
    """
    to_scheme(record, scheme, allow_missing=True)
    return scheme_order(record, scheme)


def labelled_scheme_shape(points: np.ndarray, unconfirmed: np.ndarray,
                          scheme: LandmarkScheme) -> tuple[np.ndarray, LandmarkScheme]:
    """The scheme a labelling is in, for export: ``scheme``, or the bundled scheme it derives from when every
    derived point is still unconfirmed (a 68-point file read into face78 goes out as its 68 iBUG points).

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        The shape in ``scheme``, pixel (x, y) (NaN = no position).
    unconfirmed : ndarray of bool, shape (n,)
        Points derived or suggested and not confirmed by the user.
    scheme : LandmarkScheme
        The scheme the labelling is in.

    Returns
    -------
    shape : ndarray, shape (n_out, 2)
        The points to write (projected onto the source scheme when that one is chosen).
    scheme : LandmarkScheme
        The scheme to write them in.
    """
    points = check_shape(points, scheme.n_points, allow_nan=True)
    unconfirmed = np.asarray(unconfirmed, bool)
    bundled = set(bundled_schemes())
    for d in scheme.derivations.values():
        derived = list(d.derived)
        if not derived or d.source not in bundled:
            continue
        open_ = unconfirmed[derived] | np.isnan(points[derived]).any(axis=1)
        if open_.all():
            return scheme.project_to(points, d.source), load_scheme(d.source)
    return points, scheme
