"""Make a synthesised target shape physically possible before it drives the warp.

The expression model moves each landmark on its own; added to a real face its displacements can ask for the
impossible — a lower inner lip above the upper one (sad, angry on a closed mouth), a lower lid above the upper
lid, an inner mouth corner pushed outside the outer corner, a pupil outside its eye — and no map that sends the
target onto the source can do that without folding the picture over. So, before warping, in the face frame
(x along the eye line, y down the face; :func:`engine.warping.face_parts.face_frame`):

1. **seams close, never cross**: per column, a lower chain (inner lower lip, lower lid) stays below its upper chain;
   where it would cross, both meet in the middle (a closed mouth, a closed eye);
2. **inner corners stay inside the outer ones**: along the eye line an inner mouth corner keeps at least
   :data:`CORNER_KEEP` of the source's distance from its outer corner;
3. **pupils stay inside their eye**, between the lids (under the upper lid when the eye closes);
4. **no other triangle flips**: the source's Delaunay triangles (slivers and the triangles spanning a seam
   excluded, pupils left out: the lids cover them) must keep their orientation and at least
   :data:`MIN_AREA_RATIO` of their area; a triangle that does not gets the least change of its points that restores
   it (they move apart across its short side), so that a flip costs a pixel or two where it happens, not a share of
   the whole expression.

:func:`consistent_shape` returns the shape and which points each rule moved, so that the result can say what was
done.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.warping.face_parts import FaceParts, Seam, face_frame

#: An inner mouth corner keeps at least this share of the source's distance to its outer corner (along the eye line).
CORNER_KEEP = 0.5
#: A triangle of the source's triangulation keeps at least this share of its area, with its orientation.
MIN_AREA_RATIO = 0.2
#: Triangles with area below this share of their longest edge squared are slivers: their orientation means nothing.
SLIVER = 0.02
#: Rounds of the triangle projection, and how far past its floor each projection aims (so that rounding and the
#: neighbours' next moves do not leave it just below).
TRIANGLE_ROUNDS = 40
AREA_OVERSHOOT = 1.1
#: Passes of the rules (each can disturb what an earlier one fixed; they settle within a few).
PASSES = 6
#: Passes of the seam separation within one rule application.
SEAM_PASSES = 8


@dataclass(frozen=True)
class Consistency:
    """A consistent target: ``shape`` (n, 2), and per rule the indices of the points it moved."""

    shape: np.ndarray
    moved: dict[str, tuple[int, ...]]

    @property
    def changed(self) -> bool:
        """Whether any rule moved a point."""
        return any(self.moved.values())


def consistent_shape(source: np.ndarray, target: np.ndarray, parts: FaceParts) -> Consistency:
    """``target`` made consistent with the rules above (``source`` fixes the face frame and the triangles).

    Parameters
    ----------
    source, target : (n, 2) ndarray
        The source shape and the requested target, in pixels.
    parts : FaceParts
        Where the seams, corners and pupils are.

    Returns
    -------
    Consistency
        The corrected shape and the points each rule moved.
    """
    return ShapeRules(source, parts).apply(target)


class ShapeRules:
    """The rules for one source shape (its face frame and triangles computed once), applied to many targets."""

    def __init__(self, source: np.ndarray, parts: FaceParts) -> None:
        self.parts = parts
        self.origin, self.rot = face_frame(source, parts)
        self.local_source = (np.asarray(source, dtype=np.float64) - self.origin) @ self.rot
        self.seams = ([parts.mouth] if parts.mouth is not None else []) + [e.lids for e in parts.eyes]
        self.triangles = _triangles(self.local_source, parts, self.seams)
        # What the source itself does not obey, the target need not either (a fit's slightly crossed lips): slack.
        self.seam_slack = [_seam_overlaps(self.local_source, seam) for seam in self.seams]
        self.pupil_slack = [_pupil_outside(self.local_source, eye) if eye.pupil is not None else None
                            for eye in parts.eyes]
        self.corner_needs = _corner_needs(self.local_source, parts)

    def apply(self, target: np.ndarray) -> Consistency:
        """``target`` (n, 2) made consistent.

        Parameters
        ----------
        target : array_like, shape (n, 2)
            The requested target shape, pixels, one point per source point.

        Returns
        -------
        Consistency
            The corrected shape (points no rule moved keep their coordinates exactly) and, per rule (``seams``,
            ``corners``, ``pupils``, ``triangles``), the sorted indices of the points it moved.
        """
        target = np.asarray(target, dtype=np.float64)
        s, parts = self.local_source, self.parts
        f = (target - self.origin) @ self.rot
        start = f.copy()
        moved: dict[str, set[int]] = {"seams": set(), "corners": set(), "pupils": set(), "triangles": set()}
        for _ in range(PASSES):
            before = f.copy()
            for seam, slack in zip(self.seams, self.seam_slack):
                _close_seam(f, seam, moved["seams"], slack)
            _corners_inside(f, self.corner_needs, moved["corners"])
            for eye, slack in zip(parts.eyes, self.pupil_slack):
                if slack is not None:
                    _pupil_inside(f, eye, moved["pupils"], slack)
            _keep_triangles(f, s, self.triangles, moved["triangles"])
            if np.array_equal(before, f):
                break
        changed = (f != start).any(axis=1)
        shape = target.copy()  # points no rule touched keep their coordinates bit for bit
        shape[changed] = f[changed] @ self.rot.T + self.origin
        return Consistency(shape, {k: tuple(sorted(i for i in v if changed[i])) for k, v in moved.items()})


def _chain_y(f: np.ndarray, chain: tuple[int, ...], x: np.ndarray) -> np.ndarray:
    """The chain's y, linearly interpolated at ``x`` (the chain sorted by x; constant beyond its ends)."""
    pts = f[list(chain)]
    order = np.argsort(pts[:, 0], kind="stable")
    return np.interp(x, pts[order, 0], pts[order, 1])


