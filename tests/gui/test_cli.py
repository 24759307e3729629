"""``mien gui``: options, the window it builds, and ``--screenshot`` rendering offscreen."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from gui import cli

ROOT = Path(__file__).resolve().parents[2]


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p.parse_args(list(argv))


def test_build_window_opens_the_cell_and_screenshot_writes_a_png(qtbot, dataset_dir, tmp_path):
    args = parse(str(dataset_dir), "--image", "bob/neutral", "--size", "1200x700")
    w = cli.build_window(args)
    qtbot.addWidget(w)
    assert w.labelling.key == ("bob", "neutral") and w.current_view_name() == "Label"
    out = tmp_path / "shot.png"
    cli.screenshot(w, out)
    img = cv2.imread(str(out))
    assert img.shape[:2] == (700, 1200)
    assert img.std() > 10  # a real rendering, not a blank frame


def test_view_option_and_bad_values(qtbot, dataset_dir):
    w = cli.build_window(parse(str(dataset_dir), "--view", "Dataset"))
    qtbot.addWidget(w)
    assert w.current_view_name() == "Dataset"
    for bad in (["--image", "nobody"], ["--size", "12x9000"], ["--size", "big"]):
        with pytest.raises(SystemExit):
            parse(*bad)


def test_mien_gui_screenshot_subprocess_creates_a_dataset(tmp_path):
    out, ds = tmp_path / "grid.png", tmp_path / "new-dataset"
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    res = subprocess.run([sys.executable, "-m", "engine.cli", "gui", str(ds), "--screenshot", str(out)],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert res.returncode == 0, res.stderr
    assert cv2.imread(str(out)).shape[:2] == (cli.DEFAULT_SIZE[1], cli.DEFAULT_SIZE[0])
    assert (ds / "dataset.json").exists()
    res = subprocess.run([sys.executable, "-m", "engine.cli", "gui", str(ds), "--screenshot", str(tmp_path / "x.jpg")],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert res.returncode == 2 and "must be a .png" in res.stderr


def test_demo_dataset_shows_every_cell_state(qtbot, tmp_path):
    from gui.workspace import CellState

    w = cli.build_window(parse(str(tmp_path / "demo"), "--demo"))
    qtbot.addWidget(w)
    assert w.wait_for_tasks()  # built off the GUI thread
    ws = w.workspace
    states = {e: ws.status("einstein", e).state for e in ("neutral", "happy-extreme", "surprise-moderate", "sad-moderate")}
    assert states == {"neutral": CellState.PARTIAL, "happy-extreme": CellState.LABELLED,
                      "surprise-moderate": CellState.UNCONFIRMED, "sad-moderate": CellState.UNLABELLED}
    assert ws.status("new-person", "neutral").state == CellState.NO_IMAGE
    with pytest.raises(Exception, match="not empty"):
        cli.build_window(parse(str(tmp_path / "demo"), "--demo"))


def test_models_named_on_the_command_line_win_over_the_datasets(qtbot, tmp_path):
    from engine.fitting.asm import ActiveShapeModel, default_model_path

    w = cli.build_window(parse(str(tmp_path / "ds"), "--asm", str(default_model_path())))
    qtbot.addWidget(w)
    fixed = w.inspector.asm
    assert w.asm() is fixed  # auto-fit uses it too
    trained = ActiveShapeModel.load(default_model_path())
    w.models_changed.emit({"asm": trained})  # as if Train models had just finished
    assert w.inspector.asm is fixed and w.asm() is fixed
    w2 = cli.build_window(parse(str(tmp_path / "ds2")))
    qtbot.addWidget(w2)
    w2.models_changed.emit({"asm": trained})
    assert w2.inspector.asm is trained and w2.explorer.pdm is trained.pdm


def test_the_demo_is_built_off_the_gui_thread_with_progress(qtbot, tmp_path, monkeypatch):
    """Walkthrough #7: ``--demo`` showed nothing for 17 s."""
    import threading

    from PySide6.QtWidgets import QProgressDialog

    import gui.demo as demo

    writers = []
    real = demo.write_image
    monkeypatch.setattr(demo, "write_image", lambda *a, **k: (writers.append(threading.current_thread()),
                                                              real(*a, **k))[1])
    w = cli.build_window(parse(str(tmp_path / "demo"), "--demo"))
    qtbot.addWidget(w)
    w.show()
    assert [d for d in w.findChildren(QProgressDialog) if d.isVisible()]  # the window is up and says what it does
    qtbot.waitUntil(lambda: w.workspace is not None, timeout=120_000)
    assert len(writers) == 12 and threading.main_thread() not in writers
    assert w.browser.people() == ["astronaut", "einstein", "new-person"]


GUI_UNDER_SIGNAL = """
import sys
from PySide6.QtCore import QTimer, Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication
import gui.main_window as mw
mw.AUTOSAVE_DELAY_MS = 3_600_000  # the debounced autosave never runs by itself: only the quit can save
app = QApplication([])

def place():
    w = next(x for x in app.topLevelWidgets() if isinstance(x, mw.MainWindow))
    canvas = w.labelling.canvas
    QTest.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                     canvas.viewport_pos((300.0, 420.0)))
    print("placed", w.labelling.doc.points[0], w.saved_label.text(), flush=True)

QTimer.singleShot(300, place)
from engine.cli import main
sys.exit(main(["gui", sys.argv[1], "--image", "einstein/neutral"]))
"""


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_mien_gui_saves_and_quits_with_one_line_on_sigterm_and_ctrl_c(dataset_dir, signame):
    """Walkthrough: `mien gui` ignored Ctrl+C and SIGTERM. Started in a child process on a dataset, a label placed
    with the mouse (autosave far off), the signal: the label is flushed to the dataset's files, the process ends
    by itself with 128 + signal and says so in one line."""
    import json
    import signal

    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    proc = subprocess.Popen([sys.executable, "-c", GUI_UNDER_SIGNAL, str(dataset_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("placed"), proc.stderr.read()
        assert "Saving" in line  # recorded in the journal, not yet in the files
        sidecar = dataset_dir / ".mien" / "labels" / "einstein" / "neutral.json"
        assert not sidecar.exists()
        proc.send_signal(getattr(signal, signame))
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    sig = getattr(signal, signame)
    assert proc.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip() and "propagateSizeHints" not in ln]  # offscreen's own note
    assert lines == [f"mien gui: {signame} received: every label saved, quitting"], err
    saved = json.loads(sidecar.read_text())
    assert saved["points"][0] == pytest.approx([300.0, 420.0], abs=1.0)
    from gui.workspace import Workspace

    again = Workspace.open(dataset_dir)
    assert again.recovered == []  # the files hold it: nothing was left for the journal to restore
    assert again.document("einstein", "neutral").points[0] == pytest.approx((300.0, 420.0), abs=1.0)
