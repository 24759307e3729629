import json

import numpy as np
import pytest

from engine.errors import SchemeError
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme


@pytest.mark.parametrize("name", ["face78", "ibug68", "face22"])
def test_bundled_scheme_round_trips_through_json(name):
    s = load_scheme(name)
    again = LandmarkScheme.from_dict(json.loads(json.dumps(s.to_dict())))
    assert again.names == s.names and again.contours == s.contours and again.mirror == s.mirror
    for k, d in s.derivations.items():
        np.testing.assert_allclose(again.derivations[k].weights, d.weights)


def test_bundled_schemes_listed():
    assert {"face78", "ibug68", "face22"} <= set(bundled_schemes())


def test_face78_matches_definition():
    s = load_scheme("face78")
    assert s.n_points == 78
    # Mirror pairs from docs/face78.md
    for a, b in [(0, 16), (17, 26), (36, 45), (48, 54), (68, 69), (70, 72), (71, 73), (74, 77), (75, 76)]:
        assert s.mirror[a] == b and s.mirror[b] == a
    assert s.mirror[8] == 8 and s.mirror[30] == 30
    assert s.normalisation == (36, 45)


def test_face78_derivation_rules_by_hand(rng):
    s = load_scheme("face78")
    p = rng.uniform(0, 500, (68, 2))
    out, derived = s.derive_from(p, "ibug68")
    np.testing.assert_allclose(out[:68], p)
    np.testing.assert_allclose(out[68], p[36:42].mean(axis=0))
    np.testing.assert_allclose(out[69], p[42:48].mean(axis=0))
    np.testing.assert_allclose(out[70], (p[37] + p[38]) / 2)
    np.testing.assert_allclose(out[73], (p[46] + p[47]) / 2)
    np.testing.assert_allclose(out[74], p[18] + 0.15 * (p[37] - p[18]))
    np.testing.assert_allclose(out[77], p[25] + 0.15 * (p[44] - p[25]))
    assert derived[68:].all() and not derived[:68].any()
    np.testing.assert_allclose(s.project_to(out, "ibug68"), p)


def test_derivation_propagates_missing_points(rng):
    s = load_scheme("face78")
    p = rng.uniform(0, 500, (68, 2))
    p[37] = np.nan
    out, _ = s.derive_from(p, "ibug68")
    assert np.isnan(out[37]).all() and np.isnan(out[68]).all() and np.isnan(out[70]).all()
    assert np.isfinite(out[69]).all()


def test_mirror_shape_is_an_involution(rng):
    s = load_scheme("face78")
    p = rng.uniform(0, 300, (78, 2))
    np.testing.assert_allclose(s.mirror_shape(s.mirror_shape(p, 300), 300), p)


def test_mirror_of_symmetric_face_is_itself():
    s = load_scheme("ibug68")
    # A synthetic symmetric face: take random right-side points and mirror them.
    rng = np.random.default_rng(3)
    p = np.zeros((68, 2))
    width = 201.0
    for i in range(68):
        j = s.mirror[i]
        if i < j:
            p[i] = rng.uniform(0, 90, 2)
            p[j] = [width - 1 - p[i, 0], p[i, 1]]
        elif i == j:
            p[i] = [(width - 1) / 2, rng.uniform(0, 200)]
    np.testing.assert_allclose(s.mirror_shape(p, width), p)


def test_normals_are_unit_and_perpendicular_on_a_circle():
    s = load_scheme("ibug68")
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    shape = np.zeros((68, 2)) + np.arange(68)[:, None] * [3.0, 0.0]  # a line for the other points
    shape[48:60] = np.stack([100 + 10 * np.cos(t), 100 + 10 * np.sin(t)], axis=1)
    n = s.normals(shape)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    radial = shape[48:60] - [100, 100]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs((n[48:60] * radial).sum(axis=1)), 1.0, atol=1e-9)


def test_unknown_and_malformed_schemes_are_refused(tmp_path):
    with pytest.raises(SchemeError, match="unknown landmark scheme"):
        load_scheme("nope")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mien-scheme", "format_version": 1, "names": ["a", "b", "c"], "normalisation": [0, 9]}')
    with pytest.raises(SchemeError, match="out of range"):
        load_scheme(bad)
    bad.write_text("{not json")
    with pytest.raises(SchemeError, match="not a readable"):
        load_scheme(bad)


