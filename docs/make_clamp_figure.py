"""Rebuild README's clamp figure: two helen-test faces under every expression at strength 1, with the PDM clamp as
it was (the box widened to the source's own parameters only) and as it is (also to each expression on its own at
strength up to 1), the face and, at 2×, the brows (run from the repo root; needs ../shared for the faces).

    .venv/bin/python docs/make_clamp_figure.py
"""

from pathlib import Path

import cv2
import numpy as np

from engine.expressions.expression import ExpressionModel
from engine.files.imageio import read_image, write_image
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape
from engine.warping.synthesis import SynthesisSession

OUT = Path(__file__).parent / "figures"
HELEN = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "faces" / "helen-test"
EXPRESSIONS = ("happy", "sad", "angry", "fear", "disgust", "surprise")
NOW = ExpressionModel._clamp


def _before(self, y, source, references=None):
    """The clamp as it was: no references."""
    return NOW(self, y, source, None)


def _label(tile: np.ndarray, text: str, height: int = 20) -> np.ndarray:
    tile = cv2.copyMakeBorder(tile, 0, height, 1, 1, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(tile, text, (4, tile.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return tile


def _boxes(shape, size):
    h, w = size
    e = np.linalg.norm(shape[45] - shape[36])
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    face = (max(lo[0] - .15 * e, 0), max(lo[1] - .75 * e, 0), min(hi[0] + .15 * e, w), min(hi[1] + .1 * e, h))
    brows = (max(shape[17:27, 0].min() - .1 * e, 0), max(shape[17:27, 1].min() - .35 * e, 0),
             min(shape[17:27, 0].max() + .1 * e, w), min(shape[36:48, 1].max() + .15 * e, h))
    return [tuple(int(v) for v in b) for b in (face, brows)]


def rows(image, shape, height=210):
    """Four rows: the face before / now, the brows at 2× (of the face's scale) before / now; the photo first."""
    (fx0, fy0, fx1, fy1), (bx0, by0, bx1, by1) = _boxes(shape, image.shape[:2])
    z = height / (fy1 - fy0)
    renders = {}
    for tag, clamp in (("before", _before), ("now", NOW)):
        ExpressionModel._clamp = clamp
        session = SynthesisSession(image, shape)
        renders[tag] = [image] + [session.render({e: 1.0}, exact=True).image for e in EXPRESSIONS]
    ExpressionModel._clamp = NOW
    out = []
    for (x0, y0, x1, y1), zz, part in (((fx0, fy0, fx1, fy1), z, "face"), ((bx0, by0, bx1, by1), 2 * z, "brows 2x")):
        for tag in ("before", "now"):
            names = ["photo"] + [f"{e} 1, clamp {tag}" for e in EXPRESSIONS]
            out.append(np.hstack([_label(cv2.resize(t[y0:y1, x0:x1], None, fx=zz, fy=zz, interpolation=cv2.INTER_CUBIC),
                                         n if part == "face" else f"{n} ({part})") for t, n in zip(renders[tag], names)]))
    return out


def main():
    scheme = load_scheme("face78")
    blocks = []
    for name in ("296961468_1", "2975463532_1"):
        blocks += rows(read_image(HELEN / f"{name}.jpg"), load_shape(HELEN / f"{name}.pts", scheme)[0])
    width = max(b.shape[1] for b in blocks)
    sheet = np.vstack([cv2.copyMakeBorder(b, 0, 3, 0, width - b.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
                       for b in blocks])
    write_image(OUT / "clamp-before-after.jpg", sheet)


if __name__ == "__main__":
    main()