def _seam_overlaps(f: np.ndarray, seam: Seam) -> tuple[np.ndarray, np.ndarray]:
    """(lower chain points' height above the upper chain, upper points' depth below the lower chain), ≥ 0 each."""
    lower, upper = list(seam.lower_only), list(seam.upper_only)
    over_lower = np.maximum(_chain_y(f, seam.upper, f[lower, 0]) - f[lower, 1], 0.0)
    over_upper = np.maximum(f[upper, 1] - _chain_y(f, seam.lower, f[upper, 0]), 0.0)
    return over_lower, over_upper


def _close_seam(f: np.ndarray, seam: Seam, moved: set[int], slack: tuple[np.ndarray, np.ndarray]) -> None:
    """Per column, the lower chain no higher than the upper one (by more than the source itself crosses there,
    ``slack``): crossing points meet in the middle."""
    lower, upper = np.asarray(seam.lower_only), np.asarray(seam.upper_only)
    slack_lower, slack_upper = slack
    for _ in range(SEAM_PASSES):
        done = True
        over = _chain_y(f, seam.upper, f[lower, 0]) - f[lower, 1] - slack_lower  # > 0: lower point above the upper
        bad = over > 1e-9
        if bad.any():
            done = False
            f[lower[bad], 1] += 0.5 * over[bad]
            moved.update(lower[bad].tolist())
        over = f[upper, 1] - _chain_y(f, seam.lower, f[upper, 0]) - slack_upper  # > 0: upper point below the lower
        bad = over > 1e-9
        if bad.any():
            done = False
            f[upper[bad], 1] -= 0.5 * over[bad]
            moved.update(upper[bad].tolist())
        if done:
            return
    # What the halving left (a hair): the lower points onto the upper chain.
    over = _chain_y(f, seam.upper, f[lower, 0]) - f[lower, 1] - slack_lower
    bad = over > 0
    f[lower[bad], 1] += over[bad]


