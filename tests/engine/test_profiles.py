"""Profile sampling and Mahalanobis matching on synthetic edge images (the truth is where the edge was drawn)."""

import numpy as np

from engine.fitting.profiles import ProfileModel, mahalanobis, profile_windows, profiles_at, sample_lines, tangents


def _edge_image(edge_x: float, size: int = 64, blur: float = 0.0) -> np.ndarray:
    """Dark left half, bright right half, the step at ``edge_x`` (between pixel columns)."""
    x = np.arange(size)[None, :].repeat(size, axis=0).astype(np.float32)
    img = np.where(x > edge_x, 200.0, 40.0).astype(np.float32)
    if blur:
        import cv2

        img = cv2.GaussianBlur(img, (0, 0), blur)
    return img


def test_sample_lines_reads_the_pixels_along_the_direction():
    img = np.arange(100, dtype=np.float32).reshape(10, 10)  # value = 10·y + x
    s = sample_lines(img, np.array([[4.0, 5.0]]), np.array([[1.0, 0.0]]), np.array([-2.0, 0.0, 1.5]))
    np.testing.assert_allclose(s[0], [52.0, 54.0, 55.5])


def test_profile_peak_sits_on_the_edge():
    img = _edge_image(30.5)
    m = 4
    for offset in (-3, -1, 0, 2):  # the point sits `offset` px left of the edge… the peak moves accordingly
        p = profiles_at(img, np.array([[30.5 - offset, 20.0]]), np.array([[1.0, 0.0]]), m)[0]
        assert np.argmax(p) == m + offset
        assert np.isclose(np.abs(p).sum(), 1.0, atol=0.01)  # normalised by Σ|g|


def test_tangents_are_normals_turned_by_90_degrees():
    n = np.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(tangents(n), [[-1.0, 0.0], [0.0, 1.0]])


def test_mahalanobis_with_identity_covariance_is_squared_distance(rng):
    prof = rng.normal(size=(3, 5, 7))
    mean = rng.normal(size=(3, 7))
    icov = np.repeat(np.eye(7)[None], 3, axis=0)
    expected = ((prof - mean[:, None, :]) ** 2).sum(axis=-1)
    np.testing.assert_allclose(mahalanobis(prof, mean, icov), expected)


def test_matching_finds_a_planted_edge_offset(rng):
    m, ns = 3, 4
    # Train: profiles centred on blurred edges at random sub-pixel positions, with pixel noise.
    train = []
    for _ in range(40):
        e = 30.5 + rng.uniform(-0.3, 0.3)
        img = _edge_image(e, blur=1.0) + rng.normal(0, 2.0, (64, 64)).astype(np.float32)
        train.append(profiles_at(img, np.array([[e, 32.0]]), np.array([[1.0, 0.0]]), m))
    profiles = np.stack(train)[:, None, :, None, :].repeat(2, axis=3)  # (samples, levels=1, points=1, 2 dirs, k)
    model = ProfileModel.from_profiles(profiles, m)
    img = _edge_image(30.5, blur=1.0)
    for planted in (-3, -1, 2, 4):
        start = np.array([[30.5 - planted, 32.0]])
        wins = profile_windows(img, start, np.array([[1.0, 0.0]]), m, ns)
        best = int(np.argmin(model.cost(0, wins, 0)[0])) - ns
        assert best == planted
