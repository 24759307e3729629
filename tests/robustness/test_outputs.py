"""What an output path may be (issue 23: 1, 17): a device node, FIFO, socket or folder given as an output is refused
and stays what it was, a symlink is written through and kept, and nothing is left behind: not the folders a failed
command made, not the hidden temporary files of a writer that was killed.

Special files are made in the test's own temporary folder, never the system's (a character device needs CAP_MKNOD:
skipped where it may not be made).
"""

from __future__ import annotations

import errno
import os
import signal
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from engine.cli import main
from engine.errors import MienError
from engine.files import atomic

ROOT = Path(__file__).resolve().parents[2]


def special(tmp_path: Path, kind: str, ext: str = ".csv") -> Path:
    """A FIFO, character device (null: 1, 3), Unix socket or folder named like an output file."""
    path = tmp_path / f"{kind}{ext}"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "chardev":
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, OSError) as exc:
            pytest.skip(f"cannot make a character device here ({exc.strerror}); the FIFO case covers the same path")
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        try:
            sock.bind(str(path))
        except OSError as exc:  # a path too long for sun_path
            pytest.skip(f"cannot bind a Unix socket at {path} ({exc})")
        finally:
            sock.close()
    else:
        path.mkdir()
    return path


def kind_of(path: Path) -> str:
    mode = path.lstat().st_mode
    return {stat.S_IFIFO: "fifo", stat.S_IFCHR: "chardev", stat.S_IFSOCK: "socket", stat.S_IFDIR: "folder",
            stat.S_IFREG: "file", stat.S_IFLNK: "link"}[stat.S_IFMT(mode)]


def one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("kind,words", [("fifo", "FIFO"), ("chardev", "character device"), ("socket", "socket"),
                                        ("folder", "folder")])
def test_a_special_output_is_refused_and_stays_what_it_was(bad, tmp_path, capsys, kind, words):
    """``mien convert a.pts /dev/full --format csv`` as root turned the device into a CSV file."""
    target = special(tmp_path, kind)
    if kind != "folder":  # (convert writes one file per face into a folder it is given)
        rc = main(["convert", str(bad.face_pts), str(target), "--format", "csv"])
        line = one_error(capsys)
        assert rc == 2 and str(target) in line and words in line, line
        assert kind_of(target) == kind
    # every writer goes through the same layer: an image, and the engine call itself
    image = special(tmp_path, kind, ".png")
    rc = main(["synth", str(bad.face), "--landmarks", str(bad.face_pts), "--fast", "-o", str(image)])
    assert rc == 2 and words in one_error(capsys) and kind_of(image) == kind
    with pytest.raises(MienError, match=words):
        atomic.atomic_write_text(target, "x")
    assert kind_of(target) == kind
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name, image.name])  # no temporary file


def test_a_symlink_output_is_written_through_and_kept(bad, tmp_path, capsys):
    real = tmp_path / "data" / "faces.csv"
    real.parent.mkdir()
    real.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(Path("data") / "faces.csv")
    assert main(["convert", str(bad.face_pts), str(link), "--format", "csv"]) == 0
    assert link.is_symlink() and os.readlink(link) == str(Path("data") / "faces.csv")
    first = real.read_text()
    assert main(["convert", str(bad.face_pts), str(tmp_path / "plain.csv"), "--format", "csv"]) == 0
    assert first == (tmp_path / "plain.csv").read_text() != "old\n"
    # a link inside a transaction that fails is restored through the link too
    with pytest.raises(RuntimeError), atomic.transaction():
        atomic.atomic_write_text(link, "new\n")
        assert real.read_text() == "new\n"
        raise RuntimeError
    assert link.is_symlink() and real.read_text() == first
    assert sorted(p.name for p in real.parent.iterdir()) == ["faces.csv"]


@pytest.mark.parametrize("leads_to", ["fifo", "chardev", "nowhere"])
def test_a_symlink_to_a_special_file_or_to_nothing_is_refused(bad, tmp_path, capsys, leads_to):
    if leads_to == "nowhere":
        end, words = tmp_path / "missing.csv", "leads to no file"
    else:
        end, words = special(tmp_path, leads_to), {"fifo": "FIFO", "chardev": "character device"}[leads_to]
    link = tmp_path / "out.csv"
    link.symlink_to(end)
    assert main(["convert", str(bad.face_pts), str(link), "--format", "csv"]) == 2
    line = one_error(capsys)
    assert str(link) in line and words in line, line
    assert link.is_symlink() and os.readlink(link) == str(end)
    assert leads_to == "nowhere" and not end.exists() or kind_of(end) == leads_to


