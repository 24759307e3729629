"""Rebuild README's example figure: the bundled sample photos under several expressions (run from the repo root).

    .venv/bin/python docs/make_figures.py
"""

from pathlib import Path

import cv2
import numpy as np

import resources
from engine.asm_fitting import fit_face
from engine.imageio import read_image, write_image
from engine.scheme import load_scheme
from engine.shapes_io import load_shape
from engine.synthesis import SynthesisSession

OUT = Path(__file__).parent / "figures"


def strip(image, shape, source, blends, labels, scale):
    """Face crops of ``image`` rendered with each blend, side by side with captions."""
    session = SynthesisSession(image, shape, source=source)
    x0, y0 = shape.min(axis=0)
    x1, y1 = shape.max(axis=0)
    m = 0.35 * (x1 - x0)
    x0, y0, x1, y1 = int(max(x0 - m, 0)), int(max(y0 - 1.3 * m, 0)), int(x1 + m), int(y1 + 0.5 * m)
    tiles = []
    for blend, label in zip(blends, labels):
        img = image if blend is None else session.render(blend, exact=True).image
        tile = cv2.resize(img[y0:y1, x0:x1], None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        if tile.ndim == 2:
            tile = cv2.cvtColor(tile, cv2.COLOR_GRAY2BGR)
        tile = cv2.copyMakeBorder(tile, 0, 30, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255))
        cv2.putText(tile, label, (6, tile.shape[0] - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    return np.hstack(tiles)


def main() -> None:
    scheme = load_scheme("face78")
    astro = read_image(resources.path("samples", "astronaut.png"))
    fit = fit_face(astro)
    blends = [None, {}, {"happy": 1.0}, {"surprise": 1.0}, {"sad": 1.0}, {"angry": 1.0}, {"disgust": 1.0},
              {"fear": 1.0}, {"happy": 0.6, "surprise": 0.6}]
    labels = ["photo", "neutral", "happy", "surprise", "sad", "angry", "disgust", "fear", "happy+surprise"]
    # The astronaut smiles in her portrait: she shows happy-moderate, not neutral.
    write_image(OUT / "astronaut-expressions.png", strip(astro, fit.shape, "happy-moderate", blends, labels, 1.4))
    einstein = read_image(resources.path("samples", "einstein.jpg"))
    shape, _ = load_shape(resources.path("samples", "einstein.pts"), scheme)
    e_blends = [None, {"happy": 0.8}, {"happy": 1.5}, {"surprise": 1.0}, {"sad": 1.0}]
    e_labels = ["photo (neutral)", "happy 0.8", "happy 1.5", "surprise 1.0", "sad 1.0"]
    write_image(OUT / "einstein-expressions.png", strip(einstein, shape, "neutral", e_blends, e_labels, 1.6))


if __name__ == "__main__":
    main()
