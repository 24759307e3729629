"""NME, the evaluation summary and the fit / eval-asm / train-asm CLIs (one-line errors, exit 2)."""

import csv
import json

import cv2
import numpy as np
import pytest

from engine.fitting.asm_eval import INTERIOR_23, FaceScore, auc, box_holds_face, ced, nme, summarise
from engine.cli import main
from engine.shapes.dataset import labelled_images
from engine.errors import DatasetError
from engine.shapes.shapes_io import read_landmarks


def test_nme_is_mean_error_over_outer_eye_corner_distance(rng):
    truth = rng.uniform(0, 100, (68, 2))
    truth[36], truth[45] = (10.0, 50.0), (50.0, 80.0)  # 50 px apart
    pred = truth + [3.0, 4.0]  # every point 5 px off
    assert nme(pred, truth) == pytest.approx(0.1)
    pred2 = truth.copy()
    pred2[0] += [0.0, 68 * 0.5]  # one point 34 px off → mean 0.5 px
    assert nme(pred2, truth) == pytest.approx(0.01)
    assert nme(pred2, truth, INTERIOR_23) == 0.0  # point 0 (jaw) is not interior


def test_interior_points_are_the_23_named_ones():
    assert len(INTERIOR_23) == 23 == len(set(INTERIOR_23))
    assert {31, 33, 35, 36, 51, 54, 57, 62, 66} <= set(INTERIOR_23) and 0 not in INTERIOR_23


def test_summary_counts_failures_misses_and_wrong_boxes():
    scores = [FaceScore("a", 0.05, 0.03, True, 10.0, 5.0), FaceScore("b", 0.20, 0.15, False, 12.0, 7.0, False),
              FaceScore("c", 0.07, 0.04, True, 11.0, 6.0), FaceScore("d", 0.04, 0.02, True, 30.0, 9.0),
              FaceScore("e", 0.06, 0.03, True, 14.0, 8.0, box_ok=False)]  # an ear: a failure whatever its NME
    s = summarise(scores)
    assert s["n"] == 5 and s["detector_misses"] == 1 and s["detector_wrong_boxes"] == 1
    assert s["failures"] == 2 and s["failure_rate"] == 0.4 and s["failure_rate_detected"] == 0.0
    assert s["nme_mean"] == pytest.approx(0.084) and s["nme_median"] == pytest.approx(0.06)
    assert s["nme_mean_detected"] == pytest.approx(0.16 / 3)  # a, c, d: the rightly detected faces
    assert s["detect_ms_median"] == 12.0 and s["fit_ms_median"] == 7.0
    with pytest.raises(DatasetError):
        summarise([])


def test_ced_and_auc_by_hand():
    errors = np.array([0.01, 0.02, 0.04, 0.09])
    thresholds, fractions = ced(errors)
    assert len(thresholds) == 81 and thresholds[-1] == pytest.approx(0.08)
    assert fractions[10] == 0.25 and fractions[19] == 0.25 and fractions[20] == 0.5 and fractions[80] == 0.75
    # Area under the step function on [0, 0.08], over 0.08: (0.07 + 0.06 + 0.04 + 0) / 4 / 0.08.
    assert auc(errors) == pytest.approx(0.17 / 4 / 0.08)
    area = np.trapezoid(*ced(errors, step=1e-5)[::-1]) / 0.08
    assert auc(errors) == pytest.approx(area, abs=1e-3)


def test_box_holds_face_rejects_ears_and_far_faces():
    truth = np.array([[100.0, 100.0], [180.0, 100.0], [140.0, 200.0], [110, 170], [170, 170]])  # ~80 × 100 face
    assert box_holds_face((90, 80, 100, 120), truth)
    assert not box_holds_face((190, 80, 60, 120), truth)  # beside the face
    assert not box_holds_face((135, 140, 10, 10), truth)  # a tiny box on the nose
    assert not box_holds_face((-400, -400, 1200, 1200), truth)  # the whole scene


