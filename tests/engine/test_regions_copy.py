"""A strength per face region, blended at borders; copying an expression from another face (still or video)."""

import cv2
import numpy as np
import pytest

import resources
from engine.cli import main
from engine.constants import EXPRESSIONS
from engine.expressions.copy_expression import copy_target, face_expression, with_neutral
from engine.errors import MienError
from engine.expressions.expression import load_default_expression_model
from engine.expressions.regions import apply_regions, parse_regions, region_points, region_weights
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


@pytest.fixture(scope="module")
def model():
    return load_default_expression_model()


def test_parse_regions():
    assert parse_regions(["mouth=0.5", "brows=1.2,jaw=0"]) == {"mouth": 0.5, "brows": 1.2, "jaw": 0.0}
    for bad, why in [(["nose=1"], "REGION one of"), (["mouth=x"], "not a number"), (["mouth=3"], "between 0"),
                     (["mouth=1", "mouth=0.5"], "twice")]:
        with pytest.raises(MienError, match=why):
            parse_regions(bad)


def test_region_weights_hold_inside_and_blend_at_borders(model):
    scheme = load_scheme("face78")
    pts = region_points(scheme)
    assert set(pts) == {"brows", "eyes", "mouth", "jaw"} and 68 in pts["eyes"] and 62 in pts["mouth"]
    w = region_weights(scheme, model.reference, {"mouth": 0.0, "brows": 1.5})
    assert np.abs(w[pts["mouth"]]).max() < 0.05  # the mouth holds still (within 5 %)
    assert np.abs(w[pts["brows"]] - 1.5).max() < 0.08
    nose = np.array(scheme.groups["nose_bridge"])
    assert np.abs(w[nose] - 1.0).max() < 0.1  # far from both regions: the expression as it is
    assert (w >= 0).all() and (w <= 1.5 + 1e-9).all()  # blending never overshoots the factors given
    assert np.array_equal(region_weights(scheme, model.reference, {}), np.ones(78))
    src, tgt = np.zeros((78, 2)), np.ones((78, 2))
    assert np.allclose(apply_regions(src, tgt, w), w[:, None])


def test_copying_a_face_onto_itself_gives_it_back(model):
    shape = read_landmarks(EINSTEIN_PTS)
    target = copy_target(model, shape, shape)
    full = load_scheme("face78").complete_shape(shape)
    assert np.abs(target - full).max() < 1e-6 * np.ptp(full)
    assert np.allclose(copy_target(model, shape, shape, strength=0.0),
                       model.target_shape(full, face_expression(model, shape).source, {}), atol=1e-6)


def test_a_copied_ckplus_expression_beats_no_change(ckplus, model):
    """Person A's happy-extreme copied onto person B's neutral face lands nearer B's own happy-extreme than B's
    neutral face does (NME over the 68 points after a similarity on the stable points)."""
    from engine.shapes.dataset import Dataset
    from engine.shapes.procrustes import align_batch

    ds = Dataset.open(ckplus, "face78")
    tensor, observed, people = ds.shape_tensor()
    e_n, e_h = EXPRESSIONS.index("neutral"), EXPRESSIONS.index("happy-extreme")
    who = [i for i in range(len(people)) if observed[i, e_n] and observed[i, e_h]][:6]
    idx = np.asarray(load_scheme("face78").stable)
    gains = []
    for a, b in zip(who, who[1:] + who[:1]):
        copied = copy_target(model, tensor[b, e_n], tensor[a, e_h], photo_source="neutral")
        truth = tensor[b, e_h]
        eye = np.linalg.norm(truth[36] - truth[45])
        err = lambda s: np.linalg.norm(align_batch(s, truth, idx)[:68] - truth[:68], axis=1).mean() / eye
        gains.append(err(tensor[b, e_n]) - err(copied))
    assert np.mean(gains) > 0.01 and sum(g > 0 for g in gains) >= 5


