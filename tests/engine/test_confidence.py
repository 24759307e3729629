"""The confidence model: recovers a known log-linear relation, turns it into a failure probability, round-trips
through a model file, refuses tampered values; the mirrored detection is the flipped photo's."""

from math import erf, sqrt

import numpy as np
import pytest

from engine.fitting.confidence import CAP_NME, FEATURES, ConfidenceModel
from engine.fitting.detect import FaceDetection
from engine.errors import ModelError


def test_fit_recovers_a_log_linear_relation_and_its_spread():
    rng = np.random.default_rng(2)
    X = rng.normal(0, 1, (400, len(FEATURES)))
    w = rng.normal(0, 0.2, len(FEATURES))
    log_nme = -4.0 + X @ w + rng.normal(0, 0.2, 400)  # all below the cap (NME 0.2)
    assert log_nme.max() < np.log(CAP_NME)
    model = ConfidenceModel.fit(X, np.exp(log_nme), ridge=1e-6)
    np.testing.assert_allclose(model.predict_log_nme(X), -4.0 + X @ w, atol=0.1)
    assert model.sigma == pytest.approx(0.2, rel=0.15)
    # P(NME ≤ 0.10) of a fit predicted at exactly 0.10 is one half; far below it, near one.
    x = np.zeros(len(FEATURES))
    predicted, p_ok = model.assess(x)
    z = (np.log(0.10) - np.log(predicted)) / model.sigma
    assert p_ok == pytest.approx(0.5 * (1 + erf(z / sqrt(2))))
    assert predicted == pytest.approx(np.exp(model.predict_log_nme(x)))
    # Fits far off all count as failed alike: NMEs of 0.5 and 5 teach the model the same as 0.2.
    y = np.where(np.arange(400) % 2, 0.5, 5.0)
    a, b = ConfidenceModel.fit(X, y), ConfidenceModel.fit(X, np.full(400, CAP_NME))
    np.testing.assert_allclose(a.weights, b.weights)


def test_arrays_round_trip_and_tampered_values_are_refused():
    rng = np.random.default_rng(3)
    model = ConfidenceModel.fit(rng.normal(0, 1, (50, len(FEATURES))), rng.uniform(0.02, 0.2, 50))
    arrays = model.to_arrays()
    again = ConfidenceModel.from_arrays(arrays)
    x = rng.normal(0, 1, len(FEATURES))
    assert again.assess(x) == pytest.approx(model.assess(x))
    assert ConfidenceModel.from_arrays({}) is None  # models trained without calibration have none
    bad = dict(arrays, conf_sigma_failure=np.array([-1.0, 0.1]))
    with pytest.raises(ModelError, match="confidence"):
        ConfidenceModel.from_arrays(bad)
    with pytest.raises(ModelError, match="shape"):
        ConfidenceModel.from_arrays(dict(arrays, conf_weights=np.zeros(3)))


def test_mirrored_detection_is_the_flipped_photos_and_an_involution():
    from engine.fitting.asm_fitting import mirror_detection

    det = FaceDetection((10.0, 20.0, 30.0, 40.0), ((15.0, 30.0), (32.0, 31.0)), 0.1,
                        ((15.0, 30.0), (32.0, 31.0), (24.0, 40.0), (17.0, 50.0), (30.0, 51.0)), 0.9, "yunet")
    m = mirror_detection(det, 100)
    assert m.box == (100 - 1 - 40.0, 20.0, 30.0, 40.0) and m.angle == -0.1
    # Image-left eye of the flipped photo is the flip of the image-right eye; the nose stays the nose.
    assert m.points[0] == (99 - 32.0, 31.0) and m.points[2] == (99 - 24.0, 40.0) and m.points[3] == (99 - 30.0, 51.0)
    assert m.eyes == (m.points[0], m.points[1])
    assert mirror_detection(m, 100) == det


def test_support_counts_fits_and_faces_and_the_check_ranks_only_what_carries_over():
    """With groups (the fits of one face), the model checks itself on fits of faces left out of it: a relation
    that holds across faces ranks them well; features that are noise rank them near 0 and widen sigma beyond the
    in-sample spread. The interval narrows with the number of faces."""
    from engine.fitting.confidence import spearman

    rng = np.random.default_rng(4)
    n_faces, per = 40, 6
    X = rng.normal(0, 1, (n_faces * per, len(FEATURES)))
    groups = np.repeat(np.arange(n_faces), per)
    y = np.exp(-3.5 + 0.4 * X[:, 0] + rng.normal(0, 0.1, len(X)))
    real = ConfidenceModel.fit(X, y, groups=groups, n_folds=5)
    s = real.support
    assert (s.n_samples, s.n_faces, s.n_folds) == (n_faces * per, n_faces, 5)
    assert s.rank > 0.9 and s.rank_low < s.rank < s.rank_high
    noise = ConfidenceModel.fit(X, np.exp(-3.5 + rng.normal(0, 0.3, len(X))), groups=groups)
    assert abs(noise.support.rank) < 0.25 and noise.support.rank_low < 0 < noise.support.rank_high
    in_sample = ConfidenceModel.fit(X, np.exp(-3.5 + rng.normal(0, 0.3, len(X))))
    assert np.isnan(in_sample.support.rank) and in_sample.support.n_faces == len(X)  # no groups: no check
    few = ConfidenceModel.fit(X[: 8 * per], y[: 8 * per], groups=groups[: 8 * per])
    assert few.support.rank_high - few.support.rank_low > s.rank_high - s.rank_low
    # Round trip, and what a model file may not claim.
    again = ConfidenceModel.from_arrays(real.to_arrays())
    assert again.support == s
    with pytest.raises(ModelError, match="ranking"):
        ConfidenceModel.from_arrays(dict(real.to_arrays(), conf_support=np.array([10, 5, 0, 1.5, 0, 1])))
    with pytest.raises(ModelError, match="counts"):
        ConfidenceModel.from_arrays(dict(real.to_arrays(), conf_support=np.array([10.5, 5, 0, 0.5, 0, 1])))
    with pytest.raises(ModelError, match="support"):
        ConfidenceModel.from_arrays(dict(real.to_arrays(), conf_support=np.array([10, 5, 0], np.int64)))
    bare = ConfidenceModel.from_arrays({k: v for k, v in real.to_arrays().items() if k != "conf_support"})
    assert bare.support is None and "conf_support" not in bare.to_arrays()  # as a version-1 file holds it
    # The rank correlation itself against a hand count: a reversed order is -1, ties share their rank.
    assert spearman([1, 2, 3, 4], [8, 6, 4, 2]) == pytest.approx(-1.0)
    assert spearman([1, 1, 2], [1, 2, 3]) == pytest.approx(np.sqrt(3) / 2)
