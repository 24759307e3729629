"""The live synthesis view: real sliders drive off-thread previews that equal the engine's own renders; export."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PySide6.QtCore import Qt

import resources
from engine.errors import MienError, ModelError
from engine.files.imageio import read_image
from engine.shapes.shapes_io import read_landmarks
from engine.warping.synthesis import SynthesisSession, synthesize
from gui.photo_view import qimage_from_array
from gui.synthesis_preview import PreviewFrame, SynthesisPreview
from gui.synthesis_state import SynthesisParams
from gui.synthesis_view import TICKS, SynthesisView
from tests.gui.widgets import ASTRONAUT


@pytest.fixture(scope="module")
def expression_model():
    """The bundled expression model, or one trained on CK+ for the test (skips where neither exists)."""
    from engine.expressions.expression import ExpressionModel, load_default_expression_model

    try:
        return load_default_expression_model()
    except ModelError:
        from engine.shapes.dataset import Dataset
        from tests.conftest import shared_path

        return ExpressionModel.from_dataset(Dataset.open(shared_path("data", "ckplus-expressions"), "face78"))


@pytest.fixture
def photo():
    """Einstein, shrunk to 512 px for speed and tinted so the colour channels differ."""
    grey = cv2.resize(read_image(resources.path("samples", "einstein.jpg")), (410, 512), interpolation=cv2.INTER_AREA)
    return (cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR) * [0.7, 0.85, 1.0]).astype(np.uint8)


@pytest.fixture
def shape(einstein_shape):
    return einstein_shape * [410 / 817, 512 / 1024]


@pytest.fixture
def view(qtbot, expression_model, photo, shape):
    v = SynthesisView(model=expression_model)
    qtbot.addWidget(v)
    v.resize(1100, 700)
    v.show()
    v.set_subject(photo, shape)
    v.wait_for_preview()
    yield v
    v.close()


def engine_render(model, photo, shape, params: SynthesisParams, view=None):
    """The engine's own render of these controls (of the same view of the photo as the frame, if it is one)."""
    session = SynthesisSession(photo, shape, model, source=params.source, mode=params.mode, kernel=params.kernel)
    return session.render(params.targets(), exact=False, view=view)


def frame_view(view, frame):
    """The frame shows the part of the photo the canvas shows, at the resolution it shows (never finer than 1:1)."""
    assert frame.result.view == view.preview_view()
    if frame.result.view is not None:
        w, h = frame.result.view.size
        assert frame.result.image.shape[:2] == (h, w) and frame.result.view.scale <= 1.0
    return frame.result.view


def test_moving_a_slider_changes_the_preview_to_the_engines_render(view, expression_model, photo, shape, tmp_path):
    first = view.frame
    v0 = frame_view(view, first)
    assert np.array_equal(first.result.image, engine_render(expression_model, photo, shape, view.params(), v0).image)
    view.sliders["happy"].setValue(80)  # the real QSlider: valueChanged → worker thread
    frame = view.wait_for_preview()
    assert frame.params.targets()["happy"] == pytest.approx(0.8) and sum(frame.params.targets().values()) == 0.8
    expected = engine_render(expression_model, photo, shape, frame.params, frame_view(view, frame))
    assert np.array_equal(frame.result.image, expected.image)
    assert np.allclose(frame.result.target_shape, expected.target_shape)
    # the face moved (the mouth changed), and what is painted is that frame
    assert frame.result.image.shape == first.result.image.shape
    assert np.abs(frame.result.image.astype(int) - first.result.image).mean() > 0.1
    assert view.canvas.image() is frame.qimage
    painted = frame.qimage
    y, x = frame.result.image.shape[0] // 2, frame.result.image.shape[1] // 2
    c = painted.pixelColor(x, y)
    assert (c.blue(), c.green(), c.red()) == tuple(int(v) for v in frame.result.image[y, x])
    view.grab().save(str(tmp_path / "synthesis.png"))


