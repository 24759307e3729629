"""Batch synthesis: every photo of a folder fitted and rendered under several expressions, on a process pool or a
Dask cluster; per-photo failures collected, never fatal; finished outputs skipped, so a stopped batch resumes.

Each worker process imports the engine and loads the models once (:func:`worker_state`) and then serves many
photos: the ~0.6 s a ``mien synth`` call spends starting up is paid once per worker, not once per photo.

This module plans a batch and renders one photo (:func:`process`); :mod:`engine.workflows.batch_local` runs the
photos here or on a process pool, :mod:`engine.workflows.batch_dask` on a Dask cluster.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path
from typing import TextIO

from engine.constants import BASE_EXPRESSIONS, INTENSITIES, NEUTRAL, STRENGTH_OF
from engine.errors import MienError

#: Photo files a batch picks up in the folders it is given.
PHOTO_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")
MANIFEST = ".mien-batch.json"
FAILURES = "failures.tsv"


# -- what to render ------------------------------------------------------------------------------------------------


def parse_expressions(spec: str) -> list[tuple[str, dict[str, float]]]:
    """``"happy=1,surprise=0.8,happy=0.5+sad=0.3"`` → one ``(label, blend)`` per output.

    Commas separate outputs; ``+`` joins the expressions of one blend; ``happy-moderate`` stands for
    ``happy=0.5``; ``neutral`` is the person's neutral face; ``all`` is every base expression at strength 1.

    Parameters
    ----------
    spec : str
        The ``--expressions`` value.

    Returns
    -------
    list of (str, dict of str to float)
        One file-name label and blend per output, in the order given.

    Raises
    ------
    MienError
        For an unknown expression, a bad strength, or an output asked for twice.
    """
    outputs: list[tuple[str, dict[str, float]]] = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            raise MienError(f"--expressions {spec!r}: empty item")
        if item == "all":
            outputs += [(f"{b}1", {b: 1.0}) for b in BASE_EXPRESSIONS]
            continue
        blend: dict[str, float] = {}
        for part in item.split("+"):
            name, sep, value = part.strip().partition("=")
            base, _, intensity = name.partition("-")
            if name == NEUTRAL and not sep:
                continue
            if base not in BASE_EXPRESSIONS or (intensity and intensity not in INTENSITIES) or (intensity and sep):
                raise MienError(f"--expressions {item!r}: expected EXPRESSION=STRENGTH (e.g. happy=0.8), "
                                f"BASE-moderate/-extreme or neutral; {name!r} is none of {', '.join(BASE_EXPRESSIONS)}")
            if sep:
                try:
                    s = float(value)
                except ValueError:
                    raise MienError(f"--expressions {item!r}: strength {value!r} is not a number") from None
            else:
                s = STRENGTH_OF[intensity] if intensity else 1.0
            if base in blend:
                raise MienError(f"--expressions {item!r}: {base} is given twice in one blend")
            blend[base] = s
        outputs.append((blend_label(blend), blend))
    labels = [label for label, _ in outputs]
    if len(set(labels)) != len(labels):
        raise MienError(f"--expressions {spec!r}: the same output is asked for twice")
    return outputs


def blend_label(blend: Mapping[str, float]) -> str:
    """The file-name label of a blend: ``happy1``, ``happy0.5+surprise0.3``, ``neutral``.

    Parameters
    ----------
    blend : mapping of str to float
        Strength per base expression.

    Returns
    -------
    str
        The label (``neutral`` for an empty blend).
    """
    return "+".join(f"{b}{s:g}" for b, s in blend.items()) or NEUTRAL


@dataclass(frozen=True)
class BatchSettings:
    """Everything a worker needs besides the photo (small and picklable: it travels to Dask workers)."""

    outputs: tuple[tuple[str, tuple[tuple[str, float], ...]], ...]  # (label, blend items)
    source: str = "auto"  # "auto": recognised per photo
    mode: str = "transfer"
    kernel: str = "tps"
    exact: bool = True
    landmarks: str = "auto"  # "auto" (a file beside the photo, else fit) or "fit"
    model: str | None = None  # expression model path; None = the bundled one
    format: str | None = None  # output extension; None = the photo's own
    save_landmarks: bool = False
    regions: tuple[tuple[str, float], ...] = ()  # strength per face region (engine.expressions.regions)
    likes: tuple[tuple[str, str], ...] = ()  # (label, reference file): an output copying that face's expression
    like_strength: float = 1.0  # of every copied expression (1 = as the reference shows it)
    detail: float = 1.0  # strength of the skin detail (engine.warping.skin_detail); 0: the warp alone

    @classmethod
    def build(cls, outputs: Sequence[tuple[str, Mapping[str, float]]], **kw) -> "BatchSettings":
        """Settings from ``(label, blend)`` pairs as :func:`parse_expressions` gives them.

        Parameters
        ----------
        outputs : sequence of (str, mapping of str to float)
            Label and blend per output.
        **kw
            The other fields.

        Returns
        -------
        BatchSettings
            With the blends as tuples (hashable, picklable).
        """
        return cls(tuple((label, tuple(blend.items())) for label, blend in outputs), **kw)

    def record(self) -> dict:
        """What the manifest stores to recognise the same batch when it is resumed."""
        d = asdict(self)
        d["outputs"] = [[label, [list(i) for i in items]] for label, items in self.outputs]
        d["regions"] = [list(r) for r in self.regions]
        d["likes"] = [list(r) for r in self.likes]
        if d["detail"] == 1.0:  # the default, as batches before the option rendered: their manifests still resume
            del d["detail"]
        return d

    def labels(self) -> list[str]:
        """Every output's file-name label, blends first, then the copied expressions (``like-<reference>``)."""
        return [label for label, _ in self.outputs] + [label for label, _ in self.likes]


