import numpy as np
import pytest

from engine.errors import MienError, ShapeError
from engine.expressions.strength import interpolate, lagrange_weights


def test_passes_through_the_three_nodes():
    assert lagrange_weights(0.0) == pytest.approx((1.0, 0.0, 0.0))
    assert lagrange_weights(0.5) == pytest.approx((0.0, 1.0, 0.0))
    assert lagrange_weights(1.0) == pytest.approx((0.0, 0.0, 1.0))


def test_hand_computed_values():
    # s = 0.25: 2(−¼)(−¾) = 3/8, −4(¼)(−¾) = 3/4, 2(¼)(−¼) = −1/8.
    assert lagrange_weights(0.25) == pytest.approx((0.375, 0.75, -0.125))
    # s = 1.5 (exaggeration): 2(1)(½) = 1, −4(1.5)(½) = −3, 2(1.5)(1) = 3.
    assert lagrange_weights(1.5) == pytest.approx((1.0, -3.0, 3.0))


@pytest.mark.parametrize("s", np.linspace(0, 1.5, 16))
def test_weights_sum_to_one(s):
    assert sum(lagrange_weights(s)) == pytest.approx(1.0)


def test_reproduces_any_quadratic(rng):
    for _ in range(20):
        c = rng.normal(size=(3, 4, 2))  # a vector-valued quadratic q(s) = c0 + c1 s + c2 s²
        q = lambda s: c[0] + c[1] * s + c[2] * s ** 2
        for s in rng.uniform(0, 1.5, 5):
            np.testing.assert_allclose(interpolate(q(0.0), q(0.5), q(1.0), s), q(s), atol=1e-12)


def test_strength_out_of_range_refused():
    for bad in (-0.1, 1.51, float("nan"), "x"):
        with pytest.raises(MienError):
            lagrange_weights(bad)


def test_nodes_of_different_shapes_refused():
    with pytest.raises(ShapeError, match="differ"):
        interpolate(np.zeros((3, 2)), np.zeros((4, 2)), np.zeros((3, 2)), 0.5)
    with pytest.raises(ShapeError, match="numeric"):
        interpolate("a", "b", "c", 0.5)


def test_strength_weights_with_one_intensity_are_the_line_through_neutral_and_it():
    from engine.expressions.strength import strength_weights

    assert strength_weights(0.25) == pytest.approx((0.75, -0.125))  # both: the Lagrange weights above
    assert strength_weights(0.25, has_moderate=False) == pytest.approx((0.0, 0.25))
    assert strength_weights(1.5, has_moderate=False) == pytest.approx((0.0, 1.5))
    assert strength_weights(0.25, has_extreme=False) == pytest.approx((0.5, 0.0))  # moderate at ½: slope 2
    assert strength_weights(0.5, has_extreme=False) == pytest.approx((1.0, 0.0))
    with pytest.raises(ShapeError):
        strength_weights(0.5, False, False)
