"""The one PDM projection (``engine.shapes.pdm``) reproduces the three it replaced, number for number.

The references below are verbatim copies of the code before the merge (commit 4cac999): ``PointDistributionModel.fit``,
``engine.fitting.asm.constrain_shapes`` with its pinned-point wrapper ``ActiveShapeModel._constrain``, and
``ExpressionModel._clamp`` / ``_tangent_params``. They run on fixed inputs: the bundled models' own PDMs and the bundled
Einstein landmarks, moved into each model's frame and pushed in and out of range.
"""

import numpy as np
import pytest

import resources
from engine.fitting.asm import PIN_PRIOR, PIN_WEIGHT, constrain_shapes, load_default_asm
from engine.errors import ShapeError
from engine.expressions.expression import load_default_expression_model
from engine.shapes.pdm import PointDistributionModel
from engine.shapes.procrustes import SimilarityTransform, apply_similarity, similarity_params
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape

# -- the old code, verbatim but for names ------------------------------------------------------------------------


def old_pdm_fit(pdm, shape, weights=None, n_iter=5, sigmas=3.0):
    b = np.zeros(pdm.n_modes)
    pose = SimilarityTransform.estimate(pdm.instance(b), shape, weights)
    for _ in range(n_iter):
        pose = SimilarityTransform.estimate(pdm.instance(b), shape, weights)
        y = pose.inverse()(shape)
        y = y / float(y.reshape(-1) @ pdm.mean.reshape(-1))
        if weights is None:
            b = pdm.project(y)
        else:
            w2 = np.repeat(np.asarray(weights, float), 2)
            P = pdm.components
            r = y.reshape(-1) - pdm.mean.reshape(-1)
            A = P.T @ (w2[:, None] * P) + 1e-6 * np.diag(1.0 / np.maximum(pdm.eigenvalues, 1e-12)) * w2.mean()
            b = np.linalg.solve(A, P.T @ (w2 * r))
        b = np.clip(b, -sigmas * np.sqrt(pdm.eigenvalues), sigmas * np.sqrt(pdm.eigenvalues))
    pose = SimilarityTransform.estimate(pdm.instance(b), shape, weights)
    return b, pose


def old_constrain_shapes(pdm, shapes, weights=None, n_iter=3, sigmas=3.0, prior=PIN_PRIOR):
    X = np.asarray(shapes, float)
    single = X.ndim == 2
    if single:
        X = X[None]
    n_shapes, n = X.shape[:2]
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    P = pdm.components
    mean = pdm.mean.reshape(-1)
    lim = sigmas * np.sqrt(pdm.eigenvalues)
    zx = X[..., 0] + 1j * X[..., 1]
    b = np.zeros((n_shapes, pdm.n_modes))
    if weights is not None:
        w2 = np.repeat(w * n, 2)
        gram = P.T @ (w2[:, None] * P) + prior * np.diag(1.0 / np.maximum(pdm.eigenvalues, 1e-12))
    for _ in range(n_iter + 1):
        m = (mean + b @ P.T).reshape(n_shapes, n, 2)
        zm = m[..., 0] + 1j * m[..., 1]
        mux, mum = zx @ w, zm @ w
        dm = zm - mum[:, None]
        a = ((w * np.conj(dm)) * (zx - mux[:, None])).sum(axis=1) / (w * np.abs(dm) ** 2).sum(axis=1)
        if _ == n_iter:
            break
        y = (zx - mux[:, None]) / a[:, None] + mum[:, None]
        yf = np.stack([y.real, y.imag], axis=-1).reshape(n_shapes, -1)
        yf = yf / (yf @ mean)[:, None]
        r = yf - mean
        b = r @ P if weights is None else np.linalg.solve(gram, (P.T @ (w2[:, None] * r.T))).T
        b = np.clip(b, -lim, lim)
    out = a[:, None] * (zm - mum[:, None]) + mux[:, None]
    res = np.stack([out.real, out.imag], axis=-1)
    return (res[0], b[0]) if single else (res, b)


def old_asm_constrain_pinned(pdm, pts, idx, pf):
    w = np.ones(pdm.n_points)
    w[idx] = PIN_WEIGHT
    pts = pts.copy()
    pts[idx] = pf
    out, b = old_constrain_shapes(pdm, pts, w)
    out[idx] = pf
    return out, b


def old_tangent_params(pdm, aligned):
    mean = pdm.mean.reshape(-1)
    return pdm.components.T @ (aligned / (aligned @ mean) - mean)


def old_expression_clamp(pdm, y, source):
    params = similarity_params(y, pdm.mean)
    yp = apply_similarity(y, *params).reshape(-1)
    k = yp @ pdm.mean.reshape(-1)
    b = old_tangent_params(pdm, yp)
    b_src = old_tangent_params(pdm, apply_similarity(source, *similarity_params(source, pdm.mean)).reshape(-1))
    limit = np.maximum(3.0 * np.sqrt(pdm.eigenvalues), np.abs(b_src))
    bc = np.clip(b, -limit, limit)
    if np.array_equal(b, bc):
        return y
    yp = (yp + k * (pdm.components @ (bc - b))).reshape(-1, 2)
    z, ca, cb = params
    return apply_similarity(yp, 1.0 / z, cb, ca)


# -- fixed inputs ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def asm_pdm() -> PointDistributionModel:
    return load_default_asm().pdm


@pytest.fixture(scope="module")
def expr_pdm() -> PointDistributionModel:
    return load_default_expression_model().pdm


@pytest.fixture(scope="module")
def einstein() -> np.ndarray:
    return load_shape(resources.path("samples", "einstein.pts"), load_scheme("face78"))[0]