def like_outputs(references: Sequence[str | Path], strength: float = 1.0) -> tuple[tuple[str, str], ...]:
    """``(label, absolute path)`` per reference to copy: ``like-<stem>``, with the strength where it is not 1.

    Parameters
    ----------
    references : sequence of str or Path
        Photos or landmark files whose expression each photo is to take.
    strength : float, default 1.0
        Strength of the copy (1 = as the reference shows it).

    Returns
    -------
    tuple of (str, str)
        Label and absolute path per reference, for :class:`BatchSettings`.

    Raises
    ------
    MienError
        When two references would give the same label.
    """
    out, seen = [], {}
    for ref in references:
        ref = Path(ref)
        label = f"like-{ref.stem}" + (f"{strength:g}" if strength != 1.0 else "")
        if label in seen:
            raise MienError(f"--like {ref} and {seen[label]} would both write {label}: rename one")
        seen[label] = ref
        out.append((label, str(ref.resolve())))
    return tuple(out)


@dataclass(frozen=True)
class Job:
    """One photo and the files it is to produce."""

    photo: Path
    outputs: tuple[Path, ...]
    landmark_outputs: tuple[Path, ...] = ()

    def done(self) -> bool:
        """Whether every output exists (writes are atomic, so an existing file is complete)."""
        return all(p.exists() for p in (*self.outputs, *self.landmark_outputs))


@dataclass(frozen=True)
class JobResult:
    """What became of one photo."""

    photo: Path
    error: str | None = None
    seconds: float = 0.0
    landmarks_from: str = ""
    written: int = 0
    source: str = ""  # the expression the photo was taken to show (recognised where --from auto)

    @property
    def ok(self) -> bool:
        """Whether every output was written."""
        return self.error is None


# -- planning ------------------------------------------------------------------------------------------------------


def find_photos(inputs: Iterable[str | Path], exclude: Path | None = None,
                skipped: list[str] | None = None) -> list[tuple[Path, Path]]:
    """``(photo, path relative to its input)`` for every photo file given or found in the folders given
    (recursively, sorted; hidden files and anything under ``exclude`` — the output folder — left out).

    In a folder, a symlink leading out of it is never read, and a sub-folder holding an earlier batch's outputs (its
    ``.mien-batch.json``) is not searched: each is said in ``skipped``.

    Parameters
    ----------
    inputs : iterable of str or Path
        Photos and folders.
    exclude : Path or None
        A folder whose files are never taken (the output folder).
    skipped : list of str, optional
        Receives one line per link or folder left out (none are said without it).

    Returns
    -------
    list of (Path, Path)
        Each photo and its path relative to the input it was found in.
    """
    from engine.files.fileio import files_under

    found: list[tuple[Path, Path]] = []
    seen: set[Path] = set()
    notes = skipped if skipped is not None else []
    excl = exclude.resolve() if exclude is not None else None

    def earlier_batch(folder: Path) -> bool:
        if not (folder / MANIFEST).is_file() or (excl is not None and folder.resolve() == excl):
            return False  # the output folder itself is left out silently, below
        notes.append(f"{folder}: an earlier batch's outputs ({MANIFEST}); not searched for photos")
        return True

    for item in inputs:
        root = Path(item)
        if root.is_dir():
            candidates, outside = files_under(root, lambda p: p.suffix.lower() in PHOTO_EXTENSIONS, earlier_batch)
            notes += [f"{p}: a link leading out of {root}; skipped" for p in outside]
            pairs = [(p, p.relative_to(root)) for p in candidates]
        elif root.is_file():
            pairs = [(root, Path(root.name))]
        else:
            raise MienError(f"{root}: no such file or folder")
        for p, rel in pairs:
            resolved = p.resolve()
            if resolved in seen or (excl is not None and resolved.is_relative_to(excl)):
                continue
            seen.add(resolved)
            found.append((p, rel))
    return found


