import numpy as np
import pytest

from engine.errors import ModelError, ShapeError
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.procrustes import SimilarityTransform, align_batch, generalised_procrustes, similarity_params


def random_similarity(rng):
    return SimilarityTransform(rng.uniform(0.5, 3), rng.uniform(-np.pi, np.pi), tuple(rng.uniform(-100, 100, 2)))


def test_similarity_estimate_recovers_known_transform(rng):
    src = rng.normal(size=(20, 2))
    t = random_similarity(rng)
    est = SimilarityTransform.estimate(src, t(src))
    np.testing.assert_allclose(est(src), t(src), atol=1e-9)
    assert est.scale == pytest.approx(t.scale)


def test_inverse_and_compose(rng):
    t, u = random_similarity(rng), random_similarity(rng)
    p = rng.normal(size=(5, 2))
    np.testing.assert_allclose(t.inverse()(t(p)), p, atol=1e-9)
    np.testing.assert_allclose(t.compose(u)(p), t(u(p)), atol=1e-9)
    np.testing.assert_allclose(t.matrix @ np.r_[p[0], 1.0], np.r_[t(p[:1])[0], 1.0])


def test_batch_alignment_recovers_known_transforms_on_chosen_points(rng):
    """Each shape of a batch is a known similarity of the base plus noise off the alignment points: the batch
    estimate, fitted on those points only, undoes it exactly there (and equals the one-shape estimator)."""
    base = rng.normal(size=(12, 2))
    idx = [0, 3, 4, 7, 9]
    moves = [random_similarity(rng) for _ in range(6)]
    shapes = np.stack([t(base) for t in moves])
    off = np.setdiff1d(np.arange(12), idx)
    shapes[:, off] += rng.normal(scale=5.0, size=(6, len(off), 2))
    aligned = align_batch(shapes, base, idx)
    np.testing.assert_allclose(aligned[:, idx], np.broadcast_to(base[idx], (6, len(idx), 2)), atol=1e-9)
    for k, t in enumerate(moves):
        np.testing.assert_allclose(aligned[k], t.inverse()(shapes[k]), atol=1e-9)
        np.testing.assert_allclose(aligned[k], SimilarityTransform.estimate(shapes[k][idx], base[idx])(shapes[k]),
                                   atol=1e-9)
    with pytest.raises(ShapeError, match="coincident"):
        similarity_params(np.ones((2, 12, 2)), base)


def test_weighted_estimate_ignores_zero_weight_points_and_refuses_bad_weights(rng):
    src = rng.normal(size=(10, 2))
    t = random_similarity(rng)
    dst = t(src)
    dst[7:] += 50.0  # outliers with weight 0
    est = SimilarityTransform.estimate(src, dst, weights=np.r_[np.ones(7), np.zeros(3)])
    np.testing.assert_allclose(est(src[:7]), t(src[:7]), atol=1e-9)
    for bad in (np.full(10, np.nan), -np.ones(10), np.zeros(10), np.ones(3), ["a"] * 10):
        with pytest.raises(ShapeError, match="weights"):
            SimilarityTransform.estimate(src, dst, weights=bad)


def test_estimate_refuses_coincident_points():
    with pytest.raises(ShapeError):
        SimilarityTransform.estimate(np.ones((5, 2)), np.zeros((5, 2)))


def test_gpa_removes_similarity_differences(rng):
    base = rng.normal(size=(30, 2))
    shapes = np.stack([random_similarity(rng)(base) for _ in range(8)])
    res = generalised_procrustes(shapes)
    for a in res.aligned:
        np.testing.assert_allclose(a, res.aligned[0], atol=1e-8)
    assert np.linalg.norm(res.mean) == pytest.approx(1.0)
    np.testing.assert_allclose(res.mean.mean(axis=0), 0, atol=1e-12)


def make_shapes(rng, n=60, n_points=15):
    base = rng.normal(size=(n_points, 2))
    modes = rng.normal(size=(2, n_points, 2))
    coeffs = rng.normal(size=(n, 2)) * [0.3, 0.1]
    shapes = base + np.einsum("nk,kpd->npd", coeffs, modes)
    return np.stack([random_similarity(rng)(s) for s in shapes])


