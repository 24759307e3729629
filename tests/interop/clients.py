"""The other tools that read Mien's files, as clients in the tests (the ``[interop]`` extra, part of ``[test]``):
skipped with a reason where one is not installed, required under CI=true."""

from __future__ import annotations

import importlib
import os

import pytest


def client(module: str, package: str):
    """Import a client library; skip where it is absent, fail under CI=true (the test extra installs it)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but {package} ({module}) does not import: {exc}")
        pytest.skip(f"{package} is not installed (pip install -e '.[interop]'): {exc}")
