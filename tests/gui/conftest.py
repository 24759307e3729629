"""Fixtures of the GUI tests: small synthetic datasets in tmp_path built from the bundled Einstein sample."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import resources
from engine.shapes.scheme import load_scheme
from engine.shapes.shapes_io import read_landmarks, write_landmarks

EINSTEIN_JPG = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")


@pytest.fixture
def face78():
    """The face78 scheme."""
    return load_scheme("face78")


@pytest.fixture
def einstein_shape(face78) -> np.ndarray:
    """Einstein's 68 points brought into face78 (78 points, 68–77 derived)."""
    return face78.coerce(read_landmarks(EINSTEIN_PTS))[0]


@pytest.fixture
def dataset_dir(tmp_path: Path) -> Path:
    """A dataset: ``einstein/neutral.jpg`` (no labels), ``einstein/happy-moderate.png`` (a drawn face, no labels)
    and ``bob/neutral.png`` with 68-point labels."""
    root = tmp_path / "ds"
    (root / "einstein").mkdir(parents=True)
    shutil.copyfile(EINSTEIN_JPG, root / "einstein" / "neutral.jpg")
    img = np.full((240, 200, 3), 200, np.uint8)
    cv2.ellipse(img, (100, 120), (70, 95), 0, 0, 360, (90, 120, 170), -1)
    cv2.imwrite(str(root / "einstein" / "happy-moderate.png"), img)
    (root / "bob").mkdir()
    cv2.imwrite(str(root / "bob" / "neutral.png"), img)
    shutil.copyfile(EINSTEIN_PTS, root / "bob" / "neutral.pts")
    return root


@pytest.fixture
def window(qtbot, dataset_dir):
    """A main window on ``dataset_dir`` (closed, and so flushed, at the end)."""
    from tests.gui.widgets import open_window

    return open_window(qtbot, dataset_dir)


def write_shape(path: Path, shape: np.ndarray, scheme=None) -> None:
    """Write a landmark file (helper for tests)."""
    write_landmarks(path, shape, scheme)


@pytest.fixture
def astronaut_window(qtbot, tmp_path):
    """A main window on a new dataset holding only the astronaut photo as ``astro/neutral``, opened for labelling."""
    from tests.gui.widgets import ASTRONAUT, open_window

    w = open_window(qtbot, tmp_path / "ds", create=True)
    assert w.add_person("astro") == "astro"
    assert w.add_image("astro", "neutral", ASTRONAUT) is not None
    assert w.open_image("astro", "neutral")
    return w
