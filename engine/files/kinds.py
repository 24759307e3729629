"""What a file that is not a regular file is, in words, for the one-line refusals of readers and writers."""

from __future__ import annotations

import stat

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def file_kind(mode: int) -> str:
    """What a non-regular file is, in words (``"a FIFO (named pipe)"``, ``"a folder"`` …).

    Parameters
    ----------
    mode : int
        ``st_mode`` of a file.

    Returns
    -------
    str
        The kind, with its article.
    """
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")