def test_blends_master_mode_and_kernel_reach_the_engine(view, expression_model, photo, shape):
    view.set_strengths({"happy": 0.6, "surprise": 0.5}, master=1.2)
    view.kernel_box.setCurrentText("gaussian")
    view.mode_box.setCurrentText("paper")
    frame = view.wait_for_preview()
    p = frame.params
    assert (p.kernel, p.mode) == ("gaussian", "paper")
    assert {k: v for k, v in p.targets().items() if v} == pytest.approx({"happy": 0.72, "surprise": 0.6})
    assert np.array_equal(frame.result.image, engine_render(expression_model, photo, shape, p,
                                                            frame_view(view, frame)).image)


def test_a_drag_is_coalesced_and_ends_on_the_last_value(view):
    n_before = view.worker.stats[0]
    for v in range(1, 121):  # 120 valueChanged events without returning to the event loop, like a fast drag
        view.sliders["surprise"].setValue(v)
    frame = view.wait_for_preview()
    rendered, dropped = view.worker.stats
    assert frame.params.strengths["surprise"] == pytest.approx(1.2)
    assert rendered - n_before < 120 and dropped > 0


def test_holding_space_shows_the_original(view, qtbot, photo):
    view.sliders["happy"].setValue(100)
    frame = view.wait_for_preview()
    view.setFocus()
    qtbot.keyPress(view, Qt.Key.Key_Space)
    assert view.canvas.image() is not frame.qimage and view.canvas.message == "before"
    c = view.canvas.image().pixelColor(205, 300)
    assert c.red() == photo[300, 205, 2]
    qtbot.keyRelease(view, Qt.Key.Key_Space)
    assert view.canvas.image() is frame.qimage and view.canvas.message == ""
    # with a checkbox focused, Space still means "before" and does not toggle the checkbox
    view.grid_box.setFocus()
    qtbot.keyPress(view.grid_box, Qt.Key.Key_Space)
    assert view.canvas.message == "before"
    qtbot.keyRelease(view.grid_box, Qt.Key.Key_Space)
    assert view.canvas.message == "" and not view.grid_box.isChecked()


def test_overlays_follow_the_target_shape(view):
    view.sliders["happy"].setValue(100)
    frame = view.wait_for_preview()
    view.landmarks_box.setChecked(True)
    view.grid_box.setChecked(True)
    assert np.allclose(view.canvas.overlays["landmarks"].points, frame.result.warp.target_shape)
    lines = view.canvas.overlays["grid"].polylines
    assert len(lines) == 24 and all(np.isfinite(line).all() for line in lines)
    view.set_before(True)  # before: the undeformed grid, the source landmarks
    assert np.allclose(view.canvas.overlays["landmarks"].points, view.shape)
    straight = view.canvas.overlays["grid"].polylines[0]
    assert np.ptp(straight[:, 0]) == 0
    view.landmarks_box.setChecked(False)
    assert "landmarks" not in view.canvas.overlays


def test_foldover_warning_appears_when_the_warp_folds(view, photo, shape):
    import dataclasses

    # The engine avoids folds; a frame whose applied map still folds (as an engine could deliver) gets a warning.
    real = view.frame.result
    folding = dataclasses.replace(real, warp=dataclasses.replace(real.warp, final_foldover=True,
                                                                 final_min_jacobian=-0.25))
    assert folding.foldover
    frame = PreviewFrame(view.params(), folding, qimage_from_array(real.image), 0.0)
    view.worker.frameReady.emit(view.worker.latest, frame.params, frame)
    view.wait_for_preview()
    from PySide6.QtWidgets import QApplication

    QApplication.processEvents()
    assert "folds" in view.applied_label.text() and "-0.25" in view.applied_label.text()
    view.sliders["happy"].setValue(20)
    view.wait_for_preview()
    assert view.applied_label.text() == ""


