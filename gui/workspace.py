"""A dataset folder opened for labelling: documents per cell, autosave, recovery journal, import/export — no Qt.

Files (all written atomically, temp + fsync + rename, by the engine):
- ``<person>/<expression>.pts`` (or the cell's existing landmark file): written whenever every point of the cell
  has a position, so the engine's :class:`~engine.shapes.dataset.Dataset` and training see only complete shapes; while a
  cell is incomplete it is moved to ``.mien/previous/<person>/`` (the sidecar holds the work in progress).
- ``.mien/labels/<person>/<expression>.json``: the full labelling state (positions with null, per-point states).
- ``.mien/journal.jsonl``: one line per edit, appended and fsynced at once; the sidecars are written shortly after
  (debounced by the GUI) and the journal is then emptied. On open, a non-empty journal (a crash) is replayed.
- ``.mien/quarantine/``: records that could not be used (a journal line naming a path outside the dataset or
  malformed, a damaged sidecar, a journal that is not a file) are moved here, listed in :attr:`Workspace.problems`,
  and the dataset opens with everything else. Every path built from data stays inside the dataset folder (the rule
  of ``dataset.json``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np

from engine.files.atomic import atomic_write_bytes, atomic_write_text, atomic_write_with, transaction
from engine.constants import DEFAULT_SCHEME, EXPRESSIONS
from engine.shapes.dataset import DATASET_FILE, IMAGE_EXTENSIONS, Dataset, Sample
from engine.errors import DatasetError, MienError
from engine.files.fileio import file_kind, is_inside, read_bytes, read_text
from engine.progress import ProgressCallback
from engine.shapes.scheme import LandmarkScheme, load_scheme
from engine.shapes.shapes_io import load_shape, write_landmarks
from gui.document import LandmarkDocument, PointState

STATE_DIR = ".mien"
#: Where Train models saves the dataset's models; not a person (no person may be called so).
MODELS_DIR = "models"
JOURNAL = "journal.jsonl"
FACES = "faces.json"
QUARANTINE = "quarantine"
#: Largest journal and sidecar read back (a journal line is a few kB; a session of edits, a few MB).
MAX_JOURNAL_BYTES = 256 << 20
MAX_SIDECAR_BYTES = 16 << 20
_PERSON_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

Key = tuple[str, str]


class CellState(Enum):
    """What the browser shows for one person × expression cell."""

    NO_IMAGE = "no image"
    UNLABELLED = "unlabelled"
    PARTIAL = "partly labelled"
    UNCONFIRMED = "derived points unconfirmed"
    LABELLED = "labelled"


@dataclass(frozen=True)
class CellStatus:
    """State of one cell, with how many points are settled out of the scheme's."""

    state: CellState
    n_done: int
    n_points: int
    has_image: bool
    n_suggested: int = 0
    box: tuple[float, float, float, float] | None = None  # (x, y, w, h) around the positioned points
    n_skipped: int = 0  # points skipped: no position, so the cell is incomplete


