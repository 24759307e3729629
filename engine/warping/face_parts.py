"""The parts of a face that synthesis treats apart from the skin, found in any landmark scheme by its points' names.

A mouth *seam* (the inner lip contour split at its corners into an upper and a lower chain), the outer lip chains,
the eyes (lid chains split at the eye corners, the pupil) and the jaw. A scheme without them (a sparse layout with
no inner lip contour or no pupils) simply has fewer parts: synthesis then warps that region as skin.

Chains are ordered along their contour from one corner to the other, corners included, so that the upper and
lower chain of a seam share their end points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.shapes.scheme import Contour, LandmarkScheme


@dataclass(frozen=True)
class Seam:
    """A closable opening between two landmark chains that share their corners (inner lips, or lids)."""

    upper: tuple[int, ...]  # corner → corner along the upper side, corners included
    lower: tuple[int, ...]  # the same corners, in the same order, along the lower side

    @property
    def corners(self) -> tuple[int, int]:
        """The two shared end points."""
        return self.upper[0], self.upper[-1]

    @property
    def polygon(self) -> tuple[int, ...]:
        """Indices of the closed opening polygon: the upper chain, then the lower chain back."""
        return self.upper + tuple(reversed(self.lower[1:-1]))

    @property
    def upper_only(self) -> tuple[int, ...]:
        """Upper chain points that are not corners."""
        return self.upper[1:-1]

    @property
    def lower_only(self) -> tuple[int, ...]:
        """Lower chain points that are not corners."""
        return self.lower[1:-1]


@dataclass(frozen=True)
class EyeParts:
    """One eye: its lid seam and, if the scheme has one, its pupil."""

    name: str
    lids: Seam
    pupil: int | None


@dataclass(frozen=True)
class FaceParts:
    """Where the mouth seam, the lips, the eyes and the jaw are in a scheme (``None`` / empty where absent)."""

    scheme: str
    n_points: int
    mouth: Seam | None  # inner lips
    outer_lips: Seam | None
    eyes: tuple[EyeParts, ...]
    jaw: tuple[int, ...]
    brows: tuple[int, ...]
    stable: tuple[int, ...]
    normalisation: tuple[int, int]

    @classmethod
    def from_scheme(cls, scheme: LandmarkScheme) -> "FaceParts":
        """Resolve the parts of ``scheme`` from its contours and point names.

        Parameters
        ----------
        scheme : LandmarkScheme
            The landmark scheme: closed contours ``inner_lip``, ``outer_lip``, ``right_eye`` and ``left_eye`` with
            two points named ``…corner…`` and ``upper``/``lower`` points between, points ``right_pupil`` and
            ``left_pupil``, groups ``jaw`` and ``…brow…``.

        Returns
        -------
        FaceParts
            The parts found; a part the scheme lacks (or whose contour cannot be split so) is None or empty.
        """
        names = scheme.names
        contours = {c.name: c for c in scheme.contours}
        mouth = _seam(contours.get("inner_lip"), names)
        outer = _seam(contours.get("outer_lip"), names)
        eyes = []
        for side in ("right", "left"):
            lids = _seam(contours.get(f"{side}_eye"), names)
            if lids is None:
                continue
            pupil = next((i for i, n in enumerate(names) if n == f"{side}_pupil"), None)
            eyes.append(EyeParts(side, lids, pupil))
        jaw = tuple(scheme.groups.get("jaw", ()))
        brows = tuple(sorted({i for g, idx in scheme.groups.items() if "brow" in g for i in idx}))
        return cls(scheme.name, scheme.n_points, mouth, outer, tuple(eyes), jaw, brows, tuple(scheme.stable),
                   tuple(scheme.normalisation))

    @property
    def pupils(self) -> tuple[int, ...]:
        """Indices of the pupils the scheme has."""
        return tuple(e.pupil for e in self.eyes if e.pupil is not None)

    def regions(self) -> dict[str, tuple[int, ...]]:
        """Named point sets for per-region reports: mouth (all lip points), eyes (lids), pupils, jaw, brows, rest."""
        out: dict[str, tuple[int, ...]] = {}
        lips = set()
        for s in (self.mouth, self.outer_lips):
            if s is not None:
                lips |= set(s.polygon)
        if lips:
            out["mouth"] = tuple(sorted(lips))
        lids = {i for e in self.eyes for i in e.lids.polygon}
        if lids:
            out["eyes"] = tuple(sorted(lids))
        if self.pupils:
            out["pupils"] = self.pupils
        if self.brows:
            out["brows"] = self.brows
        if self.jaw:
            out["jaw"] = self.jaw
        used = set().union(*map(set, out.values())) if out else set()
        rest = tuple(i for i in range(self.n_points) if i not in used)
        if rest:
            out["nose"] = rest  # in the bundled schemes what is left is the nose
        return out


def _seam(contour: Contour | None, names: tuple[str, ...]) -> Seam | None:
    """Split a closed contour at its two points named ``…corner…`` into its ``upper`` and ``lower`` halves."""
    if contour is None or not contour.closed:
        return None
    idx = list(contour.indices)
    corners = [k for k, i in enumerate(idx) if "corner" in names[i]]
    if len(corners) != 2:
        return None
    a, b = corners
    first = idx[a:b + 1]
    second = idx[b:] + idx[:a + 1]
    if not (len(first) >= 3 and len(second) >= 3):
        return None
    def named(chain, word):
        return any(word in names[i] for i in chain[1:-1])

    if named(first, "upper") and named(second, "lower"):
        upper, lower = first, second[::-1]
    elif named(first, "lower") and named(second, "upper"):
        upper, lower = second[::-1], first
    else:
        return None
    return Seam(tuple(upper), tuple(lower))


def face_frame(shape: np.ndarray, parts: FaceParts) -> tuple[np.ndarray, np.ndarray]:
    """(origin (2,), rotation (2, 2)) of the face frame: x along the normalisation points (eye line), y down the
    face. Coordinates in it are ``(p − origin) @ rotation``.

    Parameters
    ----------
    shape : ndarray, shape (n, 2)
        Landmarks, pixels (x, y).
    parts : FaceParts
        Its parts; ``normalisation`` names the two points that set the frame.

    Returns
    -------
    origin : ndarray, shape (2,)
        Midpoint of the two normalisation points.
    rotation : ndarray, shape (2, 2)
        Columns: the unit x axis (from the first normalisation point to the second; (1, 0) if they coincide)
        and the y axis, that turned by +90°.
    """
    a, b = shape[list(parts.normalisation)]
    d = b - a
    n = float(np.hypot(*d))
    ax = d / n if n > 1e-9 else np.array([1.0, 0.0])
    return (a + b) / 2, np.column_stack([ax, [-ax[1], ax[0]]])
