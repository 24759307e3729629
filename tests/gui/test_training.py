"""Training from the GUI: both models in a worker thread, saved next to the dataset, used at once; cancel works."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

import resources
from engine.fitting.asm import default_model_path
from engine.constants import EXPRESSIONS
from engine.errors import MienError
from engine.shapes.shapes_io import read_landmarks
from gui.training import model_paths
from tests.gui.widgets import ASTRONAUT

FAST = {"asm": {"refine": False, "n_levels": 2, "mirror": False, "n_detect": 40, "n_starts": 1},
        "expression": {"regularisation": 1.0, "person_rank": 3, "n_iter": 30}}


@pytest.fixture
def train_dir(tmp_path, ckplus, helen_train):
    """CK+ people covering all 13 expressions (landmarks only) plus three HELEN photos with labels."""
    src = tmp_path / "src"
    covered: set[str] = set()
    for person in sorted(p.name for p in ckplus.iterdir() if p.is_dir()):
        files = {f.stem for f in (ckplus / person).glob("*.pts")}
        if files - covered or len(covered) < 5:
            shutil.copytree(ckplus / person, src / person)
            covered |= files
        if covered >= set(EXPRESSIONS) and len(list(src.iterdir())) >= 4:
            break
    for k, jpg in enumerate(sorted(helen_train.glob("*.jpg"))[:3]):
        (src / f"helen{k}").mkdir()
        shutil.copyfile(jpg, src / f"helen{k}" / "neutral.jpg")
        shutil.copyfile(jpg.with_suffix(".pts"), src / f"helen{k}" / "neutral.pts")
    return src


def test_train_models_saves_and_uses_them(qtbot, train_dir, tmp_path):
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    assert w.import_folder(train_dir) > 10
    if not default_model_path().exists():
        with pytest.raises(MienError, match="no ASM model"):
            w.asm()
    heard = []
    w.models_changed.connect(heard.append)
    dlg = w.train_models(options=FAST)
    assert dlg.wait_done(60_000) and dlg.outcome != "running"
    assert dlg.outcome.count("saved") == 2, dlg.outcome  # both jobs
    paths = model_paths(w.workspace.root, "face78")
    assert paths["asm"].exists() and paths["expression"].exists()
    assert w.asm() is w.models["asm"]  # used at once
    assert set(heard[-1]) == {"asm", "expression"}  # and announced to the other views
    assert set(w.models["expression"].people) >= {"helen0"}
    # Auto-fit with the new ASM on one of its own training photos lands near the labels.
    w.open_image("helen0", "neutral")
    doc = w.labelling.doc
    doc.delete(range(doc.n_points))
    w.labelling.auto_fit()
    assert w.labelling.wait_for_auto_fit()  # the fit runs off the GUI thread
    truth = w.workspace.scheme.coerce(read_landmarks(train_dir / "helen0" / "neutral.pts"))[0]
    eye = np.linalg.norm(truth[45] - truth[36])
    err = np.linalg.norm(np.array(doc.points) - truth, axis=1).mean()
    assert err < 0.25 * eye, err / eye
    # A new window on the same folder picks the trained models up from disk.
    w2 = MainWindow()
    qtbot.addWidget(w2)
    w2.open_dataset(w.workspace.root)
    assert set(w2.models) == {"asm", "expression"}


def test_cancel_stops_training_and_keeps_no_model(qtbot, train_dir, tmp_path):
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QPushButton

    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    w.import_folder(train_dir)
    dlg = w.train_models(jobs=("expression",), options={"expression": {"regularisation": 1.0}})
    cancel = next(b for b in dlg.findChildren(QPushButton) if b.text() == "Cancel")
    qtbot.mouseClick(cancel, Qt.MouseButton.LeftButton)  # before the first progress report can arrive
    assert dlg.wait_done(30_000)
    assert "cancelled" in dlg.outcome and dlg.isVisible() and "cancelled" in dlg.labelText()
    assert cancel.text() == "Close"  # the outcome stays up; Close closes it
    qtbot.mouseClick(cancel, Qt.MouseButton.LeftButton)
    assert not dlg.isVisible()
    assert not model_paths(w.workspace.root, "face78")["expression"].exists()
    assert "expression" not in w.models


def test_training_an_asm_on_a_few_photos_warns_that_auto_fit_now_uses_it(qtbot, tmp_path):
    from engine.fitting.asm import load_default_asm
    from engine.fitting.asm_fitting import fit_face
    from engine.files.imageio import read_image
    from engine.shapes.shapes_io import write_landmarks
    from gui.main_window import MainWindow

    src = tmp_path / "src"
    for person, photo in (("einstein", resources.path("samples", "einstein.jpg")), ("astro", ASTRONAUT)):
        (src / person).mkdir(parents=True)
        shutil.copyfile(photo, src / person / f"neutral{photo.suffix}")
    shutil.copyfile(resources.path("samples", "einstein.pts"), src / "einstein" / "neutral.pts")
    asm = load_default_asm()
    write_landmarks(src / "astro" / "neutral.pts", fit_face(read_image(ASTRONAUT), asm).shape, asm.scheme)
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ds", create=True)
    assert w.import_folder(src) == 2
    dlg = w.train_models(jobs=("asm",), options={"asm": {"refine": False, "n_levels": 2, "mirror": False,
                                                         "n_detect": 2, "n_starts": 1}})
    assert dlg.wait_done(60_000) and dlg.outcome != "running"
    assert "saved" in dlg.outcome and w.asm() is w.models["asm"]  # used at once, as asked...
    assert "only 2 photos with landmarks" in dlg.labelText() and "bundled model" in dlg.labelText()  # ...and told
    assert "Trained the ASM" in w.statusBar().currentMessage()


def test_the_models_folder_is_not_a_person(qtbot, tmp_path, dataset_dir):
    """Walkthrough #3: after training, the dataset's models/ folder appeared as a person (a row of the grid)."""
    from engine.fitting.asm import load_default_asm
    from tests.gui.widgets import open_window

    saved = model_paths(dataset_dir, "face78")["asm"]
    saved.parent.mkdir()
    load_default_asm().save(saved)  # where Train models saves it
    w = open_window(qtbot, dataset_dir)
    assert w.browser.people() == ["bob", "einstein"]
    assert w.add_person("models") is None  # the name is taken by the models folder: refused, said why
    assert "models" in w.statusBar().currentMessage() and w.browser.people() == ["bob", "einstein"]


