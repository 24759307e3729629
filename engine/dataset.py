"""Datasets on disk: ``<person>/<expression>.pts`` (+ an image of the same stem), optional ``dataset.json``.

Also flat folders of ``NAME.jpg`` + ``NAME.pts`` (labelled faces for the ASM).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.constants import DEFAULT_SCHEME, EXPRESSIONS, NEUTRAL
from engine.errors import DatasetError
from engine.scheme import LandmarkScheme, load_scheme
from engine.shapes_io import LANDMARK_EXTENSIONS, load_shape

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
        """Expression ids present for ``person``, in canonical order."""
        return [e for e in EXPRESSIONS if (person, e) in self.samples]

    def has_landmarks(self, person: str, expression: str) -> bool:
        """Whether the cell exists with a landmark file."""
        s = self.samples.get((person, expression))
        return s is not None and s.landmarks is not None

    def load_shape(self, person: str, expression: str, *, allow_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The cell's shape in the dataset's scheme and its derived-point mask."""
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
        """Scan a dataset folder; unknown expression ids and stray files are listed in ``problems``."""
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"{root}: not a dataset folder")
        meta = _read_meta(root)
        if scheme is None:
            scheme = meta.get("scheme", DEFAULT_SCHEME)
        if isinstance(scheme, str):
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
                    if f.name.startswith(".") or not f.is_file():
                        continue
                    ext = f.suffix.lower()
                    key = "landmarks" if ext in LANDMARK_EXTENSIONS else "image" if ext in IMAGE_EXTENSIONS else None
                    if key is None:
                        continue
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
        """Print each skipped file (unknown expression id, duplicate) as one warning line on stderr."""
        import sys

        for problem in self.problems:
            print(f"mien {command}: warning: {problem}", file=sys.stderr)

    def check_trainable(self, *, min_people: int = 2) -> None:
        """Raise :class:`DatasetError` if the data cannot train an expression model."""
        people = self.labelled_people
        if len(people) < min_people:
            who = "1 person" if len(people) == 1 else f"{len(people)} people"
            raise DatasetError(f"{self.root}: {who} with landmarks; at least {min_people} are needed")
        for e in EXPRESSIONS:
            if not any(self.has_landmarks(p, e) for p in people):
                raise DatasetError(f"{self.root}: nobody shows expression {e!r}; every expression needs one person at least")
        if not any(self.has_landmarks(p, NEUTRAL) for p in people):
            raise DatasetError(f"{self.root}: no neutral shapes")


def _read_meta(root: Path) -> dict:
    path = root / DATASET_FILE
    if not path.exists():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DatasetError(f"{path}: unreadable dataset.json ({exc})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: dataset.json must hold a JSON object")
    if meta.get("format", DATASET_FORMAT) != DATASET_FORMAT:
        raise DatasetError(f"{path}: not a Mien dataset description")
    if "entries" in meta and not isinstance(meta["entries"], list):
        raise DatasetError(f"{path}: 'entries' must be a list")
    if "scheme" in meta and not isinstance(meta["scheme"], str):
        raise DatasetError(f"{path}: 'scheme' must be a scheme name")
    return meta


def _inside(resolved_root: Path, rel: str, root: Path) -> Path:
    """Resolve a path from dataset.json, refusing anything outside the dataset folder."""
    candidate = (resolved_root / rel).resolve()
    if candidate != resolved_root and resolved_root not in candidate.parents:
        raise DatasetError(f"{root / DATASET_FILE}: path {rel!r} points outside the dataset folder (refused)")
    return candidate


@dataclass(frozen=True)
class LabelledImage:
    """An image with its landmark file, from a flat folder."""

    name: str
    image: Path
    landmarks: Path


def labelled_images(folder: str | Path) -> list[LabelledImage]:
    """Pairs ``NAME.<image>`` + ``NAME.pts`` in a flat folder, sorted by name."""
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

