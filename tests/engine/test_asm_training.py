"""Training: augmentations move the shape with the photo (a bright dot under each point stays under it); a small
set learns a cross-validated confidence that its model file keeps; the cascade's ridge solve."""

import numpy as np
import pytest

from engine.errors import ModelError
from engine.fitting.asm_training import AUGMENTATIONS, augment_photo


def _dots(rng, size=(120, 160)):
    img = np.full(size, 60, np.float32)
    shape = np.column_stack([rng.uniform(30, size[1] - 30, 6), rng.uniform(30, size[0] - 30, 6)])
    for x, y in np.round(shape).astype(int):
        img[y - 1:y + 2, x - 1:x + 2] = 250
    return img, np.round(shape)


@pytest.mark.parametrize("kind", AUGMENTATIONS)
def test_each_augmentation_keeps_the_points_on_their_pixels(kind):
    rng = np.random.default_rng(7)
    img, shape = _dots(rng)
    out, moved = augment_photo(img, shape, kind, rng)
    assert out.dtype == np.float32 and out.ndim == 2
    h, w = out.shape
    at = out[np.clip(np.round(moved[:, 1]).astype(int), 0, h - 1), np.clip(np.round(moved[:, 0]).astype(int), 0, w - 1)]
    background = np.median(out)
    assert (at > background + 40).all(), (kind, at, background)  # still on the dots, however transformed
    if kind in ("blur", "contrast", "jpeg"):
        np.testing.assert_array_equal(moved, shape)


def test_unknown_augmentation_is_refused():
    with pytest.raises(ValueError, match="unknown augmentation"):
        augment_photo(np.zeros((10, 10), np.float32), np.zeros((1, 2)), "warp", np.random.default_rng(0))


def test_a_small_set_learns_its_confidence_by_cross_validation_and_the_file_keeps_it(helen_train, tmp_path):
    """Below the 100 faces a held-out confidence needs, every face is fitted by a model trained without its fold:
    the confidence rests on those fits (several per face: its detection and spoilt starts). Saved as ASM version 2;
    a version-1 file (no support) still reads, and saved again stays readable; a newer version is refused."""
    from engine.files.model_io import load_model, save_model
    from engine.fitting.asm import ASM_VERSION, KIND, ActiveShapeModel
    from engine.fitting.asm_training import CV_FOLDS, MIN_CV_FACES, train_asm
    from engine.shapes.dataset import labelled_images

    items = labelled_images(helen_train)[:10]
    assert MIN_CV_FACES <= len(items)
    asm = train_asm(items, refine=False, n_levels=2, mirror=False, n_detect=0, n_starts=1)
    sup = asm.confidence.support
    assert (sup.n_faces, sup.n_folds) == (10, CV_FOLDS) and sup.n_samples >= 3 * 10
    assert asm.info["n_calibration"] == 10 and asm.info["calibration_folds"] == CV_FOLDS
    assert train_asm(items[:MIN_CV_FACES - 1], refine=False, n_levels=2, mirror=False, n_detect=0,
                     n_starts=1).confidence is None
    assert train_asm(items, refine=False, n_levels=2, mirror=False, n_detect=0, n_starts=1,
                     calibrate=0).confidence is None  # asked for none
    path = tmp_path / "asm.npz"
    asm.save(path)
    meta, arrays = load_model(path, KIND)
    assert meta["asm_version"] == ASM_VERSION == 2
    again = ActiveShapeModel.load(path)
    assert again.confidence.support == sup
    np.testing.assert_array_equal(again.confidence.weights, asm.confidence.weights)

    def rewritten(name, meta_update, drop=()):
        m = {k: v for k, v in meta.items() if k not in ("format", "format_version", "kind")} | meta_update
        m = {k: v for k, v in m.items() if v is not None}
        save_model(tmp_path / name, KIND, m, {k: v for k, v in arrays.items() if k not in drop})
        return tmp_path / name

    old = ActiveShapeModel.load(rewritten("v1.npz", {"asm_version": None}, drop=("conf_support",)))
    assert old.confidence is not None and old.confidence.support is None  # read as before
    np.testing.assert_array_equal(old.confidence.weights, asm.confidence.weights)
    with pytest.raises(ModelError, match="ASM version 3"):
        ActiveShapeModel.load(rewritten("v3.npz", {"asm_version": 3}))
    old.save(tmp_path / "resaved.npz")  # a version-1 model saved again: version 2, still without a support
    resaved = ActiveShapeModel.load(tmp_path / "resaved.npz")
    assert resaved.confidence.support is None
    np.testing.assert_array_equal(resaved.confidence.weights, asm.confidence.weights)


def test_the_cascade_ridge_solve_is_the_same_with_few_samples_as_with_many():
    """The cascade's ridge regression solves the N×N dual when there are fewer samples than features: the same
    weights as the d×d normal equations (hand-built here), for N below and above d."""
    from engine.fitting.refine import _ridge_weights

    rng = np.random.default_rng(8)
    for n in (40, 300):
        phi = rng.normal(size=(n, 120)).astype(np.float32)
        phi -= phi.mean(axis=0)
        target = rng.normal(size=(n, 6)).astype(np.float32)
        gram = phi.T.astype(float) @ phi.astype(float)
        lam = 1.5 * np.trace(gram) / 120
        w = np.linalg.solve(gram + lam * np.eye(120), phi.T.astype(float) @ target)
        np.testing.assert_allclose(_ridge_weights(phi, target, 1.5), w, rtol=1e-4, atol=1e-6)


def test_train_asm_on_a_small_folder_says_what_its_confidence_rests_on(helen_train, tmp_path, capsys):
    """`mien train-asm` on 8 faces (below the 100 a hold-out needs) writes a model with a cross-validated
    confidence, and its summary line says on how many fits of how many faces it rests and how well it ranks."""
    import shutil

    from engine.cli import main
    from engine.fitting.asm import ActiveShapeModel
    from engine.shapes.dataset import labelled_images

    src = tmp_path / "faces"
    src.mkdir()
    for item in labelled_images(helen_train)[:8]:
        shutil.copyfile(item.image, src / item.image.name)
        shutil.copyfile(item.landmarks, src / item.landmarks.name)
    out = tmp_path / "asm.npz"
    assert main(["train-asm", str(src), "-o", str(out), "--classic-only"]) == 0
    line = capsys.readouterr().out
    sup = ActiveShapeModel.load(out).confidence.support
    assert sup.n_faces == 8 and sup.n_folds == 5
    assert f"confidence learnt from {sup.n_samples} 5-fold cross-validated fits of 8 training faces" in line, line
    assert f"ρ {sup.rank:.2f}" in line