def test_export_image_landmarks_and_animation(view, expression_model, photo, shape, tmp_path):
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    view.set_strengths({"happy": 0.8})
    view.wait_for_preview()
    res = view.export_image(tmp_path / "out.png")
    back = read_image(tmp_path / "out.png")
    assert back.shape == photo.shape and back.dtype == np.uint8
    exact = synthesize(photo, shape, expression_model, targets={"happy": 0.8}, exact=True)
    assert np.array_equal(back, exact.image) and np.array_equal(res.image, exact.image)
    view.export_image(tmp_path / "out.jpg")
    jpg = read_image(tmp_path / "out.jpg")
    assert jpg.shape == photo.shape and np.abs(jpg.astype(int) - exact.image).mean() < 4

    target = view.export_landmarks(tmp_path / "target.pts")
    assert np.allclose(read_landmarks(tmp_path / "target.pts"), target, atol=1e-4)
    assert np.allclose(target, exact.target_shape)
    view.export_landmarks(tmp_path / "target.ljson")
    assert np.allclose(load_shape(tmp_path / "target.ljson", load_scheme("face78"))[0], target, atol=1e-9)

    assert view.export_animation(tmp_path / "anim.gif", n_frames=5, dialog=False) == 5
    ok, anim = cv2.imreadanimation(str(tmp_path / "anim.gif"))
    assert ok and len(anim.frames) == 5 and anim.frames[0].shape[:2] == photo.shape[:2]
    assert view.export_animation(tmp_path / "anim.webm", n_frames=6) == 6  # under the progress dialog
    cap = cv2.VideoCapture(str(tmp_path / "anim.webm"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 6 and int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == photo.shape[1]
    from engine.workflows.animation import video_codecs

    if ".mp4" in video_codecs().get("h264", ()):
        assert view.export_animation(tmp_path / "anim.mp4", n_frames=3, dialog=False) == 3
    else:  # no H.264 encoder in this OpenCV: said, WebM offered, nothing written
        with pytest.raises(MienError, match=r"cannot encode H\.264.*webm"):
            view.export_animation(tmp_path / "anim.mp4", n_frames=3, dialog=False)
    expected = ["anim.gif", "anim.webm", "out.jpg", "out.png", "target.ljson", "target.pts"]
    if (tmp_path / "anim.mp4").exists():
        expected.insert(1, "anim.mp4")
    assert sorted(p.name for p in tmp_path.iterdir()) == expected  # no temporaries left


def test_cancelling_the_animation_writes_nothing(qtbot, expression_model, photo, shape, tmp_path):
    from gui.export import export_animation
    from gui.tasks import TaskCancelled

    calls = []

    def progress(done, total, message=""):
        calls.append(done)
        if done == 2:
            raise TaskCancelled("cancelled")

    with pytest.raises(TaskCancelled):
        export_animation(tmp_path / "a.gif", SynthesisPreview(photo, shape, expression_model),
                         SynthesisParams({"happy": 1.0}), n_frames=8, progress=progress)
    assert calls == [1, 2] and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind, phase", [("animation", "rendering"), ("animation", "palette"),
                                         ("animation", "encoding frame"), ("image", ""), ("landmarks", "")])
