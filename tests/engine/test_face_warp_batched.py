"""The warp's batched steps against the one-at-a-time computations they replaced: the side variants' stacked solve
against each variant's own bordered solve, the seam outlines' padded batch against each chain's monotone cubic, the
loop-summed composite against ``einsum``. Same numbers (to 1e-9, or bit for bit), fewer numpy calls a frame."""

import numpy as np
import pytest

from engine.warping.face_warp import (MERGE_PX, SEAM_SAMPLES, FaceWarper, SeamShape, _smooth_chains, _Variants,
                                      monotone_cubic)
from engine.warping.rbf import solve_interpolant, squared_distances

from tests.engine.synthetic_faces import PARTS, draw_face, face_shape, open_mouth_target


def variants_one_by_one(warper: FaceWarper, target: np.ndarray, anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(weights, affine) as each variant's own bordered system over its own rows gives them (near-duplicate
    centres merged onto the first of each pair, their displacements averaged)."""
    n_a = len(anchors)
    centres = np.vstack([anchors, target])
    offset, norm = np.asarray(warper.frame[0]), warper.frame[1]
    u = (centres - offset) / norm
    disp = np.zeros((len(centres), 2))
    disp[n_a:] = (warper.source_shape - target) / norm
    r2 = squared_distances(u, u)
    kmat = warper._kernel.phi(r2.copy(), warper.scale / norm)
    sets = warper._active_sets
    weights, affine = np.zeros((len(centres), 2 * len(sets))), np.zeros((3, 2 * len(sets)))
    for v, active in enumerate(sets):
        rows = np.concatenate([np.arange(n_a), n_a + active])
        vals = disp[rows].copy()
        drop = np.zeros(len(rows), bool)
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                if r2[rows[i], rows[j]] <= (MERGE_PX / norm) ** 2 and not drop[i] and not drop[j]:
                    vals[i] = 0.5 * (vals[i] + vals[j])
                    drop[j] = True
        rows, vals = rows[~drop], vals[~drop]
        w, a = solve_interpolant(kmat[np.ix_(rows, rows)], u[rows], vals)
        weights[rows, 2 * v:2 * v + 2] = w
        affine[:, 2 * v:2 * v + 2] = a
    return weights, affine


@pytest.mark.parametrize("case", ["open", "merged"])
def test_the_stacked_solve_gives_every_variant_its_own_solution(case):
    shape = face_shape()
    warper = FaceWarper(draw_face(shape), shape, PARTS)
    target = open_mouth_target(shape, 12.0)
    if case == "merged":  # two nose points 0.1 px apart and a lower lip point on its upper partner: they merge
        target[31] = target[33] + [0.1, 0.0]
        target[66] = target[62] + [0.0, 0.05]
    anchors = warper.support(target).ring()
    got = warper.variants(target, anchors)
    weights, affine = variants_one_by_one(warper, target, anchors)
    assert got.n_variants == len(warper._active_sets) == 4
    scale = max(np.abs(weights).max(), 1.0)
    np.testing.assert_allclose(got.weights, weights, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(got.affine, affine, rtol=0, atol=1e-9)
    # ... and so the same map (to a micro-pixel) wherever it is evaluated.
    ref = _Variants(got.kernel, got.centres, weights, affine, got.offset, got.norm, got.scale)
    pts = np.random.default_rng(3).uniform([60, 80], [240, 320], (2000, 2))
    np.testing.assert_allclose(got.displacements(pts), ref.displacements(pts), rtol=0, atol=1e-6)


def test_the_seam_outlines_in_one_batch_are_each_chains_monotone_cubic_bit_for_bit():
    rng = np.random.default_rng(0)
    chains = []
    for k in (1, 2, 2, 3, 4, 5, 7, 9):
        local = rng.normal(size=(k, 2)) * [20.0, 3.0]
        if k >= 3:
            local[1, 0] = local[0, 0] + 1e-9  # nearly equal x: merged
        chains.append((local, np.linspace(local[:, 0].min() - 3, local[:, 0].max() + 3, SEAM_SAMPLES)))
    chains.append((np.array([[0.0, 1.0], [5.0, 1.0], [10.0, 1.0]]), np.linspace(-1, 11, SEAM_SAMPLES)))  # flat
    got = _smooth_chains(chains)
    for (local, xs), g in zip(chains, got):
        order = np.argsort(local[:, 0], kind="stable")
        x, y = local[order, 0], local[order, 1]
        keep = np.concatenate([[True], np.diff(x) > 1e-6])
        x, y = x[keep], y[keep]
        want = np.full_like(xs, y.mean()) if len(x) < 2 else monotone_cubic(x, y, np.clip(xs, x[0], x[-1]))
        np.testing.assert_array_equal(g, want)
    # The warper's seams, all at once, are each seam on its own.
    shape = face_shape()
    target = open_mouth_target(shape, 9.0)
    down = np.array([0.0, 1.0])
    seams = [(name, target[list(s.upper)], target[list(s.lower)]) for name, s in
             [("mouth", PARTS.mouth)] + [(e.name, e.lids) for e in PARTS.eyes]]
    for one, (name, upper, lower) in zip(SeamShape.many(seams, down), seams):
        alone = SeamShape.from_points(name, upper, lower, down)
        for field in ("origin", "axes", "xs", "yu", "yl", "polygon"):
            np.testing.assert_array_equal(getattr(one, field), getattr(alone, field))
        assert one.length == alone.length and one.area == alone.area
    assert SeamShape.many([("c", target[[60, 60]], target[[60, 60]])], down) == [None]  # coinciding corners


def test_the_composite_sums_the_variants_as_einsum_does():
    rng = np.random.default_rng(1)
    flat = rng.normal(size=(5000, 11)) * 40  # a seam box's upsampled nodes: strided views into one array
    disp, sides = flat[:, :8].reshape(5000, 4, 2), np.clip(flat[:, 8:] / 80 + 0.5, 0, 1)
    coef = np.empty((5000, 4))
    coef[:, 1:] = 1.0 - sides
    coef[:, 0] = 1.0 - coef[:, 1:].sum(axis=1)
    np.testing.assert_array_equal(FaceWarper._combine(disp, sides), np.einsum("mv,mva->ma", coef, disp))
