"""``mien animate --like VIDEO``'s skin detail: each frame's ratio image over the video's neutral frame
(engine/workflows/video_detail.py), on clips written in tmp from real photos."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from engine.workflows.video_detail import SAME_FACE, neighbour_weights, smooth_shapes
from tests.conftest import shared_path

FACE = "2975463532_1"  # the photo animated (helen-test, neutral)


def _clip(path: Path, images: list[np.ndarray]) -> Path:
    """A lossless clip of ``images`` (FFV1 in AVI: decoded back bit for bit), else skip."""
    h, w = images[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 10, (w, h))
    if not vw.isOpened():
        pytest.skip("this OpenCV writes no FFV1")
    for im in images:
        vw.write(cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA))
    vw.release()
    return path


def _biden_pair(side: int = 360):
    a = cv2.imread(str(shared_path("samples", "biden.jpg")))
    b = cv2.imread(str(shared_path("samples", "mouths", "biden-smile.jpg")))
    size = (side, round(side * a.shape[0] / a.shape[1]))
    return cv2.resize(a, size, interpolation=cv2.INTER_AREA), cv2.resize(b, size, interpolation=cv2.INTER_AREA)


def _run(clip: Path, name: str = FACE):
    """The animation's pieces as `mien animate` builds them: targets, tracked frames, the warp's renderer."""
    from engine.commands._common import load_model
    from engine.commands.animate import like_targets
    from engine.workflows.workflow import Renderer, load_photo

    folder = shared_path("data", "faces", "helen-test")
    model = load_model(None)
    photo = load_photo(folder / f"{name}.jpg", model.scheme, landmarks=folder / f"{name}.pts")
    renderer = Renderer(photo, model, "neutral", detail=0.0)
    tracked: list = []
    targets = like_targets(renderer, clip, 4, 1.0, {}, tracked=tracked)
    return model, renderer, targets, tracked


def _detail(model, tracked, neutral, strength=1.0):
    from engine.shapes.scheme import load_scheme
    from engine.warping.face_parts import FaceParts
    from engine.workflows.video_detail import VideoDetail

    frames, shapes, _ = tracked
    return VideoDetail(frames, shapes, neutral, FaceParts.from_scheme(load_scheme(model.scheme)), strength)


@pytest.fixture(scope="module")
def biden_run(tmp_path_factory):
    neutral, smile = _biden_pair()
    clip = _clip(tmp_path_factory.mktemp("clip") / "biden.avi", [smile, smile, neutral, neutral, smile, smile])
    return _run(clip)


def test_smoothing_keeps_equal_shapes_and_cuts_and_averages_jitter(rng):
    base = np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 80.0]] + [[50.0, 40.0]] * 43 + [[60.0, 40.0]])
    base[36], base[45] = [20.0, 30.0], [80.0, 30.0]  # eyes 60 px apart
    same = smooth_shapes([base] * 5)
    assert all(np.array_equal(s, base) for s in same)
    # a cut: two faces 10 % of the eyes' distance apart are not averaged together (weight e^-4 ≈ 0.02)
    far = base + [6.0, 0.0]
    cut = smooth_shapes([base, base, base, far, far, far])
    assert np.abs(cut[2] - base).max() < 0.1 * 6 and np.abs(cut[3] - far).max() < 0.1 * 6
    # jitter of 0.5 px (1 % of the eyes' distance, weight ≈ 0.96): averaged almost as a plain mean of 5
    noisy = [base + rng.normal(0, 0.5, base.shape) for _ in range(9)]
    smoothed = smooth_shapes(noisy)
    assert np.std(np.asarray(smoothed[2:7]) - base) < 0.6 * np.std(np.asarray(noisy[2:7]) - base)
    ks, w = neighbour_weights([base, base + [0.05 * 60, 0.0], base], 1, (1.0, 2.0, 1.0))
    assert ks == [0, 1, 2] and w == pytest.approx([np.exp(-1.0), 2.0, np.exp(-1.0)])
    assert SAME_FACE == 0.05


@pytest.fixture(scope="module")
def still_run(tmp_path_factory):
    image = cv2.imread(str(shared_path("data", "faces", "helen-test", "296961468_1.jpg")))
    return _run(_clip(tmp_path_factory.mktemp("still") / "still.avi", [image] * 6))


def _still_changes(still_run):
    model, renderer, targets, tracked = still_run
    detail = _detail(model, tracked, 0)
    out = []
    for k, target in enumerate(targets):
        plain = renderer.render(target).image
        result = renderer.render(target)
        detail.apply(result, k)
        out.append(np.abs(result.image.astype(int) - plain.astype(int)))
    return out


def test_a_still_video_changes_nothing_beyond_the_warp(still_run):
    """Every frame the same photo: each frame's ratio over the neutral frame is 1 but for the tracker's landmark
    noise (≈ 1.5 px between frames, the first fitted from the detector), which moves no pixel by more than 3 levels
    (8-bit) and the face by about 0.005 on average."""
    frames, shapes, _ = still_run[3]
    assert len(frames) == 6 and all(np.array_equal(f, frames[0]) for f in frames)
    assert max(np.abs(s - shapes[0]).max() for s in shapes) > 0.5  # the landmarks do differ
    for k, d in enumerate(_still_changes(still_run)):
        assert d.max() <= 3 and d.mean() < 0.02, (k, d.max(), d.mean())


def test_without_the_temporal_smoothing_the_landmark_noise_shows(still_run, monkeypatch):
    """The smoothing is what keeps the still clip still: each frame's ratio alone, by its own landmarks, moves
    pixels by several levels."""
    import engine.workflows.video_detail as video_detail

    monkeypatch.setattr(video_detail, "SMOOTH_RADIUS", 0)
    monkeypatch.setattr(video_detail, "FRAME_WEIGHTS", (0.0, 0.0, 1.0, 0.0, 0.0))
    changes = _still_changes(still_run)
    assert max(d.max() for d in changes) >= 5 and np.mean([d.mean() for d in changes]) > 0.01


def test_the_recogniser_picks_the_neutral_frames(biden_run):
    from engine.workflows.video_detail import most_neutral_frame

    model, _, _, (frames, shapes, _) = biden_run
    assert most_neutral_frame(model, frames, shapes) in (2, 3)


def test_strength_zero_is_the_warp_and_only_the_face_changes(biden_run):
    from dataclasses import replace

    model, renderer, targets, tracked = biden_run
    k = 5  # smiling, its ratio over the neutral frame 2
    plain = renderer.render(targets[k])
    zero = replace(plain, image=plain.image.copy())
    _detail(model, tracked, 2, 0.0).apply(zero, k)
    assert np.array_equal(zero.image, plain.image)
    out = {}
    for s in (0.5, 1.0):
        r = replace(plain, image=plain.image.copy())
        _detail(model, tracked, 2, s).apply(r, k)
        out[s] = r.image.astype(float) - plain.image.astype(float)
    changed = np.abs(out[1.0]).max(axis=2) > 0
    assert changed.sum() > 500  # the smile's folds are there
    hull = np.zeros(changed.shape, np.uint8)
    cv2.fillPoly(hull, [cv2.convexHull(np.rint(plain.target_shape).astype(np.int32))], 1)
    assert not (changed & (hull == 0)).any()
    big = np.abs(out[1.0]) > 6
    assert np.median(out[0.5][big] / out[1.0][big]) == pytest.approx(0.5, abs=0.1)
    # the neutral frames themselves (the same photo as the neutral one, no smile frame beside them) change nothing
    same = replace(plain, image=renderer.render(targets[2]).image.copy())
    before = same.image.copy()
    _detail(model, tracked, 2).apply(same, 2)
    assert np.abs(same.image.astype(int) - before.astype(int)).max() <= 2


def test_animate_like_video_cli(tmp_path, capsys):
    """The command: the neutral frame named or recognised; a frame outside the video and the option without a
    video are one clear line each."""
    from engine.cli import main

    neutral, smile = _biden_pair(240)
    clip = _clip(tmp_path / "b.avi", [neutral, smile, smile])
    folder = shared_path("data", "faces", "helen-test")
    base = ["animate", str(folder / f"{FACE}.jpg"), "--landmarks", str(folder / f"{FACE}.pts"), "--from", "neutral",
            "--like", str(clip)]
    assert main(base + ["-o", str(tmp_path / "a.gif")]) == 0
    err = capsys.readouterr().err
    assert "frame 0 taken as its neutral frame" in err
    assert main(base + ["--like-neutral-frame", "7", "-o", str(tmp_path / "b.gif")]) == 2
    assert "--like-neutral-frame 7: the video has frames 0 … 2" in capsys.readouterr().err
    assert not (tmp_path / "b.gif").exists()
    assert main(base[:-1] + [str(folder / f"{FACE}.pts"), "--like-neutral-frame", "0",
                             "-o", str(tmp_path / "c.gif")]) == 2
    assert "names the neutral frame of a --like video" in capsys.readouterr().err
