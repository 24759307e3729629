"""Paths built from data stay inside their folder, and a bad record never stops a dataset from opening.

The GUI's workspace (gui/workspace.py, Qt-free) replays ``.mien/journal.jsonl`` and reads sidecars on open — the
very path ``mien gui DATASET`` (even with ``--screenshot``) takes. A journal line naming ``../..`` or an absolute
path, a malformed record, invalid UTF-8 or a journal that is a folder is quarantined in ``.mien/quarantine/``, said
in :attr:`Workspace.problems`, and the dataset opens with every good record restored. Folder scans and imports apply
dataset.json's rule: a link leading out of the folder is refused.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from engine.errors import DatasetError
from gui.document import LandmarkDocument, PointState
from gui.workspace import Workspace


@pytest.fixture
def dataset(tmp_path, bad) -> Path:
    """A dataset of the good robustness people (p0 … p3, every expression labelled), in face78."""
    root = tmp_path / "ds"
    shutil.copytree(bad.good_dataset, root)
    return root


def journal_entry(ws: Workspace, person: str, expression: str, xy=(11.0, 22.0)) -> dict:
    doc = LandmarkDocument(ws.scheme)
    doc.place_current(xy)
    return {"person": person, "expression": expression, "labels": doc.to_dict()}


def write_journal(root: Path, lines: list) -> Path:
    path = root / ".mien" / "journal.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"".join(ln if isinstance(ln, bytes) else (json.dumps(ln) + "\n").encode() for ln in lines))
    return path


def outside_of(dataset: Path, top: Path) -> set[Path]:
    """Everything under ``top`` that is not the dataset or in it."""
    return {p for p in top.rglob("*") if p != dataset and dataset not in p.parents}


def test_journal_lines_naming_paths_outside_the_dataset_are_quarantined(dataset, tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "settings.json").write_text("the user's settings")
    before_outside = outside_of(dataset, tmp_path)
    probe = Workspace(dataset, Workspace.open(dataset).scheme)
    good = journal_entry(probe, "p1", "neutral", (5.0, 6.0))
    lines = [journal_entry(probe, "p0", str(outside / "settings")),  # an absolute 'expression'
             journal_entry(probe, "../../elsewhere", "neutral"),
             journal_entry(probe, "p0/../../..", "happy-moderate"),
             journal_entry(probe, "p2", "../../../elsewhere/x"),
             good]
    journal = write_journal(dataset, lines)
    ws = Workspace.open(dataset)
    assert (outside / "settings.json").read_text() == "the user's settings"
    assert outside_of(dataset, tmp_path) == before_outside  # nothing new outside
    assert ws.recovered == [("p1", "neutral")]  # the good line is replayed
    assert tuple(ws.document("p1", "neutral").points[0]) == (5.0, 6.0)
    assert len(ws.problems) == 4 and all("journal line" in p and "quarantined" in p for p in ws.problems)
    assert journal.read_text() == ""
    kept = list((dataset / ".mien" / "quarantine").glob("journal*"))
    assert len(kept) == 1 and len(kept[0].read_text().splitlines()) == 4  # the bad lines, kept for the user


@pytest.mark.parametrize("line", [
    b"[1.0]\n", b"5\n", b'"p0"\n', b"\xff\xfe not utf-8 \xc3\x28\n", b'{"person": 5, "expression": "neutral"}\n',
    "points [1.0]", "points 5", "state bogus", "points huge", "labels not a dict",
])
def test_malformed_journal_records_are_quarantined_and_the_rest_restored(dataset, line):
    probe = Workspace(dataset, Workspace.open(dataset).scheme)
    good = journal_entry(probe, "p3", "sad-extreme", (7.0, 8.0))
    if isinstance(line, str):
        bad = journal_entry(probe, "p2", "neutral")
        pts, states = bad["labels"]["points"], bad["labels"]["states"]
        if line == "points [1.0]":
            pts[0] = [1.0]
        elif line == "points 5":
            pts[0] = 5
        elif line == "state bogus":
            states[3] = "bogus"
        elif line == "points huge":
            pts[0] = [1.0, 10 ** 400]
        else:
            bad["labels"] = [1, 2]
        line = bad
    write_journal(dataset, [line, good])
    before = (dataset / "p2" / "neutral.pts").read_bytes()
    ws = Workspace.open(dataset)
    assert ws.recovered == [("p3", "sad-extreme")]
    assert len(ws.problems) == 1 and "journal line 1" in ws.problems[0] and "quarantined" in ws.problems[0]
    assert (dataset / "p2" / "neutral.pts").read_bytes() == before  # the bad record changed nothing
    assert ws.status("p2", "neutral").n_done == ws.scheme.n_points


@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_a_journal_that_is_not_a_file_is_moved_aside_and_the_dataset_opens(dataset, kind):
    import os

    journal = dataset / ".mien" / "journal.jsonl"
    journal.parent.mkdir()
    if kind == "folder":
        journal.mkdir()
        (journal / "x").write_text("?")
    else:
        os.mkfifo(journal)
    ws = Workspace.open(dataset)
    assert len(ws.problems) == 1 and "journal" in ws.problems[0] and "quarantine" in ws.problems[0]
    ws.document("p0", "neutral").nudge((1.0, 0.0), [3])
    ws.record("p0", "neutral")  # editing journals again, into a new journal file
    assert journal.is_file() and journal.stat().st_size > 0
    ws.flush()


@pytest.mark.parametrize("content", [b"[1.0]\n", b"5\n", b"\xff\xfe\n", b"{}", "points [1.0]", "points 5"])
def test_a_malformed_sidecar_is_quarantined_and_the_cell_opens_from_its_landmarks(dataset, content):
    probe = Workspace.open(dataset)
    doc = LandmarkDocument(probe.scheme)
    record = doc.to_dict()
    if content == "points [1.0]":
        record["points"][0] = [1.0]
    elif content == "points 5":
        record["points"][0] = 5
    data = json.dumps(record).encode() if isinstance(content, str) else content
    side = probe.sidecar_path("p1", "happy-moderate")
    side.parent.mkdir(parents=True, exist_ok=True)
    side.write_bytes(data)
    marks = (dataset / "p1" / "happy-moderate.pts").read_bytes()
    ws = Workspace.open(dataset)
    status = ws.status("p1", "happy-moderate")  # the browser asks first …
    doc = ws.document("p1", "happy-moderate")  # … then the labelling view opens the cell
    assert status.n_done == doc.n_done == ws.scheme.n_points  # from the landmark file
    assert doc.states[0] == PointState.PLACED
    assert any("happy-moderate.json" in p and "quarantined" in p for p in ws.problems), ws.problems
    assert not side.exists() and (dataset / "p1" / "happy-moderate.pts").read_bytes() == marks
    assert list((dataset / ".mien" / "quarantine").rglob("*happy-moderate.json*"))


def test_a_state_folder_linked_outside_the_dataset_is_never_written(dataset, tmp_path):
    outside = tmp_path / "outside-state"
    outside.mkdir()
    (dataset / ".mien").symlink_to(outside)
    ws = Workspace.open(dataset)
    ws.document("p0", "neutral").nudge((1.0, 0.0), [3])
    ws.record("p0", "neutral")
    ws.flush()
    assert list(outside.iterdir()) == []
    assert any(".mien" in p and "outside" in p for p in ws.problems), ws.problems
    assert (dataset / ".mien").is_dir() and not (dataset / ".mien").is_symlink()


def test_a_landmark_file_linked_outside_the_dataset_is_refused_by_the_scan(dataset, tmp_path, capsys):
    from engine.cli import main
    from engine.shapes.dataset import Dataset

    secret = tmp_path / "secret.pts"
    shutil.copy(dataset / "p0" / "neutral.pts", secret)
    link = dataset / "p1" / "happy-extreme.pts"
    link.unlink()
    link.symlink_to(secret)
    with pytest.raises(DatasetError, match=rf"{link}: a link pointing outside the dataset folder"):
        Dataset.open(dataset)
    rc = main(["train-expressions", str(dataset), "-o", str(tmp_path / "m.npz")])
    err = capsys.readouterr().err
    assert rc == 2 and str(link) in err and "outside the dataset folder" in err
    inside = dataset / "p1" / "happy-extreme.pts"  # a link that stays inside is fine
    inside.unlink()
    inside.symlink_to(dataset / "p0" / "happy-extreme.pts")
    assert Dataset.open(dataset).has_landmarks("p1", "happy-extreme")


def test_import_skips_files_linked_outside_the_import_folder(dataset, tmp_path, bad):
    src = tmp_path / "import"
    (src / "q1").mkdir(parents=True)
    shutil.copy(bad.good_dataset / "p0" / "neutral.pts", src / "q1" / "neutral.pts")
    secret = tmp_path / "secret.pts"
    shutil.copy(bad.good_dataset / "p0" / "sad-moderate.pts", secret)
    (src / "q1" / "sad-moderate.pts").symlink_to(secret)
    ws = Workspace.open(dataset)
    assert ws.import_folder(src) == [("q1", "neutral")]
    assert any("sad-moderate.pts" in p and "outside" in p for p in ws.import_problems), ws.import_problems
    assert not (dataset / "q1" / "sad-moderate.pts").exists()


def test_the_main_window_says_what_was_quarantined(qtbot, dataset):
    from gui.main_window import MainWindow

    write_journal(dataset, [b"[1.0]\n"])
    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    w.open_dataset(dataset)
    assert "quarantined" in w.statusBar().currentMessage()
    assert np.isfinite(np.array(w.workspace.document("p0", "neutral").points)).all()


def test_the_main_window_says_what_it_quarantines_after_opening(qtbot, dataset):
    """A damaged sidecar is met only when its cell first loads (long after the dataset opened): the window says so."""
    from gui.main_window import MainWindow

    w = MainWindow()
    w.quiet = True
    qtbot.addWidget(w)
    ws = w.open_dataset(dataset)
    assert "quarantined" not in w.statusBar().currentMessage()
    side = ws.sidecar_path("p2", "sad-extreme")
    side.parent.mkdir(parents=True, exist_ok=True)
    side.write_bytes(b"\xff\xfe")  # written after opening, before the cell is first loaded
    w.browser.select_cell("p2", "sad-extreme")
    doc = ws.document("p2", "sad-extreme")
    message = w.statusBar().currentMessage()
    assert "set aside" in message and "sad-extreme" in message and "quarantined" in message, message
    assert doc.n_done == ws.scheme.n_points and not side.exists()  # the cell opened from its landmark file
