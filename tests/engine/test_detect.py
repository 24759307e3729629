"""Haar face detection: nothing on blank images, boxes around real faces (HELEN truth), eyes inside the box."""

import numpy as np

from engine.dataset import labelled_images
from engine.detect import FaceDetection, detect_face
from engine.imageio import read_image
from engine.shapes_io import read_landmarks


def test_blank_and_tiny_images_have_no_face():
    assert detect_face(np.full((300, 400, 3), 127, np.uint8)) is None
    assert detect_face(np.zeros((8, 8), np.uint8)) is None


def test_boxes_hold_real_faces(helen_test):
    found = 0
    items = labelled_images(helen_test)[:12]
    for item in items:
        image, truth = read_image(item.image), read_landmarks(item.landmarks)
        det = detect_face(image)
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
    assert found >= 10


def test_large_photos_are_searched_downscaled_with_boxes_in_full_resolution(helen_test):
    import cv2

    item = labelled_images(helen_test)[0]
    image = read_image(item.image)
    small = detect_face(image)
    big = detect_face(cv2.resize(image, None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC))
    assert small is not None and big is not None
    np.testing.assert_allclose(np.array(big.box) / 4, small.box, rtol=0.25, atol=8)
