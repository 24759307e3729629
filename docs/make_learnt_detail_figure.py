"""Rebuild README's learnt-detail figure: a helen-test face and Biden made happy with the warp alone, with the
bundled model's strain folds, and with a model that learnt its happy ratio image from photos (Biden's two
portraits as one person's neutral and happy, beside 10 CK+ people with landmarks only); then the helen face under
`animate --like` a clip of Biden (neutral, then smiling), the warp alone and with the clip's ratio images
(run from the repo root; needs ../shared).

    .venv/bin/python docs/make_learnt_detail_figure.py
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from engine.expressions.expression import ExpressionModel
from engine.files.imageio import read_image, write_image
from engine.fitting.asm import load_default_asm
from engine.fitting.asm_fitting import AsmFitter
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape, write_landmarks
from engine.warping.synthesis import SynthesisSession

OUT = Path(__file__).parent / "figures"
SHARED = Path(__file__).resolve().parents[1].parent / "shared"
HELEN = SHARED / "data" / "faces" / "helen-test"
FACE = "2975463532_1"


def _label(tile: np.ndarray, text: str, height: int = 22) -> np.ndarray:
    tile = cv2.copyMakeBorder(tile, 0, height, 1, 1, cv2.BORDER_CONSTANT, value=(255, 255, 255))
    cv2.putText(tile, text, (5, tile.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return tile


def _crop(image, shape, height=320):
    e = np.linalg.norm(shape[45] - shape[36])
    lo, hi = shape.min(axis=0), shape.max(axis=0)
    x0, y0 = int(max(lo[0] - 0.1 * e, 0)), int(max(lo[1] - 0.3 * e, 0))
    x1, y1 = int(min(hi[0] + 0.1 * e, image.shape[1])), int(min(hi[1] + 0.05 * e, image.shape[0]))
    z = height / (y1 - y0)
    return cv2.resize(image[y0:y1, x0:x1], None, fx=z, fy=z, interpolation=cv2.INTER_CUBIC)


def learnt_model(tmp: Path) -> ExpressionModel:
    from engine.cli import main

    ds = tmp / "dataset"
    ck = SHARED / "data" / "ckplus-expressions"
    for person in sorted(p for p in ck.iterdir() if p.is_dir())[:10]:
        shutil.copytree(person, ds / person.name)
    fitter = AsmFitter(load_default_asm())
    (ds / "biden").mkdir()
    for expr, photo in (("neutral", "biden.jpg"), ("happy-extreme", "mouths/biden-smile.jpg")):
        image = cv2.imread(str(SHARED / "samples" / photo))
        cv2.imwrite(str(ds / "biden" / f"{expr}.png"), image)
        write_landmarks(ds / "biden" / f"{expr}.pts", fitter.fit(image).shape[:68], load_scheme("ibug68"))
    main(["train-expressions", str(ds), "-o", str(tmp / "model.npz"), "--regularisation", "0.1"])
    return ExpressionModel.load(tmp / "model.npz")


def still_rows(model):
    fitter = AsmFitter(load_default_asm())
    helen_shape, _ = load_shape(HELEN / f"{FACE}.pts", load_scheme("face78"))
    biden = read_image(SHARED / "samples" / "biden.jpg")
    faces = [(read_image(HELEN / f"{FACE}.jpg"), helen_shape, 2.0), (biden, fitter.fit(biden).shape, 1.0)]
    rows = []
    for image, shape, _ in faces:
        tiles = []
        for name, m, detail in (("warp alone", model, 0.0), ("strain folds (bundled)", replace(model, skin=None), 1.0),
                                ("learnt ratio", model, 1.0)):
            r = SynthesisSession(image, shape, m, source="neutral", detail=detail).render({"happy": 1.0}, exact=True)
            tiles.append(_label(_crop(r.image, r.target_shape), f"happy 1, {name}"))
        rows.append(np.hstack(tiles))
    return rows


def video_row(tmp: Path):
    from engine.commands._common import load_model
    from engine.commands.animate import like_targets
    from engine.warping.face_parts import FaceParts
    from engine.workflows.video_detail import VideoDetail, most_neutral_frame
    from engine.workflows.workflow import Renderer, load_photo

    a = cv2.imread(str(SHARED / "samples" / "biden.jpg"))
    b = cv2.resize(cv2.imread(str(SHARED / "samples" / "mouths" / "biden-smile.jpg")), (a.shape[1], a.shape[0]),
                   interpolation=cv2.INTER_AREA)
    clip = tmp / "biden.avi"
    vw = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), 10, (a.shape[1], a.shape[0]))
    for im in [a, a, a, b, b, b, b]:
        vw.write(im)
    vw.release()
    model = load_model(None)
    photo = load_photo(HELEN / f"{FACE}.jpg", model.scheme, landmarks=HELEN / f"{FACE}.pts")
    renderer = Renderer(photo, model, "neutral", detail=0.0)
    tracked: list = []
    targets = like_targets(renderer, clip, 4, 1.0, {}, tracked=tracked)
    frames, shapes, _ = tracked
    detail = VideoDetail(frames, shapes, most_neutral_frame(model, frames, shapes),
                         FaceParts.from_scheme(load_scheme(model.scheme)))
    tiles = []
    for k in (1, 5):
        plain = renderer.render(targets[k])
        tiles.append(_label(_crop(plain.image, plain.target_shape), f"--like clip frame {k}, warp alone"))
        detail.apply(plain, k)
        tiles.append(_label(_crop(plain.image, plain.target_shape), f"frame {k}, its ratio image"))
    return np.hstack(tiles)


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="mien-learnt-") as tmp:
        tmp = Path(tmp)
        model = learnt_model(tmp)
        rows = still_rows(model) + [video_row(tmp)]
    width = max(r.shape[1] for r in rows)
    rows = [cv2.copyMakeBorder(r, 0, 4, 0, width - r.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255))
            for r in rows]
    write_image(OUT / "learnt-detail.jpg", np.vstack(rows))


if __name__ == "__main__":
    main()
