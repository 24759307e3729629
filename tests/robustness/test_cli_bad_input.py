"""Every CLI command against the folder of bad files (conftest.py): one-line error naming the file, exit 2, nothing
written; or, where the input is valid but unusual, a correct result."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.cli import main
from engine.files.imageio import read_image, to_bgr8, to_grey_float
from engine.shapes.shapes_io import read_landmarks

IMAGE_COMMANDS = ("synth", "fit", "eval-asm", "train-asm")
BAD_IMAGES = ("zero-byte.jpg", "truncated.jpg", "truncated.png", "truncated.tiff", "truncated.webp", "text.jpg",
              "bomb.png", "bomb.jpg", "bomb.tiff", "bomb.webp", "bomb.bmp", "one-pixel.png")
ODD_IMAGES = ("face-u16.png", "face-u16.tiff", "face-f32.tiff", "face-grey.png", "face-bgra.png", "face-exif6.jpg")
BAD_SHAPES = ("wrong-count.pts", "nan.pts", "inf.pts", "all-equal.pts", "collinear.pts", "far-outside.pts")


def run_cli(capsys, args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def error_line(err: str) -> str:
    """The error line (progress bars may precede it on stderr); asserts there is exactly one."""
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    return lines[0]


def assert_refused(rc: int, err: str, names: Path, reason: str) -> None:
    line = error_line(err)
    assert rc == 2, err
    assert str(names) in line, line
    assert re.search(reason, line), line
    others = [ln for ln in err.splitlines() if ln != line]  # only progress bars besides the error (no codec logs)
    assert all(re.match(r"^[a-z-]+ \[[# ]+\] ", ln) for ln in others), err


def command_for(cmd: str, bad, out: Path, *, image: Path | None = None, shape: Path | None = None,
                model: Path | None = None) -> list:
    """The command line running ``cmd`` on the face with one input replaced, writing into ``out``."""
    image, shape = image or bad.face, shape or bad.face_pts
    args = {"synth": ["synth", image, "--landmarks", shape, "-o", out / "out.png", "--save-landmarks", out / "o.pts"],
            "fit": ["fit", image, "-o", out / "fit.pts", "--show", out / "fit.png"],
            "eval-asm": ["eval-asm", bad.folder_with(f"{image.name}+{shape.name}", image, shape), "--json"],
            "train-asm": ["train-asm", bad.folder_with(f"{image.name}+{shape.name}", image, shape, pair=True),
                          "-o", out / "asm.npz", "--classic-only"],
            "bench-asm": ["bench", "asm", "--repeat", "1"]}[cmd]
    return args + (["--model", model] if model is not None else [])


def leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir())


# ------------------------------------------------------------------------------------------------ images


@pytest.mark.parametrize("name", BAD_IMAGES)
@pytest.mark.parametrize("cmd", IMAGE_COMMANDS)
def test_bad_image_is_refused_naming_the_file(bad, tmp_path, capfd, cmd, name):
    path, reason = bad.bad_images[name]
    args = command_for(cmd, bad, tmp_path, image=path)
    rc, _, err = run_cli(capfd, args)  # file-descriptor capture: also what OpenCV/libpng print from C
    named = path if cmd in ("synth", "fit") else Path(args[1]) / f"a{path.suffix}"
    if name == "one-pixel.png" and cmd != "fit":  # the image is valid; its landmarks cannot be on it
        named = bad.face_pts if cmd == "synth" else Path(args[1]) / "a.pts"
    assert_refused(rc, err, named, reason)
    assert leftovers(tmp_path) == []  # no output, no temporary file


def _face_like(image: np.ndarray) -> np.ndarray:
    """Grey float in 0…255 for comparing encodings of the same photo."""
    return to_grey_float(image)


@pytest.mark.parametrize("name", ODD_IMAGES)
def test_odd_but_valid_images_give_correct_results(bad, tmp_path, capsys, name):
    path = bad.odd_images[name]
    src = read_image(path)
    assert src.shape[:2] == bad.face_image.shape[:2]  # EXIF rotation applied: upright like the landmarks
    assert np.abs(_face_like(src) - _face_like(bad.face_image)).mean() < 2.0
    # synth: same size, depth and channels as the photo; background untouched; no NaN.
    ext = path.suffix if path.suffix in (".png", ".tiff") else ".png"
    out = tmp_path / f"synth{ext}"
    rc, _, err = run_cli(capsys, ["synth", path, "--landmarks", bad.face_pts, "-o", out])
    assert rc == 0, err
    res = read_image(out)
    expected_dtype = src.dtype if ext == ".tiff" or src.dtype != np.float32 else np.uint8
    assert res.shape == src.shape and res.dtype == expected_dtype
    diff = np.abs(_face_like(res) - _face_like(src))
    assert np.isfinite(diff).all()
    assert diff[:25, :25].max() <= 2.0 and diff[-25:, -25:].max() <= 2.0
    # fit (from a box: the detector is slow) and eval-asm (detects): the same answers as on the same pixels stored
    # as a plain 8-bit colour PNG.
    plain = bad.root / "plain" / f"{name}.png"
    plain.parent.mkdir(exist_ok=True)
    cv2.imwrite(str(plain), to_bgr8(src))
    box = ",".join(f"{v:.1f}" for v in (*bad.face_shape.min(axis=0) - 5, *(np.ptp(bad.face_shape, axis=0) + 10)))
    fits = []
    for photo in (path, plain):
        rc, _, err = run_cli(capsys, ["fit", photo, "--init-box", box, "-o", tmp_path / "fit.pts"])
        assert rc == 0, err
        fits.append(read_landmarks(tmp_path / "fit.pts"))
    eye = np.linalg.norm(bad.face_shape[36] - bad.face_shape[45])
    assert np.linalg.norm(fits[0] - fits[1], axis=1).mean() < 0.01 * eye
    scores = [eval_nme(capsys, bad, photo) for photo in (path, plain)]
    assert abs(scores[0] - scores[1]) < 0.005


_EVALS: dict[bytes, float] = {}  # eval-asm answers by image file content: the plain PNGs repeat across cases


def eval_nme(capsys, bad, photo: Path) -> float:
    data = photo.read_bytes()
    if data not in _EVALS:
        rc, out_text, err = run_cli(capsys, ["eval-asm", bad.folder_with(f"odd-{photo.name}", photo), "--json"])
        assert rc == 0, err
        _EVALS[data] = json.loads(out_text)["nme_mean"]
    return _EVALS[data]


def test_train_asm_on_odd_encodings(bad, tmp_path, capsys):
    """A training folder of 16-bit, float and EXIF-rotated photos trains a model that finds the face again."""
    from engine.shapes.scheme import load_scheme

    folder = tmp_path / "mixed"
    folder.mkdir()
    for name in ("face-u16.tiff", "face-f32.tiff", "face-exif6.jpg"):
        path = bad.odd_images[name]
        (folder / name).write_bytes(path.read_bytes())
        (folder / name).with_suffix(".pts").write_bytes(bad.face_pts.read_bytes())
    model_path = tmp_path / "asm.npz"
    rc, _, err = run_cli(capsys, ["train-asm", folder, "-o", model_path, "--classic-only"])
    assert rc == 0, err
    # Trained on this very face, the classic fit from a loose box finds it again: the profiles were sampled from
    # correctly read, upright photos.
    box = ",".join(f"{v:.1f}" for v in (*bad.face_shape.min(axis=0) - 8, *(np.ptp(bad.face_shape, axis=0) + 16)))
    rc, _, err = run_cli(capsys, ["fit", bad.face, "--model", model_path, "--method", "classic", "--init-box", box,
                                  "-o", tmp_path / "fit.pts"])
    assert rc == 0, err
    fitted = read_landmarks(tmp_path / "fit.pts")  # fit -o .pts writes the 68 iBUG points
    assert fitted.shape == (68, 2) and load_scheme("face78").can_derive_from(68)
    eye = np.linalg.norm(bad.face_shape[36] - bad.face_shape[45])
    assert np.linalg.norm(fitted - bad.face_shape, axis=1).mean() < 0.1 * eye


# ------------------------------------------------------------------------------------------------ shapes


@pytest.mark.parametrize("name", BAD_SHAPES)
@pytest.mark.parametrize("cmd", ("synth", "eval-asm", "train-asm"))
def test_bad_shape_is_refused_naming_the_file(bad, tmp_path, capsys, cmd, name):
    path, reason = bad.bad_shapes[name]
    args = command_for(cmd, bad, tmp_path, shape=path)
    rc, _, err = run_cli(capsys, args)
    named = path if cmd == "synth" else Path(args[1]) / "a.pts"
    assert_refused(rc, err, named, reason)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("box", ["100000,100000,50,50", "0,0,1e9,1e9", "-4000,10,80,80"])
def test_fit_start_box_far_outside_the_photo_is_refused(bad, tmp_path, capsys, box):
    rc, _, err = run_cli(capsys, ["fit", bad.face, f"--init-box={box}", "-o", tmp_path / "fit.pts"])
    assert_refused(rc, err, bad.face, "start shape .* lies far outside the 327×410 image")
    assert leftovers(tmp_path) == []
    rc, _, err = run_cli(capsys, ["fit", bad.face, "--init-box", "60,80,200,200", "-o", tmp_path / "fit.pts"])
    assert rc == 0, err  # a box on the photo still fits


def test_duplicated_control_points_are_regularised(bad, tmp_path, capsys):
    """Two landmarks on one spot make the TPS system singular: the photo must still warp sensibly."""
    rc, _, err = run_cli(capsys, ["synth", bad.face, "--landmarks", bad.duplicated_shape, "-o", tmp_path / "dup.png"])
    assert rc == 0, err
    rc, _, err = run_cli(capsys, ["synth", bad.face, "--landmarks", bad.face_pts, "-o", tmp_path / "clean.png"])
    assert rc == 0, err
    src, dup, clean = (read_image(p).astype(float) for p in (bad.face, tmp_path / "dup.png", tmp_path / "clean.png"))
    assert np.isfinite(dup).all() and dup.std() > 0.5 * src.std()  # not a grey or flat image
    x0, y0 = bad.face_shape.min(axis=0).astype(int)
    x1, y1 = bad.face_shape.max(axis=0).astype(int)
    away = np.ones(src.shape[:2], bool)
    away[max(0, y0 - 20):y1 + 20, max(0, x0 - 20):x1 + 20] = False
    assert np.abs(dup - src)[away].mean() < 1.0  # the background stays the photo
    assert np.abs(dup - clean)[~away].mean() < 6.0  # the face looks like the clean render


@pytest.mark.parametrize("offset", [0.0, 1e-9, 1e-5])
def test_duplicated_points_in_the_rbf_and_warp(bad, offset):
    """Coinciding (or nearly coinciding) control points sent to two places: finite, moderate, photo preserved."""
    from engine.warping.rbf import RBFTransform
    from engine.warping.warp import warp_image

    src = bad.face_shape.copy()
    src[31] = src[30] + offset
    dst = src.copy()
    dst[31] += (3.0, 2.0)  # the same source point asked to go to two places
    for kernel in ("tps", "gaussian", "wendland"):
        tf = RBFTransform.estimate(src, dst, kernel=kernel)
        grid = np.mgrid[0:bad.face_image.shape[1]:7, 0:bad.face_image.shape[0]:7].reshape(2, -1).T.astype(float)
        moved = tf(grid)
        assert np.isfinite(moved).all()
        assert np.abs(moved - grid).max() < 10.0  # no point of the photo is thrown far away
        assert np.abs(tf(src) - dst).max() < 3.0
    result = warp_image(bad.face_image, src, dst, exact=True)
    assert np.isfinite(result.image.astype(float)).all()
    assert np.abs(result.image.astype(float) - bad.face_image).mean() < 3.0


# ------------------------------------------------------------------------------------------------ model files

MODEL_CASES = ("future-version", "other-scheme", "unknown-scheme", "other-kind", "info-not-object", "nan-array", "wrong-shape",
               "missing-array", "meta-not-object", "meta-garbage", "truncated", "bit-rot", "pickle", "empty",
               "allocation-bomb")


@pytest.mark.parametrize("case", MODEL_CASES)
@pytest.mark.parametrize("cmd", ("synth", "fit", "eval-asm", "bench-asm"))
def test_bad_model_is_refused_with_model_error(bad, tmp_path, capsys, cmd, case):
    from engine.fitting.asm import ActiveShapeModel
    from engine.errors import ModelError
    from engine.expressions.expression import ExpressionModel

    kind = "expression" if cmd == "synth" else "asm"
    path, reason = bad.models[kind][case]
    with pytest.raises(ModelError) as info:  # the loader's own error type, not another MienError
        (ExpressionModel if kind == "expression" else ActiveShapeModel).load(path)
    rc, out, err = run_cli(capsys, command_for(cmd, bad, tmp_path, model=path))
    assert out == ""
    assert_refused(rc, err, path, reason)
    assert str(info.value) in err
    assert leftovers(tmp_path) == []


def test_another_kind_of_model_is_refused(bad, tmp_path, capsys):
    from resources import path as resource

    rc, _, err = run_cli(capsys, command_for("synth", bad, tmp_path, model=resource("models", "asm-face78.npz")))
    assert_refused(rc, err, resource("models", "asm-face78.npz"), "'asm' model, expected a 'expression' model")
    rc, _, err = run_cli(capsys, command_for("fit", bad, tmp_path,
                                             model=resource("models", "expressions-face78.npz")))
    assert_refused(rc, err, resource("models", "expressions-face78.npz"), "expected a 'asm' model")
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("cmd,option", [("synth", "-o"), ("synth", "--save-landmarks"), ("fit", "-o"),
                                        ("fit", "--show"), ("train-asm", "-o"), ("train-expressions", "-o")])
@pytest.mark.parametrize("where", ["folder", "under-a-file"])
def test_unwritable_output_is_refused_before_any_work(bad, tmp_path, capsys, cmd, option, where):
    ext = {"--save-landmarks": ".pts", "--show": ".png"}.get(option, {"fit": ".pts", "synth": ".png"}.get(cmd, ".npz"))
    target = tmp_path / f"target{ext}"
    if where == "folder":
        target.mkdir()
    else:
        (tmp_path / "file").write_text("I am a file")
        target = tmp_path / "file" / f"target{ext}"
    if cmd == "train-expressions":
        args = [cmd, bad.good_dataset, "-o", target]
    elif cmd == "train-asm":
        args = [cmd, bad.folder_with("good", pair=True), "-o", target, "--classic-only"]
    else:
        args = command_for(cmd, bad, tmp_path)
        args[args.index(option) + 1] = target
    before = sorted(p.name for p in tmp_path.rglob("*"))
    rc, _, err = run_cli(capsys, args)
    assert_refused(rc, err, target, "is a folder|which is a file")
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing else written either


def test_atomic_write_onto_a_folder_is_a_mien_error(tmp_path):
    from engine.errors import MienError
    from engine.files.imageio import write_image

    (tmp_path / "x.png").mkdir()
    with pytest.raises(MienError, match="x.png: is a folder, not a regular file; not replaced"):
        write_image(tmp_path / "x.png", np.zeros((4, 4), np.uint8))
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"] and not any((tmp_path / "x.png").iterdir())


# ------------------------------------------------------------------------------------------------ datasets


@pytest.mark.parametrize("name", [n for n in BAD_SHAPES if n != "far-outside.pts"])  # no photo to be outside of
@pytest.mark.parametrize("cmd", ("train-expressions", "eval-expressions"))
def test_bad_shape_in_a_dataset_is_refused_naming_the_file(bad, tmp_path, capsys, cmd, name):
    root = bad.datasets[f"shape-{name}"]
    args = [cmd, root] + (["-o", tmp_path / "model.npz"] if cmd == "train-expressions" else ["--json"])
    rc, out, err = run_cli(capsys, args)
    assert_refused(rc, err, root / "p1" / "happy-extreme.pts", bad.bad_shapes[name][1])
    assert out == "" and leftovers(tmp_path) == []


@pytest.mark.parametrize("name,reason,named", [
    ("nobody-neutral", "no neutral shapes", ""),
    ("only-neutral", "only neutral shapes", ""),
    ("bad-shape-file", "3 points", "p2/sad-extreme.pts"),
    ("degenerate-shape", "coincide", "p1/surprise-extreme.pts"),
    ("one-person", "1 person .* at least 2", ""),
    ("outside-path", r"'\.\./secret\.pts' points outside the dataset folder \(refused\)", "dataset.json"),
    ("outside-absolute", r"secret\.pts' points outside the dataset folder \(refused\)", "dataset.json"),
])
@pytest.mark.parametrize("cmd", ("train-expressions", "eval-expressions"))
def test_bad_dataset_is_refused(bad, tmp_path, capsys, cmd, name, reason, named):
    root = bad.datasets[name]
    args = [cmd, root] + (["-o", tmp_path / "model.npz"] if cmd == "train-expressions" else ["--json"])
    rc, out, err = run_cli(capsys, args)
    assert_refused(rc, err, root / named if named else root, reason)
    assert out == "" and leftovers(tmp_path) == []


@pytest.mark.parametrize("name,warning", [
    ("missing-expressions", None),
    ("person-without-neutral", None),
    ("unknown-expression-ids", r"unknown expression id 'grumpy'"),
    ("duplicate-files", r"duplicate landmarks for p1/happy-extreme"),
    ("json-repeated-entry", r"entry 52 repeats the landmarks of p0/neutral; using neutral\.pts"),
    ("bad-image-in-cell", None),  # expression training reads landmarks only
    ("nobody-angry", None),  # a model of the expressions the data set has
])
def test_imperfect_dataset_trains_and_says_what_it_skipped(bad, tmp_path, capsys, name, warning):
    from engine.constants import EXPRESSIONS
    from engine.expressions.expression import ExpressionModel

    model_path = tmp_path / "model.npz"
    rc, _, err = run_cli(capsys, ["train-expressions", bad.datasets[name], "-o", model_path])
    assert rc == 0, err
    warnings = [ln for ln in err.splitlines() if "warning:" in ln]
    if warning is None:
        assert warnings == []
    else:
        assert any(re.search(warning, ln) for ln in warnings), err
    model = ExpressionModel.load(model_path)
    assert model.people == ("p0", "p1", "p2", "p3")
    if name == "nobody-angry":
        assert model.expressions == tuple(e for e in EXPRESSIONS if not e.startswith("angry"))
        assert not model.imputed.any() and "angry" not in model.bases
        return
    missing = {"missing-expressions": [("p1", "sad-moderate"), ("p2", "fear-extreme"), ("p3", "angry-moderate")],
               "person-without-neutral": [("p2", "neutral")]}.get(name, [])
    expected = np.zeros((4, len(EXPRESSIONS)), bool)
    for person, e in missing:
        expected[int(person[1]), EXPRESSIONS.index(e)] = True
    np.testing.assert_array_equal(model.imputed, expected)  # exactly the absent cells were imputed
    # The imputed neutral still gives a usable model: synthesis from p0's neutral is finite and moves the mouth.
    neutral = read_landmarks(bad.good_dataset / "p0" / "neutral.pts")
    target = model.target_shape(neutral, "neutral", {"happy": 1.0})
    assert np.isfinite(target).all()
    assert np.linalg.norm(target - neutral, axis=1)[48:68].mean() > 0.5


FLAT_CASES = {"one-photo": "1 labelled photo; an ASM needs at least two", "empty": "no image \\+ landmark file pairs",
              "limit-0": "--limit 0: expected a positive", "limit-negative": "--limit -1: expected a positive"}


@pytest.mark.parametrize("cmd,case", [(c, k) for c in ("train-asm", "eval-asm") for k in FLAT_CASES
                                      if (c, k) != ("eval-asm", "one-photo")])  # one photo is a valid test set
def test_flat_folder_too_small_is_refused(bad, tmp_path, capsys, cmd, case):
    reason = FLAT_CASES[case]
    folder = tmp_path / "empty" if case == "empty" else bad.folder_with("good")
    folder.mkdir(exist_ok=True)
    args = [cmd, folder] + (["-o", tmp_path / "asm.npz"] if cmd == "train-asm" else [])
    args += {"limit-0": ["--limit", "0"], "limit-negative": ["--limit=-1"]}.get(case, [])
    rc, _, err = run_cli(capsys, args)
    line = error_line(err)
    assert rc == 2 and re.search(reason, line), line
    if case in ("one-photo", "empty"):
        assert str(folder) in line
    assert leftovers(tmp_path) == ([] if case != "empty" else ["empty"])


def test_eval_expressions_handles_a_person_without_neutral(bad, capsys):
    rc, out, err = run_cli(capsys, ["eval-expressions", bad.datasets["person-without-neutral"], "--json"])
    assert rc == 0, err
    result = json.loads(out)
    assert all(np.isfinite(v) for v in result["from_any"].values())


# ------------------------------------------------------------------------------------------------ overwriting inputs


@pytest.mark.parametrize("case", ["synth -o PHOTO", "synth --save-landmarks LANDMARKS", "fit --show PHOTO",
                                  "synth --save-landmarks a hard link to LANDMARKS", "train-expressions -o a dataset file"])
def test_an_output_never_silently_replaces_an_input(bad, tmp_path, capsys, case):
    import os
    import shutil

    photo, pts, link, out = tmp_path / "photo.png", tmp_path / "photo.pts", tmp_path / "link.pts", tmp_path / "o.png"
    shutil.copy(bad.face, photo)
    shutil.copy(bad.face_pts, pts)
    os.link(pts, link)  # another name for the same landmarks
    dataset = tmp_path / "ds"
    shutil.copytree(bad.good_dataset, dataset)
    synth = ["synth", photo, "--landmarks", pts]
    args, victim = {
        "synth -o PHOTO": (synth + ["-o", photo], photo),
        "synth --save-landmarks LANDMARKS": (synth + ["-o", out, "--save-landmarks", pts], pts),
        "fit --show PHOTO": (["fit", photo, "--init-box", "60,80,200,200", "--show", photo], photo),
        "synth --save-landmarks a hard link to LANDMARKS": (synth + ["-o", out, "--save-landmarks", link], link),
        "train-expressions -o a dataset file": (["train-expressions", dataset, "-o", dataset / "p1" / "neutral.pts",
                                                 "--regularisation", "1"], dataset / "p1" / "neutral.pts"),
    }[case]
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    rc, _, err = run_cli(capsys, args)
    line = error_line(err)
    assert rc == 2 and str(victim) in line and "is an input of this run" in line and "--force" in line, line
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before  # nothing written at all
    rc, _, err = run_cli(capsys, args + ["--force"])  # asked for: done
    assert rc == 0, err
    assert victim.read_bytes() != before[victim]


# ----------------------------------------------------------------------------------------- messages that blame right


def test_a_photo_too_large_to_warp_is_named(bad, tmp_path, capsys):
    tall = tmp_path / "tall.png"
    cv2.imwrite(str(tall), np.full((100_000, 2, 3), 128, np.uint8))  # valid, 200 kpixels, but 100000 px high
    rc, _, err = run_cli(capsys, ["synth", tall, "--landmarks", bad.face_pts, "-o", tmp_path / "o.png"])
    assert_refused(rc, err, tall, "2×100000 too large to warp")
    assert leftovers(tmp_path) == ["tall.png"]


def test_csv_with_x_y_z_columns_reads_x_and_y(bad, tmp_path, capsys):
    xyz = tmp_path / "face.csv"
    xyz.write_text("x,y,z\n" + "".join(f"{x},{y},{7.5}\n" for x, y in bad.face_shape))
    np.testing.assert_allclose(read_landmarks(xyz), bad.face_shape)  # not y,z ("collinear")
    rc, _, err = run_cli(capsys, ["synth", bad.face, "--landmarks", xyz, "-o", tmp_path / "o.png"])
    assert rc == 0, err
    bare = tmp_path / "bare.csv"  # three numeric columns and no header: which two are x and y?
    bare.write_text("".join(f"{x},{y},{7.5}\n" for x, y in bad.face_shape))
    rc, _, err = run_cli(capsys, ["synth", bad.face, "--landmarks", bare, "-o", tmp_path / "o2.png"])
    assert_refused(rc, err, bare, "3 numeric columns and no header")


@pytest.mark.parametrize("case", ["coincident reference", "repeated indices", "PDM mean all equal"])
def test_a_model_with_degenerate_alignment_points_is_blamed_not_the_face(bad, tmp_path, capsys, case):
    from tests.robustness.bad_files import read_npz, write_npz

    import resources

    meta, arrays = read_npz(resources.path("models", "expressions-face78.npz"))
    idx = arrays["align_indices"]
    if case == "coincident reference":
        arrays["reference"] = arrays["reference"].copy()
        arrays["reference"][idx] = arrays["reference"][idx[0]]
    elif case == "repeated indices":
        arrays["align_indices"] = np.full_like(idx, idx[0])
    else:
        arrays["pdm_mean"] = np.full_like(arrays["pdm_mean"], 0.1)
    model = write_npz(tmp_path / "model.npz", meta, arrays)
    rc, _, err = run_cli(capsys, ["synth", bad.face, "--landmarks", bad.face_pts, "--model", model,
                                  "-o", tmp_path / "o.png"])
    assert_refused(rc, err, model, "coincide")
    assert str(bad.face_pts) not in error_line(err)


def test_warnings_go_to_stderr_and_stdout_keeps_the_result(bad, tmp_path, capsys):
    out = tmp_path / "fold.png"
    rc, stdout, err = run_cli(capsys, ["synth", bad.face, "--landmarks", bad.face_pts, "--from", "neutral",
                                       "--expression", "happy", "--strength", "1.5", "--blend", "surprise=1.5",
                                       "--blend", "fear=1.5", "--fast", "-o", out])
    assert rc == 0, err
    assert stdout == f"wrote {out}\n"
    assert err and re.fullmatch(r"(mien synth: warning: [^\n]+\n)+", err), err  # held back / delivered less
