"""`mien synth --like REF` (copy another face's expression) and `--region R=S` (a factor per face region), end to end
through the face-aware synthesis, and what they refuse."""

import json

import numpy as np
import pytest

import resources
from engine.cli import main
from engine.expressions.expression import load_default_expression_model
from engine.files.imageio import read_image
from engine.expressions.regions import region_points
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks, write_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


@pytest.fixture(scope="module")
def model():
    return load_default_expression_model()


@pytest.fixture(scope="module")
def einstein78():
    return load_scheme("face78").complete_shape(read_landmarks(EINSTEIN_PTS))


def synth_json(capsys, *args) -> dict:
    rc = main(["synth", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--fast", "--json", *map(str, args)])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)


def rotated(shape: np.ndarray, degrees: float, scale: float, shift) -> np.ndarray:
    a = np.deg2rad(degrees)
    r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return scale * shape @ r.T + np.asarray(shift, float)


def test_copying_the_photos_own_landmarks_leaves_it_as_it_is(tmp_path, capsys, einstein78):
    out = tmp_path / "self.png"
    record = synth_json(capsys, "--like", EINSTEIN_PTS, "-o", out)
    assert record["like"]["source"] == record["source"]  # both recognised alike (fear-extreme)
    moved = np.abs(np.array(record["requested_landmarks"]) - einstein78).max()
    assert moved < 2e-3  # px (the record rounds to 0.001)
    assert np.abs(read_image(out).astype(int) - read_image(EINSTEIN)).max() <= 1


def test_a_copied_surprise_opens_the_mouth_and_raises_the_brows_whatever_the_references_frame(
        tmp_path, capsys, model, einstein78):
    """The reference is Einstein's face moved to surprise by the model, drawn 1.6× larger, turned 12° and shifted:
    the copy is measured in the model frame, so where the reference lies in its photo does not matter."""
    scheme = load_scheme("face78")
    surprised = model.target_shape(einstein78, "neutral", {"surprise": 1.0})
    records = []
    for k, ref in enumerate((surprised, rotated(surprised, 12, 1.6, (300, -40)))):
        path = tmp_path / f"ref{k}.pts"
        write_landmarks(path, ref, scheme)
        records.append(synth_json(capsys, "--from", "neutral", "--like", path, "-o", tmp_path / f"out{k}.png"))
    a, b = (np.array(r["requested_landmarks"]) for r in records)
    assert records[0]["like"]["source"] == "surprise-extreme"
    assert np.abs(a - b).max() < 2e-3  # px: frame-invariant (the record rounds to 0.001)
    pts = region_points(scheme)
    eye = np.linalg.norm(einstein78[scheme.normalisation[0]] - einstein78[scheme.normalisation[1]])
    up = lambda s, idx: s[idx, 1].mean()  # noqa: E731 (image y grows downwards)
    assert up(einstein78, pts["brows"]) - up(a, pts["brows"]) > 0.02 * eye  # brows rise
    jaw_drop = a[pts["jaw"], 1].max() - einstein78[pts["jaw"], 1].max()
    assert jaw_drop > 0.03 * eye  # the jaw drops: the mouth opens
    # the image shows it: the mouth's surroundings changed, the corners of the photo did not
    diff = np.abs(read_image(tmp_path / "out0.png").astype(int) - read_image(EINSTEIN)).astype(float)
    x0, y0 = einstein78[pts["mouth"]].min(axis=0).astype(int)
    x1, y1 = einstein78[pts["mouth"]].max(axis=0).astype(int)
    assert diff[y0:y1, x0:x1].mean() > 5 and diff[:40, :40].max() <= 1


def test_the_copys_strength_scales_its_movement(tmp_path, capsys, model, einstein78):
    ref = tmp_path / "happy.pts"
    write_landmarks(ref, model.target_shape(einstein78, "neutral", {"happy": 1.0}), load_scheme("face78"))
    move = {s: np.array(synth_json(capsys, "--from", "neutral", "--like", ref, "--strength", s,
                                   "-o", tmp_path / f"s{s}.png")["requested_landmarks"]) - einstein78
            for s in (0.0, 0.5, 1.0)}
    assert np.abs(move[0.0]).max() < 2e-3  # strength 0: the photo's own shape (to the record's 0.001 px)
    full = np.abs(move[1.0]).max()
    assert full > 3  # px: a real smile
    assert np.abs(move[0.5] - 0.5 * move[1.0]).max() < 0.1 * full  # halfway (up to the PDM clamp)


def test_blend_adds_on_top_of_the_copy(tmp_path, capsys, model, einstein78):
    ref = tmp_path / "happy.pts"
    write_landmarks(ref, model.target_shape(einstein78, "neutral", {"happy": 1.0}), load_scheme("face78"))
    copy = np.array(synth_json(capsys, "--from", "neutral", "--like", ref, "-o", tmp_path / "a.png")
                    ["requested_landmarks"])
    both = np.array(synth_json(capsys, "--from", "neutral", "--like", ref, "--blend", "surprise=0.5",
                               "-o", tmp_path / "b.png")["requested_landmarks"])
    surprise = model.target_shape(einstein78, "neutral", {"surprise": 0.5})
    np.testing.assert_allclose(both - copy, surprise - einstein78, atol=2e-3)


def test_region_factors_scale_each_regions_movement(tmp_path, capsys, einstein78):
    pts = region_points(load_scheme("face78"))
    free = np.array(synth_json(capsys, "--from", "neutral", "--expression", "surprise", "-o", tmp_path / "a.png")
                    ["requested_landmarks"]) - einstein78
    rec = synth_json(capsys, "--from", "neutral", "--expression", "surprise", "--region", "mouth=0,jaw=0",
                     "--region", "brows=2", "-o", tmp_path / "b.png")
    held = np.array(rec["requested_landmarks"]) - einstein78
    assert rec["regions"] == {"mouth": 0.0, "jaw": 0.0, "brows": 2.0}
    size = lambda d, r: np.linalg.norm(d[pts[r]], axis=1).mean()  # noqa: E731
    assert size(held, "mouth") < 0.05 * size(free, "mouth") and size(held, "jaw") < 0.05 * size(free, "jaw")
    assert abs(size(held, "brows") / size(free, "brows") - 2.0) < 0.15
    # the image: the mouth holds, compared with the free surprise (which opens it)
    src = read_image(EINSTEIN).astype(int)
    x0, y0 = einstein78[pts["mouth"]].min(axis=0).astype(int)
    x1, y1 = einstein78[pts["mouth"]].max(axis=0).astype(int)
    change = {k: np.abs(read_image(tmp_path / f"{k}.png").astype(int) - src)[y0:y1, x0:x1].mean() for k in "ab"}
    assert change["b"] < 0.3 * change["a"]


@pytest.mark.parametrize("args, why", [
    (["--like", "clip.mp4"], "mien animate PHOTO --like clip.mp4"),
    (["--like", "ref.pts", "--expression", "happy"], "instead of --expression"),
    (["--region", "nose=1"], "REGION one of"),
    (["--region", "mouth=3"], "between 0"),
    (["--like", "missing.pts"], "missing.pts"),
])
def test_like_and_region_refusals_are_one_line_and_write_nothing(tmp_path, capsys, args, why):
    out = tmp_path / "o.png"
    rc = main(["synth", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), *args, "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and why in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
