"""Face detection (YuNet, Haar): nothing on blank images, boxes around real faces (HELEN truth), eyes inside the
box, YuNet's five points on the eyes, nose tip and mouth corners, the same answer on a 4× larger copy."""

import cv2
import numpy as np
import pytest

from engine.shapes.dataset import labelled_images
from engine.fitting.detect import DETECTORS, FaceDetection, detect_face, detect_faces_yunet
from engine.errors import FitError
from engine.files.imageio import read_image
from engine.shapes.shapes_io import read_landmarks


@pytest.mark.parametrize("detector", DETECTORS)
def test_blank_and_tiny_images_have_no_face(detector):
    assert detect_face(np.full((300, 400, 3), 127, np.uint8), detector) is None
    assert detect_face(np.zeros((8, 8), np.uint8), detector) is None


def test_unknown_detector_is_refused():
    with pytest.raises(FitError, match="unknown face detector"):
        detect_face(np.zeros((50, 50), np.uint8), "dlib")


@pytest.mark.parametrize("detector", DETECTORS)
def test_boxes_hold_real_faces(helen_test, detector):
    found = 0
    items = labelled_images(helen_test)[:12]
    for item in items:
        image, truth = read_image(item.image), read_landmarks(item.landmarks)
        det = detect_face(image, detector)
        if det is None:
            continue
        found += 1
        assert isinstance(det, FaceDetection)
        x, y, w, h = det.box
        cx, cy = truth[27:36].mean(axis=0)  # nose
        assert x < cx < x + w and y < cy < y + h
        eye_span = np.linalg.norm(truth[36] - truth[45])
        assert 1.0 < w / eye_span < 3.0
        if det.eyes is not None:
            (ax, ay), (bx, by) = det.eyes
            assert ax < bx and x <= ax <= x + w and x <= bx <= x + w
    assert found >= (12 if detector == "yunet" else 10)


def test_yunet_points_are_eyes_nose_tip_and_mouth_corners(helen_test):
    errors = []
    for item in labelled_images(helen_test)[:12]:
        image, truth = read_image(item.image), read_landmarks(item.landmarks)
        det = detect_faces_yunet(image)[0]
        assert det.detector == "yunet" and 0 < det.score <= 1 and det.angle == 0.0
        assert np.allclose(det.points[:2], det.eyes)
        marks = np.array([truth[36:42].mean(axis=0), truth[42:48].mean(axis=0), truth[30], truth[48], truth[54]])
        errors.append(np.linalg.norm(np.array(det.points) - marks, axis=1) / np.linalg.norm(truth[36] - truth[45]))
    errors = np.array(errors)
    assert np.median(errors) < 0.08 and errors.max() < 0.3  # measured: median 0.04 of the eye-corner distance


@pytest.mark.parametrize("detector", DETECTORS)
def test_large_photos_are_searched_downscaled_with_boxes_in_full_resolution(helen_test, detector):
    item = labelled_images(helen_test)[0]
    image = read_image(item.image)
    small = detect_face(image, detector)
    big = detect_face(cv2.resize(image, None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC), detector)
    assert small is not None and big is not None
    np.testing.assert_allclose(np.array(big.box) / 4, small.box, rtol=0.25, atol=8)
    if detector == "yunet":  # the points come back in full-resolution pixels too (within YuNet's own jitter
        # between a 200 px and a 320 px search: up to 5 px of the small photo, its eyes being 80 px apart)
        np.testing.assert_allclose((np.array(small.points) + 0.5) * 4 - 0.5, big.points, atol=24)


def test_grey_and_float_photos_are_detected_like_colour(helen_test):
    image = read_image(labelled_images(helen_test)[1].image)
    colour = detect_faces_yunet(image)[0]
    grey = detect_faces_yunet(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))[0]
    unit = detect_faces_yunet(image.astype(np.float32) / 255)[0]
    np.testing.assert_allclose(grey.points, colour.points, atol=4)
    np.testing.assert_allclose(unit.points, colour.points, atol=1)
