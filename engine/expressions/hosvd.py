"""Higher-order SVD (De Lathauwer et al. 2000): unfoldings, mode-n products, full and truncated HOSVD.

Conventions: ``unfold(A, n)`` puts mode ``n`` on the rows and the remaining modes, in their original order, on the
columns with the *last* index varying fastest (C order), so ``fold(unfold(A, n), n, A.shape) == A``. The mode-n
product ``A ×_n M`` multiplies every mode-``n`` fibre by ``M`` (``M`` has shape ``(J, I_n)``). HOSVD writes
``A = S ×_1 U_1 ×_2 U_2 … ×_N U_N`` with orthonormal ``U_n`` (left singular vectors of the unfoldings) and an
all-orthogonal core ``S``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from engine.errors import MienError


def _check_mode(order: int, mode: int) -> int:
    """``mode`` as an index 0 … order−1 (negative counts from the end), or :class:`MienError`."""
    if not isinstance(mode, (int, np.integer)) or isinstance(mode, bool) or not -order <= mode < order:
        raise MienError(f"mode {mode!r} out of range for a tensor of order {order}")
    return int(mode) % order


def _whole(value, what: str) -> int:
    """``value`` as an int if it is a whole number (``3`` or ``3.0``), else :class:`MienError`."""
    try:
        out = int(value)
    except (TypeError, ValueError, OverflowError):
        raise MienError(f"{what} {value!r} is not a whole number") from None
    if out != value:
        raise MienError(f"{what} {value!r} is not a whole number")
    return out


def _as_tensor(tensor) -> np.ndarray:
    """``tensor`` as a float64 array of at least one dimension with no empty mode, or :class:`MienError`."""
    try:
        arr = np.asarray(tensor, dtype=float)
    except (TypeError, ValueError):
        raise MienError("tensor is not a numeric array") from None
    if arr.ndim < 1 or arr.size == 0:
        raise MienError(f"tensor of shape {arr.shape} has no entries to decompose")
    return arr


def unfold(tensor: np.ndarray, mode: int) -> np.ndarray:
    """Mode-``mode`` unfolding: an ``(I_mode, ∏ other I)`` matrix whose columns are the mode-``mode`` fibres.

    Parameters
    ----------
    tensor : ndarray
        Tensor of any order.
    mode : int
        Mode to put on the rows (negative counts from the end).

    Returns
    -------
    ndarray, shape (I_mode, ∏ other I)
        The unfolding, remaining modes in order, last varying fastest.

    Raises
    ------
    MienError
        ``mode`` out of range.
    """
    tensor = np.asarray(tensor)
    mode = _check_mode(tensor.ndim, mode)
    return np.moveaxis(tensor, mode, 0).reshape(tensor.shape[mode], -1)


def fold(matrix: np.ndarray, mode: int, shape: Sequence[int]) -> np.ndarray:
    """Inverse of :func:`unfold`: rebuild the tensor of ``shape`` from its mode-``mode`` unfolding.

    Parameters
    ----------
    matrix : ndarray, shape (I_mode, ∏ other I)
        A mode-``mode`` unfolding.
    mode : int
        The mode it unfolds.
    shape : sequence of int
        Shape of the tensor to rebuild.

    Returns
    -------
    ndarray of ``shape``
        The tensor.

    Raises
    ------
    MienError
        ``mode`` out of range, or sizes that do not match ``shape``.
    """
    shape = tuple(int(s) for s in shape)
    mode = _check_mode(len(shape), mode)
    moved = (shape[mode],) + shape[:mode] + shape[mode + 1:]
    matrix = np.asarray(matrix)
    if matrix.size != int(np.prod(shape)) or matrix.shape[0] != shape[mode]:
        raise MienError(f"cannot fold a {matrix.shape} matrix into mode {mode} of shape {shape}")
    return np.moveaxis(matrix.reshape(moved), 0, mode)


def mode_n_product(tensor: np.ndarray, matrix: np.ndarray, mode: int) -> np.ndarray:
    """``tensor ×_mode matrix``: replace each mode-``mode`` fibre ``f`` by ``matrix @ f``.

    Parameters
    ----------
    tensor : ndarray
        Tensor of any order.
    matrix : ndarray, shape (J, I_mode)
        Matrix applied to each mode-``mode`` fibre.
    mode : int
        The mode (negative counts from the end).

    Returns
    -------
    ndarray
        ``tensor`` with mode ``mode`` of size ``J``.

    Raises
    ------
    MienError
        ``mode`` out of range, or ``matrix`` not 2-D with ``I_mode`` columns.
    """
    tensor = np.asarray(tensor)
    matrix = np.asarray(matrix)
    mode = _check_mode(tensor.ndim, mode)
    if matrix.ndim != 2 or matrix.shape[1] != tensor.shape[mode]:
        raise MienError(f"matrix {matrix.shape} does not match mode {mode} of size {tensor.shape[mode]}")
    return np.moveaxis(np.tensordot(matrix, tensor, axes=(1, mode)), 0, mode)


def hosvd(tensor: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Full HOSVD: ``(core, factors)`` with ``tensor == reconstruct(core, factors)``; factor ``n`` is ``I_n × r_n``.

    Parameters
    ----------
    tensor : ndarray
        Finite tensor of any order with no empty mode.

    Returns
    -------
    core : ndarray
        All-orthogonal core, mode ``n`` of size ``r_n``.
    factors : list of ndarray
        Per mode, the orthonormal ``(I_n, r_n)`` factor (``r_n = min(I_n, ∏ I / I_n)``).

    Raises
    ------
    MienError
        Not numeric, empty, or NaN/inf.
    """
    tensor = _as_tensor(tensor)
    return truncated_hosvd(tensor, [min(s, int(np.prod(tensor.shape)) // s) for s in tensor.shape])


def truncated_hosvd(tensor: np.ndarray, ranks: Sequence[int | None]) -> tuple[np.ndarray, list[np.ndarray]]:
    """HOSVD keeping ``ranks[n]`` leading singular vectors per mode (None = full rank of that unfolding).

    Parameters
    ----------
    tensor : ndarray
        Finite tensor of any order with no empty mode.
    ranks : sequence of int or None
        One per mode: vectors kept, 1 … rank of that unfolding; None keeps the full rank.

    Returns
    -------
    core : ndarray
        The core, mode ``n`` of size ``ranks[n]``.
    factors : list of ndarray
        Per mode, the orthonormal ``(I_n, ranks[n])`` factor.

    Raises
    ------
    MienError
        Wrong number of ranks, a rank out of range or not whole, or a non-finite tensor.
    """
    tensor = _as_tensor(tensor)
    if len(ranks) != tensor.ndim:
        raise MienError(f"need {tensor.ndim} ranks, got {len(ranks)}")
    if not np.isfinite(tensor).all():
        raise MienError("tensor for HOSVD contains NaN or inf")
    factors = []
    for n, r in enumerate(ranks):
        mat = unfold(tensor, n)
        full = min(mat.shape)
        r = full if r is None else _whole(r, f"rank for mode {n}")
        if not 1 <= r <= full:
            raise MienError(f"rank {r} for mode {n} must be within 1 … {full}")
        factors.append(leading_subspace(mat, r))
    core = tensor
    for n, u in enumerate(factors):
        core = mode_n_product(core, u.T, n)
    return core, factors


def truncated_reconstruction(tensor: np.ndarray, ranks: Sequence[int | None]) -> np.ndarray:
    """The sequentially truncated HOSVD approximation of ``tensor``: each mode whose rank is below its size, in
    turn, projected on the leading left singular vectors of the current unfolding (None or full rank: unchanged).

    Parameters
    ----------
    tensor : ndarray
        The tensor to approximate.
    ranks : sequence of int or None
        Rank kept per mode (None or the full size: that mode is left as it is).

    Returns
    -------
    ndarray
        The approximation, same shape as ``tensor``.

    Raises
    ------
    MienError
        Wrong number of ranks, a rank not whole, or an empty or non-numeric tensor.
    """
    return truncated_projection(tensor, ranks)[0]


def truncated_projection(tensor: np.ndarray, ranks: Sequence[int | None],
                         starts: Sequence[np.ndarray | None] | None = None, *,
                         max_steps: int | None = None) -> tuple[np.ndarray, list]:
    """:func:`truncated_reconstruction` that also returns the subspaces it projected on (None for untouched modes).

    Parameters
    ----------
    tensor : array
        The tensor to approximate.
    ranks : sequence of int or None
        Rank kept per mode (None or the full size: that mode is left as it is).
    starts : sequence of arrays or None, optional
        Per mode, a previous subspace (e.g. from the last call on a slightly changed tensor): large unfoldings then
        converge in a few subspace iterations instead of a full eigendecomposition.
    max_steps : int, optional
        For large unfoldings with a start, at most this many subspace iterations (an inexact update, for iterative
        callers that converge anyway, such as the imputation); None iterates to convergence.

    Returns
    -------
    approximation : array
        The truncated reconstruction, same shape as ``tensor``.
    subspaces : list
        Per mode the orthonormal ``(I_n, r_n)`` basis used, or None.
    """
    out = _as_tensor(tensor)
    if len(ranks) != out.ndim:
        raise MienError(f"need {out.ndim} ranks, got {len(ranks)}")
    subspaces: list = [None] * out.ndim
    for n, r in enumerate(ranks):
        if r is None or r >= out.shape[n]:
            continue
        mat = unfold(out, n)
        start = None if starts is None else starts[n]
        kw = {} if max_steps is None or start is None else {"max_iter": max_steps}
        u = leading_subspace(mat, _whole(r, f"rank for mode {n}"), start, **kw)
        subspaces[n] = u
        out = fold(u @ (u.T @ mat), n, out.shape)
    return out, subspaces


#: Unfoldings whose smaller side is at most this are decomposed exactly (eigendecomposition of the small Gram
#: matrix); larger ones by block subspace iteration (cost O(rows · columns · rank) per step instead of O(size³)).
EXACT_SIDE = 256


def leading_subspace(mat: np.ndarray, r: int, start: np.ndarray | None = None, *, tol: float = 1e-12,
                     max_iter: int = 500) -> np.ndarray:
    """The ``r`` leading left singular vectors of ``mat`` (sign-fixed: each column's largest entry positive).

    Parameters
    ----------
    mat : ndarray, shape (m, n)
        The matrix (e.g. an unfolding).
    r : int
        Number of vectors, 1 … min(m, n).
    start : (m, k) array, optional
        A guess of the subspace (warm start) for large matrices; ignored for small ones.
    tol : float
        Large matrices: iterate until every wanted Ritz vector's residual ``‖M Mᵀ u − σ² u‖`` is below
        ``tol · σ₁²`` (the exact vectors to about ``√tol``, the subspace projector much closer).
    max_iter : int
        Subspace iterations at most (large matrices).

    Returns
    -------
    ndarray, shape (m, r)
        Orthonormal columns, leading first.
    """
    m, n = mat.shape
    if min(m, n) <= EXACT_SIDE:
        u = _leading_left_singular_vectors(mat, r)
    else:
        u = _subspace_iteration(mat, r, start, tol, max_iter)
    signs = np.sign(u[np.argmax(np.abs(u), axis=0), np.arange(u.shape[1])])
    return u * np.where(signs == 0, 1.0, signs)


def _subspace_iteration(mat: np.ndarray, r: int, start: np.ndarray | None, tol: float, max_iter: int) -> np.ndarray:
    """Block power iteration on ``M Mᵀ`` with Rayleigh–Ritz, block ``r + p`` (oversampled for a faster rate)."""
    m = mat.shape[0]
    b = min(r + 4, min(mat.shape))
    rng = np.random.default_rng(0)  # deterministic: the same data give the same factors
    q = rng.standard_normal((m, b))
    if start is not None and start.shape[0] == m:
        k = min(start.shape[1], b)
        q[:, :k] = start[:, :k]
    q = np.linalg.qr(q)[0]
    for _ in range(max_iter):
        z = mat.T @ q  # (n, b)
        y = mat @ z  # (m, b) = M Mᵀ q
        # Rayleigh–Ritz on span(q): H = qᵀ M Mᵀ q = zᵀ z.
        w, v = np.linalg.eigh(z.T @ z)
        w, v = w[::-1], v[:, ::-1]
        ritz = q @ v
        resid = np.linalg.norm(y @ v[:, :r] - ritz[:, :r] * w[:r], axis=0)
        if resid.max() <= tol * max(w[0], 1e-300):
            return ritz[:, :r]
        q = np.linalg.qr(y @ v)[0]
    return ritz[:, :r]


def _leading_left_singular_vectors(mat: np.ndarray, r: int) -> np.ndarray:
    """The ``r`` leading left singular vectors of ``mat``, by the eigenvectors of ``mat·matᵀ`` when it is wide."""
    if mat.shape[0] * 4 <= mat.shape[1]:
        w, v = np.linalg.eigh(mat @ mat.T)
        return v[:, ::-1][:, :r]
    return np.linalg.svd(mat, full_matrices=False)[0][:, :r]


def reconstruct(core: np.ndarray, factors: Sequence[np.ndarray]) -> np.ndarray:
    """``core ×_1 U_1 ×_2 U_2 … ×_N U_N``.

    Parameters
    ----------
    core : ndarray
        Core tensor of order N.
    factors : sequence of ndarray
        N matrices, factor ``n`` of shape ``(I_n, core.shape[n])``.

    Returns
    -------
    ndarray
        The tensor, mode ``n`` of size ``I_n``.

    Raises
    ------
    MienError
        Not one factor per mode, or a factor that does not match its mode.
    """
    out = np.asarray(core, dtype=float)
    if len(factors) != out.ndim:
        raise MienError(f"need {out.ndim} factors, got {len(factors)}")
    for n, u in enumerate(factors):
        out = mode_n_product(out, u, n)
    return out