def _corner_needs(s: np.ndarray, parts: FaceParts) -> list[tuple[int, int, float, float]]:
    """Per inner mouth corner of the source ``s``: (inner, nearest outer corner, inward sign, the inward distance the
    target must keep: CORNER_KEEP of the source's) — the source's, so computed once per source."""
    if parts.mouth is None or parts.outer_lips is None:
        return []
    inner, outer = parts.mouth.corners, parts.outer_lips.corners
    mid = s[list(outer), 0].mean()
    out = []
    for i in inner:
        o = min(outer, key=lambda j: float(np.hypot(*(s[j] - s[i]))))
        inward = 1.0 if s[o, 0] < mid else -1.0
        offset = inward * (s[i, 0] - s[o, 0])  # source's inward distance (normally > 0)
        out.append((i, o, inward, CORNER_KEEP * offset if offset > 0 else offset))
    return out


def _corners_inside(f: np.ndarray, needs: list[tuple[int, int, float, float]], moved: set[int]) -> None:
    """Inner mouth corners at least CORNER_KEEP of the source's inward distance from their outer corners
    (``needs``: :func:`_corner_needs` of the source)."""
    for i, o, inward, need in needs:
        have = inward * (f[i, 0] - f[o, 0])
        if have < need - 1e-9:
            f[i, 0] = f[o, 0] + inward * need
            moved.add(i)


def _pupil_box(f: np.ndarray, eye) -> tuple[float, float, float, float]:
    """(x0, x1, top, bottom) around the pupil's column: the eye's corners and lids there."""
    a, b = eye.lids.corners
    x0, x1 = sorted((f[a, 0], f[b, 0]))
    x = np.array([np.clip(f[eye.pupil, 0], x0, x1)])
    return x0, x1, float(_chain_y(f, eye.lids.upper, x)[0]), float(_chain_y(f, eye.lids.lower, x)[0])


def _pupil_outside(f: np.ndarray, eye) -> np.ndarray:
    """(4,) how far the pupil lies beyond its eye's left corner, right corner, upper lid, lower lid (≥ 0 each)."""
    x0, x1, top, bottom = _pupil_box(f, eye)
    x, y = f[eye.pupil]
    return np.maximum([x0 - x, x - x1, top - y, y - max(top, bottom)], 0.0)


def _pupil_inside(f: np.ndarray, eye, moved: set[int], slack: np.ndarray) -> None:
    """The pupil between its eye's corners and lids (on the lid line where the eye is closed), give or take the
    source's own ``slack`` beyond them."""
    p = eye.pupil
    x0, x1, top, bottom = _pupil_box(f, eye)
    x = float(np.clip(f[p, 0], x0 - slack[0], x1 + slack[1]))
    y = float(np.clip(f[p, 1], top - slack[2], max(top, bottom) + slack[3]))
    if x != f[p, 0] or y != f[p, 1]:
        f[p] = (x, y)
        moved.add(p)


def _triangles(s: np.ndarray, parts: FaceParts, seams: list[Seam]) -> np.ndarray:
    """(k, 3) source triangles whose orientation the target must keep: Delaunay over all points but the pupils,
    less slivers and the triangles inside or across a seam (those openings may close)."""
    keep = np.setdiff1d(np.arange(len(s)), parts.pupils)
    tri = delaunay(s[keep])
    if not len(tri):
        return np.empty((0, 3), dtype=int)
    tri = keep[tri]
    a, b, c = s[tri[:, 0]], s[tri[:, 1]], s[tri[:, 2]]
    area = 0.5 * np.abs(_cross(b - a, c - a))
    longest = np.max([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)], axis=0)
    ok = area > SLIVER * longest
    centroid = (a + b + c) / 3
    for seam in seams:
        up, lo = set(seam.upper_only), set(seam.lower_only)
        across = np.array([bool(up & set(t)) and bool(lo & set(t)) for t in tri.tolist()], dtype=bool)
        ok &= ~across & ~inside_polygon(centroid, s[list(seam.polygon)])
    return tri[ok]


