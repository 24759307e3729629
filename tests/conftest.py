"""Shared fixtures: the project's ``../shared`` data (skipped where absent, required under CI=true)."""

from __future__ import annotations

import os
from pathlib import Path

import engine  # noqa: F401  (first: it makes BLAS single-threaded before numpy loads; see engine/__init__.py)
import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MIEN_SHARED", ROOT.parent / "shared"))


def shared_path(*parts: str) -> Path:
    """A path under ../shared; skips the test where it is absent, fails under CI=true."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but shared data {p} is missing")
        pytest.skip(f"shared data {p} not present (a fresh clone without ../shared)")
    return p


@pytest.fixture
def ckplus() -> Path:
    """The CK+ expression landmark dataset."""
    return shared_path("data", "ckplus-expressions")


@pytest.fixture
def helen_train() -> Path:
    """HELEN training faces (image + 68 points)."""
    return shared_path("data", "faces", "helen-train")


@pytest.fixture
def helen_test() -> Path:
    """HELEN test faces (image + 68 points); never trained on."""
    return shared_path("data", "faces", "helen-test")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator."""
    return np.random.default_rng(12345)
