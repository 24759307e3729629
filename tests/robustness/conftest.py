"""The folder of real bad files (images, shapes, datasets, model files) every robustness test runs on."""

from __future__ import annotations

import pytest

from tests.robustness.bad_files import BadFiles, make_bad_files


@pytest.fixture(scope="session")
def bad(tmp_path_factory) -> BadFiles:
    """The generated folder of bad (and oddly encoded good) files, made once per session (see bad_files.py)."""
    return make_bad_files(tmp_path_factory.mktemp("bad-files"))


@pytest.fixture
def one_error(capsys):
    """``one_error()``: the one ``error:`` line the command just wrote on stderr (asserting there is exactly one and
    no traceback)."""

    def read() -> str:
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if "error:" in ln]
        assert len(lines) == 1 and "Traceback" not in err, err
        return lines[0]

    return read
