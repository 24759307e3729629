"""Never lose a label: the journal survives SIGKILL, autosave writes the dataset files, reopening restores all."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from engine.shapes.dataset import Dataset
from engine.shapes.shapes_io import read_landmarks
from gui.document import PointState
from gui.workspace import CellState, Workspace

ROOT = Path(__file__).resolve().parents[2]

EDITOR = textwrap.dedent("""
    import sys, time
    from PySide6.QtWidgets import QApplication
    import gui.main_window as mw
    mw.AUTOSAVE_DELAY_MS = 3_600_000  # the files are never written: only the journal can save these edits
    app = QApplication([])
    w = mw.MainWindow(); w.quiet = True
    w.open_dataset(sys.argv[1]); w.open_image("einstein", "neutral")
    doc = w.labelling.doc
    for k in range(5):
        doc.place_current((100.0 + 10 * k, 200.0 + 3 * k))
    doc.begin_drag([2]); doc.drag_to((7.0, 7.0)); doc.end_drag()
    app.processEvents()
    print("ready", flush=True)
    time.sleep(120)
""")


def test_sigkill_loses_nothing_and_the_next_window_restores(qtbot, dataset_dir):
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    proc = subprocess.Popen([sys.executable, "-c", EDITOR, str(dataset_dir)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    ws_files = dataset_dir / ".mien" / "labels" / "einstein"
    assert not (ws_files / "neutral.json").exists()  # the autosave never ran: only the journal holds the edits
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(dataset_dir)
    assert w.workspace.recovered == [("einstein", "neutral")]
    w.open_image("einstein", "neutral")
    doc = w.labelling.doc
    expected = np.array([[100.0 + 10 * k, 200.0 + 3 * k] for k in range(5)])
    expected[2] += 7.0
    np.testing.assert_allclose(doc.points[:5], expected)
    assert doc.states[:5] == (PointState.PLACED,) * 5 and doc.current == 5
    assert (ws_files / "neutral.json").exists()  # restored edits are saved again at once
    assert w.browser.workspace.status("einstein", "neutral").state == CellState.PARTIAL


def test_autosave_writes_pts_when_complete_and_dataset_sees_it(qtbot, window, einstein_shape):
    window.open_image("einstein", "neutral")
    doc = window.labelling.doc
    for i in range(doc.n_points):
        doc.place(i, tuple(einstein_shape[i]))
    qtbot.waitUntil(lambda: not window.workspace.dirty, timeout=3000)  # the debounced autosave ran
    pts = window.workspace.root / "einstein" / "neutral.pts"
    np.testing.assert_allclose(read_landmarks(pts), einstein_shape, atol=1e-4)
    ds = Dataset.open(window.workspace.root)
    np.testing.assert_allclose(ds.load_shape("einstein", "neutral")[0], einstein_shape, atol=1e-4)
    assert window.workspace.journal_path.stat().st_size == 0
    assert window.saved_label.text() == "All changes saved"
    doc.delete([5])  # incomplete again: the dataset must not see a shape with a hole
    window.flush()
    assert not pts.exists()
    moved = window.workspace.root / ".mien" / "previous" / "einstein" / "neutral.pts"
    np.testing.assert_allclose(read_landmarks(moved), einstein_shape, atol=1e-4)  # the last whole shape is kept
    side = json.loads(window.workspace.sidecar_path("einstein", "neutral").read_text())
    assert side["points"][5] is None and side["states"][5] == "missing"
    window.undo()
    window.flush()
    np.testing.assert_allclose(read_landmarks(pts), einstein_shape, atol=1e-4)


def test_existing_68_point_labels_open_with_unconfirmed_derived_points(qtbot, window, einstein_shape):
    assert window.workspace.status("bob", "neutral").state == CellState.UNCONFIRMED
    window.open_image("bob", "neutral")
    doc = window.labelling.doc
    np.testing.assert_allclose(doc.points, einstein_shape)
    assert doc.states[:68] == (PointState.PLACED,) * 68 and doc.states[68:] == (PointState.SUGGESTED,) * 10
    window.labelling.accept_suggestions()
    window.flush()
    assert window.workspace.status("bob", "neutral").state == CellState.LABELLED
    assert read_landmarks(window.workspace.root / "bob" / "neutral.pts").shape == (78, 2)


def test_torn_journal_line_is_ignored(dataset_dir):
    ws = Workspace.open(dataset_dir)
    doc = ws.document("einstein", "neutral")
    doc.place_current((10.0, 20.0))
    ws.record("einstein", "neutral")
    with open(ws.journal_path, "a", encoding="utf-8") as fh:
        fh.write('{"person": "einstein", "expression": "neu')  # the crash cut this line
    again = Workspace.open(dataset_dir)
    assert again.recovered == [("einstein", "neutral")]
    np.testing.assert_allclose(again.document("einstein", "neutral").points[0], [10.0, 20.0])


@pytest.mark.parametrize("bad", ["../evil", "", "a b", ".hidden"])
def test_bad_person_ids_are_refused(dataset_dir, bad):
    from engine.errors import DatasetError

    with pytest.raises(DatasetError, match="person id"):
        Workspace.open(dataset_dir).add_person(bad)


def test_other_schemes_label_and_save_too(qtbot, tmp_path, einstein_shape):
    from gui.main_window import MainWindow

    ws = Workspace.open(tmp_path / "ib", create=True, scheme="ibug68")
    ws.add_image("einstein", "neutral", dataset_image())
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(tmp_path / "ib")
    w.show()
    qtbot.waitExposed(w)
    assert w.workspace.scheme.name == "ibug68"
    w.open_image("einstein", "neutral")
    doc = w.labelling.doc
    assert doc.n_points == 68
    w.labelling.template.grab()  # paints it
    assert w.labelling.template._screen.shape == (68, 2)  # the face78 template, projected to iBUG-68
    for i in range(68):
        doc.place_current(tuple(einstein_shape[i]))
    w.flush()
    np.testing.assert_allclose(read_landmarks(tmp_path / "ib" / "einstein" / "neutral.pts"), einstein_shape[:68],
                               atol=1e-4)


def dataset_image():
    import resources

    return resources.path("samples", "einstein.jpg")
