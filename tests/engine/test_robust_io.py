"""Bad input on the engine's I/O: real bad files made here, fuzzed parsers, models that are not ours."""

import io
import json
import os
import pickle
import struct
import zlib

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.shapes.dataset import Dataset
from engine.errors import DatasetError, ImageError, MienError, ModelError, ParseError
from engine.files.imageio import read_image, write_image
from engine.files.model_io import load_model, save_model
from engine.shapes.landmark_formats import parse_csv, parse_ljson, parse_pts

# ---------------------------------------------------------------- images


def png_bytes(image) -> bytes:
    return cv2.imencode(".png", image)[1].tobytes()


def jpeg_with_orientation(image, orientation: int) -> bytes:
    data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 100])[1].tobytes()
    ifd = struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack("<I", 0)
    tiff = b"II*\x00" + struct.pack("<I", 8) + ifd
    app1 = b"Exif\x00\x00" + tiff
    segment = b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1
    return data[:2] + segment + data[2:]


def png_declaring(width: int, height: int) -> bytes:
    data = bytearray(png_bytes(np.zeros((1, 1), np.uint8)))
    ihdr = bytearray(data[12:29])  # b"IHDR" + 13 bytes
    ihdr[4:8] = width.to_bytes(4, "big")
    ihdr[8:12] = height.to_bytes(4, "big")
    data[12:29] = ihdr
    data[29:33] = zlib.crc32(bytes(ihdr)).to_bytes(4, "big")
    return bytes(data)


@pytest.mark.parametrize("name,content,match", [
    ("empty.png", b"", "empty file"),
    ("text.jpg", b"hello, I am not a picture\n", "not a readable image"),
    ("truncated.png", None, "not a readable image|cannot decode"),
    ("truncated.jpg", None, None),
    ("bomb.png", png_declaring(30000, 30000), "exceeds the limit"),
])
def test_bad_images_raise_image_error_naming_the_file(tmp_path, name, content, match):
    path = tmp_path / name
    if name == "truncated.png":
        content = png_bytes(np.full((64, 64, 3), 200, np.uint8))[:60]
    if name == "truncated.jpg":
        content = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8))[1].tobytes()[:300]
    path.write_bytes(content)
    if match is None:  # libjpeg may decode a truncated file partially (grey fill): either a clean error or an image
        try:
            img = read_image(path)
        except ImageError as exc:
            assert str(path) in str(exc)
        else:
            assert img.shape[:2] == (64, 64)
        return
    with pytest.raises(ImageError, match=match) as info:
        read_image(path)
    assert str(path) in str(info.value)


def test_missing_and_folder(tmp_path):
    with pytest.raises(ImageError, match="no such file"):
        read_image(tmp_path / "nope.png")
    with pytest.raises(ImageError, match="folder"):
        read_image(tmp_path)


@pytest.mark.parametrize("image", [
    np.zeros((1, 1), np.uint8),
    np.arange(12, dtype=np.uint16).reshape(3, 4) * 5000,
    np.random.default_rng(1).integers(0, 255, (5, 7, 4), dtype=np.uint8),
    np.random.default_rng(2).random((6, 5, 3)).astype(np.float32),
], ids=["1x1", "uint16-grey", "bgra", "float32-bgr"])
def test_valid_odd_images_round_trip(tmp_path, image):
    ext = ".tiff" if image.dtype == np.float32 else ".png"
    path = tmp_path / f"img{ext}"
    write_image(path, image)
    back = read_image(path)
    assert back.dtype == image.dtype and back.shape == image.shape
    np.testing.assert_array_equal(back, image)


@pytest.mark.parametrize("orientation,expected_shape", [(1, (40, 60)), (6, (60, 40)), (3, (40, 60)), (8, (60, 40))])
def test_exif_orientation_is_applied(tmp_path, orientation, expected_shape):
    img = np.zeros((40, 60, 3), np.uint8)
    img[:10, :10] = 255  # a white block in the top-left corner
    path = tmp_path / "rot.jpg"
    path.write_bytes(jpeg_with_orientation(img, orientation))
    out = read_image(path)
    assert out.shape[:2] == expected_shape
    # Where the white corner block ends up, per EXIF: 6 = rotate 90° clockwise → top-right.
    corner = {1: out[:10, :10], 3: out[-10:, -10:], 6: out[:10, -10:], 8: out[-10:, :10]}[orientation]
    assert corner.mean() > 200


