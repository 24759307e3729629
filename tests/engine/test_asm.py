"""Active Shape Model: synthetic recovery, pinned points, history, model files, detection failures, real accuracy."""

import cv2
import numpy as np
import pytest

from engine.fitting.asm import ActiveShapeModel, constrain_shapes, load_default_asm
from engine.fitting.asm_training import train_asm
from engine.fitting.asm_fitting import AsmFitter
from engine.fitting.asm_search import ClassicFitter, SdmFitter
from engine.fitting.fit_result import FitResult
from engine.shapes.dataset import labelled_images
from engine.errors import FitError, ModelError
from engine.files.imageio import read_image
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import load_shape, read_landmarks

SCHEME = load_scheme("face78")


def _drawn(shape: np.ndarray, size: int) -> np.ndarray:
    """A synthetic 'face': the scheme's contours drawn bright on grey, pupils as dots, slightly blurred."""
    img = np.full((size, size), 90, np.uint8)
    pts = np.round(shape * 16).astype(np.int32)
    for c in SCHEME.contours:
        cv2.polylines(img, [pts[list(c.indices)]], c.closed, 230, 2, cv2.LINE_AA, shift=4)
    for i in (68, 69):
        cv2.circle(img, tuple(int(v) for v in pts[i]), 16 * 4, 20, -1, cv2.LINE_AA, shift=4)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


_CACHE: dict = {}  # built once per session: the fixtures below are function-scoped because helen_train is


@pytest.fixture
def real_shapes(helen_train):
    """The first 60 helen-train faces (LabelledImage) and their face78 shapes."""
    if "shapes" not in _CACHE:
        items = labelled_images(helen_train)[:60]
        _CACHE["shapes"] = [load_shape(it.landmarks, SCHEME)[0] for it in items], items
    return _CACHE["shapes"]


@pytest.fixture
def small_model(real_shapes):
    """A small model trained on 40 helen-train faces at reduced settings (a few seconds)."""
    if "model" not in _CACHE:
        _, items = real_shapes
        _CACHE["model"] = train_asm(items[:40], n_detect=20, n_starts=1, cells=(12, 6), seed=1)
    return _CACHE["model"]


def test_classic_search_recovers_a_drawn_shape_from_a_perturbed_start(real_shapes):
    shapes, _ = real_shapes
    size = 260
    train = [(_drawn(s, size), s) for s in shapes[:40]]
    model = train_asm(train, refine=False, n_detect=0)
    assert model.methods == ("classic",)
    errors_before, errors_after = [], []
    for truth in shapes[40:50]:
        c = truth.mean(axis=0)
        start = (truth - c) * 1.06 + c + [4.0, -3.0]
        result = ClassicFitter(model).refine(_drawn(truth, size), start)
        errors_before.append(np.linalg.norm(start - truth, axis=1).mean())
        errors_after.append(np.linalg.norm(result.shape - truth, axis=1).mean())
    assert np.mean(errors_after) < 0.62 * np.mean(errors_before)  # measured 0.55 (along-normal search only)


def test_history_is_complete_and_starts_at_the_init(small_model, real_shapes, helen_train):
    _, items = real_shapes
    image = read_image(items[45].image)
    box = (40.0, 40.0, 140.0, 140.0)
    r = ClassicFitter(small_model).fit_from_bb(image, box)
    assert isinstance(r, FitResult) and r.method == "classic"
    np.testing.assert_array_equal(r.history[0].shape, r.init_shape)
    assert r.history[0].iteration == 0
    levels = [s.level for s in r.history[1:]]
    assert levels == sorted(levels, reverse=True) and set(levels) == set(range(small_model.n_levels))
    for level in range(small_model.n_levels):  # iterations of each level are numbered 1, 2, … without gaps
        its = [s.iteration for s in r.history if s.level == level and s.iteration > 0]
        assert its == list(range(1, len(its) + 1))
    assert len(r.converged) == small_model.n_levels
    np.testing.assert_array_equal(r.history[-1].shape, r.shape)
    assert all(s.b.shape == (small_model.pdm.n_modes,) for s in r.history)
    r2 = SdmFitter(small_model).fit_from_bb(image, box)
    assert [s.level for s in r2.history] == [0] + list(range(small_model.refiner.n_stages))
    np.testing.assert_array_equal(r2.history[-1].shape, r2.shape)
    assert r2.quality.shape == (78,) and (r2.quality >= 0).all()


