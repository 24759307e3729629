"""A minimal text progress bar for long CLI jobs (stderr, redrawn in place when stderr is a terminal)."""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

ProgressCallback = Callable[[int, int, str], None]
"""``callback(done, total, message)``; may raise to cancel the job."""


def text_progress(label: str, stream: TextIO | None = None) -> ProgressCallback:
    """A callback that draws ``label [#####     ] done/total message`` on ``stream``.

    Parameters
    ----------
    label : str
        Text before the bar.
    stream : TextIO, optional
        Where to draw; None: ``sys.stderr``. On a terminal the bar redraws in place, elsewhere it prints a line at most
        every 2 s (and at the end).

    Returns
    -------
    ProgressCallback
        ``callback(done, total, message="")``.
    """
    stream = stream or sys.stderr
    start = time.perf_counter()
    tty = hasattr(stream, "isatty") and stream.isatty()
    last = [-1.0]

    def callback(done: int, total: int, message: str = "") -> None:
        now = time.perf_counter()
        if not tty and done < total and now - last[0] < 2.0:
            return
        last[0] = now
        width = 30
        filled = int(width * done / max(total, 1))
        line = f"{label} [{'#' * filled}{' ' * (width - filled)}] {done}/{total} {message} ({now - start:.1f} s)"
        stream.write(("\r" + line) if tty else line + "\n")
        if tty and done >= total:
            stream.write("\n")
        stream.flush()

    return callback