def shapes_for(pdm: PointDistributionModel, face: np.ndarray) -> np.ndarray:
    """Einstein (image pixels), a plausible model instance posed in pixels, and two out-of-range variants."""
    rng = np.random.default_rng(7)
    pose = SimilarityTransform.estimate(pdm.mean, face)
    b = rng.normal(size=pdm.n_modes) * np.sqrt(pdm.eigenvalues)
    wild = pdm.instance(6 * np.sqrt(pdm.eigenvalues) * np.sign(b))
    jitter = face + rng.normal(scale=4.0, size=face.shape)
    return np.stack([face, pose(pdm.instance(b)), pose(wild), jitter])


def close(a, b, scale):
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale)


def test_fit_reproduces_the_old_pdm_fit(asm_pdm, expr_pdm, einstein):
    for pdm in (asm_pdm, expr_pdm):
        weights = np.linspace(0.2, 3.0, pdm.n_points)
        for x in shapes_for(pdm, einstein):
            for w in (None, weights):
                b0, pose0 = old_pdm_fit(pdm, x, w)
                fit = pdm.fit(x, w)
                close(fit.b, b0, np.sqrt(pdm.eigenvalues).max())
                close(fit.shape, pose0(pdm.instance(b0)), 1000)
                close(fit.pose.matrix, pose0.matrix, 1000)
                close(pdm.constrain(x, w), pose0(pdm.instance(b0)), 1000)


def test_fit_reproduces_the_old_asm_constraint_batched_and_pinned(asm_pdm, einstein):
    pdm = asm_pdm
    X = shapes_for(pdm, einstein)
    lam = np.sqrt(pdm.eigenvalues).max()
    out0, b0 = old_constrain_shapes(pdm, X)
    out, b = constrain_shapes(pdm, X)
    close(out, out0, 1000)
    close(b, b0, lam)
    w = np.linspace(0.2, 3.0, pdm.n_points)
    out0, b0 = old_constrain_shapes(pdm, X, w)
    out, b = constrain_shapes(pdm, X, w)
    close(out, out0, 1000)
    close(b, b0, lam)
    idx, pf = np.array([8, 36, 45]), X[3][[8, 36, 45]] + [[0.0, 30.0], [-5.0, 2.0], [4.0, -3.0]]
    for x in X:
        out0, b0 = old_asm_constrain_pinned(pdm, x, idx, pf)
        fit = pdm.fit(x, pins=(idx, pf), pin_weight=PIN_WEIGHT, n_iter=3, prior=PIN_PRIOR)
        close(fit.shape, out0, 1000)
        close(fit.b, b0, lam)
        np.testing.assert_array_equal(fit.shape[idx], pf)  # pins reset exactly


def test_clamp_shape_reproduces_the_old_expression_clamp(expr_pdm, einstein):
    pdm = expr_pdm
    X = shapes_for(pdm, einstein)
    moved = 0
    for source in X:
        limits = pdm.limits(at_least=pdm.tangent_params(source))
        for y in X:
            old = old_expression_clamp(pdm, y, source)
            new = pdm.clamp_shape(y, limits=limits)
            close(new, old, 1000)
            moved += old is not y
            assert (new is y) == (old is y)  # within the limits: the very same array, untouched
    assert 0 < moved < len(X) ** 2  # the inputs exercise both branches


def test_tangent_params_reproduce_the_old_ones_and_batch(expr_pdm, einstein):
    pdm = expr_pdm
    X = shapes_for(pdm, einstein)
    old = np.stack([old_tangent_params(pdm, apply_similarity(x, *similarity_params(x, pdm.mean)).reshape(-1))
                    for x in X])
    close(pdm.tangent_params(X), old, 1)
    close(pdm.tangent_params(X[1]), old[1], 1)


def test_tangent_params_of_an_instance_are_its_parameters_in_any_pose(expr_pdm, rng):
    """A model instance moved by any similarity has tangent parameters b back (to first order: b is small)."""
    pdm = expr_pdm
    b = 0.01 * rng.normal(size=pdm.n_modes) * np.sqrt(pdm.eigenvalues)
    x = SimilarityTransform(250.0, 0.3, (400.0, 300.0))(pdm.instance(b))
    np.testing.assert_allclose(pdm.tangent_params(x), b, atol=1e-3 * np.sqrt(pdm.eigenvalues).max())


def test_limits_widen_per_mode_and_clamp_to_them(expr_pdm):
    pdm = expr_pdm
    base = 3 * np.sqrt(pdm.eigenvalues)
    wide = np.zeros(pdm.n_modes)
    wide[0] = -10 * base[0]
    lim = pdm.limits(at_least=wide)
    assert lim[0] == pytest.approx(10 * base[0]) and np.array_equal(lim[1:], base[1:])
    np.testing.assert_allclose(pdm.clamp(20 * base, limits=lim), lim)
    np.testing.assert_allclose(pdm.clamp(-20 * base, limits=lim), -lim)


def test_fit_refuses_a_degenerate_or_malformed_shape(asm_pdm):
    with pytest.raises(ShapeError, match="degenerate"):
        asm_pdm.fit(np.ones((asm_pdm.n_points, 2)))
    with pytest.raises(ShapeError):
        asm_pdm.fit(np.ones((2, 5, 2)))
    with pytest.raises(ShapeError, match="NaN"):
        asm_pdm.fit(np.full((2, asm_pdm.n_points, 2), np.nan))


def test_params_at_puts_each_mode_at_its_standard_deviations(expr_pdm):
    pdm = expr_pdm
    b = pdm.params_at([1.0, -2.0])
    np.testing.assert_allclose(b[:2], [np.sqrt(pdm.eigenvalues[0]), -2 * np.sqrt(pdm.eigenvalues[1])])
    assert not b[2:].any()
    with pytest.raises(ShapeError, match="modes"):
        pdm.params_at(np.ones(pdm.n_modes + 1))