@pytest.mark.parametrize("method", ["sdm", "classic"])
def test_pinned_points_stay_exactly_where_pinned(small_model, real_shapes, method, helen_train):
    shapes, items = real_shapes
    image = read_image(items[50].image)
    truth = shapes[50]
    fitter = AsmFitter(small_model, method=method)
    free = fitter.fit_from_bb(image, (40.0, 40.0, 140.0, 140.0))
    pinned = {36: tuple(truth[36]), 45: tuple(truth[45]), 8: tuple(truth[8] + [0.0, 3.0])}
    r = fitter.refine(image, free.shape, pinned=pinned)
    for i, xy in pinned.items():
        assert tuple(r.shape[i]) == xy
        assert all(tuple(s.shape[i]) == xy for s in r.history)
    # The rest follows: the eye region moved towards the pinned corners (closer to the truth than the free fit).
    eyes = list(range(37, 45))
    assert np.linalg.norm(r.shape[eyes] - truth[eyes], axis=1).mean() < \
        np.linalg.norm(free.shape[eyes] - truth[eyes], axis=1).mean() + 0.5


def test_pinned_index_out_of_range_is_refused(small_model):
    with pytest.raises(FitError, match="pinned"):
        SdmFitter(small_model).fit_from_bb(np.zeros((100, 100), np.uint8), (10, 10, 80, 80), pinned={78: (1.0, 2.0)})


def test_constrain_keeps_plausible_shapes_and_fixes_implausible_ones(small_model, real_shapes):
    shapes, _ = real_shapes
    truth = shapes[55]
    out, b = constrain_shapes(small_model.pdm, truth)
    scale = np.linalg.norm(truth[36] - truth[45])
    assert np.linalg.norm(out - truth, axis=1).mean() < 0.05 * scale
    broken = truth.copy()
    broken[8] += [0.0, 0.6 * scale]  # chin dragged far down
    fixed, _ = constrain_shapes(small_model.pdm, broken)
    assert np.linalg.norm(fixed[8] - truth[8]) < 0.5 * np.linalg.norm(broken[8] - truth[8])


def test_save_load_round_trip_and_foreign_files(small_model, real_shapes, tmp_path):
    _, items = real_shapes
    path = tmp_path / "asm.npz"
    small_model.save(path)
    loaded = ActiveShapeModel.load(path)
    image = read_image(items[46].image)
    a = AsmFitter(small_model).fit_from_bb(image, (40.0, 40.0, 140.0, 140.0))
    b = AsmFitter(loaded).fit_from_bb(image, (40.0, 40.0, 140.0, 140.0))
    np.testing.assert_allclose(a.shape, b.shape, atol=1e-6)
    assert loaded.methods == small_model.methods and loaded.starts.use_eyes == small_model.starts.use_eyes
    small_model.pdm.save(tmp_path / "pdm.npz")
    with pytest.raises(ModelError, match="expected a 'asm' model"):
        ActiveShapeModel.load(tmp_path / "pdm.npz")
    (tmp_path / "junk.npz").write_bytes(b"\x80\x04not a model")
    with pytest.raises(ModelError, match="pickle"):
        ActiveShapeModel.load(tmp_path / "junk.npz")


def test_no_face_raises_fit_error():
    model = load_default_asm()
    with pytest.raises(FitError, match="no face"):
        AsmFitter(model).fit(np.full((240, 320, 3), 128, np.uint8))