def plan(inputs: Iterable[str | Path], out: Path, settings: BatchSettings,
         skipped: list[str] | None = None) -> list[Job]:
    """The jobs of a batch: per photo, ``OUT/<relative folder>/<stem>_<label><ext>`` for each output.

    Parameters
    ----------
    inputs : iterable of str or Path
        Photos and folders.
    out : Path
        The output folder.
    settings : BatchSettings
        The outputs and format asked for.
    skipped : list of str, optional
        Receives the links and earlier batches' folders left out (:func:`find_photos`).

    Returns
    -------
    list of Job
        One per photo, with the files it is to produce.

    Raises
    ------
    MienError
        When two photos would write the same output.
    """
    jobs = []
    targets: dict[Path, Path] = {}
    for photo, rel in find_photos(inputs, exclude=out, skipped=skipped):
        ext = settings.format or photo.suffix.lower()
        stem = out / rel.parent / rel.stem
        outputs = tuple(stem.with_name(f"{stem.name}_{label}{ext}") for label in settings.labels())
        pts = tuple(p.with_suffix(".pts") for p in outputs) if settings.save_landmarks else ()
        for o in outputs:
            if o in targets:
                other = targets[o]
                why = "the same name in two inputs" if other.name == photo.name else "same name, other extension"
                raise MienError(f"{photo} and {other} would both write {o} ({why}); rename one, or give them "
                                "separate output folders (two batches)")
            targets[o] = photo
        jobs.append(Job(photo, outputs, pts))
    return jobs


def check_manifest(out: Path, settings: BatchSettings, *, overwrite: bool = False) -> None:
    """Refuse to resume into ``out`` if it holds a batch made with other settings; record these settings.

    Parameters
    ----------
    out : Path
        The output folder.
    settings : BatchSettings
        This run's settings.
    overwrite : bool, default False
        Redo everything: the old manifest is replaced, not compared.

    Raises
    ------
    MienError
        When ``out`` holds a batch made with other settings.
    """
    from engine.files.atomic import atomic_write_text

    from engine.files.fileio import read_text

    path = out / MANIFEST
    record = {"format": 1, "settings": settings.record()}
    if (path.exists() or path.is_symlink()) and not overwrite:
        try:  # a file from outside: regular files only, size-capped (a FIFO here hung the resume)
            old = json.loads(read_text(path, max_bytes=1 << 20, what="batch manifest"))
        except ValueError:
            old = None
        if not isinstance(old, dict) or old.get("settings") != record["settings"]:
            raise MienError(f"{out}: holds a batch made with other settings ({path.name}); resuming would mix "
                            "them: use another folder, the same options, or --overwrite to redo every photo")
    atomic_write_text(path, json.dumps(record, indent=1) + "\n")


# -- one photo -----------------------------------------------------------------------------------------------------


@cache
def worker_state(model_path: str | None):
    """Per process, once: the engine imported and the expression model loaded (the ASM loads on first fit).

    Parameters
    ----------
    model_path : str or None
        An expression model file; None: the bundled one.

    Returns
    -------
    ExpressionModel
        The model, cached for the process.
    """
    import cv2

    from engine.expressions.expression import ExpressionModel, load_default_expression_model

    cv2.setNumThreads(1)  # one photo per core: the pool is the parallelism
    try:  # a Dask worker imported numpy before engine could make BLAS single-threaded (engine/__init__.py)
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    return ExpressionModel.load(Path(model_path)) if model_path else load_default_expression_model()


@cache
def _reference(model_path: str | None, path: str):
    """Per process, once per reference: the face whose expression is copied (an ASM fit for a photo)."""
    from engine.expressions.targets import Reference

    return Reference.from_file(worker_state(model_path), path)


