"""Datasets on disk: ``<person>/<expression>.pts`` (+ an image of the same stem), optional ``dataset.json``.

Also flat folders of ``NAME.jpg`` + ``NAME.pts`` (labelled faces for the ASM).
"""

from __future__ import annotations

import json
import stat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.constants import DEFAULT_SCHEME, EXPRESSIONS, NEUTRAL
from engine.errors import DatasetError, warn
from engine.files.fileio import file_kind, is_inside, read_text
from engine.shapes.scheme import LandmarkScheme, bundled_schemes, load_scheme, load_scheme_file, scheme_path
from engine.shapes.shapes_io import LANDMARK_EXTENSIONS, load_shape

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
DATASET_FILE = "dataset.json"
DATASET_FORMAT = "mien-dataset"


@dataclass(frozen=True)
class Sample:
    """One cell of a dataset: a person showing an expression, with its landmark file and/or image."""

    person: str
    expression: str
    landmarks: Path | None
    image: Path | None


@dataclass
class Dataset:
    """An expression dataset: people × expressions, each cell a :class:`Sample`."""

    root: Path
    scheme: LandmarkScheme
    samples: dict[tuple[str, str], Sample]
    name: str = ""
    problems: list[str] = field(default_factory=list)  # files that were skipped, and why

    @property
    def people(self) -> list[str]:
        """Sorted person ids."""
        return sorted({p for p, _ in self.samples})

    @property
    def labelled_people(self) -> list[str]:
        """Sorted ids of the people with at least one landmark file (a folder of photos alone trains nothing)."""
        return sorted({p for (p, _), s in self.samples.items() if s.landmarks is not None})

    def expressions_of(self, person: str) -> list[str]:
        """Expression ids present for ``person``, in canonical order.

        Parameters
        ----------
        person : str
            Person id.

        Returns
        -------
        list of str
            Expression ids with a cell (landmarks or image) for that person.
        """
        return [e for e in EXPRESSIONS if (person, e) in self.samples]

    def has_landmarks(self, person: str, expression: str) -> bool:
        """Whether the cell exists with a landmark file.

        Parameters
        ----------
        person : str
            Person id.
        expression : str
            Expression id.

        Returns
        -------
        bool
            True if the cell has a landmark file.
        """
        s = self.samples.get((person, expression))
        return s is not None and s.landmarks is not None

    def load_shape(self, person: str, expression: str, *, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The cell's shape in the dataset's scheme and its derived-point mask.

        Parameters
        ----------
        person : str
            Person id.
        expression : str
            Expression id.
        allow_missing : bool, default False
            Accept missing (NaN) points.

        Returns
        -------
        shape : ndarray, shape (n_points, 2)
            Pixel (x, y) in :attr:`scheme`; NaN for missing points.
        derived : ndarray of bool, shape (n_points,)
            True for derived points.

        Raises
        ------
        DatasetError
            The cell has no landmark file.
        ParseError, SchemeError, ShapeError
            The file is unreadable or does not fit the scheme.
        """
        s = self.samples.get((person, expression))
        if s is None or s.landmarks is None:
            raise DatasetError(f"{self.root}: no landmarks for {person}/{expression}")
        return load_shape(s.landmarks, self.scheme, allow_missing=allow_missing)

    def shape_tensor(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """All shapes as ``(n_people, 13, n_points, 2)`` (NaN where missing), the observed mask and the people
        (those with landmarks)."""
        people = self.labelled_people
        tensor = np.full((len(people), len(EXPRESSIONS), self.scheme.n_points, 2), np.nan)
        observed = np.zeros((len(people), len(EXPRESSIONS)), dtype=bool)
        for i, p in enumerate(people):
            for j, e in enumerate(EXPRESSIONS):
                if self.has_landmarks(p, e):
                    tensor[i, j] = self.load_shape(p, e)[0]
                    observed[i, j] = True
        return tensor, observed, people

    @classmethod
    def open(cls, root: str | Path, scheme: LandmarkScheme | str | None = None) -> "Dataset":
        """Scan a dataset folder; unknown expression ids and stray files are listed in ``problems``.

        Parameters
        ----------
        root : str or Path
            The dataset folder.
        scheme : LandmarkScheme or str, optional
            Scheme (or bundled name, or scheme file) of the landmarks; None: ``dataset.json``'s ``scheme``, else
            ``DEFAULT_SCHEME``.

        Returns
        -------
        Dataset
            The scanned dataset (files are read later, by :meth:`load_shape`).

        Raises
        ------
        DatasetError
            Not a folder, a malformed ``dataset.json``, a path outside the folder, or a special or broken file.
        SchemeError
            Unknown or malformed scheme.
        """
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"{root}: not a dataset folder")
        meta = _read_meta(root)
        if scheme is None:
            scheme = _dataset_scheme(root, meta.get("scheme", DEFAULT_SCHEME))
        scheme = load_scheme(scheme)
        problems: list[str] = []
        found: dict[tuple[str, str], dict[str, Path]] = {}
        resolved_root = root.resolve()
        if "entries" in meta:
            for k, entry in enumerate(meta["entries"]):
                try:
                    person, expr = str(entry["person"]), str(entry["expression"])
                except (KeyError, TypeError):
                    raise DatasetError(f"{root / DATASET_FILE}: entry {k} needs 'person' and 'expression'") from None
                cell = found.setdefault((person, expr), {})
                for key in ("landmarks", "image"):
                    if entry.get(key) is not None:
                        path = _inside(resolved_root, str(entry[key]), root)
                        if key in cell:  # the same rule as two files of one cell in a folder scan: first one wins
                            problems.append(f"{root / DATASET_FILE}: entry {k} repeats the {key} of {person}/{expr}; "
                                            f"using {cell[key].name}")
                            continue
                        cell[key] = path
        else:
            for person_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
                for f in sorted(person_dir.iterdir()):
                    if f.name.startswith(".") or f.is_dir():
                        continue
                    ext = f.suffix.lower()
                    key = "landmarks" if ext in LANDMARK_EXTENSIONS else "image" if ext in IMAGE_EXTENSIONS else None
                    if key is None:
                        continue
                    _check_data_file(resolved_root, f, root)
                    cell = found.setdefault((person_dir.name, f.stem), {})
                    if key in cell:
                        problems.append(f"{f}: duplicate {key} for {person_dir.name}/{f.stem}; using {cell[key].name}")
                        continue
                    cell[key] = f
        samples = {}
        for (person, expr), cell in found.items():
            if expr not in EXPRESSIONS:
                problems.append(f"{root / person}: unknown expression id {expr!r} (skipped)")
                continue
            samples[(person, expr)] = Sample(person, expr, cell.get("landmarks"), cell.get("image"))
        return cls(root, scheme, samples, str(meta.get("name", root.name)), problems)

    def warn_problems(self, command: str) -> None:
        """Print each skipped file (unknown expression id, duplicate) as one warning line on stderr.

        Parameters
        ----------
        command : str
            Command name for the warning prefix.
        """
        for problem in self.problems:
            warn(command, problem)

    def present_expressions(self) -> list[str]:
        """The expressions someone shows with landmarks, in canonical order (what a model trained here knows)."""
        people = self.labelled_people
        return [e for e in EXPRESSIONS if any(self.has_landmarks(p, e) for p in people)]

    def check_trainable(self, *, min_people: int = 2) -> None:
        """Raise :class:`DatasetError` if the data cannot train an expression model: two people at least, neutral
        shapes and at least one other expression (a model knows the expressions its data set has).

        Parameters
        ----------
        min_people : int, default 2
            Fewest people with landmarks.

        Raises
        ------
        DatasetError
            Too few people, no neutral shapes, or neutral only.
        """
        people = self.labelled_people
        if len(people) < min_people:
            who = "1 person" if len(people) == 1 else f"{len(people)} people"
            raise DatasetError(f"{self.root}: {who} with landmarks; at least {min_people} are needed")
        present = self.present_expressions()
        if NEUTRAL not in present:
            raise DatasetError(f"{self.root}: no neutral shapes (every expression is learnt as a change from neutral)")
        if len(present) < 2:
            raise DatasetError(f"{self.root}: only neutral shapes; an expression model needs at least one other "
                               f"expression ({', '.join(EXPRESSIONS[1:4])} …)")


def _read_meta(root: Path) -> dict:
    path = root / DATASET_FILE
    if not path.exists():
        return {}
    text = read_text(path, what="dataset description", error=DatasetError)  # a regular file, of a sane size
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise DatasetError(f"{path}: unreadable dataset.json ({exc})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: dataset.json must hold a JSON object")
    if meta.get("format", DATASET_FORMAT) != DATASET_FORMAT:
        raise DatasetError(f"{path}: not a Mien dataset description")
    if "entries" in meta and not isinstance(meta["entries"], list):
        raise DatasetError(f"{path}: 'entries' must be a list")
    if "scheme" in meta and not isinstance(meta["scheme"], str):
        raise DatasetError(f"{path}: 'scheme' must be a bundled scheme's name or a scheme file (.json) in the dataset")
    return meta


def _dataset_scheme(root: Path, name: str) -> LandmarkScheme:
    """dataset.json's ``scheme``: a bundled scheme's name, else a scheme file inside the dataset (whatever its
    extension: ``"/etc/passwd"`` or ``"../x"`` is refused, never opened)."""
    if name in bundled_schemes():
        return load_scheme_file(scheme_path(name))  # the bundled one, never a file of that name in the current folder
    path = _inside(root.resolve(), name, root)
    if not path.exists():
        raise DatasetError(f"{root / DATASET_FILE}: scheme {name!r} is neither a bundled scheme "
                           f"({', '.join(bundled_schemes())}) nor a file in the dataset folder")
    return load_scheme_file(path)


def _inside(resolved_root: Path, rel: str, root: Path) -> Path:
    """Resolve a path from dataset.json, refusing anything outside the dataset folder."""
    if not is_inside(resolved_root, rel):
        raise DatasetError(f"{root / DATASET_FILE}: path {rel!r} points outside the dataset folder (refused)")
    return (resolved_root / rel).resolve()


def _check_data_file(resolved_root: Path, f: Path, root: Path) -> None:
    """The rule of dataset.json for a file found by the folder scan: a symlink stays inside the dataset folder, and
    what is there is a regular file (a FIFO would hang the reader, a device never end)."""
    if not is_inside(resolved_root, f.absolute()):
        raise DatasetError(f"{f}: a link pointing outside the dataset folder {root} (refused)")
    try:
        mode = f.stat().st_mode
    except OSError as exc:
        raise DatasetError(f"{f}: cannot be read ({exc.strerror or exc}; a broken link?)") from None
    if not stat.S_ISREG(mode):
        raise DatasetError(f"{f}: is {file_kind(mode)}, not a data file (refused)")


@dataclass(frozen=True)
class LabelledImage:
    """An image with its landmark file, from a flat folder."""

    name: str
    image: Path
    landmarks: Path


def labelled_images(folder: str | Path) -> list[LabelledImage]:
    """Pairs ``NAME.<image>`` + ``NAME.pts`` in a flat folder, sorted by name.

    Parameters
    ----------
    folder : str or Path
        A flat folder of images and landmark files.

    Returns
    -------
    list of LabelledImage
        One per stem that has both an image and a landmark file.

    Raises
    ------
    DatasetError
        Not a folder, or no pairs.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not a folder")
    images: dict[str, Path] = {}
    marks: dict[str, Path] = {}
    for f in folder.iterdir():
        ext = f.suffix.lower()
        if ext in IMAGE_EXTENSIONS:
            images.setdefault(f.stem, f)
        elif ext in LANDMARK_EXTENSIONS:
            marks.setdefault(f.stem, f)
    out = [LabelledImage(n, images[n], marks[n]) for n in sorted(images.keys() & marks.keys())]
    if not out:
        raise DatasetError(f"{folder}: no image + landmark file pairs (NAME.jpg + NAME.pts)")
    return out

