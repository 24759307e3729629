"""Reading files that come from outside: regular files only, a size cap checked before reading, paths built from
data kept inside their folder.

A FIFO would block a read forever, ``/dev/zero`` never ends and a symlink may lead anywhere: every image, landmark
file, model, dataset description and GUI record is read through :func:`read_bytes` / :func:`read_text`, and every
path named by a data file (``dataset.json``, the GUI journal, an import) goes through :func:`inside`. Each file read
is noted as an input of the running command (:func:`engine.files.atomic.note_input`), so no output replaces it unasked.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import Callable

from engine.files.atomic import note_input
from engine.files.kinds import file_kind
from engine.errors import MienError

#: Default cap on a file read whole (a landmark file, a JSON record).
MAX_FILE_BYTES = 64 << 20

def read_bytes(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES, what: str = "file",
               error: type[MienError] = MienError) -> bytes:
    """The content of a regular file of at most ``max_bytes``, or ``error`` saying why not.

    Parameters
    ----------
    path : str or Path
        The file (a symlink is followed, and what it leads to must be a regular file).
    max_bytes : int
        Largest size accepted, checked before anything is read.
    what : str
        What the file is for, in the message (``"image"``, ``"model"`` …).
    error : type
        The :class:`~engine.errors.MienError` subclass to raise (``ImageError``, ``ModelError`` …).

    Returns
    -------
    bytes
        The whole file.

    Raises
    ------
    MienError
        (``error``) Missing, a folder or special file, over ``max_bytes``, or unreadable.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer would otherwise wait forever; it is refused below anyway.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not {_a(what)} file") from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a socket, or a FIFO opened for writing only
            raise error(f"{path}: is not a regular file; refused") from None
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: is {file_kind(st.st_mode)}, not {_a(what)} file; refused")
        if st.st_size > max_bytes:
            raise error(f"{path}: {st.st_size} bytes, over the limit of {max_bytes} for {_a(what)} file (refused)")
        os.set_blocking(fd, True)
        chunks, total = [], 0
        while True:  # read to the end, but never more than the cap (the file may grow while it is read)
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise error(f"{path}: more than {max_bytes} bytes, over the limit for {_a(what)} file (refused)")
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    note_input(path, st)
    return b"".join(chunks)


def _a(word: str) -> str:
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def read_text(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES, what: str = "file",
              error: type[MienError] = MienError) -> str:
    """A regular file's content as UTF-8 text (:func:`read_bytes`; a byte-order mark dropped), or ``error`` (also
    for invalid UTF-8).

    Parameters
    ----------
    path : str or Path
        The file.
    max_bytes : int, default MAX_FILE_BYTES (64 MiB)
        Largest size accepted, checked before reading.
    what : str, default "file"
        What the file is for, in the message.
    error : type, default MienError
        The :class:`~engine.errors.MienError` subclass to raise.

    Returns
    -------
    str
        The decoded text.
    """
    data = read_bytes(path, max_bytes=max_bytes, what=what, error=error)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (invalid byte at offset {exc.start})") from None


def inside(root: str | Path, rel: str | Path, *, what: str = "path") -> Path:
    """``root / rel`` resolved (symlinks followed), refused unless it stays inside ``root``.

    Parameters
    ----------
    root : str or Path
        The folder the path must stay in.
    rel : str or Path
        A path taken from data (relative, or absolute: either way it must end up inside ``root``).
    what : str
        Where the path came from, in the message.

    Returns
    -------
    Path
        The resolved path.

    Raises
    ------
    MienError
        The path leaves ``root`` or cannot be resolved (a symlink loop, a NUL byte).
    """
    base = Path(root).resolve()
    try:
        candidate = (base / rel).resolve()
    except (OSError, RuntimeError, ValueError) as exc:  # a symlink loop, a NUL byte
        raise MienError(f"{what} {str(rel)!r}: not a usable path ({exc})") from None
    if candidate != base and base not in candidate.parents:
        raise MienError(f"{what} {str(rel)!r} points outside {root} (refused)")
    return candidate


def is_inside(root: str | Path, path: str | Path) -> bool:
    """Whether ``path`` (symlinks followed; relative to ``root`` unless absolute) lies inside ``root``.

    Parameters
    ----------
    root : str or Path
        The folder.
    path : str or Path
        The path to test.

    Returns
    -------
    bool
        True if :func:`inside` accepts it.

    Examples
    --------
    >>> is_inside("/srv/dataset", "p1/neutral.pts"), is_inside("/srv/dataset", "p1/../../etc/passwd")
    (True, False)
    >>> is_inside("/srv/dataset", "/etc/passwd")
    False
    """
    try:
        inside(root, path)
    except MienError:
        return False
    return True


def files_under(root: str | Path, keep: Callable[[Path], bool] = lambda p: True,
                skip_folder: Callable[[Path], bool] = lambda p: False) -> tuple[list[Path], list[Path]]:
    """The regular files below ``root`` (recursively, sorted; hidden files and folders left out) that ``keep``
    accepts, and apart from them the symlinks that lead out of ``root``: never read, for the caller to name.

    Symlinked folders are not entered; a link to a file inside ``root`` is taken; a link to a FIFO, a device or
    nothing is left out like any other file that is not a regular one.

    Parameters
    ----------
    root : str or Path
        The folder searched.
    keep : callable, optional
        ``keep(path)``: whether a file is wanted (by its name: it is called before the file is looked at).
    skip_folder : callable, optional
        ``skip_folder(folder)``: a folder below ``root`` not to enter (``root`` itself is always searched).

    Returns
    -------
    files : list of Path
        ``root / …`` of each file taken, sorted.
    outside : list of Path
        The links that leave ``root``, sorted.
    """
    root = Path(root)
    base = root.resolve()
    files, outside = [], []
    for folder, dirs, names in os.walk(root):
        here = Path(folder)
        dirs[:] = [d for d in dirs if not d.startswith(".") and not skip_folder(here / d)]
        for name in names:
            p = here / name
            if name.startswith(".") or not keep(p):
                continue
            if p.is_symlink() and not is_inside(base, p.absolute()):
                outside.append(p)
                continue
            try:
                if stat.S_ISREG(p.stat().st_mode):
                    files.append(p)
            except OSError:  # a dangling link, or gone since
                continue
    return sorted(files), sorted(outside)