def process(job: Job, settings: BatchSettings) -> JobResult:
    """Fit and render one photo under every output blend; any error becomes the result's one-line reason.

    Parameters
    ----------
    job : Job
        The photo and its outputs (those that exist are skipped).
    settings : BatchSettings
        What to render.

    Returns
    -------
    JobResult
        Its outputs written, or the one-line reason it failed.
    """
    start = time.perf_counter()
    how = ""
    try:
        from engine.files.imageio import write_image
        from engine.shapes.shapes_io import write_landmarks
        from engine.expressions.source import resolve_source
        from engine.fitting.photo import load_photo
        from engine.workflows.workflow import Renderer

        model = worker_state(settings.model)
        photo = load_photo(job.photo, model.scheme, landmarks=settings.landmarks)
        how = photo.landmarks_from
        source, _ = resolve_source(settings.source, photo.shape, model, photo.image)
        renderer = Renderer(photo, model, source, mode=settings.mode, kernel=settings.kernel,
                            regions=dict(settings.regions), detail=settings.detail)
        written = 0
        pts_files = job.landmark_outputs or (None,) * len(job.outputs)
        requests = [renderer.request(dict(blend)) for _, blend in settings.outputs]
        requests += [renderer.request(like=_reference(settings.model, ref), like_strength=settings.like_strength)
                     for _, ref in settings.likes]
        for request, out, pts in zip(requests, job.outputs, pts_files):
            if out.exists() and (pts is None or pts.exists()):
                continue  # finished by an earlier run
            requested = renderer.targets.shape_for(request)
            warp = renderer.render(requested, exact=settings.exact)
            if pts is not None:  # what the image shows (the warp may have held the movement back)
                write_landmarks(pts, warp.target_shape if warp.target_shape is not None else requested)
            write_image(out, warp.image, metadata=photo.metadata)
            written += 1
        return JobResult(job.photo, None, time.perf_counter() - start, how, written, source)
    except MienError as exc:
        return JobResult(job.photo, str(exc), time.perf_counter() - start, how)
    except MemoryError:
        return JobResult(job.photo, "out of memory", time.perf_counter() - start, how)
    except Exception as exc:  # noqa: BLE001 — one photo's bug must not stop a batch of 10⁵; its reason is kept
        return JobResult(job.photo, f"internal error: {type(exc).__name__}: {exc}", time.perf_counter() - start, how)


# -- progress ------------------------------------------------------------------------------------------------------


@dataclass
class BatchProgress:
    """A progress line on stderr: done/total, failures, photos/s and the time left (ETA) at the current rate."""

    total: int
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    label: str = "batch"
    done: int = 0
    failed: int = 0
    start: float = field(default_factory=time.perf_counter)
    _last: float = -1e9

    def __call__(self, result: JobResult) -> None:
        """Count one finished photo and redraw (a terminal: in place; a log: every 5 s and at the end)."""
        self.done += 1
        self.failed += 0 if result.ok else 1
        self.draw()

    def line(self) -> str:
        """The current progress line."""
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        width = 24
        filled = int(width * self.done / max(self.total, 1))
        fail = f", {self.failed} failed" if self.failed else ""
        return (f"{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}{fail} "
                f"{rate:.2f} photos/s, {_duration(elapsed)} elapsed, ETA {_duration(left)}")

    def draw(self, force: bool = False) -> None:
        """Write the line if it is time to.

        Parameters
        ----------
        force : bool, default False
            Write it now (the last line).
        """
        now = time.perf_counter()
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        end = self.done >= self.total
        if not (tty or force or end or now - self._last >= 5.0):
            return
        self._last = now
        self.stream.write(("\r" + self.line() + ("\n" if end else "")) if tty else self.line() + "\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):  # NaN: no rate yet
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def write_failures(out: Path, results: Iterable[JobResult]) -> Path | None:
    """``OUT/failures.tsv`` (photo, reason) for the failed photos of this run; removed when none failed.

    Parameters
    ----------
    out : Path
        The output folder.
    results : iterable of JobResult
        This run's results.

    Returns
    -------
    Path or None
        The file written, or None when nothing failed.
    """
    from engine.files.atomic import atomic_write_text

    failed = [r for r in results if not r.ok]
    path = out / FAILURES
    if not failed:
        if path.exists():
            os.unlink(path)
        return None
    rows = ["photo\treason"] + [f"{r.photo}\t{' '.join(str(r.error).split())}" for r in failed]
    atomic_write_text(path, "\n".join(rows) + "\n")
    return path
