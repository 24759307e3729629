"""Rebuild README's figures: the bundled sample photos under every expression, with 2× crops of the mouth and the
eyes (run from the repo root).

    .venv/bin/python docs/make_figures.py
"""

from pathlib import Path

import cv2
import numpy as np

import resources
from engine.fitting.asm_fitting import fit_face
from engine.files.imageio import read_image, write_image
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape
from engine.warping.synthesis import SynthesisSession

OUT = Path(__file__).parent / "figures"
#: helen-test faces in the hero figure: a closed mouth, a smile showing its teeth.
HELEN = ("2968784797_1", "3213270807_4")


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


EXPRESSIONS = ("happy", "surprise", "fear", "sad", "angry", "disgust")


def _label(tile: np.ndarray, text: str, height: int = 24) -> np.ndarray:
    tile = cv2.copyMakeBorder(tile, 0, height, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(tile, text, (6, tile.shape[0] - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return tile


def _box(points: np.ndarray, pad: float, shape) -> tuple[int, int, int, int]:
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    h, w = shape[:2]
    return int(max(lo[0], 0)), int(max(lo[1], 0)), int(min(hi[0], w)), int(min(hi[1], h))


def hero(rows: list[tuple[str, np.ndarray, np.ndarray, str]], widths=(200, 300, 380)) -> np.ndarray:
    """Per subject (name, photo, shape, the expression it shows) a block: one row per rendering — the photo, then
    each base expression at strength 1 — of the face, a crop of the mouth and one of the eyes, both magnified at
    least 2× (nearest neighbour: every pixel as it is). Blocks side by side."""
    blocks = []
    for name, image, shape, source in rows:
        session = SynthesisSession(image, shape, source=source)
        renders = [image] + [session.render({e: 1.0}, exact=True).image for e in EXPRESSIONS]
        labels = [f"{name}: photo ({source})"] + [f"{e} 1" for e in EXPRESSIONS]
        size = float(np.sqrt(np.ptp(shape[:, 0]) * np.ptp(shape[:, 1])))
        face = _box(shape, 0.0, image.shape)
        m = 0.3 * (face[2] - face[0])
        face = (int(max(face[0] - m, 0)), int(max(face[1] - 1.2 * m, 0)), int(min(face[2] + m, image.shape[1])),
                int(min(face[3] + 0.6 * m, image.shape[0])))
        mouth = _box(shape[48:68], 0.1 * size, image.shape)
        mouth = (mouth[0], mouth[1], mouth[2], min(mouth[3] + int(0.1 * size), image.shape[0]))
        eyes = _box(shape[36:48], 0.06 * size, image.shape)
        lines = []
        for img, label in zip(renders, labels):
            tiles = []
            for box, width, nearest in ((face, widths[0], False), (mouth, widths[1], True), (eyes, widths[2], True)):
                crop = img[box[1]:box[3], box[0]:box[2]]
                k = width / crop.shape[1]
                if nearest:
                    k = max(2, int(round(k)))
                tile = cv2.resize(crop, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)
                if tile.ndim == 2:
                    tile = cv2.cvtColor(tile, cv2.COLOR_GRAY2BGR)
                tiles.append(cv2.copyMakeBorder(tile, 0, 0, 0, 3, cv2.BORDER_CONSTANT, value=(255, 255, 255)))
            h = max(t.shape[0] for t in tiles)
            line = np.hstack([cv2.copyMakeBorder(t, 0, h - t.shape[0], 0, 0, cv2.BORDER_CONSTANT,
                                                 value=(255, 255, 255)) for t in tiles])
            lines.append(_label(line, label))
        w = max(x.shape[1] for x in lines)
        blocks.append(np.vstack([cv2.copyMakeBorder(x, 0, 3, 0, w - x.shape[1], cv2.BORDER_CONSTANT,
                                                    value=(255, 255, 255)) for x in lines]))
    h = max(b.shape[0] for b in blocks)
    return np.hstack([cv2.copyMakeBorder(b, 0, h - b.shape[0], 0, 12, cv2.BORDER_CONSTANT, value=(255, 255, 255))
                      for b in blocks])


def main() -> None:
    scheme = load_scheme("face78")
    astro = read_image(resources.path("samples", "astronaut.png"))
    fit = fit_face(astro)
    biden = read_image(resources.path("samples", "biden.jpg"))
    biden_fit = fit_face(biden)
    rows = [("biden", biden, biden_fit.shape, "neutral"), ("astronaut", astro, fit.shape, "happy-moderate")]
    helen = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "faces" / "helen-test"
    for name in HELEN:  # two small faces (a mouth ~45 px wide), where the developers' data is at hand
        if (helen / f"{name}.jpg").is_file():
            shape, _ = load_shape(helen / f"{name}.pts", scheme)
            rows.append((f"helen {name}", read_image(helen / f"{name}.jpg"), shape, "neutral"))
    write_image(OUT / "hero.png", hero(rows))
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
