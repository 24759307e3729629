"""Detection and fitting on the bundled sample photos, against positions read off the pictures by hand."""

import cv2
import numpy as np
import pytest

import resources
from engine.fitting.detect import detect_face, detect_face_haar, detect_faces_yunet
from engine.files.imageio import read_image

# astronaut.png (512×512): her face spans about x 180–270, y 65–165; eyes near (203, 102) and (246, 103).
ASTRONAUT_FACE_CENTRE = np.array([224.0, 115.0])
ASTRONAUT_EYES = np.array([[203.0, 102.0], [246.0, 103.0]])


@pytest.mark.parametrize("detector", ["yunet", "haar"])
def test_astronaut_detection_is_her_face_not_the_shuttle(detector):
    det = detect_face(read_image(resources.path("samples", "astronaut.png")), detector)
    assert det is not None and det.detector == detector
    assert np.linalg.norm(det.centre - ASTRONAUT_FACE_CENTRE) < 25
    assert 60 < det.box[2] < 140


def test_astronaut_fit_lands_on_her_eyes():
    from engine.fitting.asm_fitting import fit_face

    fit = fit_face(read_image(resources.path("samples", "astronaut.png")))
    pupils = fit.shape[[68, 69]]  # face78 pupils: image-left (her right) first
    assert np.linalg.norm(pupils - ASTRONAUT_EYES, axis=1).max() < 8


# einstein.jpg (817×1024): his face is small (outer eye corners ≈ 45 px apart) and tilted ≈ 18° (his left eye lower);
# the upright cascades found only a false box on the lectern. einstein.pts holds 68 points placed by hand.
def _einstein():
    from engine.shapes.shapes_io import read_landmarks

    return read_image(resources.path("samples", "einstein.jpg")), read_landmarks(resources.path("samples", "einstein.pts"))


def test_einstein_detection_is_his_tilted_face_with_his_eyes():
    image, truth = _einstein()
    det = detect_face_haar(image)
    assert det is not None and det.eyes is not None
    eyes = np.array([truth[36:42].mean(axis=0), truth[42:48].mean(axis=0)])  # eye centres from the hand points
    assert np.linalg.norm(np.array(det.eyes) - eyes, axis=1).max() < 6
    assert np.linalg.norm(det.centre - truth.mean(axis=0)) < 25
    tilt = np.degrees(np.arctan2(*(truth[45] - truth[36])[::-1]))  # ≈ 18°
    assert abs(np.degrees(det.angle) - tilt) < 6


def test_einstein_fit_lands_on_his_face():
    from engine.fitting.asm import load_default_asm
    from engine.fitting.asm_eval import nme
    from engine.fitting.asm_fitting import fit_face
    from engine.shapes.scheme import load_scheme

    image, truth = _einstein()
    model = load_default_asm()
    fit = fit_face(image, model)
    # Measured 0.149 (from the lectern box it was > 3); his open mouth and deep-set eyes keep it above HELEN's 0.045.
    assert nme(load_scheme(model.scheme).project_to(fit.shape, "ibug68"), truth) < 0.20


@pytest.mark.parametrize("degrees", [30.0, -30.0])
def test_rotated_astronaut_is_found_with_its_rotation(degrees):
    image = read_image(resources.path("samples", "astronaut.png"))
    m = cv2.getRotationMatrix2D(tuple(ASTRONAUT_FACE_CENTRE), degrees, 1.0)  # counter-clockwise on screen
    turned = cv2.warpAffine(image, m, image.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)
    eyes = ASTRONAUT_EYES @ m[:, :2].T + m[:, 2]
    det = detect_face_haar(turned)
    assert det is not None and det.eyes is not None
    assert np.linalg.norm(np.array(det.eyes) - eyes, axis=1).max() < 5
    tilt = np.degrees(np.arctan2(*(eyes[1] - eyes[0])[::-1]))  # image axes: ≈ -degrees
    assert abs(np.degrees(det.angle) - tilt) < 5


def test_box_start_turns_with_the_detection_angle():
    from engine.fitting.asm import load_default_asm
    from engine.fitting.detect import FaceDetection

    model = load_default_asm()
    box = (180.0, 65.0, 90.0, 90.0)
    upright = model.starts.from_box(model.frame, FaceDetection(box).box)
    angle = np.radians(25.0)
    turned = model.starts.from_box(model.frame, FaceDetection(box, angle=angle).box, angle)
    c, s = np.cos(angle), np.sin(angle)
    centre = np.array([box[0] + box[2] / 2, box[1] + box[3] / 2])
    np.testing.assert_allclose(turned, (upright - centre) @ np.array([[c, -s], [s, c]]).T + centre, atol=1e-9)


def test_box_params_invert_the_turned_box_start():
    from engine.fitting.start_poses import box_params, from_box

    rng = np.random.default_rng(3)
    anchor = np.array([30.0, 40.0])
    for _ in range(5):
        p = np.array([rng.uniform(0.5, 2.0), rng.uniform(-0.3, 0.3), *rng.uniform(-0.2, 0.2, 2)])
        box, angle = tuple(rng.uniform(50, 200, 4)), rng.uniform(-0.6, 0.6)
        np.testing.assert_allclose(box_params(from_box(p, box, anchor, angle), box, anchor, angle), p, atol=1e-9)