def test_training_on_a_few_photos_asks_first_and_reports_in_full(qtbot, tmp_path):
    """Walkthrough #4 (and #9's "1 people"): training on a couple of photos swapped auto-fit's model without asking,
    and the outcome was cut off in the status bar even at 1600 px."""
    from PySide6.QtCore import Qt, QTimer
    from PySide6.QtWidgets import QApplication, QMessageBox

    import resources
    from engine.fitting.asm import load_default_asm
    from tests.gui.widgets import open_window

    src = tmp_path / "src" / "einstein"
    src.mkdir(parents=True)
    shutil.copyfile(resources.path("samples", "einstein.jpg"), src / "neutral.jpg")
    shutil.copyfile(resources.path("samples", "einstein.pts"), src / "neutral.pts")
    w = open_window(qtbot, tmp_path / "ds", create=True)
    w.resize(1600, 1000)
    assert w.import_folder(tmp_path / "src") == 1
    bundled = w.asm()
    asked = []

    def answer() -> None:  # the question is modal: answer it as a user would, by its button
        box = QApplication.activeModalWidget()
        asked.append(box.text() if isinstance(box, QMessageBox) else "")
        if isinstance(box, QMessageBox):
            skip = next(b for b in box.buttons() if "Skip the ASM" in b.text())
            qtbot.mouseClick(skip, Qt.MouseButton.LeftButton)

    QTimer.singleShot(0, answer)
    w.actions_by_name["train_models"].trigger()
    assert asked and "1 photo with landmarks" in asked[0] and "bundled" in asked[0]
    dlg = w._training
    assert dlg.wait_done(60_000) and dlg.outcome != "running"
    assert "asm" not in w.models and type(w.asm()) is type(bundled)  # auto-fit keeps the bundled model
    assert "1 person with landmarks" in dlg.outcome  # the expression model needs two people
    assert dlg.isVisible() and dlg.outcome in dlg.labelText()  # the whole outcome stays readable in the dialog
    bar = w.statusBar()
    message = bar.currentMessage()
    room = bar.width() - w.saved_label.width() - 40
    assert message and bar.fontMetrics().horizontalAdvance(message) <= room, message


def _auc(good: np.ndarray, score: np.ndarray) -> float:
    """Probability that a good fit's score beats a bad one's (ties half): the Mann–Whitney AUC."""
    a, b = score[good], score[~good]
    return float(((a[:, None] > b[None]).sum() + 0.5 * (a[:, None] == b[None]).sum()) / (len(a) * len(b)))


