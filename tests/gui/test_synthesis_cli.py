"""``mien gui --screenshot OUT.png --synth PHOTO --expression happy=0.8``: the synthesis view rendered offscreen."""

from __future__ import annotations

import numpy as np
import pytest

import resources
from engine.cli import main
from engine.imageio import read_image
from tests.gui.test_synthesis_view import expression_model  # noqa: F401  (fixture)


@pytest.fixture
def model_file(expression_model, tmp_path):  # noqa: F811
    path = tmp_path / "expressions.npz"
    expression_model.save(path)
    return path


def shot(tmp_path, name, *extra) -> np.ndarray:
    out = tmp_path / name
    argv = ["gui", "--screenshot", str(out), "--size", "1000x640", "--synth",
            str(resources.path("samples", "einstein.jpg")), *extra]
    assert main(argv) == 0
    return read_image(out)


def test_screenshot_before_and_after_differ_only_in_the_photo(qapp, tmp_path, model_file):
    after = shot(tmp_path, "after.png", "--expression", "happy=0.8", "--expression-model", str(model_file))
    before = shot(tmp_path, "before.png", "--expression", "happy=0.8", "--expression-model", str(model_file),
                  "--before")
    assert after.shape[:2] == (640, 1000)
    changed = np.abs(after.astype(int) - before).sum(axis=2) > 30
    xs = np.nonzero(changed)[1]
    assert changed.sum() > 500  # the face moved
    assert xs.max() < 0.75 * after.shape[1]  # ... and only in the photo, left of the control panel


def test_bad_expression_option_is_a_clear_error(qapp, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["gui", "--screenshot", str(tmp_path / "x.png"), "--synth", "x.jpg", "--expression", "joy=0.5"])
    assert "unknown 'joy'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["gui", "--screenshot", str(tmp_path / "x.png"), "--synth", "x.jpg", "--expression", "happy=2"])


def test_missing_photo_is_one_line_and_exit_2(qapp, tmp_path, capsys, model_file):
    assert main(["gui", "--screenshot", str(tmp_path / "x.png"), "--synth", str(tmp_path / "none.jpg"),
                 "--expression-model", str(model_file)]) == 2
    assert "no such file" in capsys.readouterr().err