def _union(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> tuple[float, ...]:
    """The box ``(x, y, w, h)`` around two boxes."""
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return x0, y0, x1 - x0, y1 - y0


def check_person_id(name: str) -> str:
    """Validate a person id (letters, digits, ``_.-``; used as a folder name)."""
    name = name.strip()
    if not _PERSON_RE.match(name):
        raise DatasetError(f"person id {name!r}: use 1–64 letters, digits, '_', '.' or '-', starting with a letter or digit")
    if name == MODELS_DIR:
        raise DatasetError(f"person id {name!r} is taken: the {MODELS_DIR}/ folder holds the dataset's trained models")
    return name


class Workspace:
    """A dataset folder being labelled."""

    def __init__(self, root: Path, scheme: LandmarkScheme) -> None:
        self.root = Path(root)
        self.scheme = scheme
        self._docs: dict[Key, LandmarkDocument] = {}
        self._dirty: set[Key] = set()
        self._status_cache: dict[Key, tuple[tuple, CellStatus]] = {}
        self.import_problems: list[str] = []  # files the last import skipped, and why
        self.recovered: list[Key] = []
        self._faces: dict | None = None  # person/expression -> detector box of the photo (.mien/faces.json)
        self.faces_to_find: set[Key] = set()  # cells whose status wants a face box not found yet
        self.problems: list[str] = []  # records quarantined since opening, and why
        #: Called with each problem found after opening (a damaged sidecar met when its cell first loads).
        self.problem_listeners: list[Callable[[str], None]] = []
        self.dataset = Dataset.open(self.root, scheme)

    # -- opening -------------------------------------------------------------------------------------------------
    @classmethod
    def open(cls, root: str | Path, *, create: bool = False, scheme: str | None = None) -> "Workspace":
        """Open a dataset folder (``create`` makes an empty one) and replay the journal of a crashed session."""
        root = Path(root)
        if not root.exists():
            if not create:
                raise DatasetError(f"{root}: no such dataset folder")
            root.mkdir(parents=True)
            atomic_write_text(root / DATASET_FILE, json.dumps(
                {"format": "mien-dataset", "name": root.name, "scheme": scheme or DEFAULT_SCHEME}, indent=1) + "\n")
        if not root.is_dir():
            raise DatasetError(f"{root}: not a folder")
        meta_scheme = scheme
        if meta_scheme is None and (root / DATASET_FILE).exists():
            meta_scheme = Dataset.open(root).scheme.name
        ws = cls(root, load_scheme(meta_scheme or DEFAULT_SCHEME))
        ws._check_state_dir()
        ws.recover()
        return ws

    def refresh(self) -> None:
        """Rescan the folder (after files were added)."""
        self.dataset = Dataset.open(self.root, self.scheme)

    # -- cells ---------------------------------------------------------------------------------------------------
    def people(self) -> list[str]:
        """Person folders, including people without any files yet."""
        dirs = {p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".") and p.name != MODELS_DIR}
        return sorted((dirs | set(self.dataset.people)) - {MODELS_DIR})

    def image_path(self, person: str, expression: str) -> Path | None:
        """The cell's photo, if any."""
        s = self.dataset.samples.get((person, expression))
        return None if s is None else s.image

    def landmark_path(self, person: str, expression: str) -> Path | None:
        """The cell's landmark file, if any."""
        s = self.dataset.samples.get((person, expression))
        return None if s is None else s.landmarks

    def sidecar_path(self, person: str, expression: str) -> Path:
        """Where the cell's full labelling state is kept (refused if it would leave the dataset folder)."""
        return self._contained(self.root / STATE_DIR / "labels" / person / f"{expression}.json")

    @property
    def journal_path(self) -> Path:
        """The recovery journal."""
        return self._contained(self.root / STATE_DIR / JOURNAL)

    def _contained(self, path: Path) -> Path:
        """``path`` if it (links followed) lies inside the dataset folder, else :class:`DatasetError`."""
        if not is_inside(self.root, path.absolute()):
            raise DatasetError(f"{path}: leads outside the dataset folder {self.root} (refused)")
        return path

    # -- quarantine ----------------------------------------------------------------------------------------------
    def _quarantine_path(self, name: str) -> Path:
        folder = self.root / STATE_DIR / QUARANTINE
        folder.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        for k in range(1000):
            path = folder / f"{name}.{stamp}{'' if not k else f'-{k}'}"
            if not os.path.lexists(path):
                return self._contained(path)
        raise DatasetError(f"{folder}: too many quarantined files named {name}")

    def _problem(self, text: str) -> None:
        """Record a problem and tell the listeners."""
        self.problems.append(text)
        for listener in list(self.problem_listeners):
            listener(text)

    def _quarantine(self, path: Path, name: str, why: str) -> None:
        """Move ``path`` (a file, folder, FIFO or link) into the quarantine and say so in :attr:`problems`."""
        try:
            target = self._quarantine_path(name)
            os.replace(path, target)
            self._problem(f"{path}: {why}; moved to {target} (quarantined)")
        except (OSError, MienError) as exc:
            self._problem(f"{path}: {why}; could not be quarantined ({exc}): move it away by hand")

    def _check_state_dir(self) -> None:
        """A ``.mien`` that is a link out of the dataset (or not a folder) is moved aside for a fresh one: the
        journal and sidecars are never written outside the dataset."""
        state = self.root / STATE_DIR
        if not os.path.lexists(state):
            return
        inside = is_inside(self.root, state.absolute())
        if inside and state.is_dir() and not state.is_symlink():
            return
        why = "leads outside the dataset folder" if not inside else f"is {file_kind(os.lstat(state).st_mode)}"
        aside = self.root / f"{STATE_DIR}.quarantined-{time.strftime('%Y%m%d-%H%M%S')}"
        try:
            os.replace(state, aside)
        except OSError as exc:
            raise DatasetError(f"{state}: {why}, and cannot be moved aside ({exc.strerror or exc})") from None
        self._problem(f"{state}: {why}; moved to {aside} (quarantined), a fresh {STATE_DIR} is used")

    def document(self, person: str, expression: str) -> LandmarkDocument:
        """The cell's labelling document (loaded once, then kept: switching cells never drops points)."""
        key = (person, expression)
        if key not in self._docs:
            self._docs[key] = self._load(person, expression)
        return self._docs[key]

    def loaded(self, person: str, expression: str) -> LandmarkDocument | None:
        """The cell's document if it is loaded already."""
        return self._docs.get((person, expression))

    def _load(self, person: str, expression: str) -> LandmarkDocument:
        side = self.sidecar_path(person, expression)
        marks = self.landmark_path(person, expression)
        if os.path.lexists(side) and (marks is None or side.stat().st_mtime_ns >= marks.stat().st_mtime_ns):
            try:
                text = read_text(side, max_bytes=MAX_SIDECAR_BYTES, what="labels", error=DatasetError)
                return LandmarkDocument.from_dict(self.scheme, json.loads(text))
            except (MienError, ValueError, RecursionError) as exc:
                source = f"the cell opens from {marks.name}" if marks is not None else "the cell opens empty"
                self._quarantine(side, f"labels-{person}-{expression}.json", f"unreadable labels ({exc}); {source}")
        if marks is not None:
            shape, derived = load_shape(marks, self.scheme, allow_missing=True)
            states = [PointState.MISSING if not np.isfinite(p).all() else
                      PointState.SUGGESTED if d else PointState.PLACED for p, d in zip(shape, derived)]
            return LandmarkDocument(self.scheme, shape, states)
        return LandmarkDocument(self.scheme)

    def status(self, person: str, expression: str) -> CellStatus:
        """Cell state for the browser (reads the sidecar or landmark file; loaded documents win)."""
        doc = self._docs.get((person, expression))
        if doc is not None:
            return self._status(person, expression, doc)
        stamp = self._stamp(person, expression)
        cached = self._status_cache.get((person, expression))
        if cached is not None and cached[0] == stamp:
            return cached[1]
        if stamp[1] is not None or stamp[2] is not None:
            try:
                doc = self._load(person, expression)
            except MienError:
                doc = None
        status = self._status(person, expression, doc)
        self._status_cache[(person, expression)] = (stamp, status)
        return status

    def _stamp(self, person: str, expression: str) -> tuple:
        """What a cell's status depends on: its files and their modification times."""
        def mtime(p: Path | None) -> int | None:
            try:
                return None if p is None else p.stat().st_mtime_ns
            except FileNotFoundError:
                return None
        image, marks = self.image_path(person, expression), self.landmark_path(person, expression)
        return (image, mtime(self.sidecar_path(person, expression)), marks and (marks, mtime(marks)))

    def _status(self, person: str, expression: str, doc: LandmarkDocument | None) -> CellStatus:
        n = self.scheme.n_points
        has_image = self.image_path(person, expression) is not None
        if doc is None or doc.count(PointState.MISSING) == n and not doc.has_unconfirmed:
            state = CellState.UNLABELLED if has_image else CellState.NO_IMAGE
            return CellStatus(state, 0, n, has_image)
        if doc.count(PointState.MISSING, PointState.SKIPPED):  # a skipped point has no position: incomplete
            state = CellState.PARTIAL
        elif doc.has_unconfirmed:
            state = CellState.UNCONFIRMED
        else:
            state = CellState.LABELLED
        pts = np.array(doc.points)
        pts = pts[np.isfinite(pts).all(axis=1)]
        box = None
        if len(pts) >= 2:
            (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
            box = (float(x0), float(y0), float(x1 - x0), float(y1 - y0))
        if len(pts) < n / 2 and has_image:  # a few points span a sliver of the face: take the detector's face too
            face = self.face_box(person, expression, detect=False)
            if face is not None:
                box = face if box is None else _union(box, face)
        return CellStatus(state, doc.n_done, n, has_image, doc.count(PointState.SUGGESTED), box,
                          doc.count(PointState.SKIPPED))

    def face_box(self, person: str, expression: str, *, detect: bool = True) -> tuple[float, float, float, float] | None:
        """The face detector's box ``(x, y, w, h)`` on the cell's photo (None: no photo, or no face found), cached
        per photo and modification time in ``.mien/faces.json``: one detection per photo, once. With ``detect``
        False only the cache is read, and a cell still to detect is added to :attr:`faces_to_find` (the browser
        finds them off the GUI thread: a detection takes 0.4 s and more)."""
        image = self.image_path(person, expression)
        try:
            stamp = None if image is None else image.stat().st_mtime_ns
        except OSError:
            stamp = None
        if stamp is None:
            return None
        key, cache = f"{person}/{expression}", self._face_cache()
        hit = cache.get(key)
        if isinstance(hit, dict) and hit.get("name") == image.name and hit.get("stamp") == stamp:
            box = hit.get("box")
            if box is None:
                return None
            if isinstance(box, list) and len(box) == 4 and all(isinstance(v, (int, float)) for v in box) \
                    and np.isfinite(box).all():
                return tuple(float(v) for v in box)
        if not detect:
            self.faces_to_find.add((person, expression))
            return None
        from engine.fitting.detect import detect_face
        from engine.files.imageio import read_image

        try:
            found = detect_face(read_image(image))
        except MienError:
            found = None
        box = None if found is None else [float(v) for v in found.box]
        cache[key] = {"name": image.name, "stamp": stamp, "box": box}
        self._status_cache.pop((person, expression), None)  # its box changes
        self.faces_to_find.discard((person, expression))
        try:
            atomic_write_text(self.root / STATE_DIR / FACES, json.dumps(cache) + "\n")
        except OSError:
            pass  # a read-only dataset: the box is still used, and found again next time
        return None if box is None else tuple(box)

    def _face_cache(self) -> dict:
        if self._faces is None:
            try:  # a cache: anything wrong with it (not a regular file, huge, not JSON) and it is rebuilt
                data = json.loads(read_text(self.root / STATE_DIR / FACES, max_bytes=MAX_SIDECAR_BYTES,
                                            what="face cache"))
            except (OSError, ValueError, MienError):
                data = {}
            self._faces = data if isinstance(data, dict) else {}
        return self._faces

    # -- autosave ------------------------------------------------------------------------------------------------
    def record(self, person: str, expression: str) -> None:
        """Journal the cell's current state at once (fsynced) and mark it for saving by :meth:`flush`."""
        doc = self.document(person, expression)
        line = json.dumps({"person": person, "expression": expression, "labels": doc.to_dict()}) + "\n"
        self.journal_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.journal_path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        self._dirty.add((person, expression))

    @property
    def dirty(self) -> set[Key]:
        """Cells edited since the last flush."""
        return set(self._dirty)

    def flush(self) -> None:
        """Save every edited cell (sidecar + landmark file), then empty the journal."""
        for key in sorted(self._dirty):
            self.save(*key)
        self._dirty.clear()
        if self.journal_path.exists() and self.journal_path.stat().st_size:
            atomic_write_text(self.journal_path, "")

    def save(self, person: str, expression: str, doc: LandmarkDocument | None = None) -> None:
        """Write one cell: the sidecar always, the dataset landmark file iff every point has a position."""
        doc = doc or self.document(person, expression)
        atomic_write_text(self.sidecar_path(person, expression), json.dumps(doc.to_dict()) + "\n")
        marks = self.landmark_path(person, expression)
        if doc.is_complete:
            marks = marks or (self.root / person / f"{expression}.pts")
            write_landmarks(marks, np.array(doc.points), self.scheme)
        elif marks is not None:
            if marks.exists():
                backup = self.root / STATE_DIR / "previous" / person / marks.name
                backup.parent.mkdir(parents=True, exist_ok=True)
                os.replace(marks, backup)  # kept, out of the dataset's sight while the cell is incomplete
            marks = None
        self._set_sample(person, expression, marks, self.image_path(person, expression))

    def _set_sample(self, person: str, expression: str, marks: Path | None, image: Path | None) -> None:
        """Update one cell of the scanned dataset (cheaper than rescanning the folder after every save)."""
        if marks is None and image is None:
            self.dataset.samples.pop((person, expression), None)
        else:
            self.dataset.samples[(person, expression)] = Sample(person, expression, marks, image)

    def recover(self) -> list[Key]:
        """Replay the journal left by a session that did not flush (a crash): the last state per cell wins.

        Lines that cannot be used (torn by the crash, malformed, naming a cell outside the dataset) are moved to
        the quarantine and listed in :attr:`problems`; a journal that is not a regular file is moved there whole.
        """
        path = self.journal_path
        try:
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            return []
        if not stat.S_ISREG(mode):
            self._quarantine(path, JOURNAL, f"is {file_kind(mode)}, not a journal")
            return []
        try:
            data = read_bytes(path, max_bytes=MAX_JOURNAL_BYTES, what="journal", error=DatasetError)
        except DatasetError as exc:
            self._quarantine(path, JOURNAL, str(exc).removeprefix(f"{path}: "))
            return []
        if not data:
            return []
        last: dict[Key, LandmarkDocument] = {}
        bad: list[bytes] = []
        reasons: list[str] = []
        for k, raw in enumerate(data.split(b"\n"), 1):
            if not raw.strip():
                continue
            try:
                key, doc = self._journal_record(raw)
            except ValueError as exc:
                bad.append(raw)
                reasons.append(f"journal line {k}: {exc}")
                continue
            last[key] = doc
        if bad:
            try:
                target = self._quarantine_path(JOURNAL)
                atomic_write_bytes(target, b"\n".join(bad) + b"\n")
                where = f"quarantined in {target}"
            except (OSError, MienError) as exc:
                where = f"not quarantined ({exc}); dropped"
            for r in reasons:
                self._problem(f"{path}: {r}; {where}")
        kept = []
        for (person, expression), doc in last.items():
            try:
                self.save(person, expression, doc)
            except MienError as exc:  # e.g. a read-only landmark file: the edit stays in the journal
                self._problem(f"{path}: {person}/{expression} not restored ({exc}); kept in the journal")
                kept.append(json.dumps({"person": person, "expression": expression, "labels": doc.to_dict()}))
                continue
            self._docs.pop((person, expression), None)
        atomic_write_text(path, "".join(line + "\n" for line in kept))
        self.recovered = sorted(set(last) - {(json.loads(k)["person"], json.loads(k)["expression"]) for k in kept})
        return self.recovered

    def _journal_record(self, raw: bytes) -> tuple[Key, LandmarkDocument]:
        """One journal line checked as strictly as the files it would write: ValueError saying what is wrong."""
        try:
            entry = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise ValueError("not UTF-8 text") from None
        except (ValueError, RecursionError):
            raise ValueError("not a JSON record (torn by a crash?)") from None
        if not isinstance(entry, dict) or not isinstance(entry.get("labels"), dict):
            raise ValueError("not a journal record (person, expression, labels)")
        person, expression = entry.get("person"), entry.get("expression")
        if not isinstance(person, str) or not _PERSON_RE.match(person):
            raise ValueError(f"person {person!r} is not a person id (a folder name inside the dataset)")
        if expression not in EXPRESSIONS:
            raise ValueError(f"expression {expression!r} is not one of the 13 expression ids")
        try:
            self._contained(self.root / person)
            self.sidecar_path(person, expression)
        except DatasetError as exc:
            raise ValueError(str(exc)) from None
        doc = LandmarkDocument.from_dict(self.scheme, entry["labels"])
        return (person, expression), doc

    # -- adding content ------------------------------------------------------------------------------------------
    def add_person(self, name: str) -> str:
        """Create a person folder; returns the validated id."""
        name = check_person_id(name)
        (self.root / name).mkdir(exist_ok=True)
        return name

    def add_image(self, person: str, expression: str, source: str | Path, *, rescan: bool = True) -> Path:
        """Copy a photo into the cell (replacing its previous photo); returns the new path (``rescan`` False: the
        caller updates the scanned dataset itself)."""
        source = Path(source)
        if expression not in EXPRESSIONS:
            raise DatasetError(f"unknown expression id {expression!r}; use one of {', '.join(EXPRESSIONS)}")
        ext = source.suffix.lower()
        if ext not in IMAGE_EXTENSIONS:
            raise DatasetError(f"{source}: not an image file ({', '.join(IMAGE_EXTENSIONS)})")
        if not source.is_file():
            raise DatasetError(f"{source}: no such file")
        person = self.add_person(person)
        old = self.image_path(person, expression)
        target = self.root / person / f"{expression}{ext}"
        atomic_write_with(target, lambda tmp: shutil.copyfile(source, tmp))  # an import's transaction sees it
        if old is not None and old != target:
            old.unlink(missing_ok=True)
        if rescan:
            self.refresh()
        return target

    def import_folder(self, folder: str | Path, *, expression: str = "neutral",
                      progress: ProgressCallback | None = None) -> list[Key]:
        """Import labels (and the photos beside them) from a folder or an annotation file, through
        :func:`engine.shapes.annotations.read_annotations`: CK+-style trees ``<person>/<expression>.<ext>``, flat
        ``<person>_<expression>.<ext>`` folders, flat 300-W folders (``NAME.jpg`` + ``NAME.pts``: person ``NAME``
        showing ``expression``), and COCO / dlib imglab / labelme / LJSON / CSV files. Cells already labelled here are
        left alone; what was found, read and skipped (and why) is in :attr:`import_report` and
        :attr:`import_problems`. ``progress(done, total, message)`` per record (it runs off the GUI thread).

        The import is all or nothing: when it fails or ``progress`` raises (Cancel), every file it wrote and every
        person folder it made are removed again (:func:`engine.files.atomic.transaction`) and the dataset is as
        before."""
        folder = Path(folder)
        if not folder.exists():
            raise DatasetError(f"{folder}: no such folder or file")
        folders = {p for p in self.root.iterdir() if p.is_dir()}
        try:
            with transaction():
                return self._import(folder, expression, progress)
        except BaseException:
            for made in sorted({p for p in self.root.iterdir() if p.is_dir()} - folders, reverse=True):
                with contextlib.suppress(OSError):
                    made.rmdir()  # empty again now the transaction has taken its files back
            self.refresh()  # the cells the import had added to the scanned dataset
            raise

    def _import(self, folder: Path, expression: str, progress: ProgressCallback | None) -> list[Key]:
        from engine.shapes.annotations import ReadReport, placed_points, read_annotations, record_key

        report = read_annotations(folder)
        base = folder if folder.is_dir() else folder.parent
        imported: list[Key] = []
        problems = list(report.skipped)
        done: set[Key] = set()
        for k, rec in enumerate(report.records):
            if progress is not None:
                progress(k, len(report.records), Path(rec.source).name)
            key = record_key(rec)
            try:
                if key is None:
                    raise DatasetError("its name says no person (NAME.pts, <person>_<expression>.pts or a photo name)")
                person, expr = key
                if expr is None:
                    if rec.image is None:  # no expression id, no photo beside: not a face of a 300-W folder
                        raise DatasetError("no expression id in its name and no photo beside it")
                    expr = expression
                person = check_person_id(person)
                if (person, expr) in done:
                    raise DatasetError(f"a second face for {person}/{expr} (the first is kept)")
                points = placed_points(rec, self.scheme)  # validates: name, count, layout
            except MienError as exc:
                problems.append(f"{rec.source}: skipped ({exc})")
                continue
            done.add((person, expr))
            if self.landmark_path(person, expr) is not None or self.sidecar_path(person, expr).exists():
                continue
            src = Path(rec.source)
            if src.is_file() and src.suffix.lower() in (".pts", ".ljson", ".csv") and points.shape == rec.points.shape \
                    and np.array_equal(points, rec.points, equal_nan=True):
                target = self.root / person / f"{expr}{src.suffix.lower()}"
                target.parent.mkdir(parents=True, exist_ok=True)
                # As is (68-point files stay derivable); a regular file of a sane size, read once.
                atomic_write_bytes(target, read_bytes(src, what="landmark", error=DatasetError))
            else:  # labelme, COCO, imglab …: the points in the scheme's order (or the one it derives from), LJSON
                target = self.root / person / f"{expr}.ljson"
                target.parent.mkdir(parents=True, exist_ok=True)
                write_landmarks(target, points, self.scheme if len(points) == self.scheme.n_points else None)
            photo, image = _photo_of(rec, base), self.image_path(person, expr)
            if photo is not None and image is None:
                try:
                    image = self.add_image(person, expr, photo, rescan=False)
                except MienError as exc:
                    problems.append(f"{photo}: photo not copied ({exc})")
            self._set_sample(person, expr, target, image)  # rescanning the folder per cell made imports O(n²)
            imported.append((person, expr))
        self.refresh()
        self.import_report = ReadReport(report.records, report.found, problems)
        self.import_problems = problems
        return imported

    # -- export --------------------------------------------------------------------------------------------------
    def photos_with_landmarks(self) -> int:
        """Photos that have a landmark file beside them, whatever its state: what training learns from (the
        browser's heading and the Train dialog count these alike)."""
        return sum(s.image is not None and s.landmarks is not None for s in self.dataset.samples.values())

    def labelled_cells(self) -> list[tuple[Key, LandmarkDocument]]:
        """Cells with at least one positioned point, in people × expression order."""
        out = []
        for person in self.people():
            for expr in EXPRESSIONS:
                st = self.status(person, expr)
                if st.state in (CellState.UNLABELLED, CellState.NO_IMAGE):
                    continue
                out.append(((person, expr), self.document(person, expr)))
        return out

    def export_items(self) -> list["ExportItem"]:
        """A snapshot of every labelled cell to export (call on the thread that edits; write it on any)."""
        return [ExportItem(p, e, np.array(doc.points), doc.states, self.image_path(p, e))
                for (p, e), doc in self.labelled_cells()]

    def export(self, target: str | Path, fmt: str, progress: ProgressCallback | None = None) -> "ExportReport":
        """Export every labelled cell under the folder ``target`` as ``pts`` or ``ljson``, or as one ``coco``
        keypoints file (``target`` itself when it ends in .json); see :func:`write_export`."""
        return write_export(self.export_items(), target, fmt, self.scheme, self.root, progress)


#: Export formats: what the user is told they are (titles, messages).
EXPORT_FORMATS = {"pts": ".pts files", "ljson": "LJSON files", "coco": "COCO keypoints"}


@dataclass(frozen=True, eq=False)
class ExportItem:
    """One labelled cell to export: its points (NaN where none), point states and photo."""

    person: str
    expression: str
    points: np.ndarray
    states: tuple[PointState, ...]
    image: Path | None


@dataclass(frozen=True)
class ExportReport:
    """What an export wrote, and which cells it left out and why."""

    fmt: str
    folder: Path  # where it went (the keypoints file for COCO)
    n_written: int
    skipped: tuple[tuple[str, int], ...] = ()  # (why, with {cells} for "1 cell" / "n cells"; number of cells)

    def summary(self) -> str:
        """One line for the user: what was written, where, and what was left out."""
        def cells(n: int) -> str:
            return "1 cell" if n == 1 else f"{n} cells"

        text = f"Exported {cells(self.n_written)} as {EXPORT_FORMATS.get(self.fmt, self.fmt)} to {self.folder}"
        left = [why.format(cells=cells(n)) for why, n in self.skipped if n]
        return text + ("; skipped " + ", ".join(left) if left else "") + "."


def write_export(items: list[ExportItem], target: str | Path, fmt: str, scheme: LandmarkScheme, root: Path,
                 progress: ProgressCallback | None = None) -> ExportReport:
    """Write ``items`` (atomically, file by file; safe on a worker thread) as ``pts`` (complete cells only: .pts has
    no missing points) or ``ljson`` (missing points as null), one file per cell under the folder ``target``, or as
    one ``coco`` keypoints file (``target`` itself when it ends in .json, else ``target``/keypoints.json; cells with
    a photo only, COCO needs its size; photos named relative to that file's folder).

    Each cell keeps the scheme it was labelled in: a cell read from a 68-point file whose derived points nobody
    confirmed is written as its 68 iBUG points, not as 78 (:func:`engine.shapes.annotations.labelled_scheme_shape`).
    COCO holds the workspace's scheme; derived points still unconfirmed get v = 1, occluded ones too.
    """
    from engine.shapes.annotations import labelled_scheme_shape
    from engine.shapes.coco import CocoItem, write_coco
    from engine.files.imageio import read_image

    if fmt not in EXPORT_FORMATS:
        raise MienError(f"unknown export format {fmt!r}; use {', '.join(EXPORT_FORMATS)}")
    target = Path(target)
    coco_path = target if target.suffix.lower() == ".json" else target / "keypoints.json"
    n, incomplete, no_photo, coco = 0, 0, 0, []
    for k, item in enumerate(items):
        if progress is not None:
            progress(k, len(items), f"{item.person}/{item.expression}")
        unconfirmed = np.array([st == PointState.SUGGESTED for st in item.states])
        if fmt in ("pts", "ljson"):
            shape, cell_scheme = labelled_scheme_shape(item.points, unconfirmed, scheme)
            if fmt == "pts" and np.isnan(shape).any():
                incomplete += 1
                continue
            write_landmarks(target / item.person / f"{item.expression}.{fmt}", shape, cell_scheme)
            n += 1
        elif item.image is None:
            no_photo += 1
        else:
            h, w = read_image(item.image).shape[:2]
            visible = np.array([s not in (PointState.OCCLUDED, PointState.SUGGESTED) for s in item.states])
            # named relative to the COCO file's folder, where loaders (pycocotools, detectron2) are pointed
            name = Path(os.path.relpath(os.path.abspath(item.image), os.path.abspath(coco_path.parent))).as_posix()
            coco.append(CocoItem(name, w, h, item.points, visible))
    if fmt == "coco":
        path = coco_path
        if progress is not None:
            progress(len(items), len(items), path.name)
        write_coco(path, coco, scheme)
        n, target = len(coco), path
    skipped = (("{cells} with points to place (.pts cannot hold missing points; LJSON keeps them)", incomplete),
               ("{cells} without a photo (COCO needs the photo's size)", no_photo))
    return ExportReport(fmt, target, n, tuple((r, c) for r, c in skipped if c))


def _photo_of(record, base: Path) -> Path | None:
    """The photo an imported record names, inside the folder it came from (else None)."""
    from engine.files.fileio import inside

    if not record.image:
        return None
    here = Path(record.source.split(": ")[0]).parent
    for root in (here, base):
        try:
            p = inside(root, record.image, what="photo")
        except MienError:
            continue
        if p.is_file():
            return p
    return None
