"""The main window: a tab per view (Dataset, Label, Inspector, Shape model, Synthesis; more with :meth:`add_view`).

It owns the open :class:`~gui.workspace.Workspace`, the QUndoStack (undo/redo across image switches), autosave
(every edit is journalled at once and saved a moment later; nothing asks "save?") and the models, and it wires the
views to each other through their typed attributes (``window.inspector``, ``window.synthesis`` …): the inspector
hands fits to the synthesis view and accepted fits to the dataset, every view follows the models the dataset
trains or loads unless the command line fixed them.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QUndoStack
from PySide6.QtWidgets import (QFileDialog, QLabel, QMainWindow, QMessageBox, QTabWidget, QToolBar,
                               QWidget)

from engine.constants import EXPRESSIONS
from engine.errors import MienError
from engine.files.imageio import read_image, to_bgr8
from gui.actions import ACTIONS, build_actions, menus
from gui.browser_view import DatasetBrowserView
from gui.dialogs import AddPhotoDialog, PersonDialog
from gui.document import OPEN, Diff
from gui.inspector_view import InspectorView
from gui.labelling_view import LabellingView
from gui.shape_explorer_view import ShapeExplorerView
from gui.synthesis_view import SynthesisView
from gui.training import FEW_ASM_PHOTOS, TrainDialog, Training, model_paths
from gui.undo import DiffCommand
from gui.workspace import MODELS_DIR, Workspace

AUTOSAVE_DELAY_MS = 300
TOOLBAR = ("new_dataset", "open_dataset_dialog", "add_person", "add_photo", "import_folder", "train_models", None, "undo", "redo")


class MainWindow(QMainWindow):
    """Mien's main window; views are tabs, added by name.

    ``models_changed(models)`` is emitted when models are trained here or loaded with a dataset (``models`` maps
    ``"asm"`` / ``"expression"`` to the engine objects), so other views can switch to them at once.
    """

    models_changed = Signal(dict)

    DATASET, LABEL, INSPECTOR, EXPLORER, SYNTHESIS = "Dataset", "Label", "Inspector", "Shape model", "Synthesis"

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Mien")
        self._tabs = QTabWidget(self)
        self._tabs.setDocumentMode(True)
        self.setCentralWidget(self._tabs)
        self._views: dict[str, QWidget] = {}
        self.workspace: Workspace | None = None
        self.models: dict[str, object] = {}  # "asm", "expression": models trained here, used at once
        self.fixed_models: dict[str, object] = {}  # models given on the command line: they win over the dataset's
        self.quiet = False  # True: errors go to the status bar only, never a message box (tests, scripting)
        self.undo_stack = QUndoStack(self)
        self._autosave = QTimer(self)
        self._autosave.setSingleShot(True)
        self._autosave.setInterval(AUTOSAVE_DELAY_MS)
        self._autosave.timeout.connect(self.flush)
        self._image_cache: tuple[Path, int, object] | None = None
        self._photo_dir = ""  # the folder the last photo was added from (Add photo… starts there)

        self.browser = DatasetBrowserView(self)
        self.browser.open_cell.connect(self._open_from_browser)
        self.browser.image_dropped.connect(lambda p, e, f: self.add_image(p, e, Path(f)))
        self.labelling = LabellingView(self, asm_provider=self.asm)
        self.labelling.message.connect(self.say)
        self.inspector = InspectorView(self)
        self.explorer = ShapeExplorerView(parent=self)
        self.synthesis = SynthesisView(self)
        from gui.file_dialogs import ExportFolders, install_column_fit

        install_column_fit()  # every Qt file dialog of the run fits its Size / Type / Date columns
        self.export_folders = ExportFolders()  # where the next export starts: the last one's folder
        self.synthesis.exports.folders = self.export_folders
        self.add_view(self.DATASET, self.browser)
        self.add_view(self.LABEL, self.labelling)
        self.add_view(self.INSPECTOR, self.inspector)
        self.add_view(self.EXPLORER, self.explorer)
        self.add_view(self.SYNTHESIS, self.synthesis)
        self._wire_views()

        self.actions_by_name = build_actions({"window": self, "label": self.labelling},
                                             tuple(s for s in ACTIONS if s.scope == "window"))
        self.actions_by_name.update(self.labelling.actions_by_name)
        self.undo_stack.canUndoChanged.connect(self.actions_by_name["undo"].setEnabled)
        self.undo_stack.canRedoChanged.connect(self.actions_by_name["redo"].setEnabled)
        self.actions_by_name["undo"].setEnabled(False)
        self.actions_by_name["redo"].setEnabled(False)
        for title, names in menus():
            menu = self.menuBar().addMenu(title)
            for n in names:
                menu.addAction(self.actions_by_name[n])
        bar = QToolBar("Main", self)
        bar.setObjectName("main_toolbar")
        bar.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
        for n in TOOLBAR:
            bar.addSeparator() if n is None else bar.addAction(self.actions_by_name[n])
        self.addToolBar(bar)
        self.saved_label = QLabel("No dataset open", self)
        self.statusBar().addPermanentWidget(self.saved_label)

    # -- views -------------------------------------------------------------------------------------------------
    def add_view(self, name: str, widget: QWidget) -> None:
        """Add ``widget`` as a view (a tab) called ``name``."""
        if name in self._views:
            raise ValueError(f"a view called {name!r} exists already")
        self._views[name] = widget
        self._tabs.addTab(widget, name)

    def view(self, name: str) -> QWidget:
        """The view called ``name``."""
        try:
            return self._views[name]
        except KeyError:
            raise KeyError(f"no view {name!r}; views: {', '.join(self._views)}") from None

    def view_names(self) -> list[str]:
        """Names of the views, in tab order."""
        return list(self._views)

    def show_view(self, name: str) -> None:
        """Bring the view called ``name`` to the front."""
        self._tabs.setCurrentWidget(self.view(name))

    def current_view_name(self) -> str:
        """Name of the view in front."""
        w = self._tabs.currentWidget()
        return next((n for n, v in self._views.items() if v is w), "")

    def prepare_screenshot(self) -> None:
        """Hook called just before ``--screenshot`` grabs the window (long jobs end, views fit their content)."""
        self.wait_for_tasks()
        self.browser.wait_for_faces()
        for w in self._views.values():
            hook = getattr(w, "prepare_screenshot", None)
            if callable(hook):
                hook()

    def say(self, text: str, ms: int = 8000) -> None:
        """Show a message in the status bar."""
        self.statusBar().showMessage(text, ms)

    def _error(self, title: str, exc: Exception) -> None:
        self.say(f"{title}: {exc}")
        if self.isVisible() and not self.quiet:
            QMessageBox.warning(self, title, str(exc))

    # -- dataset -------------------------------------------------------------------------------------------------
    def open_dataset(self, path: str | Path, *, create: bool = False) -> Workspace:
        """Open (or create) a dataset folder; a crashed session's journalled edits are restored first."""
        self.flush()
        ws = Workspace.open(Path(path), create=create)
        self.workspace = ws
        self.statusBar().clearMessage()  # messages about the previous dataset do not belong to this one
        self.inspector.start_dir = self.synthesis.start_dir = str(ws.root)
        self.undo_stack.clear()
        self.models = {}
        self.labelling.set_cell(None, None, None)
        self.browser.set_workspace(ws)
        self.setWindowTitle(f"Mien — {ws.root}")
        self._load_trained_models()
        self.saved_label.setText("All changes saved")
        if ws.recovered:
            self.say(f"Restored unsaved edits of {len(ws.recovered)} image(s) from the recovery journal.", 15000)
        if ws.problems:  # damaged records were set aside (the dataset opened without them): say which
            self.say(f"{len(ws.problems)} damaged record(s) quarantined: {ws.problems[0]}", 30000)
        ws.problem_listeners.append(lambda text: self.say(f"Damaged record set aside: {text}", 30000))  # later ones
        self.show_view(self.DATASET)
        return ws

    def _load_trained_models(self) -> None:
        ws = self.workspace
        for kind, path in model_paths(ws.root, ws.scheme.name).items():
            if not path.exists():
                continue
            try:
                if kind == "asm":
                    from engine.fitting.asm import ActiveShapeModel as cls
                else:
                    from engine.expressions.expression import ExpressionModel as cls
                self.models[kind] = cls.load(path)
            except (ImportError, MienError) as exc:
                self.say(f"{path.name}: not loaded ({exc})")
        if self.models:
            self.models_changed.emit(dict(self.models))

    def new_dataset(self) -> None:
        """Ask for a folder and create an empty dataset there."""
        from gui.file_dialogs import ask_new_folder

        path = ask_new_folder(self, "New dataset: type a new folder's name (or pick an empty folder)",
                              self._beside_dataset())
        if path:
            try:
                self.open_dataset(path, create=True)
            except MienError as exc:
                self._error("New dataset", exc)

    def open_dataset_dialog(self) -> None:
        """Ask for a dataset folder and open it."""
        path = QFileDialog.getExistingDirectory(self, "Open a dataset folder", self._beside_dataset())
        if path:
            try:
                self.open_dataset(Path(path))
            except MienError as exc:
                self._error("Open dataset", exc)

    def _need_workspace(self) -> Workspace | None:
        if self.workspace is None:
            self.say("Open or create a dataset first (File ▸ Open dataset…).")
        return self.workspace

    def add_person(self, name: str | None = None) -> str | None:
        """Add a person row (asks for the id when ``name`` is None)."""
        if (ws := self._need_workspace()) is None:
            return None
        if name is None:
            from gui.workspace import check_person_id

            dialog = PersonDialog(check_person_id, self)
            if not dialog.exec():
                return None
            name = dialog.value()
        try:
            name = ws.add_person(name)
        except MienError as exc:
            self._error("Add person", exc)
            return None
        self.browser.refresh()
        self.say(f"Added {name}: drop photos on its row, or Dataset ▸ Add photo…")
        return name

    def add_photo(self) -> None:
        """Ask for a photo and the cell it belongs to, and add it."""
        if (ws := self._need_workspace()) is None:
            return
        cell = self.browser.current_cell() or (None, None)
        dlg = AddPhotoDialog(ws.people(), *cell, parent=self, start_dir=self._photo_dir or self._beside_dataset())
        if dlg.exec():
            person, expression, path = dlg.values()
            if self.add_image(person, expression, path) is not None:
                self._photo_dir = str(path.parent)  # the next photo probably comes from the same folder

    def add_image(self, person: str, expression: str, path: Path) -> Path | None:
        """Copy a photo into a cell (drag-and-drop and the dialog end here)."""
        if (ws := self._need_workspace()) is None:
            return None
        try:
            target = ws.add_image(person, expression, path)
        except MienError as exc:
            self._error("Add photo", exc)
            return None
        self.browser.refresh()
        self.browser.select_cell(person, expression)
        self.say(f"Added {path.name} as {person}/{expression}.")
        return target

    def import_folder(self, folder: Path | None = None, *, wait: bool | None = None) -> int | None:
        """Import a folder of labels: CK+-style trees, <person>_<expression> files, 300-W NAME.jpg + NAME.pts,
        annotation files of any supported format (asks for it when None), off the GUI thread with progress.
        ``wait`` (default: when ``folder`` is given, as scripts and tests do) waits for the count."""
        if self._need_workspace() is None:
            return 0
        wait = folder is not None if wait is None else wait
        if folder is None:
            chosen = QFileDialog.getExistingDirectory(self, "Import labels from a folder", self._dataset_dir())
            if not chosen:
                return 0
            folder = Path(chosen)
        return self._import(folder, wait)

    def import_file(self, path: Path | None = None, *, wait: bool | None = None) -> int | None:
        """Import an annotation file (COCO keypoints, dlib imglab XML, labelme, LJSON, .pts, CSV); asks for it when
        None; off the GUI thread, waiting for the count as :meth:`import_folder` does."""
        if self._need_workspace() is None:
            return 0
        wait = path is not None if wait is None else wait
        if path is None:
            chosen, _ = QFileDialog.getOpenFileName(
                self, "Import an annotation file", self._dataset_dir(),
                "Annotations (*.json *.xml *.pts *.ljson *.csv);;COCO keypoints / labelme / LJSON (*.json *.ljson);;"
                "dlib imglab (*.xml);;iBUG (*.pts);;CSV (*.csv)")
            if not chosen:
                return 0
            path = Path(chosen)
        return self._import(path, wait)

    def _import(self, source: Path, wait: bool) -> int | None:
        ws = self.workspace
        self.flush()

        def done(cells: list) -> None:
            self.browser.refresh()
            skipped = ws.import_problems
            n = len(cells)
            self.say(f"Imported {n} labelled {'cell' if n == 1 else 'cells'} from {source} "
                     f"({ws.import_report.summary()})"
                     + (f"; skipped: {skipped[0]}" + (" …" if len(skipped) > 1 else "") if skipped else "."), 20000)
            if not cells and skipped:  # nothing came in: say why in a box, not only in the status bar
                self._error("Import", MienError(f"nothing imported from {source}: " + "; ".join(skipped[:3])
                                                + (" …" if len(skipped) > 3 else "")))

        def failed(message: str) -> None:
            self.browser.refresh()
            if message == "cancelled":  # the workspace took back everything the import had written
                self.say("Import cancelled: nothing was kept, the dataset is as it was before.", 20000)
            else:
                self._error("Import", MienError(f"{message} (nothing was kept, the dataset is as it was before)"))

        task = self._run("Importing labels", lambda progress: ws.import_folder(source, progress=progress), done,
                         failed)
        return self._outcome(task, len, wait)

    def export(self, fmt: str, folder: Path | None = None, *, wait: bool | None = None) -> int | None:
        """Export the labels as ``pts`` or ``ljson`` into a folder, or ``coco`` into one file (asks for the folder
        or the file when None), off the GUI thread with progress; says what was written and what was left out.
        ``wait`` (default: when ``folder`` is given) waits for the number of cells written."""
        from gui.workspace import EXPORT_FORMATS, write_export

        if (ws := self._need_workspace()) is None:
            return 0
        self.flush()
        what = EXPORT_FORMATS.get(fmt, fmt)
        wait = folder is not None if wait is None else wait
        if folder is None:
            start = self.export_folders.start(ws.root.parent)  # the last export's folder, else beside the dataset
            if fmt == "coco":
                chosen, _ = QFileDialog.getSaveFileName(self, "Export COCO keypoints to a file",
                                                        str(Path(start) / f"{ws.root.name}-keypoints.json"),
                                                        "COCO keypoints (*.json)")
                if chosen and not chosen.lower().endswith(".json"):
                    chosen += ".json"
            else:
                chosen = QFileDialog.getExistingDirectory(self, f"Export {what} into a folder", start)
            if not chosen:
                return 0
            folder = Path(chosen)
        items = ws.export_items()  # a snapshot, taken here: the thread only writes
        task = self._run(f"Exporting {what}",
                         lambda progress: write_export(items, folder, fmt, ws.scheme, ws.root, progress),
                         lambda report: (self.export_folders.used(folder), self.say(report.summary(), 20000)),
                         lambda message: self._failed("Export", message))
        return self._outcome(task, lambda report: report.n_written, wait)

    def build_demo(self, root: Path, *, wait: bool = False):
        """Fill the new folder ``root`` with the demo dataset off the GUI thread (with progress), then open it."""
        from gui.demo import build_demo

        self.browser.heading.setText(f"Building the demo dataset in {root}: twelve expressions synthesised from "
                                     "the Einstein sample…")
        task = self._run("Building the demo dataset", lambda progress: build_demo(root, progress),
                         lambda _ws: self.open_dataset(root), lambda message: self._failed("Demo", message))
        if wait:
            task.wait_done()
        return task

    # -- long jobs ------------------------------------------------------------------------------------------------
    def _run(self, title: str, job, on_done, on_error):
        """Run ``job(progress)`` off the GUI thread under a progress dialog (see gui.tasks)."""
        from gui.tasks import run_task

        self._tasks = [t for t in getattr(self, "_tasks", []) if t.running]
        task = run_task(self, title, job, on_done, on_error)
        self._tasks.append(task)
        return task

    def _outcome(self, task, value, wait: bool):
        """``value(result)`` of a finished task when ``wait`` (0 if it failed), else None (the task reports)."""
        if not wait:
            return None
        task.wait_done()
        return value(task.result) if task.error == "" else 0

    def wait_for_tasks(self, timeout_ms: int = 120_000) -> bool:
        """Process events until every long job has ended (scripts, tests, screenshots)."""
        return all(t.wait_done(timeout_ms) for t in list(getattr(self, "_tasks", [])))

    @property
    def busy(self) -> bool:
        """Whether a long job (import, export, demo) is running: autosave waits for it."""
        return any(t.running for t in getattr(self, "_tasks", []))

    def _failed(self, title: str, message: str) -> None:
        if message == "cancelled":
            self.say(f"{title} cancelled.")
        else:
            self._error(title, MienError(message))

    def _dataset_dir(self) -> str:
        """Where import and export dialogs start: the open dataset's folder (else the current one)."""
        return str(self.workspace.root) if self.workspace is not None else ""

    def _beside_dataset(self) -> str:
        """Where dataset dialogs start: the folder holding the open dataset (its siblings are other datasets)."""
        return str(self.workspace.root.parent) if self.workspace is not None else ""

    # -- labelling -----------------------------------------------------------------------------------------------
    def open_image(self, person: str, expression: str) -> bool:
        """Show a cell in the labelling view (its points are kept across switches); False if it has no photo."""
        if (ws := self._need_workspace()) is None:
            return False
        path = ws.image_path(person, expression)
        if path is None:
            self.say(f"{person}/{expression} has no photo yet: drop one on the cell or use Dataset ▸ Add photo…")
            return False
        try:
            image = self._read(path)
        except MienError as exc:
            self._error("Open photo", exc)
            return False
        key = (person, expression)
        try:
            doc = ws.document(person, expression)
        except MienError as exc:
            self._error("Open labels", exc)
            return False
        doc.recorder = lambda diff, k=key: self._record(k, diff)
        self.labelling.set_cell(key, doc, image)
        self.browser.select_cell(person, expression)
        self.show_view(self.LABEL)
        return True

    def _open_from_browser(self, person: str, expression: str) -> None:
        """A cell opened from the grid: if by the mouse, the rest of that double-click (whose second click may land
        on the photo now shown in its place) must not place a point."""
        at = self.browser.opened_at
        if self.open_image(person, expression) and at is not None:
            self.labelling.canvas.ignore_press_at(at)

    def _read(self, path: Path):
        stamp = path.stat().st_mtime_ns
        if self._image_cache is None or self._image_cache[:2] != (path, stamp):
            self._image_cache = (path, stamp, to_bgr8(read_image(path)))
        return self._image_cache[2]

    def _cells_with_photos(self) -> list[tuple[str, str]]:
        ws = self.workspace
        return [(p, e) for p in ws.people() for e in EXPRESSIONS if ws.image_path(p, e) is not None]

    def _step_image(self, step: int) -> None:
        if self._need_workspace() is None:
            return
        cells = self._cells_with_photos()
        if not cells:
            self.say("No photos in this dataset yet.")
            return
        cur = self.labelling.key
        k = cells.index(cur) + step if cur in cells else 0
        self.open_image(*cells[k % len(cells)])

    def next_image(self) -> None:
        """Label the next cell that has a photo."""
        self._step_image(1)

    def previous_image(self) -> None:
        """Label the previous cell that has a photo."""
        self._step_image(-1)

    def _record(self, key: tuple[str, str], diff: Diff) -> None:
        self.undo_stack.push(DiffCommand(key, diff, self._apply_diff))
        self._edited(key)

    def _apply_diff(self, key: tuple[str, str], diff: Diff, reverse: bool) -> None:
        if self.labelling.key != key and not self.open_image(*key):
            self.workspace.document(*key).apply(diff, reverse=reverse)  # photo gone: still keep the labels right
        else:
            self.labelling.doc.apply(diff, reverse=reverse)
        self._edited(key)

    def _edited(self, key: tuple[str, str]) -> None:
        self.workspace.record(*key)  # journalled and fsynced now; the files follow after AUTOSAVE_DELAY_MS
        self.saved_label.setText("Saving…")
        self._autosave.start()

    def flush(self) -> None:
        """Save every edited cell now (autosave calls this; it waits while an import writes to the dataset)."""
        self._autosave.stop()
        ws = self.workspace
        if ws is None:
            return
        if self.busy:
            self._autosave.start()
            return
        dirty = ws.dirty
        try:
            ws.flush()
        except (MienError, OSError) as exc:
            self.saved_label.setText("NOT SAVED (edits kept in the journal)")
            self._error("Autosave", exc)
            return
        for key in dirty:
            self.browser.refresh_key(*key)
        self.saved_label.setText("All changes saved")

    def undo(self) -> None:
        """Undo the last edit, switching to its image if needed."""
        self.undo_stack.undo()

    def redo(self) -> None:
        """Redo the last undone edit."""
        self.undo_stack.redo()

    # -- wiring between the views ---------------------------------------------------------------------------------
    def _wire_views(self) -> None:
        self.inspector.dataset_sink = self.accept_fit_into_dataset
        self.inspector.synthesiseRequested.connect(self._synthesise_fit)
        self.synthesis.asm_provider = self.asm  # photos without landmarks are fitted with the dataset's ASM
        self.explorer.set_model_loader(lambda: (self.inspector.asm.pdm, self.inspector.scheme,
                                                "The ASM's point distribution model: each slider moves one mode "
                                                "over ±3σ."))
        self.models_changed.connect(self._follow_models)

    def copy_expression(self) -> None:
        """Synthesis ▸ Copy expression from photo…: in the synthesis view, onto its photo."""
        self.show_view(self.SYNTHESIS)
        self.synthesis.copy_expression_dialog()

    def _synthesise_fit(self, image, shape, name: str) -> None:
        """The inspector's "Synthesise with this fit": the photo and its corrected shape in the synthesis view."""
        try:
            photo = self.inspector.photo
            self.synthesis.set_subject(image, shape, source="auto", name=name,  # its expression recognised
                                       folder=photo.parent if photo is not None else None)
        except MienError as exc:
            self.synthesis.status.setText(f"cannot synthesise on this fit: {exc}")
        self.show_view(self.SYNTHESIS)

    def use_fixed_models(self, **models) -> None:
        """Use these models (``asm=…``, ``expression=…``) in every view, whatever the dataset trains or loads."""
        self.fixed_models.update(models)
        if "asm" in models:
            self.inspector.set_asm(models["asm"])
        if "expression" in models:
            self.synthesis.set_model(models["expression"])

    def _follow_models(self, models: dict) -> None:
        """The dataset's models (loaded or trained here) replace the bundled ones, unless fixed."""
        asm = models.get("asm")
        if asm is not None and "asm" not in self.fixed_models and asm is not self.inspector._asm:
            self.inspector.set_asm(asm)
            self.explorer.set_model(asm.pdm, self.inspector.scheme,
                                    title="The dataset's ASM (trained here): each slider moves one mode over ±3σ.")
        model = models.get("expression")
        if model is not None and "expression" not in self.fixed_models and model is not self.synthesis.state.model:
            try:
                self.synthesis.set_model(model)
            except MienError as exc:
                self.synthesis.status.setText(f"the dataset's expression model does not fit this photo: {exc}")

    def accept_fit_into_dataset(self, photo: Path, shape) -> tuple[str, object] | None:
        """Put an accepted fit into the open dataset's cell showing ``photo`` (None if it is not one): its open
        points are filled and confirmed as undoable edits, the points already placed are kept. Returns what to say
        and the cell's labelling now. Writing the ``.pts`` behind the workspace's back was lost at the cell's next
        autosave."""
        import numpy as np

        ws = self.workspace
        if ws is None:
            return None
        photo = Path(photo).resolve()
        cell = next(((p, e) for p in ws.people() for e in EXPRESSIONS
                     if (ip := ws.image_path(p, e)) is not None and ip.resolve() == photo), None)
        if cell is None:
            return None
        back = self.current_view_name()
        if not self.open_image(*cell):
            return None
        doc = self.labelling.doc
        open_points = [i for i, st in enumerate(doc.states) if st in OPEN]
        doc.suggest(shape, "inspector fit")
        doc.accept(open_points)
        self.show_view(back)
        kept = doc.n_points - len(open_points)
        note = (f"accepted into {cell[0]}/{cell[1]}: {len(open_points)} points from the fit"
                + (f", {kept} placed by hand kept" if kept else "") + " (Ctrl+Z undoes)")
        return note, np.array(doc.points)

    # -- models --------------------------------------------------------------------------------------------------
    def asm(self):
        """The ASM for auto-fit: given on the command line, else trained here, else the bundled default; raises
        MienError when there is none."""
        if "asm" in self.fixed_models:
            return self.fixed_models["asm"]
        if "asm" in self.models:
            return self.models["asm"]
        try:
            from engine.fitting.asm import load_default_asm
        except ImportError:
            raise MienError("no ASM model (the engine has no ASM yet)") from None
        try:
            return load_default_asm()
        except MienError as exc:
            raise MienError(f"no ASM model ({exc}); train one with Dataset ▸ Train models…") from None

    def train_models_dialog(self) -> TrainDialog | None:
        """Dataset ▸ Train models…: both models, but with fewer than FEW_ASM_PHOTOS labelled photos the user is
        asked first whether such an ASM should replace the bundled one for auto-fit (or be skipped)."""
        if (ws := self._need_workspace()) is None:
            return None
        jobs = ("asm", "expression")
        n = ws.photos_with_landmarks()
        if n < FEW_ASM_PHOTOS:
            choice = self._ask_few_photos(n)
            if choice is None:
                return None
            jobs = jobs if choice else ("expression",)
        return self.train_models(jobs)

    def train_models(self, jobs: tuple[str, ...] = ("asm", "expression"),
                     options: dict[str, dict] | None = None) -> TrainDialog | None:
        """Train the models from this dataset in a worker thread with a cancellable progress dialog
        (``options``: per job, keyword options of the engine constructors)."""
        if (ws := self._need_workspace()) is None:
            return None
        self.flush()
        dlg = TrainDialog(Training(ws.root, ws.scheme.name, jobs, options), self)
        dlg.trained.connect(self._trained)
        self._training = dlg
        return dlg.start()

    def _ask_few_photos(self, n: int) -> bool | None:
        """Train an ASM from only ``n`` labelled photos? True: train and use it; False: skip the ASM; None: cancel."""
        photos = "1 photo with landmarks" if n == 1 else f"{n} photos with landmarks"
        box = QMessageBox(QMessageBox.Icon.Question, "Train models",
                          f"This dataset has only {photos}. An active shape model trained on them will likely fit "
                          f"worse than the bundled one (trained on 870 faces), and auto-fit in this dataset would use "
                          f"it from now on.\n\nTrain it anyway, or train only the expression model and keep the "
                          f"bundled ASM?", parent=self)
        use = box.addButton("Train the ASM and use it", QMessageBox.ButtonRole.AcceptRole)
        skip = box.addButton("Skip the ASM", QMessageBox.ButtonRole.AcceptRole)
        box.addButton(QMessageBox.StandardButton.Cancel)
        box.setDefaultButton(skip)
        box.exec()
        return True if box.clickedButton() is use else False if box.clickedButton() is skip else None

    def _trained(self, models: dict, text: str) -> None:
        self.models.update(models)
        names = {"asm": "the ASM", "expression": "the expression model"}
        done = " and ".join(names[k] for k in models if k in names)
        # The full outcome (paths, warnings, why a job was skipped) stays in the training dialog; the status bar
        # has a line that fits.
        self.say((f"Trained {done}, saved in the dataset's {MODELS_DIR}/ folder" if done else "Nothing trained")
                 + " — details in the training dialog.", 0)
        if models:
            self.models_changed.emit(dict(self.models))

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt)
        training = getattr(self, "_training", None)
        for task in [*getattr(self, "_tasks", []), *([training] if training is not None else [])]:
            if task.running:  # an import, export or training still working: stop it at its next step
                task.cancel_task()
                task.wait_done(10_000)
        self.flush()
        for view in (self.browser, self.labelling, self.inspector, self.synthesis):
            view.shutdown()  # their background threads stop
        super().closeEvent(event)