def test_coerce_rejects_wrong_point_count():
    s = load_scheme("face78")
    with pytest.raises(SchemeError, match="50 points"):
        s.coerce(np.zeros((50, 2)))


def test_complete_shape_derives_by_point_count_and_refuses_missing_points(rng):
    from engine.errors import ShapeError

    s = load_scheme("face78")
    p = rng.uniform(0, 500, (68, 2))
    np.testing.assert_array_equal(s.complete_shape(p), s.derive_from(p, "ibug68")[0])
    full = s.derive_from(p, "ibug68")[0]
    np.testing.assert_array_equal(s.complete_shape(full), full)
    p[37] = np.nan  # an eye point: derived points 68 and 70 go missing too
    for bad in (p, full[:50], "x"):
        with pytest.raises(ShapeError):
            s.complete_shape(bad)


def test_every_real_shape_fits_the_layout_of_its_schemes(ckplus, helen_test):
    """CK+ (every expression) and HELEN (in the wild, turned heads) agree with iBUG-68, face78 and face22's layouts."""
    from engine.shapes.shapes_io import read_landmarks

    schemes = [load_scheme(n) for n in ("ibug68", "face78", "face22")]
    files = sorted(ckplus.glob("*/*.pts")) + sorted(helen_test.glob("*.pts"))[:120]
    assert len(files) > 500
    for f in files:
        p = read_landmarks(f)
        for s in schemes:
            shape = p if s.n_points == 68 else s.derive_from(p, "ibug68")[0]
            assert s.layout_problems(shape) == [], (f, s.name)


def test_files_in_another_point_order_are_refused_naming_points(tmp_path, rng):
    """A 22-point file is not face22 by its count: shuffled, mirrored or in an AR-face-like order it is refused."""
    from engine.shapes.shapes_io import load_shape, write_landmarks
    from tests.faces import face68

    s = load_scheme("face22")
    face = s.derive_from(face68(rng), "ibug68")[0]
    write_landmarks(tmp_path / "ok.pts", face)
    load_shape(tmp_path / "ok.pts", s)
    caught = 0
    for k in range(50):
        write_landmarks(tmp_path / "x.pts", face[rng.permutation(22)])
        try:
            load_shape(tmp_path / "x.pts", s)
        except SchemeError as exc:
            caught += 1
            assert "x.pts" in str(exc) and "lies" in str(exc)
    assert caught == 50
    write_landmarks(tmp_path / "m.pts", face[list(s.mirror)])  # left and right labels swapped
    with pytest.raises(SchemeError, match="points out of place for scheme 'face22'"):
        load_shape(tmp_path / "m.pts", s)
    p68 = face68(rng)
    p68[[36, 45]] = p68[[45, 36]]  # a 68-point file with its outer eye corners swapped, read into face78
    write_landmarks(tmp_path / "e.pts", p68)
    with pytest.raises(SchemeError, match=r"read as ibug68.*'right_eye_outer_corner' \(36\)"):
        load_shape(tmp_path / "e.pts", load_scheme("face78"))


def test_layout_survives_json_and_bad_layouts_are_refused():
    s = load_scheme("face22")
    assert LandmarkScheme.from_dict(json.loads(json.dumps(s.to_dict()))).above == s.above and len(s.above) >= 10
    base = {"format": "mien-scheme", "format_version": 1, "names": ["left_a", "right_a", "c"], "normalisation": [0, 1]}
    with pytest.raises(SchemeError, match="unknown point 'd'"):
        LandmarkScheme.from_dict({**base, "layout": {"above": [["c", "d"]]}})
    with pytest.raises(SchemeError, match="same side"):
        LandmarkScheme.from_dict({**base, "names": ["left_a", "left_b", "c"], "mirror": [1, 0, 2]})
    ok = LandmarkScheme.from_dict({**base, "mirror": [1, 0, 2], "layout": {"above": [[0, "c"]]}})
    assert ok.above == ((0, 2),) and ok.sides.tolist() == [1, -1, 0]