def test_an_asm_trained_in_the_app_on_a_small_set_has_a_confidence_that_ranks_fits(qtbot, tmp_path, helen_train,
                                                                                   helen_test):
    """Walkthrough #7: an ASM trained in the app (a few dozen faces, far below the 100 a held-out confidence
    needs) had no confidence ("this model has none"). Trained on 24 helen-train faces it has one, learnt from
    cross-validated fits of those faces; the inspector says what it rests on; and on held-out helen-test faces,
    fitted from their detections and from spoilt ones, its confidence is lower for the fits that are truly off."""
    from engine.files.imageio import read_image
    from engine.fitting.asm_eval import nme
    from engine.fitting.asm_fitting import AsmFitter
    from engine.fitting.asm_training import _spoilt
    from engine.fitting.confidence import spearman
    from engine.fitting.detect import FaceDetection, detect_faces_yunet
    from engine.shapes.dataset import labelled_images
    from gui.main_window import MainWindow

    src = tmp_path / "src"
    for k, item in enumerate(labelled_images(helen_train)[:24]):  # 68-point files: the dataset derives face78
        (src / f"h{k:02d}").mkdir(parents=True)
        shutil.copyfile(item.image, src / f"h{k:02d}" / f"neutral{item.image.suffix}")
        shutil.copyfile(item.landmarks, src / f"h{k:02d}" / "neutral.pts")
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.resize(1200, 800)
    w.show()
    w.open_dataset(tmp_path / "ds", create=True)
    assert w.import_folder(src) == 24
    dlg = w.train_models(jobs=("asm",))  # the app's own options
    assert dlg.wait_done(180_000) and "saved" in dlg.outcome, dlg.outcome
    asm = w.models["asm"]
    assert asm.confidence is not None
    sup = asm.confidence.support
    # The training dialog's outcome says it has a confidence and what it rests on.
    assert f"fit confidence learnt from {sup.n_samples} 5-fold cross-validated fits of 24 training faces" in \
        dlg.outcome, dlg.outcome
    os.makedirs("/tmp/gui3", exist_ok=True)
    dlg.grab().save("/tmp/gui3/train-dialog-confidence.png")
    assert (sup.n_faces, sup.n_folds) == (24, 5) and sup.n_samples >= 24 * 5
    assert -1 <= sup.rank_low < sup.rank < sup.rank_high <= 1
    from engine.fitting.asm import ActiveShapeModel

    again = ActiveShapeModel.load(model_paths(w.workspace.root, "face78")["asm"])  # saved with the model
    assert again.confidence.support == sup
    # The inspector (switched to the trained model) states the confidence and what it rests on.
    test_items = labelled_images(helen_test)[:30]
    w.show_view(w.INSPECTOR)
    w.inspector.open_photo(test_items[0].image)
    assert w.inspector.wait_for_fit() is not None
    text = w.inspector.confidence.text()
    assert "Confidence 0." in text or "Confidence 1.00" in text, text
    assert f"from {sup.n_samples} 5-fold cross-validated fits of 24 training faces" in text, text
    from PySide6.QtWidgets import QApplication

    os.makedirs("/tmp/gui3", exist_ok=True)
    QApplication.processEvents()
    w.grab().save("/tmp/gui3/inspector-small-set-confidence.png")
    # Held-out faces: fits from the detection and from two spoilt starts each; true error against confidence.
    fitter, rng = AsmFitter(asm), np.random.default_rng(7)
    conf, err = [], []
    for item in test_items:
        image, truth = read_image(item.image), read_landmarks(item.landmarks)
        found = detect_faces_yunet(image)
        if not found:
            continue
        eye = float(np.linalg.norm(truth[36] - truth[45]))
        for det in (found[0], _spoilt(found[0], rng, 0.3, eye),
                    FaceDetection(_spoilt(found[0], rng, 0.35, eye).box, detector="user")):
            r = fitter.fit_from_detection(image, det)
            conf.append(r.confidence)
            err.append(nme(fitter.to_ibug68(r.shape), truth))
    conf, err = np.array(conf), np.array(err)
    good = err <= asm.confidence.failure_nme
    assert len(conf) >= 60 and 10 <= good.sum() <= len(conf) - 10, (len(conf), good.sum())
    assert spearman(conf, err) < -0.4
    assert _auc(good, conf) > 0.8
