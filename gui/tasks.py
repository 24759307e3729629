"""Long jobs off the GUI thread: exports, imports, the demo dataset, full-resolution renders and animations.

:class:`TaskDialog` runs ``job(progress)`` in a ``QThread`` under a progress dialog: the job reports
``progress(done, total, message)``, the dialog shows it (window-modal: the window keeps painting and its timers keep
running, but takes no edits meanwhile), Cancel stops the job at its next report (:class:`TaskCancelled`, nothing is
written by jobs that write atomically at the end), and ``ended(result, error)`` arrives on the GUI thread.
"""

from __future__ import annotations

from typing import Any, Callable

from PySide6.QtCore import QObject, Qt, QThread, Signal, Slot
from PySide6.QtWidgets import QApplication, QLabel, QProgressDialog, QWidget

from engine.errors import MienError
from engine.progress import ProgressCallback

#: Room beside the title for the window manager's buttons and frame (pixels), so the title is never cut off.
TITLE_ROOM = 180
MIN_WIDTH = 460


class TaskCancelled(MienError):
    """Raised inside a job's progress callback once the user has cancelled."""


class _TaskWorker(QObject):
    """Runs the job in the task's thread and reports through queued signals."""

    progress = Signal(int, int, str)
    finished = Signal(object)
    failed = Signal(str)

    def __init__(self, job: Callable[[ProgressCallback], Any]) -> None:
        super().__init__()
        self.job = job
        self.cancel_requested = False

    def report(self, done: int, total: int, message: str = "") -> None:
        """The job's progress callback (worker thread)."""
        if self.cancel_requested:
            raise TaskCancelled("cancelled")
        self.progress.emit(int(done), int(total), str(message))

    @Slot()
    def run(self) -> None:
        try:
            result = self.job(self.report)
        except TaskCancelled:
            self.failed.emit("cancelled")
        except (MienError, OSError) as exc:
            self.failed.emit(str(exc))
        except Exception as exc:  # noqa: BLE001 - any engine failure is reported, never kills the thread silently
            self.failed.emit(f"{type(exc).__name__}: {exc}")
        else:
            self.finished.emit(result)


class TaskDialog(QProgressDialog):
    """A progress dialog running one job in a worker thread; ``ended(result, error)`` when it is over
    (``error`` is ``""`` on success, ``"cancelled"`` after Cancel, else the one-line reason).

    With ``keep_open`` the dialog stays up when the job ends, shows :meth:`outcome_text` in full and turns Cancel
    into Close (training: the outcome names files and carries warnings)."""

    ended = Signal(object, str)

    def __init__(self, title: str, job: Callable[[ProgressCallback], Any], parent: QWidget | None = None, *,
                 keep_open: bool = False) -> None:
        super().__init__(f"{title}…", "Cancel", 0, 0, parent)
        self.setWindowTitle(title)
        self.setWindowModality(Qt.WindowModality.WindowModal)
        self.setMinimumDuration(0)
        self.setAutoClose(False)
        self.setAutoReset(False)
        self._label = QLabel(f"{title}…", self)
        self._label.setWordWrap(True)
        self.setLabel(self._label)
        self.setMinimumWidth(max(MIN_WIDTH, self.fontMetrics().horizontalAdvance(title) + TITLE_ROOM))
        self.title = title
        self.keep_open = keep_open
        self.result: Any = None
        self.error: str | None = None  # None while running
        self._worker = _TaskWorker(job)
        self._thread = QThread(self)
        self._worker.moveToThread(self._thread)
        self._thread.started.connect(self._worker.run)
        for sig in (self._worker.finished, self._worker.failed):  # direct: ends the thread even if the GUI waits
            sig.connect(self._thread.quit, Qt.ConnectionType.DirectConnection)
        self._worker.progress.connect(self._progress)
        self._worker.finished.connect(self._finished)
        self._worker.failed.connect(self._failed)
        self.canceled.connect(self.cancel_task)

    def start(self) -> "TaskDialog":
        """Show the dialog and start the job."""
        self.show()
        self._thread.start()
        return self

    @property
    def cancel_requested(self) -> bool:
        """Whether Cancel was pressed (a job that completed before its next report still ends with its result)."""
        return self._worker.cancel_requested

    @property
    def running(self) -> bool:
        """Whether the job has not ended yet (its result not yet delivered)."""
        return self.error is None

    def cancel_task(self) -> None:
        """Stop the job at its next progress report (Close, once a kept-open dialog's job has ended)."""
        if not self.running:
            if self.keep_open:
                self.close()
            return
        self._worker.cancel_requested = True
        self.show()  # QProgressDialog hides on Cancel: keep saying what happens
        self.setLabelText(f"{self.title}: cancelling…")

    def wait_done(self, timeout_ms: int = 120_000) -> bool:
        """Process GUI events until the job has ended and its result was delivered (scripts, tests, screenshots);
        False on timeout."""
        from PySide6.QtCore import QElapsedTimer

        timer = QElapsedTimer()
        timer.start()
        while self.running:
            if timer.elapsed() > timeout_ms:
                return False
            self._thread.wait(20)
            QApplication.processEvents()
        return True

    def _progress(self, done: int, total: int, message: str) -> None:
        if not self.running or self._worker.cancel_requested:
            return
        self.setMaximum(max(total, 1))
        self.setValue(min(done, max(total, 1)))
        self.setLabelText(f"{self.title}: {message}" if message else f"{self.title}…")

    def _finished(self, result: Any) -> None:
        self.result, self.error = result, ""
        self._close()

    def _failed(self, message: str) -> None:
        self.error = message
        self._close()

    def outcome_text(self) -> str:
        """What a kept-open dialog shows once the job has ended ("; " separates lines)."""
        return f"{self.title}: {self.error}" if self.error else f"{self.title}: done"

    def labelText(self) -> str:  # noqa: N802 (Qt)
        """The text shown (the outcome, once a kept-open dialog's job has ended)."""
        return self._label.text().replace("\n", "; ")

    def _close(self) -> None:
        self._thread.wait(5000)
        if self.keep_open:
            self.setMaximum(1)
            self.setValue(1)
            self._label.setText(self.outcome_text().replace("; ", "\n"))
            self.setCancelButtonText("Close")
            self.show()  # QProgressDialog hides itself on Cancel: the outcome stays readable
            self.adjustSize()
        else:
            self.reset()
            self.hide()
        self.ended.emit(self.result, self.error)


def run_task(parent: QWidget, title: str, job: Callable[[ProgressCallback], Any],
             on_done: Callable[[Any], None] | None = None,
             on_error: Callable[[str], None] | None = None) -> TaskDialog:
    """Start ``job(progress)`` off the GUI thread under a progress dialog; ``on_done(result)`` or
    ``on_error(message)`` run on the GUI thread afterwards (a cancelled job calls ``on_error("cancelled")``)."""
    dialog = TaskDialog(title, job, parent)

    def ended(result: Any, error: str) -> None:
        if error:
            if on_error is not None:
                on_error(error)
        elif on_done is not None:
            on_done(result)

    dialog.ended.connect(ended)
    return dialog.start()