def delaunay(points: np.ndarray) -> np.ndarray:
    """(k, 3) indices of the Delaunay triangles of ``points`` (m, 2) (OpenCV's Subdiv2D; coincident points count
    once).

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Points, (x, y).

    Returns
    -------
    ndarray of int, shape (k, 3)
        Indices into ``points`` of each triangle's corners; ``(0, 3)`` when there is no triangle.
    """
    lo, hi = points.min(axis=0) - 10, points.max(axis=0) + 10
    sub = cv2.Subdiv2D((float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])))
    for p in points:
        sub.insert((float(p[0]), float(p[1])))
    corners = sub.getTriangleList().reshape(-1, 3, 2)
    inside = ((corners >= lo) & (corners <= hi)).all(axis=(1, 2))  # drop triangles on Subdiv2D's outer frame
    corners = corners[inside]
    if not len(corners):
        return np.empty((0, 3), dtype=int)
    d = ((corners.reshape(-1, 1, 2) - points[None].astype(np.float32)) ** 2).sum(axis=2)
    return d.argmin(axis=1).reshape(-1, 3)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(m,) bool: which ``points`` (m, 2) lie inside the closed ``polygon`` (k, 2) (even-odd rule).

    Parameters
    ----------
    points : ndarray, shape (m, 2)
        Points to test, (x, y).
    polygon : ndarray, shape (k, 2)
        Vertices in order; the last joins the first.

    Returns
    -------
    ndarray of bool, shape (m,)
        True for the points inside.
    """
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return ((crosses & (x < xs)).sum(axis=1) % 2) == 1


def _keep_triangles(f: np.ndarray, s: np.ndarray, tri: np.ndarray, moved: set[int]) -> None:
    """Every triangle that flips or shrinks below MIN_AREA_RATIO of its source area gets the least change of its
    three points that restores the area (a Gauss–Newton projection on the area constraint: each point moves
    perpendicular to its opposite edge), round after round until none is left (each round can disturb a neighbour;
    the source satisfies every constraint, so they settle)."""
    if not len(tri):
        return
    e1, e2 = s[tri[:, 1]] - s[tri[:, 0]], s[tri[:, 2]] - s[tri[:, 0]]
    sign = np.sign(_cross(e1, e2))
    floor = MIN_AREA_RATIO * np.abs(_cross(e1, e2))
    for _ in range(TRIANGLE_ROUNDS):
        a, b, c = f[tri[:, 0]], f[tri[:, 1]], f[tri[:, 2]]
        area = sign * _cross(b - a, c - a)
        bad = np.flatnonzero(area < floor - 1e-9)
        if not len(bad):
            return
        for k in bad:  # one at a time: neighbouring triangles share points
            i, j, m = tri[k]
            a, b, c = f[i], f[j], f[m]
            # ∂(signed area)/∂ each point: the opposite edge turned by 90°.
            g = sign[k] * np.array([[b[1] - c[1], c[0] - b[0]], [c[1] - a[1], a[0] - c[0]], [a[1] - b[1], b[0] - a[0]]])
            have = sign[k] * _cross(b - a, c - a)
            norm2 = float((g * g).sum())
            if have >= floor[k] or norm2 < 1e-12:
                continue
            step = (AREA_OVERSHOOT * floor[k] - have) / norm2 * g
            f[[i, j, m]] += step
            moved.update((int(i), int(j), int(m)))
    # Whatever still fails after the rounds goes back to the source, the one shape that satisfies all.
    a, b, c = f[tri[:, 0]], f[tri[:, 1]], f[tri[:, 2]]
    bad = tri[sign * _cross(b - a, c - a) < floor - 1e-9].ravel()
    f[bad] = s[bad]
    moved.update(bad.tolist())
