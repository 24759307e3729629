"""Detection and fitting on the bundled sample photos, against positions read off the pictures by hand."""

import numpy as np

import resources
from engine.detect import detect_face
from engine.imageio import read_image

# astronaut.png (512×512): her face spans about x 180–270, y 65–165; eyes near (203, 102) and (246, 103).
ASTRONAUT_FACE_CENTRE = np.array([224.0, 115.0])
ASTRONAUT_EYES = np.array([[203.0, 102.0], [246.0, 103.0]])


def test_astronaut_detection_is_her_face_not_the_shuttle():
    det = detect_face(read_image(resources.path("samples", "astronaut.png")))
    assert det is not None
    assert np.linalg.norm(det.centre - ASTRONAUT_FACE_CENTRE) < 25
    assert 60 < det.box[2] < 140


def test_astronaut_fit_lands_on_her_eyes():
    from engine.asm import load_default_asm

    fit = load_default_asm().fit(read_image(resources.path("samples", "astronaut.png")))
    pupils = fit.shape[[68, 69]]  # face78 pupils: image-left (her right) first
    assert np.linalg.norm(pupils - ASTRONAUT_EYES, axis=1).max() < 8
