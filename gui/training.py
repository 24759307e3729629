"""Training from the GUI: build the ASM and the expression model in a worker thread, with a cancellable dialog.

The engine calls report progress through ``callback(done, total, message)``; the worker's callback raises
:class:`Cancelled` once the user cancels, which stops the engine at its next report. Models are saved under
``<dataset>/models/`` and handed to the main window, which uses them at once.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QObject, Qt, QThread, Signal, Slot
from PySide6.QtWidgets import QLabel, QProgressDialog, QWidget

from engine.errors import MienError
from engine.imageio import read_image
from gui.workspace import MODELS_DIR

#: Fewer labelled photos than this and the trained ASM is saved and used, with a warning that it may fit worse
#: than the bundled one (trained on 870 HELEN faces): two photos of one person made auto-fit tilt every face.
FEW_ASM_PHOTOS = 20


class Cancelled(Exception):
    """Raised inside an engine progress callback to stop training."""


def model_paths(root: Path, scheme: str) -> dict[str, Path]:
    """Where training saves each model of a dataset."""
    return {"asm": root / MODELS_DIR / f"asm-{scheme}.npz", "expression": root / MODELS_DIR / f"expressions-{scheme}.npz"}


class TrainingWorker(QObject):
    """Runs the training jobs (call :meth:`run` in a worker thread)."""

    progress = Signal(int, int, str)
    finished = Signal(dict, list)  # models by kind, messages
    failed = Signal(str)
    cancelled = Signal()

    def __init__(self, root: Path, scheme: str, jobs: tuple[str, ...] = ("asm", "expression"),
                 options: dict[str, dict] | None = None) -> None:
        super().__init__()
        self.root, self.scheme, self.jobs = Path(root), scheme, jobs
        self.options = options or {}  # per job: keyword options of the engine's from_… constructor
        self._cancel = False
        self.n_asm_photos: int | None = None  # labelled photos the last ASM was trained on

    def cancel(self) -> None:
        """Ask the running job to stop at its next progress report."""
        self._cancel = True

    def _callback(self, stage: str):
        def cb(done: int, total: int, message: str = "") -> None:
            if self._cancel:
                raise Cancelled()
            self.progress.emit(int(done), int(total), f"{stage}: {message}")
        return cb

    @Slot()
    def run(self) -> None:
        """Train each job; emits ``finished`` with the models (and notes on skipped jobs), or ``failed``/``cancelled``."""
        from engine.dataset import Dataset

        models, notes = {}, []
        paths = model_paths(self.root, self.scheme)
        try:
            dataset = Dataset.open(self.root, self.scheme)
            for job in self.jobs:
                try:
                    model = self._train(job, dataset)
                except ImportError as exc:
                    notes.append(f"{job}: the engine cannot train it yet ({exc})")
                    continue
                except MienError as exc:
                    notes.append(f"{job}: {exc}")
                    continue
                model.save(paths[job])
                models[job] = model
                notes.append(f"{job}: saved {paths[job]}" + self._caution(job))
        except Cancelled:
            self.cancelled.emit()
            return
        except Exception as exc:  # noqa: BLE001 - report any engine failure instead of killing the thread
            self.failed.emit(f"{type(exc).__name__}: {exc}")
            return
        self.finished.emit(models, notes)

    def _caution(self, job: str) -> str:
        n = self.n_asm_photos
        if job != "asm" or n is None or n >= FEW_ASM_PHOTOS:
            return ""
        return (f" — trained on only {n} labelled photos: auto-fit in this dataset now uses it and may fit worse "
                f"than the bundled model until about {FEW_ASM_PHOTOS} faces are labelled (delete that file to go "
                "back to the bundled model)")

    def _train(self, job: str, dataset):
        if job == "asm":
            from engine.asm import ActiveShapeModel

            items = []
            for (person, expr), s in sorted(dataset.samples.items()):
                if s.image is not None and s.landmarks is not None:
                    items.append((read_image(s.image), dataset.load_shape(person, expr)[0]))
            self.n_asm_photos = len(items)
            if len(items) < 2:
                raise MienError(f"needs at least 2 labelled photos; the dataset has {len(items)}")
            return ActiveShapeModel.from_images(items, scheme=self.scheme, progress=self._callback("ASM"),
                                                 **self.options.get("asm", {}))
        if job == "expression":
            from engine.expression import ExpressionModel

            dataset.check_trainable()
            return ExpressionModel.from_dataset(dataset, progress=self._callback("expression model"),
                                                **self.options.get("expression", {}))
        raise ValueError(f"unknown training job {job!r}")


class TrainDialog(QProgressDialog):
    """A progress dialog that runs a :class:`TrainingWorker` in a QThread; Cancel stops it.

    ``ended(models, text)`` is emitted in the GUI thread when the worker is done, failed or cancelled.
    """

    ended = Signal(dict, str)

    def __init__(self, worker: TrainingWorker, parent: QWidget | None = None) -> None:
        super().__init__("Training models…", "Cancel", 0, 0, parent)
        self.setWindowTitle("Train models")
        self.setMinimumWidth(560)
        self._label = QLabel("Training models…", self)
        self._label.setWordWrap(True)  # the outcome names files and may carry warnings: it must not be cut off
        self._label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.setLabel(self._label)
        self.setMinimumDuration(0)
        self.setAutoClose(False)
        self.setAutoReset(False)
        self.worker = worker
        self.thread_ = QThread(self)
        worker.moveToThread(self.thread_)
        self.thread_.started.connect(worker.run)
        worker.progress.connect(self._progress)
        for sig in (worker.finished, worker.failed, worker.cancelled):  # direct: works while the GUI thread waits
            sig.connect(self.thread_.quit, Qt.ConnectionType.DirectConnection)
        worker.finished.connect(self._finished)  # bound methods of this GUI-thread object: queued, GUI thread
        worker.failed.connect(self._failed)
        worker.cancelled.connect(self._cancelled)
        self.canceled.connect(self._cancel)
        self.outcome: str = "running"
        self.models: dict = {}

    def start(self) -> None:
        """Start training in the worker thread."""
        self.thread_.start()

    def _progress(self, done: int, total: int, message: str) -> None:
        self.setMaximum(max(total, 1))
        self.setValue(min(done, max(total, 1)))
        self.setLabelText(message)

    def _finished(self, models: dict, notes: list) -> None:
        self.models = models
        self._end("; ".join(notes) or "nothing trained")

    def _failed(self, message: str) -> None:
        self._end(f"Training failed: {message}")

    def _cancelled(self) -> None:
        self._end("Training cancelled; models unchanged.")

    def _end(self, text: str) -> None:
        """Show the outcome in full (one line per job) and turn Cancel into Close."""
        self.outcome = text
        self.setMaximum(1)
        self.setValue(1)
        self.setLabelText(text.replace("; ", "\n"))
        self.setCancelButtonText("Close")
        self.adjustSize()
        self.ended.emit(self.models, text)

    def labelText(self) -> str:  # noqa: N802 (Qt)
        """The text shown (the outcome once training has ended)."""
        return self._label.text().replace("\n", "; ")

    def _cancel(self) -> None:
        if self.outcome != "running":  # Close
            self.close()
            return
        self.show()  # QProgressDialog hides itself on Cancel; keep showing what happens
        self.setLabelText("Cancelling at the next step…")
        self.worker.cancel()

    def wait(self, ms: int = 60_000) -> bool:
        """Block until the worker thread ends (tests, closing the window)."""
        return self.thread_.wait(ms)
