"""Synthetic faces with exact landmarks, for the face-aware warp's and layers' tests.

The face78 layout comes from the bundled Einstein landmarks (real proportions), normalised to a given face width;
the picture is drawn from the landmarks themselves — skin with a smooth texture, red lips, an opening that is closed
or open (optionally with white teeth rows), white eyes with a dark iris disc and a black pupil — so every test
knows where each feature is.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from engine.warping.face_parts import FaceParts, face_frame
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape

ROOT = Path(__file__).resolve().parents[2]
SCHEME = load_scheme("face78")
PARTS = FaceParts.from_scheme(SCHEME)
SKIN = (150, 170, 215)
LIP = (90, 90, 190)
CAVITY = (30, 25, 60)
TEETH = (235, 240, 245)
SCLERA = (235, 235, 240)
IRIS = (40, 70, 110)


def face_shape(width: float = 150.0, centre=(150.0, 190.0), gap: float = 0.0) -> np.ndarray:
    """face78 landmarks of a face ``width`` px wide at ``centre``; the inner lips ``gap`` px apart (0: closed), the
    outer lower lip and chin lowered with them."""
    shape, _ = load_shape(ROOT / "resources" / "samples" / "einstein.pts", SCHEME)
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    shape = (shape - (lo + hi) / 2) * (width / (hi[0] - lo[0])) + centre
    m = PARTS.mouth
    origin, rot = face_frame(shape, PARTS)  # closed in the face's own frame (the sample's head is tilted)
    f = (shape - origin) @ rot
    for u, l in zip(m.upper_only, reversed(m.lower_only)):  # pair 61-67, 62-66, 63-65
        mid = 0.5 * (f[u] + f[l])
        f[u], f[l] = mid - [0, 0.05], mid + [0, 0.05]
    shape = f @ rot.T + origin
    if gap:
        shape[list(m.lower_only), 1] += gap
        shape[list(PARTS.outer_lips.lower_only), 1] += gap
        chin = np.array([5, 6, 7, 8, 9, 10, 11])
        shape[chin, 1] += gap * np.array([0.3, 0.6, 0.9, 1.0, 0.9, 0.6, 0.3])
    return shape


def draw_face(shape: np.ndarray, size=(380, 300), rng=None, teeth: str = "", iris_radius: float | None = None,
              image: np.ndarray | None = None) -> np.ndarray:
    """A BGR picture of the face ``shape`` on a smooth textured background (or over ``image``). ``teeth``: "" (none),
    "upper", "both" (two rows with a dark line between)."""
    rng = np.random.default_rng(7) if rng is None else rng
    h, w = size
    if image is None:
        noise = cv2.GaussianBlur(rng.random((h, w, 3)).astype(np.float32), (0, 0), 4)
        noise = (noise - noise.min()) / (noise.max() - noise.min())
        image = (80 + 100 * noise).astype(np.uint8)
    img = image.copy()
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    centre = ((lo + hi) / 2).astype(int)
    axes = ((hi - lo) / 2 * [1.05, 1.25]).astype(int)
    cv2.ellipse(img, (int(centre[0]), int(centre[1] - 0.1 * axes[1])), (int(axes[0]), int(axes[1])), 0, 0, 360,
                SKIN, -1, cv2.LINE_AA)
    speckle = cv2.GaussianBlur(rng.normal(0, 6, (h, w)).astype(np.float32), (0, 0), 1.2)[..., None]
    face = np.zeros((h, w), np.uint8)
    cv2.ellipse(face, (int(centre[0]), int(centre[1] - 0.1 * axes[1])), (int(axes[0]), int(axes[1])), 0, 0, 360, 1, -1)
    img = np.where(face[..., None] > 0, np.clip(img + speckle, 0, 255), img).astype(np.uint8)

    def poly(idx):
        return np.rint(shape[list(idx)] * 16).astype(np.int32)

    cv2.fillPoly(img, [poly(PARTS.outer_lips.polygon)], LIP, cv2.LINE_AA, 4)
    m = PARTS.mouth
    opening = np.zeros((h, w), np.uint8)
    cv2.fillPoly(opening, [poly(m.polygon)], 1, cv2.LINE_8, 4)
    if opening.any():
        img[opening > 0] = CAVITY
        if teeth:  # rows along the mouth: the upper one above its middle, the lower one below, a dark line between
            from engine.warping.face_warp import SeamShape

            _, rot = face_frame(shape, PARTS)
            seam = SeamShape.from_points("m", shape[list(m.upper)], shape[list(m.lower)], rot[:, 1])
            ys, xs = np.nonzero(opening)
            q = seam.local(np.column_stack([xs, ys]).astype(float))
            yu, yl = np.interp(q[:, 0], seam.xs, seam.yu), np.interp(q[:, 0], seam.xs, seam.yl)
            v = (q[:, 1] - yu) / np.maximum(yl - yu, 1e-6)
            u = q[:, 0] / seam.length
            row = (u > 0.12) & (u < 0.88) & ((v < 0.42) if teeth == "upper" else ((v < 0.42) | (v > 0.58)))
            img[ys[row], xs[row]] = TEETH
    for eye in PARTS.eyes:
        cv2.fillPoly(img, [poly(eye.lids.polygon)], SCLERA, cv2.LINE_AA, 4)
        inside = np.zeros((h, w), np.uint8)
        cv2.fillPoly(inside, [poly(eye.lids.polygon)], 1, cv2.LINE_8, 4)
        width = float(np.hypot(*(shape[eye.lids.upper[-1]] - shape[eye.lids.upper[0]])))
        r = 0.2 * width if iris_radius is None else iris_radius
        disc = np.zeros((h, w), np.uint8)
        c = shape[eye.pupil]
        cv2.circle(disc, (int(round(c[0] * 16)), int(round(c[1] * 16))), int(round(r * 16)), 1, -1, cv2.LINE_8, 4)
        img[(disc > 0) & (inside > 0)] = IRIS
        pupil = np.zeros((h, w), np.uint8)
        cv2.circle(pupil, (int(round(c[0] * 16)), int(round(c[1] * 16))), int(round(0.4 * r * 16)), 1, -1,
                   cv2.LINE_8, 4)
        img[(pupil > 0) & (inside > 0)] = (10, 10, 10)
        cv2.polylines(img, [poly(eye.lids.upper)], False, (40, 40, 60), 1, cv2.LINE_AA, 4)
    for brow in ((17, 18, 19, 20, 21), (22, 23, 24, 25, 26)):
        cv2.polylines(img, [poly(brow)], False, (50, 60, 80), 3, cv2.LINE_AA, 4)
    return img


def open_mouth_target(shape: np.ndarray, drop: float) -> np.ndarray:
    """``shape`` with the jaw dropped by ``drop`` px: lower lips and chin down (a surprise-like target)."""
    t = shape.copy()
    m = PARTS.mouth
    t[list(m.lower_only), 1] += drop
    t[list(PARTS.outer_lips.lower_only), 1] += drop
    jaw = np.arange(17)
    t[jaw, 1] += drop * np.clip(1.0 - np.abs(jaw - 8) / 7.0, 0.0, 1.0)
    t[list(m.corners), 1] += 0.3 * drop
    t[list(PARTS.outer_lips.corners), 1] += 0.3 * drop
    return t


def closed_mouth_target(shape: np.ndarray) -> np.ndarray:
    """``shape`` with the lips closed: the inner lips meet halfway, the outer lips follow."""
    t = shape.copy()
    m = PARTS.mouth
    for u, l in zip(m.upper_only, reversed(m.lower_only)):
        half = 0.5 * (t[l, 1] - t[u, 1])
        t[u, 1] += half
        t[l, 1] -= half
    for u, l in zip(PARTS.outer_lips.upper_only, reversed(PARTS.outer_lips.lower_only)):
        t[u, 1] += 0.3 * (shape[l, 1] - shape[u, 1]) * 0.3
        t[l, 1] -= 0.3 * (shape[l, 1] - shape[u, 1]) * 0.3
    return t


def wide_eyes_target(shape: np.ndarray, lift: float) -> np.ndarray:
    """``shape`` with each upper lid (not the corners) raised by ``lift`` px, the brows with it."""
    t = shape.copy()
    for eye in PARTS.eyes:
        t[list(eye.lids.upper_only), 1] -= lift
    t[list(PARTS.brows), 1] -= lift
    return t