def test_pdm_finds_the_generating_modes(rng):
    shapes = make_shapes(rng)
    pdm = PointDistributionModel.from_shapes(shapes, variance_kept=0.999)
    # Two generating modes: linearised tangent-space PCA needs 2 (plus tiny nonlinear residue) modes.
    assert 2 <= pdm.n_modes <= 4
    np.testing.assert_allclose(pdm.components.T @ pdm.components, np.eye(pdm.n_modes), atol=1e-10)
    assert pdm.eigenvalues[0] >= pdm.eigenvalues[1]


def test_pdm_instance_is_mean_plus_P_b(rng):
    pdm = PointDistributionModel.from_shapes(make_shapes(rng))
    b = rng.normal(size=pdm.n_modes) * np.sqrt(pdm.eigenvalues)
    expected = pdm.mean.reshape(-1) + pdm.components @ b  # x = x̄ + P b (not minus)
    np.testing.assert_allclose(pdm.instance(b).reshape(-1), expected)
    np.testing.assert_allclose(pdm.project(pdm.instance(b)), b, atol=1e-10)


def test_clamp_limits_to_three_sigma(rng):
    pdm = PointDistributionModel.from_shapes(make_shapes(rng))
    b = 10 * np.sqrt(pdm.eigenvalues)
    np.testing.assert_allclose(pdm.clamp(b), 3 * np.sqrt(pdm.eigenvalues))
    np.testing.assert_allclose(pdm.clamp(-b), -3 * np.sqrt(pdm.eigenvalues))
    for bad in (b[:-1], "x", np.ones((2, pdm.n_modes))):
        with pytest.raises(ShapeError, match="parameters"):
            pdm.clamp(bad)
        with pytest.raises(ShapeError, match="parameters"):
            pdm.instance(bad)


def test_constrain_keeps_a_training_shape_and_fixes_a_wild_one(rng):
    shapes = make_shapes(rng)
    pdm = PointDistributionModel.from_shapes(shapes, variance_kept=0.999)
    np.testing.assert_allclose(pdm.constrain(shapes[3]), shapes[3], atol=1e-3 * np.ptp(shapes[3]))
    wild = shapes[3] + rng.normal(size=shapes[3].shape) * np.ptp(shapes[3])
    fixed = pdm.constrain(wild)
    limit = 3 * np.sqrt(pdm.eigenvalues)
    # Re-fitted *without* a clamp (fit clamps by default, which made this check unable to fail).
    assert (np.abs(pdm.fit(wild, sigmas=np.inf).b) > limit).any()  # the premise: the wild shape is out of range
    assert (np.abs(pdm.fit(fixed, sigmas=np.inf).b) <= limit * (1 + 1e-9)).all()


def test_pdm_save_load_round_trip(tmp_path, rng):
    pdm = PointDistributionModel.from_shapes(make_shapes(rng), scheme="test")
    pdm.save(tmp_path / "m.npz")
    again = PointDistributionModel.load(tmp_path / "m.npz", scheme="test")
    np.testing.assert_array_equal(again.components, pdm.components)
    with pytest.raises(ModelError, match="scheme"):
        PointDistributionModel.load(tmp_path / "m.npz", scheme="face78")


def test_real_shapes_pdm(ckplus):
    from engine.shapes.dataset import Dataset
    ds = Dataset.open(ckplus)
    shapes = np.stack([ds.load_shape(p, "neutral")[0] for p in ds.people if ds.has_landmarks(p, "neutral")])
    pdm = PointDistributionModel.from_shapes(shapes, scheme="face78")
    lam = pdm.eigenvalues
    assert (np.cumsum(lam)[-1] / lam.sum()) == pytest.approx(1.0)
    assert 3 <= pdm.n_modes < len(shapes)


def test_non_numeric_shapes_raise_shape_errors():
    from engine.shapes.procrustes import normalise_shape

    for call in (generalised_procrustes, PointDistributionModel.from_shapes, normalise_shape):
        with pytest.raises(ShapeError):
            call("abc")


def test_transforming_points_that_are_not_x_y_pairs_raises_shape_error(rng):
    t = random_similarity(rng)
    for bad in (np.zeros((4, 3)), "ab", 3.0):
        with pytest.raises(ShapeError, match="points to transform"):
            t(bad)
