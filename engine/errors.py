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


def warn_some(command: str, messages: list[str], most: int = 5) -> None:
    """:func:`warn` the first ``most`` of ``messages``, then one line counting the rest (a folder of 10⁵ bad links
    must not write 10⁵ lines).

    Parameters
    ----------
    command : str
        Command name shown after ``mien``.
    messages : list of str
        The warnings, one line each.
    most : int, default 5
        How many are said in full.
    """
    for message in messages[:most]:
        warn(command, message)
    if len(messages) > most:
        warn(command, f"… and {len(messages) - most} more like these")


def reason(exc: BaseException, limit: int = 120) -> str:
    """An exception as words for a one-line message: its text (never a Python repr such as ``ValueError('…')``),
    a ``KeyError`` as the field it missed, on one line and at most ``limit`` characters.

    Parameters
    ----------
    exc : BaseException
        What went wrong.
    limit : int, default 120
        Longest text returned (a longer one ends in "…").

    Returns
    -------
    str
        The reason.

    Examples
    --------
    >>> reason(KeyError("images")), reason(ValueError("cannot reshape array of size 203 into shape (3)"))
    ("no 'images' field", 'cannot reshape array of size 203 into shape (3)')
    """
    if isinstance(exc, KeyError) and exc.args:
        text = f"no {str(exc.args[0])[:40]!r} field"
    else:
        text = str(exc) or type(exc).__name__
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 1] + "…"
