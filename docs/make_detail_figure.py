"""Rebuild README's skin-detail figure: Biden, the astronaut and two helen-test faces under every expression at
strength 1, without (``--detail 0``: the warp alone) and with the skin detail, the face at full size and at 2× for
the small faces (run from the repo root; needs ../shared for the helen-test faces).

    .venv/bin/python docs/make_detail_figure.py
"""

from pathlib import Path

import cv2
import numpy as np

import resources
from engine.files.imageio import read_image, write_image
from engine.fitting.asm_fitting import fit_face
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape
from engine.warping.synthesis import SynthesisSession

OUT = Path(__file__).parent / "figures"
HELEN = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "faces" / "helen-test"
EXPRESSIONS = ("happy", "sad", "angry", "fear", "disgust", "surprise")


def _label(tile: np.ndarray, text: str, height: int = 22) -> np.ndarray:
    tile = cv2.copyMakeBorder(tile, 0, height, 1, 1, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(tile, text, (5, tile.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return tile


def rows(image, shape, source, height=300):
    """Two rows (detail 0, detail 1) of face crops, the photo first, scaled to ``height`` px (cubic)."""
    e = np.linalg.norm(shape[45] - shape[36])
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    x0, y0 = int(max(lo[0] - 0.15 * e, 0)), int(max(lo[1] - 0.75 * e, 0))
    x1, y1 = int(min(hi[0] + 0.15 * e, image.shape[1])), int(min(hi[1] + 0.1 * e, image.shape[0]))
    z = height / (y1 - y0)
    out = []
    for detail in (0.0, 1.0):
        session = SynthesisSession(image, shape, source=source, detail=detail)
        tiles = [image] + [session.render({e: 1.0}, exact=True).image for e in EXPRESSIONS]
        names = ["photo"] + [f"{e} (detail {detail:g})" for e in EXPRESSIONS]
        out.append(np.hstack([_label(cv2.resize(t[y0:y1, x0:x1], None, fx=z, fy=z, interpolation=cv2.INTER_CUBIC),
                                     n) for t, n in zip(tiles, names)]))
    width = max(r.shape[1] for r in out)
    return [cv2.copyMakeBorder(r, 0, 0, 0, width - r.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
            for r in out]


def main():
    scheme = load_scheme("face78")
    subjects = []
    biden = read_image(resources.path("samples", "biden.jpg"))
    subjects.append((biden, fit_face(biden).shape, "neutral"))
    astro = read_image(resources.path("samples", "astronaut.png"))
    subjects.append((astro, fit_face(astro).shape, "happy-moderate"))
    for name in ("296961468_1", "2975463532_1"):
        subjects.append((read_image(HELEN / f"{name}.jpg"), load_shape(HELEN / f"{name}.pts", scheme)[0], "neutral"))
    blocks = [r for s in subjects for r in rows(*s)]
    width = max(b.shape[1] for b in blocks)
    sheet = np.vstack([cv2.copyMakeBorder(b, 0, 4, 0, width - b.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
                       for b in blocks])
    write_image(OUT / "skin-detail.jpg", sheet)


if __name__ == "__main__":
    main()
