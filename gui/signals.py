"""Ctrl+C and ``kill`` end ``mien gui`` cleanly: every edit saved, the views' threads stopped, one line said.

Qt's event loop runs in C++, where Python's signal handlers never get a turn, so a terminal's Ctrl+C (SIGINT) or a
SIGTERM did nothing. The C-level handler that Python installs writes the signal's number to a wakeup socket
(:func:`signal.set_wakeup_fd`); a :class:`QSocketNotifier` on its other end wakes the event loop, which closes the
window (its ``closeEvent`` flushes the autosave and stops running tasks) and quits with ``128 + signal``.
"""

from __future__ import annotations

import signal
import socket
import sys

from PySide6.QtCore import QObject, QSocketNotifier
from PySide6.QtWidgets import QApplication, QWidget

#: The signals that end the GUI cleanly (those this platform has).
QUIT_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class SignalQuitter(QObject):
    """Installed by :func:`quit_on_signals`: closes ``window`` and quits ``app`` when one of :data:`QUIT_SIGNALS`
    arrives; ``received`` is the signal's number once one did (None before)."""

    def __init__(self, app: QApplication, window: QWidget) -> None:
        super().__init__(app)
        self.app, self.window = app, window
        self.received: int | None = None
        self._read, self._write = socket.socketpair()
        for s in (self._read, self._write):
            s.setblocking(False)
        self._previous_fd = signal.set_wakeup_fd(self._write.fileno())
        self._previous = {s: signal.signal(s, _ignore) for s in QUIT_SIGNALS}
        self._notifier = QSocketNotifier(self._read.fileno(), QSocketNotifier.Type.Read, self)
        self._notifier.activated.connect(self._woken)

    def _woken(self, *_) -> None:
        try:
            data = self._read.recv(64)
        except (BlockingIOError, InterruptedError):
            return
        signums = [b for b in data if b in QUIT_SIGNALS]
        if not signums or self.received is not None:
            return
        self.received = signums[0]
        name = signal.Signals(self.received).name
        self.window.close()  # flushes the autosave, cancels imports/exports/training, stops the views' threads
        print(f"mien gui: {name} received: every label saved, quitting", file=sys.stderr, flush=True)
        self.app.exit(128 + self.received)

    def uninstall(self) -> None:
        """Give the signals back their previous handlers and close the wakeup socket."""
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        signal.set_wakeup_fd(self._previous_fd)
        self._notifier.setEnabled(False)
        self._read.close()
        self._write.close()


def _ignore(signum, frame) -> None:  # noqa: ARG001 - the wakeup socket does the work; this only replaces dying
    pass


def quit_on_signals(app: QApplication, window: QWidget) -> SignalQuitter:
    """Make Ctrl+C / SIGTERM / SIGHUP close ``window`` (saving) and end ``app.exec()`` with ``128 + signal``.

    Parameters
    ----------
    app : QApplication
        The running application (main thread).
    window : QWidget
        The window whose close saves the work.

    Returns
    -------
    SignalQuitter
        The installed handler (``uninstall()`` restores the previous ones).
    """
    return SignalQuitter(app, window)