def test_fit_cli_writes_landmarks_and_overlay(helen_test, tmp_path):
    item = labelled_images(helen_test)[3]
    out, show = tmp_path / "face.pts", tmp_path / "face.png"
    assert main(["fit", str(item.image), "-o", str(out), "--show", str(show)]) == 0
    shape, truth = read_landmarks(out), read_landmarks(item.landmarks)
    assert shape.shape == (68, 2)  # .pts as other tools read it: the 68 iBUG points (--scheme face78: all 78)
    assert nme(shape, truth) < 0.15
    assert main(["fit", str(item.image), "-o", str(tmp_path / "f78.ljson"), "--scheme", "face78"]) == 0
    np.testing.assert_allclose(read_landmarks(tmp_path / "f78.ljson")[:68], shape, atol=1e-3)
    overlay = cv2.imread(str(show))
    assert overlay.shape[:2] == cv2.imread(str(item.image)).shape[:2]
    assert ((overlay[..., 2] > 200) & (overlay[..., 1] < 60)).any()  # red landmark dots drawn


def test_fit_cli_blank_image_exits_2_unless_a_box_is_given(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 200, 3), 128, np.uint8))
    out = tmp_path / "blank.pts"
    assert main(["fit", str(blank), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no face found" in err[0]
    assert not out.exists()
    assert main(["fit", str(blank), "-o", str(out), "--init-box", "40,40,120,120"]) == 0
    assert read_landmarks(out).shape == (68, 2)
    assert main(["fit", str(blank), "--init-box", "40,40,-5,120"]) == 2


def test_eval_asm_json_per_face_and_plot(helen_test, capsys, tmp_path):
    per_face, plot = tmp_path / "faces.csv", tmp_path / "ced.png"
    assert main(["eval-asm", str(helen_test), "--json", "--limit", "4", "--per-face", str(per_face),
                 "--plot", str(plot)]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)  # stdout holds the JSON alone; progress went to stderr
    assert "eval-asm [" in captured.err and "done" in captured.err
    for key in ("n", "nme_mean", "nme_median", "nme_interior23", "failure_rate", "detector_misses",
                "detector_wrong_boxes", "auc_0.08", "detect_ms_median", "fit_ms_median"):
        assert key in out
    assert out["n"] == 4 and 0 < out["nme_mean"] < 0.2
    rows = list(csv.DictReader(per_face.open()))
    assert [r["name"] for r in rows] == [it.name for it in labelled_images(helen_test)[:4]]
    e = np.array([float(r["nme"]) for r in rows])
    assert out["nme_mean"] == pytest.approx(e.mean(), abs=1e-6)
    assert out["auc_0.08"] == pytest.approx(auc(e), abs=1e-5)
    assert out["ced"]["fraction"][-1] == pytest.approx((e <= 0.08).mean())
    picture = cv2.imread(str(plot))
    assert picture is not None and picture.shape == (480, 640, 3)
    assert ((picture[..., 0] > 150) & (picture[..., 2] < 80)).sum() > 200  # the blue CED curve is drawn


def test_train_asm_cli_on_a_small_set(helen_train, tmp_path, capsys):
    # 12 faces copied by link, classic only: checks the command end to end, not accuracy.
    folder = tmp_path / "faces"
    folder.mkdir()
    for item in labelled_images(helen_train)[:12]:
        (folder / item.image.name).symlink_to(item.image)
        (folder / item.landmarks.name).symlink_to(item.landmarks)
    model = tmp_path / "m.npz"
    assert main(["train-asm", str(folder), "-o", str(model), "--classic-only"]) == 0
    assert model.exists() and "trained on 12 faces" in capsys.readouterr().out
    assert main(["train-asm", str(tmp_path / "nothing"), "-o", str(model)]) == 2


def test_fit_cli_json_gives_confidence_and_a_box_on_nothing_warns(helen_test, tmp_path, capsys):
    item = labelled_images(helen_test)[3]
    assert main(["fit", str(item.image), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert len(out["points"]) == 78 and out["detection"]["detector"] == "yunet" and len(out["detection"]["points"]) == 5
    assert out["confidence"] > 0.7 and not out["probably_wrong"] and "warning" not in captured.err
    truth = read_landmarks(item.landmarks)
    assert nme(np.array(out["points"])[:68], truth) < 0.08
    # The face on the left, an empty wall on the right, the box drawn on the wall: the fit says it is probably wrong.
    face = cv2.imread(str(item.image))
    h, w = face.shape[:2]
    photo = tmp_path / "wall.png"
    cv2.imwrite(str(photo), np.hstack([face, np.full((h, 2 * w, 3), 140, np.uint8)]))
    assert main(["fit", str(photo), "--json", "--init-box", f"{1.5 * w:.0f},{0.1 * h:.0f},{0.8 * w:.0f},{0.8 * h:.0f}"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["probably_wrong"] and out["confidence"] < 0.5
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mien fit: warning:") and "probably wrong" in lines[0]