def test_a_failed_convert_removes_the_folders_it_made(bad, tmp_path, capsys, monkeypatch):
    """The second face's file cannot be written (disk full): the first is removed and so are the new folders."""
    src = tmp_path / "in"
    for person in ("p1", "p2"):
        (src / person).mkdir(parents=True)
        (src / person / "neutral.pts").write_bytes(bad.face_pts.read_bytes())
    out = tmp_path / "new" / "out"
    real_write = os.write

    def write(fd, data):
        if os.readlink(f"/proc/self/fd/{fd}").startswith(str(out / "p2")):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", write)
    rc = main(["convert", str(src), str(out)])
    monkeypatch.undo()
    assert rc == 2 and "No space left" in one_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]  # new/, new/out/, out/p1/, out/p2/ all gone


def test_a_failed_write_outside_a_transaction_removes_the_folders_it_made(tmp_path):
    target = tmp_path / "a" / "b" / "x.txt"

    def fail(tmp):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    with pytest.raises(MienError, match="Input/output error"):
        atomic.atomic_write_with(target, fail)
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "a").mkdir()  # an existing folder stays
    with pytest.raises(MienError):
        atomic.atomic_write_with(target, fail)
    assert [p.name for p in tmp_path.rglob("*")] == ["a"]


# -- leftovers of killed writers --------------------------------------------------------------------------------------

# Runs `mien batch` (one worker: in this process) and stops it inside the atomic write of its first output, with the
# rendered image in the hidden temporary file, until the test kills it.
KILLED_BATCH = r"""
import os, signal, sys
import engine.files.atomic as atomic
from engine.cli import main

def hook(stage, target, tmp):
    if stage == "written" and target.suffix == ".png":
        os.write(1, f"at {stage} {tmp}\n".encode())
        while True:
            signal.pause()

atomic.stage_hook = hook
sys.exit(main(sys.argv[1:]))
"""


def test_a_rerun_removes_what_a_killed_batch_left_behind(bad, tmp_path, capsys):
    photos, out = tmp_path / "photos", tmp_path / "out"
    photos.mkdir()
    (photos / "a.png").write_bytes(bad.face.read_bytes())
    (photos / "a.pts").write_bytes(bad.face_pts.read_bytes())
    args = ["batch", str(photos), "-o", str(out), "--workers", "1", "--fast", "--from", "neutral"]
    proc = subprocess.Popen([sys.executable, "-c", KILLED_BATCH, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, cwd=ROOT, text=True)
    try:
        line = proc.stdout.readline().split()
        assert line[:2] == ["at", "written"], line
        tmp = Path(line[2])
        assert tmp.parent == out and tmp.name.startswith(".a_happy1.png.") and tmp.stat().st_size > 0
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert tmp.exists()  # what SIGKILL leaves: the hidden temporary file, which used to stay for good
    assert main(args + ["--overwrite"]) == 0
    capsys.readouterr()
    assert not tmp.exists()
    assert sorted(p.name for p in out.iterdir()) == [".mien-batch.json", "a_happy1.png"]


def test_leftovers_of_live_processes_and_other_files_are_kept(tmp_path):
    me = atomic._owner_tag()
    parent = f"{atomic._host_tag()}-{os.getppid()}"  # alive: the process that started this one
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # reaped: its pid names no process (until reused, which only keeps a file)
    names = {f".x.png.{me}.abcdefgh.png": True, f".x.png.{parent}.abcdefgh.png": True,
             f".x.png.{atomic._host_tag()}-{dead.pid}.abcdefgh.png": False,
             f".x.png.{atomic._host_tag()}-{dead.pid}.abcd_fgh.bak": False,
             f".x.png.00000000-{dead.pid}.abcdefgh.png": True,  # another host's: its process is not ours to ask
             f".x.png.{atomic._host_tag()}-{dead.pid}.abc.png": True,  # not a name the writer makes
             "x.png": True, ".hidden.png": True}
    for name in names:
        (tmp_path / name).write_text("x")
    removed = atomic.remove_leftovers(tmp_path)
    assert sorted(p.name for p in removed) == sorted(n for n, keep in names.items() if not keep)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(n for n, keep in names.items() if keep)
