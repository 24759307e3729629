"""Any subset of the test folders collects together: ``pytest tests/gui tests/robustness`` failed at collection
(two ``conftest.py`` imported under one module name, ``conftest``), while the whole suite collected."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = sorted(p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and any(p.glob("test_*.py")))


def test_every_test_folder_is_a_package():
    """Packages give each conftest and helper module a unique name (``tests.gui.conftest``)."""
    assert {"gui", "robustness", "engine"} <= set(FOLDERS)
    assert all((ROOT / "tests" / f / "__init__.py").exists() for f in FOLDERS), FOLDERS
    assert (ROOT / "tests" / "__init__.py").exists()


@pytest.mark.parametrize("order", [1, -1], ids=["forward", "reversed"])
def test_the_folders_collect_together_in_either_order(order):
    folders = [f"tests/{f}" for f in FOLDERS[::order]]
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "--co", "-p", "no:cacheprovider", *folders],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=240)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "error" not in res.stdout.splitlines()[-1].lower()