def test_cancel_during_an_export_leaves_nothing(view, qtbot, tmp_path, monkeypatch, kind, phase):
    """Walkthrough (issue 22 #3): Cancel 1.5 s into an animation export still wrote the whole GIF and said "wrote",
    the bar at "frame 24/24 · 100 %" while encoding went on. The real Cancel button, pressed while the dialog shows
    each phase (an image or landmarks: as soon as the dialog is up, while it renders), must leave no file;
    encoding shows its own progress."""
    import threading

    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QFileDialog, QPushButton

    import gui.export
    from gui.tasks import TaskDialog

    out = tmp_path / "out" / {"animation": "anim.gif", "image": "face.png", "landmarks": "face.pts"}[kind]
    out.parent.mkdir()
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(out), ""))
    seen, pressed = [], threading.Event()
    if kind != "animation":  # the render of a small photo is quick: it ends once Cancel is pressed, not before
        real = gui.export.render_final
        monkeypatch.setattr(gui.export, "render_final", lambda *a, **k: (pressed.wait(30), real(*a, **k))[1])

    def watch() -> None:
        task = view.exports.task
        if isinstance(task, TaskDialog) and task.running:
            label = task.labelText()
            seen.append((label, task.value(), task.maximum()))
            if phase in label and not task.cancel_requested:
                qtbot.mouseClick(task.findChild(QPushButton), Qt.MouseButton.LeftButton)
                pressed.set()
        if task is None or task.running:
            QTimer.singleShot(5, watch)

    QTimer.singleShot(0, watch)
    qtbot.mouseClick(getattr(view, f"export_{kind}_button"), Qt.MouseButton.LeftButton)
    assert view.exports.task.wait_done()
    assert view.exports.task.error == "cancelled", seen[-3:]
    assert list(out.parent.iterdir()) == [] and "cancelled, nothing written" in view.status.text()
    encoding = [(v, m) for label, v, m in seen if "encoding frame" in label or "palette" in label]
    if kind == "animation" and phase != "rendering":
        assert encoding and all(v < m for v, m in encoding)  # not "100 %" while encoding goes on


def test_the_animation_dialog_offers_what_this_machine_writes_and_the_chosen_codec_is_used(view, qtbot, tmp_path,
                                                                                             monkeypatch):
    """Walkthrough (issue 22 #5): the save dialog offered *.mp4, then refused it with advice about ``-o`` and
    ``--codec`` options the GUI does not have. Each format offered must really be written here, in the codec its
    filter names; every codec/container pair left out must be one the engine refuses here."""
    from PySide6.QtWidgets import QFileDialog, QMessageBox

    from engine.workflows.animation import CODECS, read_video_frames, write_animation

    offered, warnings = [], []
    monkeypatch.setattr(QMessageBox, "warning", lambda *a, **k: warnings.append(a[2]))
    frames = [np.full((16, 16, 3), v, np.uint8) for v in (0, 255)]
    for ext, codec in [(e, c) for c, (_, exts) in CODECS.items() for e in exts]:
        try:
            write_animation(tmp_path / f"probe{ext}", frames, 5.0, codec)
        except MienError:
            continue
        offered.append((ext, codec))
    fourcc = {name: {code.lower()} for name, (code, _) in CODECS.items()}
    fourcc["mp4v"].add("fmp4")  # FFmpeg reads MPEG-4 Part 2 back under its own tag
    seen_filters = []

    def save_as(name):
        def ask(parent, title, start="", filters=""):
            seen_filters.append(filters.split(";;"))
            pick = next((f for f in filters.split(";;") if name[1] and CODEC_NAMES[name[1]][0] in f
                         and f"*{name[0]}" in f), filters.split(";;")[0])
            return str(tmp_path / "out" / f"anim-{name[1]}"), pick  # typed without a suffix: the filter's
        return ask

    from gui.synthesis_export import CODEC_NAMES

    view.exports.task = None
    for ext, codec in offered:
        monkeypatch.setattr(QFileDialog, "getSaveFileName", save_as((ext, codec)))
        qtbot.mouseClick(view.export_animation_button, Qt.MouseButton.LeftButton)
        assert view.exports.task.wait_done() and view.exports.task.error == ""
        out = tmp_path / "out" / f"anim-{codec}{ext}"
        cap = cv2.VideoCapture(str(out))
        code = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode("latin-1")
        cap.release()
        assert code.lower() in fourcc[codec] and len(list(read_video_frames(out))) == 24
        assert view.status.text() == f"wrote {out}"
    filters = seen_filters[0]
    assert filters[0].endswith("(*.gif)") and len(filters) == 1 + len(offered)  # the GIF and each pair that works
    assert not warnings and all("--codec" not in f and "-o " not in f for f in filters)
    view.grab().save(str(tmp_path / "after-exports.png"))