def test_default_model_beats_the_mean_shape_start_on_helen_test(helen_test):
    model = load_default_asm()
    fitter = AsmFitter(model)
    init_err, fit_err = [], []
    for item in labelled_images(helen_test)[:30]:
        image, truth = read_image(item.image), read_landmarks(item.landmarks)
        d = np.linalg.norm(truth[36] - truth[45])
        det = fitter.detect(image)
        r = fitter.fit_from_detection(image, det) if det is not None else \
            fitter.fit_from_bb(image, model.centre_box(image.shape))
        init_err.append(np.linalg.norm(r.init_shape[:68] - truth, axis=1).mean() / d)
        fit_err.append(np.linalg.norm(r.shape[:68] - truth, axis=1).mean() / d)
    assert np.mean(fit_err) < 0.6 * np.mean(init_err)
    assert np.mean(fit_err) < 0.06  # measured 0.044 on these 30 faces (mean-shape start: 0.121)


@pytest.mark.parametrize("method", ["sdm", "classic"])
def test_refitting_a_fitted_shape_keeps_it(helen_test, method):
    model = load_default_asm()
    item = labelled_images(helen_test)[5]
    image, truth = read_image(item.image), read_landmarks(item.landmarks)
    fitter = AsmFitter(model, method=method)
    first = fitter.fit(image)
    again = fitter.refine(image, first.shape)  # what the GUI does after a drag, without pins
    d = np.linalg.norm(truth[36] - truth[45])
    assert np.linalg.norm(again.shape - first.shape, axis=1).mean() < 0.02 * d
    assert again.history[0].level == (model.refiner.n_stages - 1 if method == "sdm" else 0)


def test_pinning_the_worst_points_to_the_truth_improves_the_others(helen_test):
    model = load_default_asm()
    fitter = AsmFitter(model)
    before, after = [], []
    for item in labelled_images(helen_test)[10:22]:
        image, truth68 = read_image(item.image), read_landmarks(item.landmarks)
        truth = load_shape(item.landmarks, SCHEME)[0]
        fit = fitter.fit_from_bb(image, model.centre_box(image.shape))
        worst = np.argsort(np.linalg.norm(fit.shape[:68] - truth68, axis=1))[-3:]
        rest = np.setdiff1d(np.arange(68), worst)
        r = fitter.refine(image, fit.shape, pinned={int(i): tuple(truth[i]) for i in worst})
        np.testing.assert_array_equal(r.shape[worst], truth[worst])
        d = np.linalg.norm(truth68[36] - truth68[45])
        before.append(np.linalg.norm(fit.shape[rest] - truth68[rest], axis=1).mean() / d)
        after.append(np.linalg.norm(r.shape[rest] - truth68[rest], axis=1).mean() / d)
    # Measured 0.034 → 0.031 (with Haar starts, whose fits were worse, 0.084 → 0.066): the better the fit, the less
    # three pinned points have left to correct.
    assert np.mean(after) < 0.95 * np.mean(before)


def test_a_68_point_start_is_derived_to_face78(helen_test):
    model = load_default_asm()
    item = labelled_images(helen_test)[7]
    image, truth = read_image(item.image), read_landmarks(item.landmarks)
    r = AsmFitter(model).refine(image, truth)  # 68 iBUG points as the start
    assert r.shape.shape == (78, 2) and r.init_shape.shape == (78, 2)
    np.testing.assert_allclose(r.init_shape[68], truth[36:42].mean(axis=0))  # derived pupil
    assert np.linalg.norm(r.shape[:68] - truth, axis=1).mean() / np.linalg.norm(truth[36] - truth[45]) < 0.04


def _edited_model(src, dst, **arrays):
    """A copy of the model file ``src`` with some arrays replaced."""
    from engine.files.model_io import load_model, save_model

    meta, old = load_model(src, "asm")
    save_model(dst, "asm", meta, {**old, **arrays})
    return dst


