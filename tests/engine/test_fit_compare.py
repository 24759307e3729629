"""Fit vs manual comparison: per-point error and NME against hand-computed values."""

import numpy as np
import pytest

from engine.errors import ShapeError
from engine.fitting.fit_compare import compare_fit
from engine.shapes.scheme import load_scheme


def test_errors_and_nme_by_hand(rng):
    scheme = load_scheme("face78")
    manual = rng.uniform(0, 200, (78, 2))
    i, j = scheme.normalisation
    manual[i], manual[j] = (50.0, 80.0), (150.0, 80.0)  # outer eye corners 100 px apart
    fitted = manual.copy()
    fitted[3] += (3.0, 4.0)  # 5 px off
    fitted[10] += (0.0, -10.0)  # 10 px off
    manual[20] = np.nan  # not labelled: ignored
    c = compare_fit(fitted, manual, scheme)
    assert c.errors[3] == pytest.approx(5.0) and c.errors[10] == pytest.approx(10.0)
    assert np.isnan(c.errors[20])
    assert c.normaliser == pytest.approx(100.0)
    assert c.nme == pytest.approx(15.0 / 77 / 100.0)
    assert c.mean_error == pytest.approx(15.0 / 77)


def test_missing_normalisation_points_is_a_clear_error():
    scheme = load_scheme("face78")
    manual = np.zeros((78, 2))
    with pytest.raises(ShapeError, match="normalisation"):
        compare_fit(manual, manual, scheme)
