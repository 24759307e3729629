"""``mien gui --screenshot OUT.png --synth PHOTO --expression happy=0.8``: the synthesis view rendered offscreen."""

from __future__ import annotations

import numpy as np
import pytest

import resources
from engine.cli import main
from engine.files.imageio import read_image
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


def test_like_and_region_options_set_the_views_controls(qtbot, tmp_path, model_file, capsys):
    """--like REF --like-strength S --region R=S open the synthesis view with the copy and the factors set, and
    the preview renders them; a reference that cannot be read and a bad region are one line each."""
    import argparse

    from engine.expressions.expression import ExpressionModel
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import read_landmarks, write_landmarks
    from gui import cli

    model = ExpressionModel.load(model_file)
    scheme = load_scheme(model.scheme)
    pts = resources.path("samples", "einstein.pts")
    ref = tmp_path / "surprised.pts"
    write_landmarks(ref, model.target_shape(scheme.coerce(read_landmarks(pts))[0], "fear-extreme",
                                            {"surprise": 1.0}), scheme)
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    w = cli.build_window(p.parse_args(["--synth", str(resources.path("samples", "einstein.jpg")), "--expression-model",
                                       str(model_file), "--like", str(ref), "--like-strength", "0.6",
                                       "--region", "mouth=0,brows=1.5"]))
    qtbot.addWidget(w)
    params = w.synthesis.state.params
    assert params.like is not None and params.like.name == "surprised.pts" and params.like_strength == 0.6
    assert params.regions == {"mouth": 0.0, "brows": 1.5}
    frame = w.synthesis.wait_for_preview()
    assert frame.params.like is params.like and frame.params.regions == params.regions
    assert w.synthesis.region_sliders["brows"].value() == 150 and w.synthesis.like_slider.value() == 60
    photo = str(resources.path("samples", "einstein.jpg"))
    assert main(["gui", "--screenshot", str(tmp_path / "x.png"), "--synth", photo, "--expression-model",
                 str(model_file), "--like", str(tmp_path / "none.pts")]) == 2
    assert main(["gui", "--screenshot", str(tmp_path / "x.png"), "--region", "nose=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "none.pts" in err[0] and "nose" in err[1]
    assert not (tmp_path / "x.png").exists()


def test_zoom_and_split_options_frame_the_screenshot(qtbot, tmp_path, model_file):
    """--zoom mouth --split: the synthesis view opens on the mouth, split into before and after, its preview
    rendered for just that part."""
    import argparse

    from gui import cli

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    w = cli.build_window(p.parse_args(["--synth", str(resources.path("samples", "einstein.jpg")), "--expression-model",
                                       str(model_file), "--expression", "happy=1", "--zoom", "mouth", "--split"]))
    qtbot.addWidget(w)
    w.resize(1000, 640)
    w.show()
    qtbot.waitExposed(w)
    v = w.synthesis
    frame = v.wait_for_preview()
    assert v.framing == "mouth" and v.canvas.split == 0.5 and v.split_box.isChecked()
    x, y, mw, mh = v.zoom_rect("mouth")
    x0, y0, x1, y1 = frame.result.view.region
    assert x0 <= x + 1 and y0 <= y + 1 and x1 >= x + mw - 1 and y1 >= y + mh - 1  # the whole mouth is rendered
    assert (x1 - x0) * (y1 - y0) < 0.1 * 817 * 1024  # ... and little else
    with pytest.raises(SystemExit):
        p.parse_args(["--zoom", "nose"])
