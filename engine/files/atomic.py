"""Atomic file writing: write a temporary file in the same folder, fsync, rename over the target.

Inside :func:`transaction` (the CLI runs every engine command in one) each file replaced keeps a backup until the
whole block has succeeded: a run that fails half-way (disk full on its second output, Ctrl+C, a bad input found
late) is rolled back, its new files removed and the replaced ones restored, so it leaves nothing; and no output
replaces a file the run has read (:func:`note_input`) unless the transaction is forced (``--force``).

Every OS failure (disk full, ``ulimit -f``, read-only target, permissions) becomes one :class:`~engine.errors.MienError`
naming the target, and the temporary file goes.

What an output path may be: a regular file (replaced), nothing yet (created, with the folders it needs; a rolled-back
transaction removes the folders it made), or a symlink to a regular file, written through (the file it leads to is
replaced atomically, the link stays). A device node, FIFO, socket or folder is refused, never replaced by a regular
file (``-o /dev/null`` as root would otherwise turn the device into a file), and so is a link that leads nowhere.

Temporary files and backups are named ``.NAME.<host>-<pid>.XXXXXXXX(.suffix|.bak)``: one left behind by a process
that was killed (SIGKILL, power loss) is removed by the next write into its folder, of this host, once its process
is gone (each folder is swept once per process).
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import hashlib
import os
import re
import socket
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import Callable, Iterator

from engine.errors import MienError

_UMASK_LOCK = threading.Lock()
#: Bytes per ``os.write`` call.
CHUNK = 1 << 20

#: Fault-injection point for tests (None in normal use): called as ``stage_hook(stage, target, tmp)`` at each stage
#: of a write: ``"open"`` (temporary file created, empty), ``"partial"`` (its first chunk written, more to come),
#: ``"written"``, ``"synced"`` (fsynced, not yet renamed), ``"replaced"`` (the target holds the new content).
stage_hook: Callable[[str, Path, Path], None] | None = None



class _Transaction:
    """The files written (target → backup of what it replaced, None for a new file) and the inputs read, by
    ``(st_dev, st_ino)``."""

    def __init__(self, force: bool) -> None:
        self.force = force
        self.written: dict[Path, Path | None] = {}
        self.inputs: dict[tuple[int, int], Path] = {}
        self.folders: list[Path] = []  # folders the writes created, in creation order


_current: contextvars.ContextVar[_Transaction | None] = contextvars.ContextVar("mien_transaction", default=None)


def note_input(path: str | Path, st: os.stat_result | None = None) -> None:
    """Record ``path`` as read by the running transaction (nothing outside one): it will not be overwritten.

    Parameters
    ----------
    path : str or Path
        A file the running command has read.
    st : os.stat_result, optional
        Its stat, if already known; None stats ``path`` (a file that cannot be stat'ed is not recorded).
    """
    tr = _current.get()
    if tr is None:
        return
    try:
        st = st or os.stat(path)
    except OSError:
        return
    tr.inputs.setdefault((st.st_dev, st.st_ino), Path(path))


def check_not_input(target: str | Path) -> None:
    """Raise :class:`MienError` if ``target`` is a file the running transaction has read (unless it is forced):
    what :func:`atomic_path` would refuse, said before the work that would produce it.

    Parameters
    ----------
    target : str or Path
        A file about to be written.

    Raises
    ------
    MienError
        ``target`` is (a link to) an input of the running transaction.
    """
    _check_not_input(Path(target))


def _check_not_input(target: Path) -> None:
    tr = _current.get()
    if tr is None or tr.force:
        return
    try:
        st = target.stat()
    except OSError:
        return
    source = tr.inputs.get((st.st_dev, st.st_ino))
    if source is not None:
        same = "" if source == target else f" (the same file as {source})"
        raise MienError(f"{target}: is an input of this run{same}; not overwritten (use --force to replace it)")


def _stage(stage: str, target: Path, tmp: Path) -> None:
    if stage_hook is not None:
        stage_hook(stage, target, tmp)


def _failure(target: Path, exc: OSError) -> MienError:
    return MienError(f"{target}: cannot write ({exc.strerror or exc})")


def check_replaceable(target: str | Path) -> Path:
    """Raise :class:`MienError` if ``target`` may not be written: it exists and is read-only (no write permission bit,
    or not writable by this user: it is the user's to protect), or it is not a regular file (a device node, FIFO,
    socket or folder, or a symlink to one), or it is a symlink that leads nowhere. A symlink to a regular file is
    fine: it is written through.

    Parameters
    ----------
    target : str or Path
        A file about to be written.

    Returns
    -------
    Path
        ``target`` as a :class:`~pathlib.Path`.

    Raises
    ------
    MienError
        ``target`` is read-only, special, a folder or a dangling symlink.
    """
    target = Path(target)
    destination(target)
    return target


def destination(target: str | Path) -> Path:
    """The file a write to ``target`` replaces: ``target`` itself, or for a symlink the regular file it leads to
    (so the link is kept); refused as :func:`check_replaceable` says.

    Parameters
    ----------
    target : str or Path
        A file about to be written.

    Returns
    -------
    Path
        ``target``, or the absolute path a symlink resolves to.

    Raises
    ------
    MienError
        ``target`` is read-only, special, a folder or a dangling symlink.
    """
    from engine.files.kinds import file_kind

    target = Path(target)
    try:
        lst = target.lstat()
    except OSError:
        return target  # nothing there (or an unreachable folder: the write will say)
    real = target
    if stat.S_ISLNK(lst.st_mode):
        try:
            real = Path(os.path.realpath(target, strict=True))
        except (OSError, RuntimeError):  # leads nowhere, or a loop
            raise MienError(f"{target}: is a symlink to {os.readlink(target)!s}, which leads to no file; not "
                            "written (remove the link or choose another name)") from None
    st = real.stat()
    if not stat.S_ISREG(st.st_mode):
        via = f" (the symlink leads to {real})" if real is not target else ""
        raise MienError(f"{target}: is {file_kind(st.st_mode)}{via}, not a regular file; not replaced "
                        "(choose a file name for the output)")
    if not st.st_mode & 0o222 or not os.access(real, os.W_OK):
        raise MienError(f"{target}: is read-only; not replaced (make it writable or choose another name)")
    return real


# -- temporary files: named after their process, swept once it is gone ---------------------------------------------


@functools.cache
def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


def _owner_tag() -> str:
    """``<host>-<pid>`` of this process (the pid read each time: a forked child has its own)."""
    return f"{_host_tag()}-{os.getpid()}"


_LEFTOVER = re.compile(r"^\..+\.(?P<host>[0-9a-f]{8})-(?P<pid>[0-9]+)\.[A-Za-z0-9_]{8}(?:\.[^./]*)?$")
_swept: set[tuple[int, int, int]] = set()
_SWEPT_LOCK = threading.Lock()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # someone else's process, or no permission to ask: alive as far as we know
        return True
    return True


def remove_leftovers(folder: str | Path) -> list[Path]:
    """Remove the temporary files and backups that killed writers left in ``folder``: those of this host whose
    process is gone (a live process's, another host's, and any other file are kept).

    Parameters
    ----------
    folder : str or Path
        A folder outputs are written to.

    Returns
    -------
    list of Path
        The files removed.
    """
    folder = Path(folder)
    removed = []
    host, me = _host_tag(), os.getpid()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = _LEFTOVER.match(entry.name) if entry.name.startswith(".") else None
        if m is None or m["host"] != host or int(m["pid"]) == me or _alive(int(m["pid"])):
            continue
        with contextlib.suppress(OSError):
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _sweep_once(folder: Path) -> None:
    """:func:`remove_leftovers` the first time this process writes into ``folder``."""
    try:
        st = folder.stat()
    except OSError:
        return
    key = (os.getpid(), st.st_dev, st.st_ino)
    with _SWEPT_LOCK:
        if key in _swept:
            return
        _swept.add(key)
    remove_leftovers(folder)


def _make_folders(folder: Path) -> list[Path]:
    """``folder`` and its missing parents created; returns those it made, outermost first."""
    missing = []
    for p in (folder, *folder.parents):
        if p.exists() or p.is_symlink():
            break
        missing.append(p)
    folder.mkdir(parents=True, exist_ok=True)
    return missing[::-1]


def _remove_folders(folders: list[Path]) -> None:
    """Remove the folders a write made, innermost first, where they are still empty."""
    for p in reversed(folders):
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; when the block succeeds it is fsynced and renamed onto ``target``
    (inside a :func:`transaction`, keeping what it replaced until the transaction ends).

    Parameters
    ----------
    target : str or Path
        Final file; its folder is created if missing. A symlink is written through: the regular file it leads to is
        replaced, the link stays.
    suffix : str, optional
        Suffix of the temporary file (writers that choose a format by suffix need it); None: ``target``'s suffix,
        or ``.tmp``.

    Yields
    ------
    Path
        The temporary file to write.

    Raises
    ------
    MienError
        ``target`` is read-only, not a regular file (a device, FIFO, socket or folder), a dangling symlink or an
        input of the running transaction (unless forced), or any OS failure while writing, syncing or renaming.
    """
    target = destination(target)  # a symlink: the file it leads to
    _check_not_input(target)
    made: list[Path] = []
    try:
        made = _make_folders(target.parent)
        _sweep_once(target.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{_owner_tag()}.", suffix=suffix or target.suffix or ".tmp",
                                   dir=target.parent)
    except OSError as exc:
        _remove_folders(made)
        raise _failure(target, exc) from None
    os.close(fd)
    tmp_path = Path(tmp)
    tr = _current.get()
    if tr is not None:  # removed again if the transaction is rolled back
        tr.folders += made
    done = False
    try:
        _stage("open", target, tmp_path)
        try:
            yield tmp_path
        except OSError as exc:  # the writer's own failure: disk full, file too large …
            raise _failure(target, exc) from None
        _stage("written", target, tmp_path)
        try:
            with open(tmp_path, "rb+") as fh:
                os.fsync(fh.fileno())
            # The permissions it will have, set only now: a temporary file made 0444 before it was written could
            # not be written by its owner.
            os.chmod(tmp_path, _mode_for(target))
        except OSError as exc:
            raise _failure(target, exc) from None
        _stage("synced", target, tmp_path)
        first = tr is not None and target not in tr.written
        if first:  # recorded before the rename: an interrupt at any point after it is rolled back
            tr.written[target] = backup = _backup(target)
        try:
            _replace(tmp_path, target)
        except MienError:  # not replaced: nothing to roll back for this target
            if first:
                del tr.written[target]
                if backup is not None:
                    backup.unlink()
            raise
        done = True
    finally:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if not done and tr is None:  # outside a transaction, a failed write takes its new folders away at once
            _remove_folders(made)


def _backup(target: Path) -> Path | None:
    """A hidden hard link (or copy) of ``target`` beside it, for a rollback; None if there is no target."""
    if not target.is_file():
        return None
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.{_owner_tag()}.", suffix=".bak", dir=target.parent)
    os.close(fd)
    backup = Path(name)
    try:
        os.unlink(backup)
        try:
            os.link(target, backup)
        except OSError:  # no hard links here: copy
            shutil.copy2(target, backup)
    except OSError as exc:
        with contextlib.suppress(OSError):
            backup.unlink()
        raise _failure(target, exc) from None
    return backup


def _replace(tmp: Path, target: Path) -> None:
    try:
        os.replace(tmp, target)
    except OSError as exc:  # e.g. the target is a folder: the old content stays, the temporary file goes
        raise _failure(target, exc) from None
    _stage("replaced", target, tmp)
    _fsync_dir(target.parent)


@contextlib.contextmanager
def transaction(*, force: bool = False) -> Iterator[None]:
    """Keep what every atomic write inside (in this thread) replaces until the block ends: without an exception the
    backups go; with one, every file written is removed or restored to what it was. A write onto a file read inside
    (:func:`note_input`) is refused unless ``force``.

    Parameters
    ----------
    force : bool, default False
        Allow writes onto files the transaction has read (``--force``).

    Yields
    ------
    None
        The block runs inside the transaction.
    """
    tr = _Transaction(force)
    token = _current.set(tr)
    ok = False
    try:
        yield
        ok = True
    finally:
        _current.reset(token)
        with _signals_held():
            for target, backup in reversed(tr.written.items()):
                with contextlib.suppress(OSError):
                    if ok:
                        if backup is not None:
                            backup.unlink()
                    elif backup is not None:
                        os.replace(backup, target)
                    else:
                        target.unlink()
            if not ok:
                for folder in {t.parent for t in tr.written}:
                    _fsync_dir(folder)
                _remove_folders(tr.folders)


@contextlib.contextmanager
def _signals_held():
    """SIGINT and SIGTERM wait (in the main thread) while a transaction ends, so it is never left half undone."""
    main = threading.current_thread() is threading.main_thread() and hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM}) if main else None
    try:
        yield
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def atomic_write_bytes(target: str | Path, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically.

    Parameters
    ----------
    target : str or Path
        File to write.
    data : bytes
        Its whole new content.

    Raises
    ------
    MienError
        As :func:`atomic_path`.
    """
    with atomic_path(target) as tmp:
        view = memoryview(data)
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
        try:
            done = 0
            while done < len(view):
                done += os.write(fd, view[done:done + CHUNK])
                if done < len(view):
                    _stage("partial", Path(target), tmp)
        finally:
            os.close(fd)


def atomic_write_text(target: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically.

    Parameters
    ----------
    target : str or Path
        File to write.
    text : str
        Its whole new content.

    Raises
    ------
    MienError
        As :func:`atomic_path`.
    """
    atomic_write_bytes(target, text.encode("utf-8"))


def atomic_write_with(target: str | Path, writer: Callable[[Path], None], suffix: str | None = None) -> None:
    """Call ``writer(tmp_path)`` and move the result onto ``target`` atomically.

    Parameters
    ----------
    target : str or Path
        File to write.
    writer : callable
        ``writer(tmp_path)`` writes the content to the temporary file.
    suffix : str, optional
        Suffix of the temporary file (as :func:`atomic_path`).

    Raises
    ------
    MienError
        As :func:`atomic_path` (an ``OSError`` from ``writer`` included).
    """
    with atomic_path(target, suffix=suffix) as tmp:
        writer(tmp)


def _current_umask() -> int:
    """The process umask (read by setting and restoring it; brief, so done under a lock)."""
    with _UMASK_LOCK:
        umask = os.umask(0o077)
        os.umask(umask)
    return umask


def _mode_for(target: Path) -> int:
    """The target's current permissions, or the usual ones for a new file (mkstemp would leave 0600)."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        return 0o666 & ~_current_umask()


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