# ---------------------------------------------------------------- parsers (fuzzed)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=400))
def test_pts_parser_gives_points_or_parse_error(text):
    try:
        p = parse_pts(text)
    except ParseError:
        return
    assert p.ndim == 2 and p.shape[1] == 2 and len(p) > 0


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(max_size=300), st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.sampled_from(["version", "landmarks", "points", "labels", "x"]), c, max_size=4),
    max_leaves=20).map(json.dumps)))
def test_ljson_parser_gives_points_or_parse_error(text):
    try:
        p = parse_ljson(text)
    except ParseError:
        return
    assert p.ndim == 2 and p.shape[1] == 2


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("0123456789.,-e \n\"xyanNIf")), max_size=300))
def test_csv_parser_gives_points_or_parse_error(text):
    try:
        p = parse_csv(text)
    except ParseError:
        return
    assert p.ndim == 2 and p.shape[1] == 2


@settings(max_examples=150, deadline=None)
@given(st.one_of(st.binary(max_size=200).map(lambda b: b.decode("latin-1")), st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(max_size=8),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.sampled_from(["entries", "scheme", "format", "person", "expression", "landmarks", "image"]), c, max_size=4),
    max_leaves=15).map(json.dumps)))
def test_dataset_json_gives_dataset_or_dataset_error(tmp_path_factory, text):
    root = tmp_path_factory.mktemp("ds")
    (root / "dataset.json").write_text(text, encoding="utf-8")
    try:
        Dataset.open(root)
    except MienError:
        return


def test_dataset_of_one_person_and_no_neutral(tmp_path):
    from engine.shapes.shapes_io import write_landmarks

    write_landmarks(tmp_path / "A" / "happy-extreme.pts", np.random.default_rng(0).uniform(0, 9, (68, 2)))
    ds = Dataset.open(tmp_path)
    assert ds.people == ["A"]
    with pytest.raises(DatasetError):
        ds.check_trainable()


# ---------------------------------------------------------------- model files


def test_model_files_that_are_not_ours_are_refused(tmp_path):
    good = tmp_path / "good.npz"
    save_model(good, "pdm", {"scheme": "face78"}, {"a": np.arange(3.0)})
    meta, arrays = load_model(good, "pdm", scheme="face78")
    np.testing.assert_array_equal(arrays["a"], np.arange(3.0))
    cases = {}
    cases["pickle.npz"] = pickle.dumps({"a": 1})
    cases["truncated.npz"] = good.read_bytes()[: len(good.read_bytes()) // 2]
    buf = io.BytesIO()
    np.savez(buf, a=np.arange(3))
    cases["plain.npz"] = buf.getvalue()
    buf = io.BytesIO()
    np.savez(buf, x=np.array([{"evil": 1}], dtype=object))
    cases["objects.npz"] = buf.getvalue()
    cases["text.npz"] = b"hello"
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ModelError) as info:
            load_model(tmp_path / name, "pdm")
        assert name in str(info.value)
    with pytest.raises(ModelError, match="scheme"):
        load_model(good, "pdm", scheme="ibug68")
    with pytest.raises(ModelError, match="expected a 'asm' model"):
        load_model(good, "asm")


def test_wrong_format_version_is_refused(tmp_path, monkeypatch):
    import engine.files.model_io as mio

    monkeypatch.setattr(mio, "MODEL_FORMAT_VERSION", 99)
    save_model(tmp_path / "future.npz", "pdm", {}, {"a": np.zeros(1)})
    monkeypatch.undo()
    with pytest.raises(ModelError, match="format version 99"):
        load_model(tmp_path / "future.npz", "pdm")


# ---------------------------------------------------------------- atomic saving
# (SIGKILL at each stage of a write: tests/robustness/test_kill_mid_save.py)


def test_atomic_write_keeps_usual_permissions(tmp_path):
    from engine.files.atomic import atomic_write_text

    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "new.txt", "x")
        assert (tmp_path / "new.txt").stat().st_mode & 0o777 == 0o644
        os.chmod(tmp_path / "new.txt", 0o600)
        atomic_write_text(tmp_path / "new.txt", "y")  # an existing file keeps its mode
        assert (tmp_path / "new.txt").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(umask)


def test_unencodable_images_raise_image_error_and_write_nothing(tmp_path):
    from engine.files.imageio import write_image

    for image, ext in ((np.zeros((8, 9, 5), np.uint8), ".png"), (np.zeros((8, 9), np.int16), ".jpg"),
                       (np.zeros((0, 9), np.uint8), ".png"), ([[0, 1]], ".png")):
        with pytest.raises(ImageError):
            write_image(tmp_path / f"out{ext}", image)
    assert list(tmp_path.iterdir()) == []
