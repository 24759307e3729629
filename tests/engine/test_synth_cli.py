"""`mien synth` end to end on the bundled sample, and its one-line errors (exit 2, nothing written)."""

import numpy as np
import pytest

import resources
from engine.cli import main
from engine.commands.synth import parse_targets
from engine.errors import MienError
from engine.files.imageio import read_image
from engine.shapes.shapes_io import read_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


def test_parse_targets():
    assert parse_targets("happy", 0.8, ["surprise=0.3"]) == {"happy": 0.8, "surprise": 0.3}
    assert parse_targets("sad-moderate", None, []) == {"sad": 0.5}
    assert parse_targets("neutral", None, []) == {}
    with pytest.raises(MienError, match="unknown expression"):
        parse_targets("grumpy", 1, [])
    with pytest.raises(MienError, match="EXPRESSION=STRENGTH"):
        parse_targets("happy", 1, ["surprise"])


def test_synth_on_the_sample(tmp_path, capsys):
    out, pts = tmp_path / "happy.png", tmp_path / "happy.pts"
    rc = main(["synth", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--expression", "happy", "--strength",
               "0.8", "-o", str(out), "--save-landmarks", str(pts)])
    assert rc == 0, capsys.readouterr().err
    src, res = read_image(EINSTEIN), read_image(out)
    assert res.shape == src.shape and res.dtype == src.dtype
    before, after = read_landmarks(EINSTEIN_PTS), read_landmarks(pts)
    assert after.shape == (68, 2)  # answered in the scheme the user gave
    moved = np.linalg.norm(after - before, axis=1)
    eye = np.linalg.norm(before[36] - before[45])
    assert moved[48:68].mean() > 0.02 * eye  # the mouth moves
    assert moved[27:31].mean() < moved[48:68].mean()  # the nose bridge moves less than the mouth
    # Far background (image corners) is unchanged.
    diff = np.abs(res.astype(int) - src.astype(int))
    assert diff[:40, :40].max() <= 2 and diff[-40:, -40:].max() <= 2
    # The mouth region changed.
    x0, y0 = before[48:60].min(axis=0).astype(int)
    x1, y1 = before[48:60].max(axis=0).astype(int)
    assert diff[y0:y1, x0:x1].mean() > 3


@pytest.mark.parametrize("case", ["text_as_jpg", "wrong_count", "nan", "unknown_expression", "strength"])
def test_synth_errors_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, case):
    image, marks, expr, strength = EINSTEIN, EINSTEIN_PTS, "happy", "0.8"
    if case == "text_as_jpg":
        image = tmp_path / "fake.jpg"
        image.write_text("not an image")
    elif case == "wrong_count":
        marks = tmp_path / "few.pts"
        marks.write_text("1 2\n3 4\n5 6\n")
    elif case == "nan":
        marks = tmp_path / "nan.pts"
        lines = EINSTEIN_PTS.read_text().splitlines()
        lines[5] = "nan nan"
        marks.write_text("\n".join(lines))
    elif case == "unknown_expression":
        expr = "grumpy"
    elif case == "strength":
        strength = "7"
    out = tmp_path / "out.png"
    rc = main(["synth", str(image), "--landmarks", str(marks), "--expression", expr, "--strength", strength,
               "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "error" in err
    assert not out.exists() and list(tmp_path.glob(".out*")) == []


def test_synthesize_takes_a_68_point_shape_like_target_shape():
    from engine.shapes.scheme import load_scheme
    from engine.warping.synthesis import synthesize

    image, pts = read_image(EINSTEIN), read_landmarks(EINSTEIN_PTS)
    derived = load_scheme("face78").derive_from(pts, "ibug68")[0]
    got = synthesize(image, pts, targets={"happy": 0.8}, exact=False)
    want = synthesize(image, derived, targets={"happy": 0.8}, exact=False)
    np.testing.assert_array_equal(got.source_shape, derived)
    np.testing.assert_array_equal(got.image, want.image)


def test_synth_json_says_what_was_asked_and_what_was_done(tmp_path, capsys):
    import json

    out, pts = tmp_path / "s.png", tmp_path / "s.pts"
    rc = main(["synth", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--from", "neutral", "--expression",
               "surprise", "-o", str(out), "--save-landmarks", str(pts), "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    record = json.loads(captured.out)  # one JSON object, nothing else on stdout
    for key in ("requested_landmarks", "applied_landmarks", "damping", "foldover", "delivered"):
        assert key in record
    assert np.shape(record["applied_landmarks"]) == (78, 2) and np.shape(record["requested_landmarks"]) == (78, 2)
    assert record["damping"] == 1.0 and record["foldover"] is False
    assert record["delivered"]["all"] > 0.95 and {"mouth", "eyes", "jaw"} <= set(record["delivered"])
    # The saved landmarks are the applied ones (answered in the user's 68-point scheme).
    from engine.shapes.scheme import load_scheme

    applied = load_scheme("face78").project_to(np.array(record["applied_landmarks"]), "ibug68")
    np.testing.assert_allclose(read_landmarks(pts), applied, atol=2e-3)
    assert all(line.startswith("mien synth: warning:") for line in captured.err.splitlines())


def test_warnings_name_the_factor_and_the_regions():
    from types import SimpleNamespace

    from engine.commands.synth import warnings

    keep = np.ones(78)
    keep[[17, 18]] = 0.75
    result = SimpleNamespace(damping=0.81, foldover=False, delivered={"all": 0.9, "brows": 0.7, "mouth": 0.99},
                             warp=SimpleNamespace(keep=keep, final_min_jacobian=0.3))
    text = "\n".join(warnings(result))
    assert "81%" in text and "0.810" in text  # the global factor, named
    assert "2 points" in text and "75%" in text  # the local damping, named
    assert "brows 70%" in text and "mouth" not in text  # the regions below 95 %, and only those
    delivered = SimpleNamespace(damping=1.0, foldover=False, delivered={"all": 1.0},
                                warp=SimpleNamespace(keep=np.ones(78), final_min_jacobian=0.5))
    assert warnings(delivered) == []
