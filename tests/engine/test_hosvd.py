import numpy as np
import pytest

from engine.errors import MienError
from engine.expressions.hosvd import (fold, hosvd, mode_n_product, reconstruct, truncated_hosvd,
                                      truncated_reconstruction, unfold)

# A 2×2×2 tensor with A[i, j, k] = 4i + 2j + k + 1, i.e. the numbers 1…8 in C order:
#   A[0] = [[1, 2], [3, 4]]   A[1] = [[5, 6], [7, 8]]
A222 = np.arange(1.0, 9.0).reshape(2, 2, 2)


def test_unfoldings_of_small_tensor_by_hand():
    # Mode 0: rows i, columns (j, k) with k fastest: row 0 = A[0, :, :] flattened = 1 2 3 4.
    np.testing.assert_array_equal(unfold(A222, 0), [[1, 2, 3, 4], [5, 6, 7, 8]])
    # Mode 1: rows j, columns (i, k): row j=0 holds A[0,0,0], A[0,0,1], A[1,0,0], A[1,0,1] = 1 2 5 6.
    np.testing.assert_array_equal(unfold(A222, 1), [[1, 2, 5, 6], [3, 4, 7, 8]])
    # Mode 2: rows k, columns (i, j): row k=0 holds A[0,0,0], A[0,1,0], A[1,0,0], A[1,1,0] = 1 3 5 7.
    np.testing.assert_array_equal(unfold(A222, 2), [[1, 3, 5, 7], [2, 4, 6, 8]])


def test_mode_products_of_small_tensor_by_hand():
    m = np.array([[1.0, 1.0], [1.0, -1.0]])  # sum and difference of each fibre
    # Mode 0 fibres pair A[0,j,k] with A[1,j,k]: sums 6 8 10 12, differences −4 everywhere.
    np.testing.assert_array_equal(mode_n_product(A222, m, 0), [[[6, 8], [10, 12]], [[-4, -4], [-4, -4]]])
    # Mode 2 fibres pair A[i,j,0] with A[i,j,1]: sums 3 7 11 15, differences −1.
    np.testing.assert_array_equal(mode_n_product(A222, m, 2), [[[3, -1], [7, -1]], [[11, -1], [15, -1]]])
    # A 1×2 matrix collapses mode 1: A[i,0,k] + A[i,1,k] = [[4, 6]], [[12, 14]].
    np.testing.assert_array_equal(mode_n_product(A222, [[1.0, 1.0]], 1), [[[4, 6]], [[12, 14]]])


def test_fold_inverts_unfold(rng):
    a = rng.normal(size=(3, 4, 5))
    for n in range(3):
        np.testing.assert_array_equal(fold(unfold(a, n), n, a.shape), a)
    with pytest.raises(MienError):
        fold(np.zeros((3, 7)), 0, (3, 4, 5))
    # A mode past the order is refused, not wrapped round (fold(…, 3, …) silently meant mode 0).
    for bad in (3, -4, 1.0, "1"):
        with pytest.raises(MienError, match="mode"):
            fold(unfold(a, 0), bad, a.shape)
        with pytest.raises(MienError, match="mode"):
            unfold(a, bad)


def test_bad_tensors_and_ranks_raise_mien_errors():
    for bad in (np.zeros((0, 3, 2)), [["a", "b"]], 3.0):
        with pytest.raises(MienError, match="tensor"):
            hosvd(bad)
    with pytest.raises(MienError, match="whole number"):
        truncated_hosvd(np.ones((2, 3)), ["a", None])
    with pytest.raises(MienError, match="whole number"):
        truncated_hosvd(np.ones((2, 3)), [1.5, None])
    assert truncated_hosvd(np.ones((2, 3)), [1.0, None])[0].shape == (1, 2)  # mode 1: full rank min(3, 2)


def test_mode_product_matches_unfolding_identity(rng):
    # (A ×_n M)_(n) = M · A_(n)
    a = rng.normal(size=(3, 4, 5))
    m = rng.normal(size=(6, 4))
    np.testing.assert_allclose(unfold(mode_n_product(a, m, 1), 1), m @ unfold(a, 1), atol=1e-12)
    with pytest.raises(MienError):
        mode_n_product(a, rng.normal(size=(2, 3)), 1)


@pytest.mark.parametrize("shape", [(2, 2, 2), (4, 13, 30), (30, 13, 4), (5, 6, 7)])
def test_full_hosvd_reconstructs_exactly_with_orthonormal_factors(rng, shape):
    a = rng.normal(size=shape)
    core, factors = hosvd(a)
    np.testing.assert_allclose(reconstruct(core, factors), a, atol=1e-10)
    for u in factors:
        np.testing.assert_allclose(u.T @ u, np.eye(u.shape[1]), atol=1e-10)


