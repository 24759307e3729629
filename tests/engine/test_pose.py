"""Head yaw taken out of landmarks before the shape is read: learnt on helen-train, checked on helen-test."""

from __future__ import annotations

import numpy as np
import pytest

import resources
from engine.errors import ModelError
from engine.expressions.expression import load_default_expression_model
from engine.expressions.pose import YawModel, bundled_yaw, fit_yaw_folder, yaw_indicator
from engine.expressions.recognition import Recogniser
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks


def test_the_bundled_model_is_what_helen_train_gives(helen_train, tmp_path):
    fitted, bundled = fit_yaw_folder(helen_train), bundled_yaw()
    assert np.allclose(fitted.mean, bundled.mean, atol=1e-9) and np.allclose(fitted.beta, bundled.beta, atol=1e-9)
    assert np.allclose(fitted.gamma, bundled.gamma, atol=1e-9) and fitted.stable == bundled.stable
    fitted.save(tmp_path / "yaw.npz")
    again = YawModel.load(tmp_path / "yaw.npz")
    assert np.array_equal(again.beta, fitted.beta) and np.array_equal(again.gamma, fitted.gamma)
    # the mean frame is upright: outer eye corners level, one unit apart
    assert np.allclose(bundled.mean[[36, 45]], [[-0.5, 0.0], [0.5, 0.0]], atol=1e-9)


def test_a_frontal_face_is_left_alone_and_a_turn_is_undone(helen_test):
    yaw, scheme = bundled_yaw(), load_scheme("face78")
    shape = scheme.complete_shape(read_landmarks(helen_test / "2978322154_2.pts"))
    assert yaw.frontalise(shape).shape == shape.shape
    # a mirror-symmetric face is frontal: left as it is (to rounding: the frame it is aligned in is nearly symmetric)
    mirrored = yaw.mean[list(scheme.mirror)] * (-1, 1)
    base = (yaw.mean + mirrored) / 2.0
    photo = base * 90 + (200, 150)
    assert abs(yaw_indicator(base)) < 1e-12
    assert np.abs(yaw.frontalise(photo) - photo).max() < 0.2  # px, at 90 px between the outer eye corners
    # a turn of the model's own kind (u0 β + u0² γ) is undone to first order
    u0 = 0.15
    turned = base + u0 * yaw.beta + u0 * u0 * yaw.gamma
    back = yaw.frontalise(turned * 90 + (200, 150))
    before = np.abs(turned - base).max() * 90
    assert np.abs(back - (base * 90 + (200, 150))).max() < 0.35 * before


def test_turned_heads_in_the_wild_read_less_like_odd_expressions(helen_test):
    """On helen-test (never fitted on): in the quarter of faces turned most, the shape recogniser reads neutral or
    happy (what most photos show) far more often after frontalising; frontal faces read as before. Measured at
    commit: turned quarter 0.53 → 0.78, frontal quarter 0.65 → 0.66, all faces 0.66 → 0.75."""
    yaw, scheme = bundled_yaw(), load_scheme("face78")
    rec = Recogniser(load_default_expression_model())
    u, before, after = [], [], []
    for pts in sorted(helen_test.glob("*.pts")):
        s = scheme.complete_shape(read_landmarks(pts))
        u.append(abs(yaw_indicator(s)))
        before.append(rec.recognise(s).base in ("neutral", "happy"))
        after.append(rec.recognise(yaw.frontalise(s)).base in ("neutral", "happy"))
    u, before, after = np.array(u), np.array(before), np.array(after)
    turned, frontal = u >= np.quantile(u, 0.75), u <= np.quantile(u, 0.25)
    assert after[turned].mean() >= before[turned].mean() + 0.1
    assert after[frontal].mean() >= before[frontal].mean() - 0.05


def test_a_bad_yaw_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError):
        YawModel.load(tmp_path / "absent.npz")
    with pytest.raises(ModelError):
        YawModel.load(resources.path("models", "asm-face78.npz"))  # another kind of model
