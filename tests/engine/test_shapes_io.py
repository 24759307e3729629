import numpy as np
import pytest

from engine.errors import ParseError, SchemeError
from engine.shapes.scheme import load_scheme
from tests.faces import face68
from engine.shapes.landmark_formats import format_ljson, parse_csv, parse_ljson, parse_pts
from engine.shapes.shapes_io import load_shape, read_landmarks, write_landmarks


def test_pts_with_and_without_header():
    with_header = "version: 1\nn_points:  3\n{\n1 2\n3.5 4\n5 6e1\n}\n"
    bare = "1 2\n3.5 4\n5 60\n"
    expected = np.array([[1, 2], [3.5, 4], [5, 60.0]]) - 1  # iBUG counts pixels from 1, Mien from 0
    np.testing.assert_array_equal(parse_pts(with_header), expected)
    np.testing.assert_array_equal(parse_pts(bare), expected)


def test_pts_are_one_based_like_menpo(tmp_path):
    # menpo's PTS importer subtracts 1 (MATLAB origin) and its exporter adds 1: "1 1" is the top-left pixel centre.
    img = np.zeros((5, 7), np.uint8)
    img[3, 4] = 255  # row 3, column 4 (0-based)
    (tmp_path / "a.pts").write_text("version: 1\nn_points: 1\n{\n5 4\n}\n")
    x, y = read_landmarks(tmp_path / "a.pts")[0]
    assert img[int(y), int(x)] == 255
    write_landmarks(tmp_path / "b.pts", np.array([[4.0, 3.0]]))
    assert (tmp_path / "b.pts").read_text().splitlines()[3] == "5.0000 4.0000"


def test_mirrored_shape_follows_the_flipped_image():
    # A point on a pixel stays on the same pixel's content when image and shape are mirrored together.
    s = load_scheme("face78")
    rng = np.random.default_rng(4)
    img = rng.integers(0, 255, (40, 31), np.uint8)
    shape = rng.integers(0, 30, (78, 2)).astype(float)
    flipped = s.mirror_shape(shape, img.shape[1])
    mirror = np.asarray(s.mirror)
    flipped_img = img[:, ::-1]
    xs, ys = shape[:, 0].astype(int), shape[:, 1].astype(int)
    fx, fy = flipped[:, 0].astype(int), flipped[:, 1].astype(int)
    np.testing.assert_array_equal(flipped_img[fy, fx], img[ys, xs][mirror])


@pytest.mark.parametrize("text,match", [
    ("version: 1\nn_points: 4\n{\n1 2\n}\n", "header says 4"),
    ("version: 1\nn_points: 1\n1 2\n", "without"),
    ("1 2 3\n", "two numbers"),
    ("a b\n", "not numeric"),
    ("", "no points"),
    ("1 inf\n", "infinite"),
])
def test_pts_errors(text, match):
    with pytest.raises(ParseError, match=match):
        parse_pts(text)


@pytest.mark.parametrize("ext", [".pts", ".ljson", ".csv"])
def test_round_trip_every_format(tmp_path, rng, ext):
    s = load_scheme("face78")
    shape = rng.uniform(0, 1000, (78, 2)).round(4)
    path = tmp_path / f"a{ext}"
    write_landmarks(path, shape, s)
    np.testing.assert_allclose(read_landmarks(path), shape, atol=1e-4)


def test_ljson_null_is_missing_and_axes_are_y_x():
    text = '{"version": 2, "labels": [], "landmarks": {"points": [[10, 20], [null, null]], "connectivity": []}}'
    p = parse_ljson(text)
    np.testing.assert_array_equal(p[0], [20, 10])
    assert np.isnan(p[1]).all()
    again = parse_ljson(format_ljson(p))
    np.testing.assert_array_equal(np.isnan(again), np.isnan(p))


def test_csv_with_header_and_missing():
    p = parse_csv("index,name,x,y\n0,a,1,2\n1,b,,\n")
    np.testing.assert_array_equal(p[0], [1, 2])
    assert np.isnan(p[1]).all()


def test_load_shape_derives_face78_from_68(tmp_path, rng):
    s = load_scheme("face78")
    p68 = face68(rng).round(3)
    path = tmp_path / "x.pts"
    write_landmarks(path, p68)
    shape, derived = load_shape(path, s)
    assert shape.shape == (78, 2) and derived.sum() == 10
    np.testing.assert_allclose(shape[:68], p68, atol=1e-4)


def test_load_shape_names_the_file_on_wrong_count(tmp_path):
    path = tmp_path / "x.pts"
    path.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(SchemeError, match="x.pts"):
        load_shape(path, load_scheme("face78"))


def test_unknown_extension(tmp_path):
    with pytest.raises(ParseError, match="unknown landmark format"):
        read_landmarks(tmp_path / "x.txt")


def test_real_pts_files_parse(ckplus):
    p = read_landmarks(ckplus / "S011" / "neutral.pts")
    assert p.shape == (68, 2) and np.isfinite(p).all()