def test_core_is_all_orthogonal_with_ordered_norms(rng):
    core, _ = hosvd(rng.normal(size=(4, 5, 6)))
    for n in range(3):
        c = unfold(core, n)
        gram = c @ c.T  # slices along mode n are mutually orthogonal …
        np.testing.assert_allclose(gram - np.diag(np.diag(gram)), 0, atol=1e-10)
        norms = np.sqrt(np.diag(gram))  # … and ordered by decreasing norm (the n-mode singular values)
        assert np.all(np.diff(norms) <= 1e-10)


def test_hosvd_of_small_tensor_singular_values_by_hand():
    # Mode-0 unfolding [[1,2,3,4],[5,6,7,8]]: Gram = [[30, 70], [70, 174]], eigenvalues 102 ± √(72² + 70²)
    # = 102 ± √10084; the core's mode-0 slice norms are their square roots.
    core, _ = hosvd(A222)
    expected = np.sqrt([102 + np.sqrt(10084), 102 - np.sqrt(10084)])
    np.testing.assert_allclose(np.linalg.norm(unfold(core, 0), axis=1), expected, rtol=1e-10)


def test_truncated_hosvd_of_low_rank_tensor_is_exact(rng):
    core = rng.normal(size=(2, 3, 2))
    us = [np.linalg.qr(rng.normal(size=(s, r)))[0] for s, r in zip((10, 13, 8), core.shape)]
    a = reconstruct(core, us)
    c2, f2 = truncated_hosvd(a, (2, 3, 2))
    assert c2.shape == (2, 3, 2)
    np.testing.assert_allclose(reconstruct(c2, f2), a, atol=1e-10)
    # A lower rank loses something.
    c1, f1 = truncated_hosvd(a, (1, None, None))
    assert np.linalg.norm(reconstruct(c1, f1) - a) > 1e-3


def test_bad_ranks_and_nan_refused(rng):
    a = rng.normal(size=(3, 4, 5))
    with pytest.raises(MienError):
        truncated_hosvd(a, (4, None, None))
    with pytest.raises(MienError):
        truncated_hosvd(a, (1, 1))
    a[0, 0, 0] = np.nan
    with pytest.raises(MienError):
        hosvd(a)


def test_truncated_reconstruction_keeps_a_tensor_of_that_multilinear_rank_and_shrinks_others(rng):
    core = rng.normal(size=(2, 3, 2))
    factors = [np.linalg.qr(rng.normal(size=(n, r)))[0] for n, r in zip((6, 5, 7), core.shape)]
    low = reconstruct(core, factors)  # multilinear rank (2, 3, 2) by construction
    np.testing.assert_allclose(truncated_reconstruction(low, (2, 3, 2)), low, atol=1e-10)
    np.testing.assert_array_equal(truncated_reconstruction(low, (None, None, 7)), low)
    noisy = low + rng.normal(scale=0.1, size=low.shape)
    approx = truncated_reconstruction(noisy, (2, 3, 2))
    assert np.linalg.matrix_rank(unfold(approx, 1), tol=1e-8) == 3
    assert np.linalg.norm(approx - low) < np.linalg.norm(noisy - low)  # the projection removes noise


def test_leading_subspace_of_a_large_matrix_matches_the_svd(rng):
    """Above EXACT_SIDE rows and columns the subspace iteration runs; its vectors are the SVD's, cold or warm."""
    from engine.expressions.hosvd import EXACT_SIDE, leading_subspace

    m, n, r = EXACT_SIDE + 60, EXACT_SIDE + 200, 5
    low = rng.normal(size=(m, r)) @ np.diag([50.0, 30.0, 20.0, 12.0, 8.0]) @ rng.normal(size=(r, n))
    mat = low + rng.normal(scale=0.5, size=(m, n))
    truth = np.linalg.svd(mat, full_matrices=False)[0][:, :r]
    for start in (None, truth + rng.normal(scale=0.05, size=truth.shape)):
        u = leading_subspace(mat, r, start)
        np.testing.assert_allclose(u.T @ u, np.eye(r), atol=1e-10)
        np.testing.assert_allclose(np.abs(u.T @ truth), np.eye(r), atol=1e-6)  # same vectors up to sign
        assert (u[np.argmax(np.abs(u), axis=0), np.arange(r)] > 0).all()  # sign fixed