def test_a_video_drives_the_animation_frame_by_frame(tmp_path, capsys, model):
    """A 'video' of Einstein's own photo warped to a smile and back; the fitted frames drive a copy."""
    from engine.workflows.animation import write_animation
    from engine.warping.synthesis import SynthesisSession

    image = cv2.imread(str(EINSTEIN))[150:600, 200:620]
    shape = read_landmarks(EINSTEIN_PTS) - [200, 150]
    session = SynthesisSession(image, shape, model, source="neutral")
    frames = [session.render({"happy": s}, exact=False).image for s in (0.0, 0.6, 1.0)]
    video = tmp_path / "ref.webm"
    write_animation(video, frames, 5.0, "vp9")
    photo = tmp_path / "face.png"
    cv2.imwrite(str(photo), image)
    out = tmp_path / "copy.gif"
    shape_file = tmp_path / "face.pts"
    shape_file.write_text("version: 1\nn_points: 68\n{\n" + "\n".join(f"{x} {y}" for x, y in shape) + "\n}\n")
    rc = main(["animate", str(photo), "--landmarks", str(shape_file), "--from", "neutral", "--like", str(video),
               "--fast", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    from PIL import Image

    with Image.open(out) as gif:
        assert gif.n_frames == 3  # one output frame per video frame
        gif.seek(2)
        last = cv2.cvtColor(np.asarray(gif.convert("RGB")), cv2.COLOR_RGB2BGR)
    mouth = shape[48:68]
    x0, y0 = (mouth.min(axis=0) - 5).astype(int)
    x1, y1 = (mouth.max(axis=0) + 5).astype(int)
    assert np.abs(last[y0:y1, x0:x1].astype(int) - image[y0:y1, x0:x1]).mean() > 4  # the smile was copied
    assert np.abs(last[:40].astype(int) - image[:40]).mean() < 2  # the top of the photo stays put
    face = face_expression(model, shape, "neutral")
    assert np.allclose(with_neutral(model, shape, face).displacement, 0.0, atol=1e-9)


def test_animate_with_regions(tmp_path, capsys):
    """--region mouth=0 keeps the mouth from following the expression (the brows still rise as without it)."""
    from PIL import Image

    image = cv2.imread(str(EINSTEIN)).astype(int)
    shape = read_landmarks(EINSTEIN_PTS)

    def last_frame(*region):
        out = tmp_path / f"r{len(region)}.gif"
        rc = main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--from", "neutral", "--expression",
                   "surprise", *region, "--frames", "2", "--fast", "-o", str(out)])
        assert rc == 0, capsys.readouterr().err
        with Image.open(out) as gif:
            gif.seek(1)
            return cv2.cvtColor(np.asarray(gif.convert("RGB")), cv2.COLOR_RGB2BGR).astype(int)

    def change(frame, points):
        x0, y0 = (points.min(axis=0) - 3).astype(int)
        x1, y1 = (points.max(axis=0) + 3).astype(int)
        return np.abs(frame[y0:y1, x0:x1] - image[y0:y1, x0:x1]).mean()

    held, free = last_frame("--region", "mouth=0"), last_frame()
    lips, brows = shape[48:60], shape[17:27]
    assert change(free, lips) > 15  # surprise opens Einstein's mouth …
    assert change(held, lips) < 0.3 * change(free, lips)  # … and mouth=0 holds it
    # brows as without (within 2 % of their change: the warp couples the held mouth to the brows a little)
    assert change(held, brows) > 0.5 and abs(change(held, brows) - change(free, brows)) < 0.02 * change(free, brows)


def test_animate_like_takes_a_blend_on_top_and_refuses_what_it_cannot_do(tmp_path, capsys, model):
    """As in synth: --blend adds to the copy (displacements add), --strength is the copy's; --expression beside
    --like and a strength out of range are one line before any work."""
    from engine.commands.animate import like_targets
    from engine.shapes.shapes_io import write_landmarks
    from engine.fitting.photo import load_photo
    from engine.workflows.workflow import Renderer

    scheme = load_scheme("face78")
    photo = load_photo(EINSTEIN, "face78", landmarks=EINSTEIN_PTS)
    ref = tmp_path / "surprised.pts"
    write_landmarks(ref, model.target_shape(photo.shape, "neutral", {"surprise": 1.0}), scheme)
    renderer = Renderer(photo, model, "neutral")
    copy = like_targets(renderer, ref, 3, 0.8)
    both = like_targets(renderer, ref, 3, 0.8, {"happy": 0.5})
    assert np.abs(copy[0] - photo.shape).max() < 1e-9 and np.abs(both[0] - photo.shape).max() < 1e-9  # the photo
    happy = model.target_shape(photo.shape, "neutral", {"happy": 0.5}) - photo.shape
    np.testing.assert_allclose(both[-1] - copy[-1], happy, atol=1e-6)
    assert np.abs(happy).max() > 2  # px: a real smile on top
    out = tmp_path / "a.gif"
    for extra, why in [(["--expression", "happy"], "instead of --expression"), (["--strength", "7"], "--strength")]:
        assert main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--like", str(ref), *extra,
                     "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and why in err[0]
    assert not out.exists()
