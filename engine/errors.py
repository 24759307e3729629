"""The engine's error types: one base class the CLI turns into a one-line message and exit code 2; and
:func:`warn`, the one way a command says something went less than right (stderr, so stdout keeps the results)."""

import sys


class MienError(Exception):
    """Base class of every error the engine raises on purpose (bad input, bad model, bad data)."""


class ImageError(MienError):
    """An image could not be read, decoded or written."""


class ShapeError(MienError):
    """A landmark shape is malformed: wrong point count, NaN/inf, degenerate."""


class ParseError(MienError):
    """A landmark or metadata file could not be parsed."""


class SchemeError(MienError):
    """A landmark scheme is unknown or inconsistent."""


class DatasetError(MienError):
    """A dataset folder is malformed or insufficient for the requested job."""


class ModelError(MienError):
    """A model file is missing, foreign, corrupt, of the wrong format version or the wrong scheme."""


class FitError(MienError):
    """A fit could not start or failed (e.g. no face found)."""


def warn(command: str, message: str) -> None:
    """Print ``mien COMMAND: warning: MESSAGE`` on stderr (never stdout: that carries results, e.g. ``--json``).

    Parameters
    ----------
    command : str
        Command name shown after ``mien``.
    message : str
        The warning, one line.
    """
    print(f"mien {command}: warning: {message}", file=sys.stderr)