@pytest.mark.parametrize("name,value,match", [
    ("frame_size", np.array([200_000, 200_000], np.int32), "frame size"),
    ("frame_size", np.array([0, 0], np.int32), "frame size"),
    ("frame_size", np.array([-180, 200], np.int32), "frame size"),
    ("frame_size", np.array([180.5, 200.0]), "frame size"),
    ("sdm_cells", np.array([10**9, 6], np.int32), "cells"),
    ("sdm_layout", np.array([0, 8], np.int32), "grid|shape"),
    ("start_box_haar", np.array([0.0, 0.0, 0.0, 0.0]), "box → start"),
    ("start_preg_scale", np.zeros(14), "five-point"),
    ("start_preg_weights", np.full((14, 156), 1e9), "five-point"),
])
def test_out_of_range_model_values_are_refused_in_one_line(small_model, tmp_path, capsys, name, value, match):
    from engine.cli import main

    good = tmp_path / "good.npz"
    small_model.save(good)
    bad = _edited_model(good, tmp_path / "bad.npz", **{name: value})
    with pytest.raises(ModelError, match=match):
        ActiveShapeModel.load(bad)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 200, 3), 128, np.uint8))
    assert main(["fit", str(blank), "--model", str(bad), "--init-box", "40,40,120,120"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.npz" in err[0]


def test_a_user_box_goes_through_the_default_detectors_map(small_model, real_shapes):
    from engine.fitting.detect import FaceDetection

    _, items = real_shapes
    image = read_image(items[47].image)
    fitter = AsmFitter(small_model)
    box = (40.0, 40.0, 140.0, 140.0)
    drawn = fitter.fit_from_bb(image, box)
    detected = fitter.fit_from_detection(image, FaceDetection(box, detector=small_model.detector))
    np.testing.assert_allclose(drawn.init_shape, detected.init_shape)
    assert drawn.detection.detector == "user" and drawn.start == "box"
    # The box a user should draw around a fitted face maps back to that face's scale and position.
    from engine.shapes.procrustes import SimilarityTransform

    again = small_model.starts.from_box(small_model.frame, fitter.expected_box(drawn.shape))
    t_fit = SimilarityTransform.estimate(small_model.frame.reference, drawn.shape)
    t_box = SimilarityTransform.estimate(small_model.frame.reference, again)
    assert t_box.scale == pytest.approx(t_fit.scale)
    anchor = small_model.frame.centre[None]
    np.testing.assert_allclose(t_box(anchor), t_fit(anchor), atol=1e-6)
    with pytest.raises(TypeError):
        fitter.fit_from_bb(image, box, 0.1)  # angle is keyword-only


def test_a_few_placed_points_never_spoil_the_plain_fit(helen_test):
    # The GUI case: points placed on one side of the jaw (an ill-conditioned alignment) or anywhere; pinned exactly,
    # and the fit is not worse than the plain one from the detector (measured on the hold-out: see README).
    model = load_default_asm()
    fitter = AsmFitter(model)
    rng = np.random.default_rng(5)
    for item in labelled_images(helen_test)[30:33]:
        image, truth68 = read_image(item.image), read_landmarks(item.landmarks)
        truth = load_shape(item.landmarks, SCHEME)[0]
        plain = np.linalg.norm(fitter.fit(image).shape[:68] - truth68, axis=1).mean()
        for idx in (np.arange(5), rng.choice(68, 4, replace=False)):
            points = {int(i): tuple(truth[i]) for i in idx}
            r = fitter.fit_from_points(image, points)
            np.testing.assert_array_equal(r.shape[idx], truth[idx])
            assert "seeds" in r.start
            err = np.linalg.norm(r.shape[:68] - truth68, axis=1).mean()
            assert err <= plain + 0.005 * np.linalg.norm(truth68[36] - truth68[45])


def test_placed_points_beat_a_detection_of_another_face(helen_test):
    from engine.fitting.detect import FaceDetection

    model = load_default_asm()
    fitter = AsmFitter(model)
    item = labelled_images(helen_test)[2]
    face = read_image(item.image)
    truth = load_shape(item.landmarks, SCHEME)[0]
    h, w = face.shape[:2]
    canvas = np.full((h, 3 * w, 3), 120, np.uint8)
    canvas[:, :w] = face
    # As if the detector had picked another face: a face-sized box on the empty part of the photo.
    fitter.detect = lambda image: FaceDetection((1.8 * w, 0.2 * h, 0.6 * w, 0.6 * h), detector="user")
    placed = {i: tuple(truth[i]) for i in (36, 45, 30, 48, 54, 8)}
    r = fitter.fit_from_points(canvas, placed)
    assert r.start == "seeds"
    err = np.linalg.norm(r.shape[:68] - truth[:68], axis=1).mean() / np.linalg.norm(truth[36] - truth[45])
    assert err < 0.08


def test_the_five_point_regression_recovers_a_linear_map_and_clips_outliers():
    from engine.fitting.points_regression import N_POINT_INPUTS, POINT_INPUT_CLIP, PointsRegression

    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 10.0, (300, N_POINT_INPUTS))  # all within 3 standard deviations
    w = rng.normal(0.0, 1.5, (N_POINT_INPUTS, 2 * 6))
    mean_shape = rng.normal(0.0, 30.0, (6, 2))
    z = (x - x.mean(axis=0)) / x.std(axis=0)
    shapes = mean_shape + (z @ w).reshape(-1, 6, 2)
    reg = PointsRegression.fit(x, shapes, ridge=1e-8)
    np.testing.assert_allclose(reg.predict(x), shapes, atol=1e-4)
    far = x[:1] + 0.0
    far[0, 2] = x[:, 2].mean() + 50 * x[:, 2].std()  # 50 standard deviations out: read as 3
    at_clip = far + 0.0
    at_clip[0, 2] = x[:, 2].mean() + POINT_INPUT_CLIP * x[:, 2].std()
    np.testing.assert_allclose(reg.predict(far), reg.predict(at_clip), atol=1e-9)


def test_the_five_point_start_moves_with_the_face_and_survives_saving(small_model, tmp_path):
    # Scaling and shifting the five points and their box scales and shifts the start shape alike
    # (the regression sees them in the reference frame); the saved model predicts the same start.
    from engine.shapes.procrustes import SimilarityTransform

    starts, frame = small_model.starts, small_model.frame
    assert starts.points_regression is not None
    points = np.array([[70.0, 80.0], [112.0, 79.0], [92.0, 104.0], [75.0, 124.0], [110.0, 125.0]])
    box = (52.0, 50.0, 80.0, 96.0)
    start = starts.from_points(frame, points, box)
    assert not np.allclose(start, starts.from_points(frame, points))  # the regression changed the plain start
    t = SimilarityTransform(1.3, 0.0, (15.0, -7.0))
    corner = t(np.array([box[:2]]))[0]
    moved = starts.from_points(frame, t(points), (corner[0], corner[1], 1.3 * box[2], 1.3 * box[3]))
    np.testing.assert_allclose(moved, t(start), atol=1e-6)
    small_model.save(tmp_path / "m.npz")
    again = ActiveShapeModel.load(tmp_path / "m.npz").starts.from_points(frame, points, box)
    np.testing.assert_allclose(again, start, atol=1e-9)


def test_among_doubtful_fits_the_one_agreeing_with_the_others_is_kept(small_model):
    # When every retried fit is doubtful, their confidences no longer rank them: the medoid goes first.
    from types import SimpleNamespace

    from engine.fitting.asm_fitting import _by_consensus

    base = small_model.frame.reference
    near = [SimpleNamespace(shape=base + d) for d in (0.0, 1.0, -1.5)]
    far = SimpleNamespace(shape=base * 1.4 + 30.0)
    ranked = _by_consensus(small_model, [far, near[1], near[0], near[2]])
    assert ranked[0] is near[0] and len(ranked) == 4 and {id(r) for r in ranked} == {id(far), *map(id, near)}
