"""Contract tests over the RBF kernel registry, plus checks against scipy's independent RBF interpolator."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import RBFInterpolator

from engine.errors import MienError, ShapeError
from engine.warping.rbf import KERNELS, RBFTransform, get_kernel

ALL = sorted(KERNELS)


def scattered(rng, n=40, size=400.0):
    """Well-spread random control points (no two closer than 8 px) and a smooth displacement field (random phase)."""
    pts = []
    while len(pts) < n:
        p = rng.uniform(0, size, 2)
        if all(np.hypot(*(p - q)) > 8 for q in pts):
            pts.append(p)
    src = np.array(pts)
    phase = rng.uniform(0, 2 * np.pi, 2)
    x, y = src[:, 0] / size, src[:, 1] / size
    disp = 5 * np.column_stack([np.sin(4 * x + 3 * y + phase[0]), np.cos(3 * x - 5 * y + phase[1])])
    return src, src + disp


@pytest.mark.parametrize("kernel", ALL)
def test_interpolates_control_points_exactly(kernel, rng):
    src, dst = scattered(rng)
    tform = RBFTransform.estimate(src, dst, kernel=kernel)
    np.testing.assert_allclose(tform(src), dst, atol=1e-4)


@pytest.mark.parametrize("kernel", ALL)
def test_identity_when_source_equals_target(kernel, rng):
    src, _ = scattered(rng)
    tform = RBFTransform.estimate(src, src, kernel=kernel)
    q = rng.uniform(-200, 600, (500, 2))
    np.testing.assert_array_equal(tform(q), q)


@pytest.mark.parametrize("kernel", ALL)
def test_reproduces_affine_maps_everywhere(kernel, rng):
    src, _ = scattered(rng)
    a = np.array([[1.1, 0.2], [-0.15, 0.9]])
    b = np.array([12.0, -7.0])
    tform = RBFTransform.estimate(src, src @ a.T + b, kernel=kernel)
    q = rng.uniform(-300, 700, (500, 2))  # far outside the control points too
    np.testing.assert_allclose(tform(q), q @ a.T + b, atol=1e-6)
    np.testing.assert_allclose(tform.weights, 0, atol=1e-9)


@pytest.mark.parametrize("kernel", ALL)
def test_jacobian_matches_finite_differences(kernel, rng):
    src, dst = scattered(rng)
    tform = RBFTransform.estimate(src, dst, kernel=kernel)
    p = rng.uniform(0, 400, (30, 2))
    e = 1e-4
    numeric = np.stack([(tform(p + [e, 0]) - tform(p - [e, 0])) / (2 * e),
                        (tform(p + [0, e]) - tform(p - [0, e])) / (2 * e)], axis=2)
    np.testing.assert_allclose(tform.jacobian(p), numeric, atol=1e-5)


@pytest.mark.parametrize("kernel", ALL)
def test_float32_evaluation_is_accurate(kernel, rng):
    src, dst = scattered(rng)
    tform = RBFTransform.estimate(src, dst, kernel=kernel)
    q = rng.uniform(0, 400, (2000, 2))
    np.testing.assert_allclose(tform.displacement(q, dtype=np.float32), tform.displacement(q), atol=2e-3)


@pytest.mark.parametrize("kernel", ALL)
def test_chunked_evaluation_equals_one_block(kernel, rng):
    src, dst = scattered(rng)
    tform = RBFTransform.estimate(src, dst, kernel=kernel)
    q = rng.uniform(0, 400, (1000, 2))
    np.testing.assert_allclose(tform.displacement(q, chunk=7), tform.displacement(q), atol=1e-12)


@pytest.mark.parametrize("kernel", ALL)
def test_duplicated_control_points_give_finite_sane_maps(kernel, rng):
    src, dst = scattered(rng)
    # Exact duplicates and 1e-9 px near-duplicates of the first ten points, with conflicting targets.
    src2 = np.vstack([src, src[:5], src[5:10] + 1e-9])
    dst2 = np.vstack([dst, dst[:5] + 3.0, dst[5:10] - 2.0])
    tform = RBFTransform.estimate(src2, dst2, kernel=kernel)
    assert tform.n_centres == len(src)
    # The same as fitting each merged point once, at the mean of its targets.
    merged = dst.copy()
    merged[:5] += 1.5
    merged[5:10] -= 1.0
    ref = RBFTransform.estimate(src, merged, kernel=kernel, scale=tform.scale)
    q = rng.uniform(0, 400, (2000, 2))
    np.testing.assert_allclose(tform(q), ref(q), atol=1e-3)
    assert np.abs(tform(q) - q).max() < 3 * np.abs(dst2 - src2).max()


def test_tps_matches_scipy_thin_plate_spline(rng):
    src, dst = scattered(rng)
    tform = RBFTransform.estimate(src, dst, kernel="tps", regularisation=0.0)
    ref = RBFInterpolator(src, dst, kernel="thin_plate_spline", degree=1)
    q = rng.uniform(-100, 500, (500, 2))
    np.testing.assert_allclose(tform(q), ref(q), atol=1e-6)


def test_gaussian_matches_scipy_gaussian(rng):
    src, dst = scattered(rng)
    sigma = 30.0
    tform = RBFTransform.estimate(src, dst, kernel="gaussian", regularisation=0.0, scale=sigma)
    # scipy's Gaussian is exp(−(εr)²): ε = 1 / (σ√2). Our map adds the identity, so compare displacements.
    ref = RBFInterpolator(src, dst - src, kernel="gaussian", epsilon=1 / (sigma * np.sqrt(2)), degree=1)
    q = rng.uniform(-100, 500, (500, 2))
    np.testing.assert_allclose(tform(q) - q, ref(q), atol=1e-5)


def test_wendland_kernel_values_and_compact_support():
    k = get_kernel("wendland")
    h = 2.0
    r = np.array([0.0, 0.5, 1.0, 1.9, 2.0, 3.0])
    q = r / h
    expected = np.where(q < 1, (1 - q) ** 4 * (4 * q + 1), 0.0)  # hand formula ψ₃,₁
    np.testing.assert_allclose(k.phi(r ** 2, h), expected, atol=1e-12)


def test_wendland_map_is_affine_beyond_the_support(rng):
    src, dst = scattered(rng, n=20, size=100.0)
    tform = RBFTransform.estimate(src, dst, kernel="wendland", scale=30.0)
    far = rng.uniform(200, 400, (100, 2))  # ≥ 100 px from every centre
    u = tform.normalised(far)
    affine = far + tform.norm * (u @ tform.affine[:2] + tform.affine[2])
    np.testing.assert_allclose(tform(far), affine, atol=1e-9)


def test_tps_of_one_moved_point_hand_checked():
    # Three fixed corners and one moved centre: the TPS must interpolate all four and keep Σw = 0, Σw·c = 0.
    src = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0], [5.0, 5.0]])
    dst = src.copy()
    dst[4] += [1.0, 0.0]
    tform = RBFTransform.estimate(src, dst, kernel="tps", regularisation=0.0)
    np.testing.assert_allclose(tform(src), dst, atol=1e-10)
    np.testing.assert_allclose(tform.weights.sum(axis=0), 0, atol=1e-12)
    c = tform.normalised(tform.centres)
    np.testing.assert_allclose(c.T @ tform.weights, 0, atol=1e-12)
    # By symmetry the centre's neighbours on the vertical axis move the same, only in x.
    top, bottom = tform(np.array([[5.0, 2.0], [5.0, 8.0]]))
    assert top[0] == pytest.approx(bottom[0]) and top[1] == pytest.approx(2.0) and 5.0 < top[0] < 6.0


def test_few_or_collinear_points_still_finite():
    one = RBFTransform.estimate([[3.0, 4.0]], [[5.0, 4.0]])
    np.testing.assert_allclose(one(np.array([[3.0, 4.0], [100.0, -50.0]])), [[5.0, 4.0], [102.0, -50.0]], atol=1e-9)
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    tform = RBFTransform.estimate(line, line + [1.0, 0.0])
    np.testing.assert_allclose(tform(line), line + [1.0, 0.0], atol=1e-6)


def test_bad_input_raises_specific_errors():
    with pytest.raises(MienError, match="unknown RBF kernel"):
        RBFTransform.estimate([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]], kernel="cubic")
    with pytest.raises(ShapeError):
        RBFTransform.estimate([[0, 0], [np.nan, 0]], [[0, 0], [1, 0]])
    with pytest.raises(ShapeError):
        RBFTransform.estimate([[0, 0], [1, 0]], [[0, 0]])
    with pytest.raises(MienError, match="regularisation"):
        RBFTransform.estimate([[0, 0], [1, 0]], [[0, 0], [1, 0]], regularisation=-1)
    with pytest.raises(MienError, match="positive scale"):
        RBFTransform.estimate([[0, 0], [1, 0]], [[0, 0], [1, 0]], kernel="gaussian", scale=0)
    pts = [[0, 0], [1, 0], [0, 1]]
    for kwargs, match in (({"regularisation": "a"}, "regularisation"), ({"kernel": "gaussian", "scale": "a"}, "scale"),
                          ({"frame": (1.0, 2.0)}, "frame")):
        with pytest.raises(MienError, match=match):
            RBFTransform.estimate(pts, pts, **kwargs)
    tform = RBFTransform.estimate(pts, pts)
    for bad in (np.zeros((3, 4)), "ab", np.zeros((5, 3))):  # a (3, 4) array was silently read as six points
        for call in (tform, tform.displacement, tform.jacobian):
            with pytest.raises(ShapeError):
                call(bad)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 25), duplicates=st.integers(0, 5),
       kernel=st.sampled_from(ALL))
def test_any_point_set_gives_a_finite_map_through_its_distinct_points(seed, n, duplicates, kernel):
    rng = np.random.default_rng(seed)
    src = rng.uniform(0, 100, (n, 2))
    dst = src + rng.normal(0, 2, (n, 2))
    dup = rng.integers(0, n, duplicates)
    src2, dst2 = np.vstack([src, src[dup]]), np.vstack([dst, dst[dup]])  # exact duplicates, same targets
    tform = RBFTransform.estimate(src2, dst2, kernel=kernel)
    q = rng.uniform(-50, 150, (200, 2))
    assert np.isfinite(tform(q)).all()
    far_apart = np.sqrt(((src[:, None] - src[None]) ** 2).sum(-1) + np.eye(n) * 1e9).min() > 1.0
    if far_apart and (n >= 3 and np.linalg.matrix_rank(src - src.mean(0)) == 2 or n == 1):
        np.testing.assert_allclose(tform(src), dst, atol=1e-3)