def test_bad_export_paths_are_clear_errors(view, tmp_path):
    from engine.errors import MienError

    with pytest.raises(MienError, match="use .gif, .mp4 or .webm"):
        view.export_animation(tmp_path / "a.avi", n_frames=2, dialog=False)
    with pytest.raises(MienError, match="unknown landmark format"):
        view.export_landmarks(tmp_path / "a.txt")


def test_sessions_are_reused_and_the_least_recently_used_dropped(expression_model, photo, shape):
    from gui.synthesis_preview import MAX_SESSIONS

    preview = SynthesisPreview(photo, shape, expression_model)
    first = preview.session(SynthesisParams())
    assert preview.session(SynthesisParams({"happy": 1.0})) is first  # strengths do not need a new session
    kernels = ("gaussian", "wendland")
    sources = ("happy-moderate", "sad-extreme")
    for k in kernels:
        for src in sources:
            preview.session(SynthesisParams(source=src, kernel=k))
    assert len(preview._sessions) == MAX_SESSIONS
    assert preview.session(SynthesisParams()) is not first  # dropped, rebuilt
    frame = preview.render(SynthesisParams({"happy": 0.5}, source="sad-extreme", kernel="wendland"))
    assert frame.result.image.shape == photo.shape


@pytest.mark.parametrize("kernel", ["tps", "wendland"])
def test_deformation_grid_is_the_warps_own_forward_map(qtbot, kernel):
    from engine.warping.warp import Warper
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.kernel_box.setCurrentText(kernel)
    v.grid_box.setChecked(True)
    v.set_strengths({"happy": 1.0, "surprise": 0.8})
    assert v.wait_for_preview() is not None
    drawn = np.concatenate(v.canvas.overlays["grid"].polylines)
    flat = np.concatenate(v.grid.lines(v.image, v.shape, kernel, None))
    truth = Warper(v.image, v.shape, kernel=kernel).forward(v._applied_target())(flat)
    np.testing.assert_allclose(drawn, truth, atol=1e-6)
    assert np.abs(truth - flat).max() > 5  # the grid really bends on this blend


def test_synthesis_follows_the_dataset_models(qtbot, tmp_path, monkeypatch):
    from engine.fitting import asm_fitting
    from engine.fitting.asm import ActiveShapeModel
    from engine.fitting.asm import default_model_path as default_asm_path
    from engine.expressions.expression import ExpressionModel, default_model_path
    from gui.main_window import MainWindow

    fitted_with = []  # the model of every detect-and-fit
    original = asm_fitting.AsmFitter.fit
    monkeypatch.setattr(asm_fitting.AsmFitter, "fit", lambda self, image: fitted_with.append(self.model) or
                        original(self, image))
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    w.models["asm"] = trained = ActiveShapeModel.load(default_asm_path())  # as if trained here
    view = w.synthesis
    view.open_photo(ASTRONAUT)  # no landmarks beside it: fitted with the dataset's ASM, not the bundled one
    assert len(fitted_with) == 1 and fitted_with[0] is trained
    view.set_strengths({"happy": 0.8})
    assert view.wait_for_preview() is not None
    retrained = ExpressionModel.load(default_model_path())
    w.models_changed.emit({"expression": retrained})  # Train models just finished
    assert view.preview.model is retrained
    frame = view.wait_for_preview()
    assert frame is not None and frame.params.strengths["happy"] == pytest.approx(0.8)  # same sliders, new model


def test_synthesis_previews_a_second_photo_at_once(qtbot):
    from engine.files.imageio import read_image
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    for k in range(1, 6):  # a few slider moves: the first photo's worker counts up to 6 frames
        v.set_strengths({"happy": k / 10})
        assert v.wait_for_preview() is not None
    einstein = resources.path("samples", "einstein.jpg")
    v.open_photo(einstein)
    frame = v.wait_for_preview()  # used to stay None (frames dropped) until the new worker's count caught up
    assert frame is not None and frame.result.view == v.preview_view()  # this photo's view of it
    if frame.result.view is None:
        assert frame.result.image.shape[:2] == read_image(einstein).shape[:2]
    else:
        assert frame.result.view.region[2] <= read_image(einstein).shape[1]
    np.testing.assert_allclose(frame.result.source_shape, v.shape)
    assert v.canvas.image() is frame.qimage  # and it is what the user sees


