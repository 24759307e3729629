"""COCO keypoint files Mien writes, read by pycocotools (the reference COCO API, which detectron2 and mmpose use):
coordinates exact, one image entry per photo, photos found from the file's folder, and COCOeval with the face
sigmas Mien documents (:func:`engine.shapes.coco.oks_sigmas`)."""

from __future__ import annotations

import contextlib
import io
import json

import cv2
import numpy as np

from engine.cli import main
from engine.shapes.coco import oks_sigmas
from engine.shapes.landmark_formats import format_labelme
from engine.shapes.shapes_io import write_landmarks
from tests.faces import face68
from tests.interop.clients import client


def faces_in_photos(tmp_path, rng):
    """photos/: a.jpg with two faces (labelme, two group_ids), b.jpg with one (.pts), c.jpg with one (.pts)."""
    photos = tmp_path / "photos"
    photos.mkdir()
    truth = {}
    for name, (w, h) in {"a": (900, 700), "b": (640, 800), "c": (800, 800)}.items():
        cv2.imwrite(str(photos / f"{name}.jpg"), np.zeros((h, w, 3), np.uint8))
    two = [face68(rng, scale=0.5) - 150, face68(rng, scale=0.5) + 100]
    doc = json.loads(format_labelme(two[0], [str(i) for i in range(68)], "a.jpg", (900, 700)))
    second = json.loads(format_labelme(two[1], [str(i) for i in range(68)], "a.jpg", (900, 700)))["shapes"]
    for sh in doc["shapes"]:
        sh["group_id"] = 1
    for sh in second:
        sh["group_id"] = 2
    doc["shapes"] += second
    (photos / "a.json").write_text(json.dumps(doc))
    truth["a"] = two
    for name in ("b", "c"):
        truth[name] = [face68(rng)]
        write_landmarks(photos / f"{name}.pts", truth[name][0])
    return photos, truth


def test_pycocotools_reads_mien_coco_exactly_and_once_per_photo(tmp_path, rng, capsys):
    coco_mod = client("pycocotools.coco", "pycocotools")
    photos, truth = faces_in_photos(tmp_path, rng)
    out = tmp_path / "ann" / "faces.json"  # not beside the photos
    assert main(["convert", str(photos), str(out), "--format", "coco"]) == 0, capsys.readouterr().err
    with contextlib.redirect_stdout(io.StringIO()):
        coco = coco_mod.COCO(str(out))
    assert len(coco.getImgIds()) == 3  # a.jpg once, though it shows two faces
    assert len(coco.getAnnIds()) == 4
    names = coco.loadCats(coco.getCatIds())[0]["keypoints"]
    assert names[:2] == ["jaw_00", "jaw_01"] and len(names) == 68  # 68 points, named as iBUG's, by count
    skeleton = coco.loadCats(coco.getCatIds())[0]["skeleton"]
    assert [1, 2] in skeleton and all(1 <= a <= 68 and 1 <= b <= 68 for a, b in skeleton)
    for img in coco.loadImgs(coco.getImgIds()):
        stem = img["file_name"].rsplit("/", 1)[-1].split(".")[0]
        photo = cv2.imread(str(out.parent / img["file_name"]))  # the photo, from the COCO file's folder
        assert photo is not None, img["file_name"]
        assert (img["width"], img["height"]) == (photo.shape[1], photo.shape[0])
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        got = sorted((np.array(a["keypoints"]).reshape(-1, 3) for a in anns), key=lambda k: k[0, 0])
        want = sorted(truth[stem], key=lambda s: s[0, 0])
        assert len(got) == len(want)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g[:, :2], w, atol=5.1e-5)  # 0-based pixel centres (.pts keeps 4 decimals)
            assert (g[:, 2] == 2).all()


def test_cocoeval_with_the_documented_face_sigmas(tmp_path, rng, capsys):
    client("pycocotools.coco", "pycocotools")
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    photos, truth = faces_in_photos(tmp_path, rng)
    gt_path = tmp_path / "gt.json"
    assert main(["convert", str(photos), str(gt_path), "--format", "coco"]) == 0, capsys.readouterr().err
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(gt_path))

    def score(noise_px: float) -> float:
        dets = []
        for ann in gt.loadAnns(gt.getAnnIds()):
            kp = np.array(ann["keypoints"], float).reshape(-1, 3)
            kp[:, :2] += rng.normal(scale=noise_px, size=(len(kp), 2))
            dets.append({"image_id": ann["image_id"], "category_id": ann["category_id"], "score": 1.0,
                         "keypoints": kp.ravel().tolist()})
        with contextlib.redirect_stdout(io.StringIO()):
            ev = COCOeval(gt, gt.loadRes(dets), iouType="keypoints")
            ev.params.kpt_oks_sigmas = oks_sigmas(68)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        return float(ev.stats[0])  # AP over OKS 0.50:0.95

    perfect, near, far = score(0.0), score(2.0), score(40.0)
    assert perfect == 1.0  # the ground truth scores itself perfectly
    assert far < near < perfect  # and the score falls with the error, as OKS should
    assert far < 0.1
