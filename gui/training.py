"""Training from the GUI: build the ASM and the expression model off the GUI thread, with a cancellable dialog.

The jobs run as a :class:`~gui.tasks.TaskDialog` job (one worker thread and progress dialog for every long job of
the GUI): the engine reports progress through ``callback(done, total, message)``, which raises
:class:`~gui.tasks.TaskCancelled` once the user cancels and so stops the engine at its next report. Models are
saved under ``<dataset>/models/`` and handed to the main window, which uses them at once.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QWidget

from engine.errors import MienError
from engine.files.imageio import read_image
from engine.progress import ProgressCallback
from gui.tasks import TaskCancelled, TaskDialog
from gui.workspace import MODELS_DIR
from engine.fitting.asm_training import MIN_CV_FACES

#: Fewer labelled photos than this and the trained ASM is saved and used, with a warning that it may fit worse
#: than the bundled one (trained on 870 HELEN faces): two photos of one person made auto-fit tilt every face.
FEW_ASM_PHOTOS = 20


def model_paths(root: Path, scheme: str) -> dict[str, Path]:
    """Where training saves each model of a dataset."""
    return {"asm": root / MODELS_DIR / f"asm-{scheme}.npz", "expression": root / MODELS_DIR / f"expressions-{scheme}.npz"}


class Training:
    """The training jobs of one dataset, run as a :class:`~gui.tasks.TaskDialog` job: :meth:`run` off the GUI thread."""

    def __init__(self, root: Path, scheme: str, jobs: tuple[str, ...] = ("asm", "expression"),
                 options: dict[str, dict] | None = None) -> None:
        self.root, self.scheme, self.jobs = Path(root), scheme, jobs
        self.options = options or {}  # per job: keyword options of the engine's from_… constructor
        self.n_asm_photos: int | None = None  # labelled photos the last ASM was trained on

    def run(self, progress: ProgressCallback) -> tuple[dict, list[str]]:
        """Train and save each job; the models by kind and a note per job (saved where, or why it was skipped).
        ``progress`` raises :class:`~gui.tasks.TaskCancelled` once the user cancels, which stops the engine at its
        next report."""
        from engine.shapes.dataset import Dataset

        models, notes = {}, []
        paths = model_paths(self.root, self.scheme)
        dataset = Dataset.open(self.root, self.scheme)
        for job in self.jobs:
            def stage(done: int, total: int, message: str = "", _job=job) -> None:
                progress(done, total, f"{'ASM' if _job == 'asm' else 'expression model'}: {message}")
            try:
                model = self._train(job, dataset, stage)
            except TaskCancelled:
                raise
            except ImportError as exc:
                notes.append(f"{job}: the engine cannot train it yet ({exc})")
                continue
            except MienError as exc:
                notes.append(f"{job}: {exc}")
                continue
            model.save(paths[job])
            models[job] = model
            notes.append(f"{job}: saved {paths[job]}" + self._confidence(job, model) + self._caution(job))
        return models, notes

    @staticmethod
    def _confidence(job: str, model) -> str:
        """For an ASM, what its fit confidence rests on (or that it has none, and why)."""
        if job != "asm":
            return ""
        conf = getattr(model, "confidence", None)
        if conf is None:
            return f" — no fit confidence (it learns one from {MIN_CV_FACES} labelled faces on)"
        return f" — fit confidence {conf.support.describe()}" if conf.support is not None else ""

    def _caution(self, job: str) -> str:
        n = self.n_asm_photos
        if job != "asm" or n is None or n >= FEW_ASM_PHOTOS:
            return ""
        return (f" — trained on only {n} photos with landmarks: auto-fit in this dataset now uses it and may fit "
                f"worse than the bundled model until about {FEW_ASM_PHOTOS} faces are labelled (delete that file to "
                "go back to the bundled model)")

    def _train(self, job: str, dataset, progress: ProgressCallback):
        if job == "asm":
            from engine.fitting.asm_training import train_asm

            items = []
            for (person, expr), s in sorted(dataset.samples.items()):
                if s.image is not None and s.landmarks is not None:
                    items.append((read_image(s.image), dataset.load_shape(person, expr)[0]))
            self.n_asm_photos = len(items)
            if len(items) < 2:
                raise MienError(f"needs at least 2 labelled photos; the dataset has {len(items)}")
            return train_asm(items, scheme=self.scheme, progress=progress, **self.options.get("asm", {}))
        if job == "expression":
            from engine.expressions.expression import ExpressionModel

            dataset.check_trainable()
            return ExpressionModel.from_dataset(dataset, progress=progress,
                                                **self.options.get("expression", {}))
        raise ValueError(f"unknown training job {job!r}")


class TrainDialog(TaskDialog):
    """The training dialog: a :class:`~gui.tasks.TaskDialog` that stays open with the outcome, one line per job.

    ``trained(models, text)`` is emitted in the GUI thread when training is done, failed or cancelled.
    """

    trained = Signal(dict, str)

    def __init__(self, training: Training, parent: QWidget | None = None) -> None:
        super().__init__("Train models", training.run, parent, keep_open=True)
        self._label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.setMinimumWidth(560)
        self.training = training
        self.ended.connect(self._ended)

    @property
    def models(self) -> dict:
        """The models trained and saved, by kind (empty while running, after a failure or a cancel)."""
        return dict(self.result[0]) if self.result and not self.error else {}

    @property
    def outcome(self) -> str:
        """``"running"``, then what :meth:`outcome_text` shows."""
        return "running" if self.running else self.outcome_text()

    def outcome_text(self) -> str:
        """One note per job; or why training failed; or that it was cancelled."""
        if self.error == "cancelled":
            return "Training cancelled; models unchanged."
        if self.error:
            return f"Training failed: {self.error}"
        return "; ".join(self.result[1]) or "nothing trained"

    def _ended(self, result, error: str) -> None:
        self.trained.emit(self.models, self.outcome)