def test_exported_landmarks_match_the_exported_image_when_the_warp_is_damped(qtbot, tmp_path, monkeypatch):
    import engine.warping.face_warp
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT, source="neutral")  # (auto takes her smile as happy: less movement to damp)
    # Every expression at 1.5 at once nearly folds; with local damping switched off the warp's last resort, a
    # global factor, has to hold it back.
    monkeypatch.setattr(engine.warping.face_warp, "DAMP_ROUNDS", 0)
    v.set_strengths({name: 1.5 for name in ("happy", "sad", "angry", "fear", "disgust", "surprise")}, master=1.0)
    result = v.export_image(tmp_path / "out.png")
    assert result.warp.damping < 1
    v.export_landmarks(tmp_path / "out.pts")
    written, _ = load_shape(tmp_path / "out.pts", load_scheme("face78"))
    np.testing.assert_allclose(written, result.warp.target_shape, atol=1e-3)  # .pts keeps 3 decimals or so
    np.testing.assert_array_equal(result.target_shape, result.warp.target_shape)  # one meaning: the applied shape
    assert np.abs(result.requested_shape - result.target_shape).max() > 5  # the request is kept beside it


def test_fold_warning_says_the_preview_is_damped(qtbot, monkeypatch):
    import engine.warping.face_warp
    from gui.synthesis_view import SynthesisView

    monkeypatch.setattr(engine.warping.face_warp, "DAMP_ROUNDS", 0)  # the global last resort only (see above)
    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT, source="neutral")  # (auto would take her smile off at strength 0: a movement too)
    v.set_strengths({name: 1.5 for name in ("happy", "sad", "angry", "fear", "disgust", "surprise")})
    warp = v.wait_for_preview().result.warp
    assert warp.damping < 1  # all six at 1.5 would (nearly) fold: the global last resort damps it
    text = v.applied_label.text()
    assert f"damped to {100 * warp.damping:.0f}%" in text  # what is shown is not the blend
    v.reset_strengths()
    v.wait_for_preview()
    assert v.applied_label.text() == ""


def test_export_buttons_propose_a_name_and_add_a_missing_extension(qtbot, tmp_path, monkeypatch):
    from PySide6.QtWidgets import QFileDialog

    from engine.files.imageio import read_image
    from gui.synthesis_view import SynthesisView

    v = SynthesisView()
    qtbot.addWidget(v)
    v.open_photo(ASTRONAUT)
    v.set_strengths({"happy": 0.8, "surprise": 0.4})
    proposed = []

    def save_dialog(parent, title, name, filters):
        proposed.append(name)
        return str(tmp_path / "mine"), filters  # the user typed a name without an extension

    monkeypatch.setattr(QFileDialog, "getSaveFileName", save_dialog)
    v.export_image_button.click()
    assert proposed == [str(ASTRONAUT.parent / "astronaut-happy0.80-surprise0.40.png")]  # beside the photo
    qtbot.waitUntil(lambda: "wrote" in v.status.text(), timeout=30_000)  # written off the GUI thread
    assert read_image(tmp_path / "mine.png").shape == read_image(ASTRONAUT).shape  # written, as PNG
    v.export_landmarks_button.click()
    qtbot.waitUntil(lambda: (tmp_path / "mine.pts").exists(), timeout=30_000)
    assert proposed[-1].endswith(".pts")


