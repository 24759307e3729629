"""labelme files Mien writes, opened by labelme's own loader (``labelme.LabelFile``): it finds the photo from the
file's folder (``imagePath`` is relative to the JSON), checks the declared ``imageWidth`` / ``imageHeight`` against
it, and holds the points at Mien's + 0.5 px (labelme measures from the image corner). Each face of a photo is its
own ``group_id`` when read back. labelme imports PyQt5, so it runs in a child process (never beside PySide6)."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np

from engine.cli import main
from engine.shapes.annotations import read_file
from engine.shapes.shapes_io import write_landmarks
from tests.faces import face68
from tests.interop.clients import client

LOAD = """
import json, sys
import labelme
out = []
for path in sys.argv[1:]:
    f = labelme.LabelFile(path)
    out.append({"image_bytes": len(f.image_data), "shapes": [[s["label"], s["points"], s.get("group_id")]
                                                               for s in f.shapes]})
print(json.dumps(out))
"""


def labelme_load(*paths) -> list[dict]:
    """labelme's ``LabelFile(path)`` for each path, in a child process: image bytes read and shapes."""
    done = subprocess.run([sys.executable, "-c", LOAD, *map(str, paths)], capture_output=True, text=True, timeout=120,
                          env={"QT_QPA_PLATFORM": "offscreen", "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_labelme_opens_mien_files_written_into_another_folder(tmp_path, rng, capsys):
    client("labelme", "labelme")
    photos = tmp_path / "photos" / "sub"
    photos.mkdir(parents=True)
    cv2.imwrite(str(photos / "a.jpg"), np.zeros((700, 900, 3), np.uint8))
    truth = face68(rng)
    write_landmarks(photos / "a.pts", truth)
    out = tmp_path / "labels"
    assert main(["convert", str(tmp_path / "photos"), str(out), "--format", "labelme"]) == 0, capsys.readouterr().err
    (written,) = out.rglob("*.json")
    doc = json.loads(written.read_text())
    assert (doc["imageWidth"], doc["imageHeight"]) == (900, 700)
    (got,) = labelme_load(written)  # before: imagePath a bare name, not found from labels/sub/
    assert got["image_bytes"] == (photos / "a.jpg").stat().st_size
    assert [s[0] for s in got["shapes"]][:2] == ["jaw_00", "jaw_01"]
    np.testing.assert_allclose(np.array([s[1][0] for s in got["shapes"]]), truth + 0.5, atol=5.1e-5)


def test_two_faces_in_one_labelme_file_are_two_groups(tmp_path, rng):
    client("labelme", "labelme")
    cv2.imwrite(str(tmp_path / "two.jpg"), np.zeros((900, 900, 3), np.uint8))
    faces = [face68(rng, scale=0.5) - 150, face68(rng, scale=0.5) + 150]
    doc = {"version": "5.5.0", "flags": {}, "imagePath": "two.jpg", "imageData": None, "imageHeight": 900,
           "imageWidth": 900, "shapes": [{"label": str(i), "points": [[float(x) + 0.5, float(y) + 0.5]],
                                          "group_id": g + 1, "shape_type": "point", "flags": {}}
                                         for g, face in enumerate(faces) for i, (x, y) in enumerate(face)]}
    (tmp_path / "two.json").write_text(json.dumps(doc))
    (got,) = labelme_load(tmp_path / "two.json")  # labelme itself reads it (the photo, the shapes)
    assert len(got["shapes"]) == 136 and {s[2] for s in got["shapes"]} == {1, 2}
    report = read_file(tmp_path / "two.json")  # before: one face and 68 "label repeated" lines
    assert len(report.records) == 2 and report.skipped == []
    for rec, face in zip(report.records, faces):
        np.testing.assert_allclose(rec.points, face, atol=1e-9)