def test_file_dialogs_start_beside_the_photo_and_progress_titles_fit(view, qtbot, tmp_path, monkeypatch, photo,
                                                                      shape):
    """Walkthrough #9: file dialogs started in the process's working directory; the progress dialog's title was
    cut off ("Exportin... imation")."""
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication, QFileDialog, QProgressDialog

    from engine.files.imageio import write_image
    from engine.shapes.shapes_io import write_landmarks

    folder = tmp_path / "photos"
    folder.mkdir()
    write_image(folder / "face.png", photo)
    write_landmarks(folder / "face.pts", shape)
    view.open_photo(folder / "face.png")
    asked = []
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda parent, title, start="", filters="": (
        asked.append(start), ("", ""))[1])
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda parent, title, start="", filters="": (
        asked.append(start), (str(tmp_path / "anim.gif"), filters))[1])
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)
    widths = []

    def measure() -> None:  # while the export runs
        for d in QApplication.topLevelWidgets():
            if isinstance(d, QProgressDialog) and d.isVisible():
                widths.append((d.width(), d.fontMetrics().horizontalAdvance(d.windowTitle())))
        if not widths and (tmp_path / "anim.gif").exists() is False:
            QTimer.singleShot(0, measure)

    QTimer.singleShot(0, measure)
    qtbot.mouseClick(view.export_animation_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: (tmp_path / "anim.gif").exists(), timeout=60_000)
    assert asked[0] == str(folder) and asked[1].startswith(str(folder / "face-"))
    assert widths and all(w >= title + 150 for w, title in widths)  # room for the title beside the WM's buttons


def test_the_view_shows_applied_against_asked_whenever_they_differ(qtbot):
    """Walkthrough #8: more strength could give less expression; the view must always show what is applied, and
    how it differs from what was asked (the engine makes an impossible target consistent, or holds movement back
    near a fold)."""
    from PySide6.QtWidgets import QLabel

    import resources
    from engine.shapes.scheme import load_scheme

    v = SynthesisView()
    qtbot.addWidget(v)
    v.resize(1100, 700)
    v.show()
    v.open_photo(resources.path("samples", "astronaut.png"), source="neutral")
    v.wait_for_preview()
    qtbot.mouseClick(v.landmarks_box, Qt.MouseButton.LeftButton)
    for name in ("happy", "surprise"):  # both to the end of their range, with the keyboard
        v.sliders[name].setFocus()
        qtbot.keyClick(v.sliders[name], Qt.Key.Key_End)
    r = v.wait_for_preview().result
    apart = np.hypot(*(r.target_shape - r.requested_shape).T)
    assert apart.max() > 1.0  # this blend cannot be shown exactly as asked
    text = " ".join(lab.text() for lab in v.findChildren(QLabel))
    worst = load_scheme(v.preview.model.scheme).names[int(apart.argmax())].replace("_", " ")  # as people read it
    if r.damping < 1:
        assert f"{100 * r.damping:.0f}% of the asked movement" in text
    else:
        px = f"{apart.max():.2f}" if apart.max() < 2 else f"{apart.max():.1f}"
        assert f"differs from the asked blend by up to {px} px ({worst})" in text
    from gui.synthesis_overlays import APPLIED_STYLES

    severe = r.damping < 1 or v.frame.foldover
    assert v.applied_label.styleSheet() == APPLIED_STYLES["warning" if severe else "note"]
    np.testing.assert_allclose(v.canvas.overlays["landmarks"].points, r.target_shape)  # what the photo shows
    np.testing.assert_allclose(v.canvas.overlays["asked"].points, r.requested_shape)  # beside what was asked
    for name in ("happy", "surprise"):  # back to no blend at all: shown exactly as asked
        qtbot.keyClick(v.sliders[name], Qt.Key.Key_Home)
    r = v.wait_for_preview().result
    assert np.hypot(*(r.target_shape - r.requested_shape).T).max() <= 1.0 and "asked" not in v.canvas.overlays
    assert "asked blend" not in " ".join(lab.text() for lab in v.findChildren(QLabel))


@pytest.mark.parametrize("deviation, damping, foldover, expected, severity", [
    (1.04, 1.0, False, "by up to 1.04 px (lip)", "note"),  # over the 1 px threshold: never shown as "1.0 px"
    (3.46, 1.0, False, "by up to 3.5 px (lip)", "note"),
    (0.6, 0.8, False, "damped to 80% of the asked movement", "warning"),
    (0.5, 1.0, True, "folds over", "warning"),
])
def test_the_applied_note_never_contradicts_its_threshold_and_warns_only_for_real_trouble(
        qtbot, deviation, damping, foldover, expected, severity):
    """Walkthrough (issue 22 #8): a bold red warning for a frame "up to 1.0 px" from the asked blend, at the 1 px
    threshold itself: the number is shown so it is over the threshold, and only a fold-over or damping is a
    (bold red) warning; a consistent frame a few pixels off is a plain note."""
    from types import SimpleNamespace

    from gui.synthesis_overlays import APPLIED_STYLES, applied_severity, applied_text
    from gui.synthesis_state import AppliedMovement

    move = AppliedMovement(damping, {}, 10.0, 12.0, deviation, 1)
    frame = SimpleNamespace(foldover=foldover, result=SimpleNamespace(warp=SimpleNamespace(final_min_jacobian=-0.1)))
    assert expected in applied_text(frame, move, ("jaw", "lip"), False)
    assert applied_severity(frame, move) == severity
    assert ("bold" in APPLIED_STYLES[severity]) == (severity == "warning")


def test_wait_for_preview_says_why_when_a_photo_fails_to_open_or_to_render(view, qtbot, tmp_path, monkeypatch):
    """Walkthrough: after opening a photo failed, ``wait_for_preview`` waited (and then handed out the previous
    photo's frame as if it were the new one's). Through the real Open button it now raises at once with the
    reason; a render that fails raises with the engine's message; shut-down previews do not wait out the timeout;
    a good photo afterwards waits as before."""
    import os
    import time

    from PySide6.QtWidgets import QFileDialog, QMessageBox

    bad = tmp_path / "cut.jpg"
    bad.write_bytes(resources.path("samples", "einstein.jpg").read_bytes()[:3000])  # truncated JPEG
    chosen = [str(bad)]
    monkeypatch.setattr(QFileDialog, "getOpenFileName", staticmethod(lambda *a, **k: (chosen[0], "")))
    warned = []
    monkeypatch.setattr(QMessageBox, "warning", staticmethod(lambda parent, title, text, *a: warned.append(text)))
    old_frame = view.frame
    assert old_frame is not None
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)
    assert warned and "truncated" in warned[0]
    t0 = time.perf_counter()
    with pytest.raises(MienError, match="truncated"):
        view.wait_for_preview(20_000)
    assert time.perf_counter() - t0 < 1.0
    assert "cut.jpg" in view.status.text()
    os.makedirs("/tmp/gui3", exist_ok=True)
    view.grab().save("/tmp/gui3/synthesis-open-failed.png")
    # A render that fails on the worker: the engine's message, not the last good frame.
    import gui.synthesis_preview as sp

    def broken(self):
        raise MienError("the warp folded over")

    monkeypatch.setattr(sp.SynthesisRequest, "render", broken)
    good = tmp_path / "face.jpg"
    cv2.imwrite(str(good), cv2.resize(read_image(resources.path("samples", "einstein.jpg")), (410, 512)))
    write = __import__("engine.shapes.shapes_io", fromlist=["write_landmarks"]).write_landmarks
    write(tmp_path / "face.pts", read_landmarks(resources.path("samples", "einstein.pts")) * [410 / 817, 512 / 1024])
    chosen[0] = str(good)
    qtbot.mouseClick(view.open_button, Qt.MouseButton.LeftButton)
    with pytest.raises(MienError, match="preview failed: .*folded over"):
        view.wait_for_preview(20_000)
    monkeypatch.undo()
    view.set_strengths({"happy": 0.5})
    frame = view.wait_for_preview(20_000)
    assert frame is not None and frame is not old_frame and view.frame is frame
    view.set_strengths({"happy": 0.8})
    view.shutdown()
    t0 = time.perf_counter()
    with pytest.raises(MienError, match="shut down"):
        view.wait_for_preview(20_000)
    assert time.perf_counter() - t0 < 2.0
