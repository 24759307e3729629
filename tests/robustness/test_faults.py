"""Faults while a command runs: disk full (ENOSPC), ``ulimit -f`` (EFBIG), an I/O error at fsync, a read-only target or
folder as a normal user, SIGINT / SIGTERM at every stage. Each ends in one line, an exit code ≠ 0 and nothing
written: no output, no temporary file, and an output that existed before is there unchanged.

Faults are injected deterministically: ``os.write``/``os.fsync`` fail for files under a chosen folder (the engine
writes every output through them, engine/files/atomic.py), the kernel's own RLIMIT_FSIZE, a 64 kB tmpfs where mounting
is allowed, and signals sent when the child reports (through a pipe) that it has reached the stage under test.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from engine.cli import main

ROOT = Path(__file__).resolve().parents[2]


def commands(bad, out: Path, full: Path) -> dict[str, list]:
    """Command lines whose last output goes to ``full`` (the folder that fails), the others to ``out``."""
    return {
        "synth": ["synth", bad.face, "--landmarks", bad.face_pts, "-o", out / "o.png", "--save-landmarks",
                  full / "o.pts"],
        "fit": ["fit", bad.face, "--init-box", "60,80,200,200", "-o", out / "o.pts", "--show", full / "x.png"],
        "train-expressions": ["train-expressions", bad.good_dataset, "-o", full / "m.npz", "--regularisation", "1"],
    }


def snapshot(*folders: Path) -> dict[str, bytes]:
    return {str(p): p.read_bytes() for f in folders for p in sorted(f.rglob("*")) if p.is_file()}


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if "error:" in ln or "Traceback" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def folders(tmp_path):
    out, full = tmp_path / "out", tmp_path / "full"
    out.mkdir()
    full.mkdir()
    (out / "o.pts").write_text("the user's old landmarks\n")  # outputs that exist already must survive a failure
    (out / "o.png").write_bytes(b"the user's old picture")
    return out, full


@pytest.mark.parametrize("cmd", ["synth", "fit", "train-expressions"])
@pytest.mark.parametrize("fault", ["ENOSPC", "EFBIG", "EIO-at-fsync"])
def test_a_write_fault_ends_in_one_line_and_leaves_nothing(bad, folders, capsys, monkeypatch, cmd, fault):
    out, full = folders
    real_write, real_fsync = os.write, os.fsync

    def failing(fd) -> bool:
        try:
            return os.readlink(f"/proc/self/fd/{fd}").startswith(str(full))
        except OSError:
            return False

    def write(fd, data):
        if fault != "EIO-at-fsync" and failing(fd):
            code = errno.ENOSPC if fault == "ENOSPC" else errno.EFBIG
            raise OSError(code, os.strerror(code))
        return real_write(fd, data)

    def fsync(fd):
        if fault == "EIO-at-fsync" and failing(fd):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real_fsync(fd)

    before = snapshot(out, full)
    monkeypatch.setattr(os, "write", write)
    monkeypatch.setattr(os, "fsync", fsync)
    rc = main([str(a) for a in commands(bad, out, full)[cmd]])
    monkeypatch.undo()
    line = one_error_line(capsys.readouterr().err)
    assert rc == 2
    assert str(full) in line and os.strerror({"ENOSPC": errno.ENOSPC, "EFBIG": errno.EFBIG}.get(fault, errno.EIO)) in line
    assert snapshot(out, full) == before  # nothing new, the old outputs as they were, no temporary files


def test_ulimit_f_in_a_real_process(bad, folders):
    """The kernel's RLIMIT_FSIZE (``ulimit -f``): the PNG is larger than the limit, the landmarks are not."""
    out, _ = folders
    before = snapshot(out)
    limit = "import resource; resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))\n"
    args = ["synth", bad.face, "--landmarks", bad.face_pts, "-o", out / "new.png", "--save-landmarks", out / "n.pts"]
    res = subprocess.run([sys.executable, "-B", "-c", limit + "from engine.cli import main; import sys\n"
                          f"sys.exit(main({[str(a) for a in args]!r}))"], capture_output=True, text=True, cwd=ROOT)
    line = one_error_line(res.stderr)
    assert res.returncode == 2 and str(out / "new.png") in line and "File too large" in line
    assert snapshot(out) == before


def _can_mount_tmpfs(where: Path) -> bool:
    where.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)], capture_output=True)
    return res.returncode == 0


def test_disk_full_on_a_real_filesystem(bad, folders, tmp_path):
    """A 64 kB tmpfs: the second output does not fit (runs where mounting is allowed, e.g. as root)."""
    out, _ = folders
    disk = tmp_path / "disk"
    if shutil.which("mount") is None or not _can_mount_tmpfs(disk):
        pytest.skip("cannot mount a tmpfs here (needs root); the injected ENOSPC above covers the same path")
    try:
        before = snapshot(out, disk)
        res = subprocess.run([sys.executable, "-m", "engine.cli", "fit", str(bad.face), "--init-box", "60,80,200,200",
                              "-o", str(out / "o.pts"), "--show", str(disk / "x.png")],
                             capture_output=True, text=True, cwd=ROOT)
        line = one_error_line(res.stderr)
        assert res.returncode == 2 and str(disk / "x.png") in line and "No space left on device" in line
        assert snapshot(out, disk) == before
    finally:
        subprocess.run(["umount", str(disk)], check=True)


# ------------------------------------------------------------------------------------------ a normal user


def as_normal_user() -> list[str]:
    """A command prefix running as an unprivileged user (root bypasses file permissions), or skip."""
    if os.getuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: cannot test as a normal user")
    return ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]


@pytest.mark.parametrize("what", ["read-only target", "read-only folder"])
def test_read_only_targets_as_a_normal_user(bad, tmp_path, what):
    prefix = as_normal_user()
    work = tmp_path / "work"
    work.mkdir()
    target = work / "out.png"
    target.write_bytes(b"precious")
    if prefix:
        os.chown(work, 65534, 65534)
        os.chown(target, 65534, 65534)
    face = work / "face.png"
    shutil.copy(bad.face, face)
    shutil.copy(bad.face_pts, work / "face.pts")
    for p in (face, work / "face.pts"):
        os.chmod(p, 0o644)
    os.chmod(target, 0o444 if what == "read-only target" else 0o644)
    if what == "read-only folder":
        os.chmod(work, 0o555)
    os.chmod(tmp_path, 0o755)
    res = subprocess.run(prefix + [sys.executable, "-B", "-m", "engine.cli", "synth", str(face), "--landmarks",
                                   str(work / "face.pts"), "-o", str(target)],
                         capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, HOME=str(work)))
    os.chmod(work, 0o755)
    line = one_error_line(res.stderr)
    assert res.returncode == 2 and str(target) in line, res.stderr
    assert re.search("read-only|not writable|Permission denied", line), line
    assert target.read_bytes() == b"precious"
    assert sorted(p.name for p in work.iterdir()) == ["face.png", "face.pts", "out.png"]


# ------------------------------------------------------------------------------------------ signals

# One server imports the engine once and forks a child per case; the child reports each stage of the engine's atomic
# writer on stdout and waits there until the parent has signalled it (the pipe handshake): the signal arrives inside
# the stage under test, whatever the machine's load.
SERVER = textwrap.dedent(r"""
    import json, os, sys, time
    import engine.files.atomic as atomic
    from engine.cli import main
    from engine.expressions.expression import load_default_expression_model
    atomic.CHUNK = 1 << 12  # 4 KiB writes: every output has a "partial" stage
    load_default_expression_model()  # loaded once, here: each forked child has it
    print("ready", flush=True)
    for line in sys.stdin:
        stage, err_path, args = json.loads(line)
        pid = os.fork()
        if pid == 0:
            def hook(at, target, tmp):
                if at == stage:
                    os.write(1, f"at {at}\n".encode())
                    while True:  # the signal's handler runs here, whether it came before or during a sleep
                        time.sleep(0.01)
            atomic.stage_hook = hook
            fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 2)
            try:
                rc = main(args)
            except BaseException as exc:
                print(f"raised {exc!r}", file=sys.stderr)
                rc = 99
            sys.stderr.flush()
            os._exit(rc)
        print(pid, flush=True)
        _, status = os.waitpid(pid, 0)
        print(os.waitstatus_to_exitcode(status), flush=True)
""")


@pytest.fixture(scope="module")
def server():
    proc = subprocess.Popen([sys.executable, "-c", SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    assert proc.stdout.readline().strip() == "ready"
    yield proc
    proc.kill()
    proc.wait()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("stage", ["open", "partial", "synced", "replaced"])
def test_a_signal_at_any_stage_of_writing_leaves_nothing(bad, folders, server, sig, stage):
    import json

    out, _ = folders
    before = snapshot(out)
    args = ["synth", bad.face, "--landmarks", bad.face_pts, "-o", out / "o.png", "--save-landmarks", out / "o.pts",
            "--fast"]
    err_path = out.parent / "stderr.txt"
    server.stdin.write(json.dumps([stage, str(err_path), [str(a) for a in args]]) + "\n")
    server.stdin.flush()
    lines = [server.stdout.readline().strip() for _ in range(2)]  # the child's pid and "at STAGE", in either order
    assert f"at {stage}" in lines, lines
    pid = int(next(ln for ln in lines if ln.lstrip("-").isdigit()))
    os.kill(pid, sig)
    rc = int(server.stdout.readline())
    name = "interrupted" if sig == signal.SIGINT else "terminated"
    err = err_path.read_text()
    assert rc == 128 + sig and err.strip() == f"mien synth: {name}", err
    assert snapshot(out) == before


SITE = textwrap.dedent(r"""
    # Loaded at interpreter start (PYTHONPATH): waits for the parent as soon as module WAIT_FOR has been imported.
    import importlib.abc, os, sys
    class _Wait(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name != os.environ["WAIT_FOR"]:
                return None
            sys.meta_path.remove(self)
            import importlib.util
            spec = importlib.util.find_spec(name)
            loader = spec.loader
            real = loader.exec_module
            def exec_module(module):
                real(module)
                print("imported", flush=True)
                sys.stdin.readline()
            loader.exec_module = exec_module
            return spec
    sys.meta_path.insert(0, _Wait())
""")


@pytest.mark.parametrize("module", ["engine.cli", "engine.commands.synth", "cv2"])
def test_ctrl_c_in_the_first_second_is_one_line(bad, tmp_path, module):
    """The real ``mien`` script, interrupted while it imports: the CLI module, a command, OpenCV."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SITE)
    mien = Path(sys.executable).with_name("mien")
    if not mien.exists():
        pytest.skip(f"no mien script beside {sys.executable}")
    env = dict(os.environ, PYTHONPATH=f"{site}{os.pathsep}{ROOT}", WAIT_FOR=module)
    proc = subprocess.Popen([str(mien), "synth", str(bad.face), "--landmarks", str(bad.face_pts), "-o",
                             str(tmp_path / "o.png")], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    try:
        assert proc.stdout.readline().strip() == "imported", proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        proc.stdin.close()
        err = proc.stderr.read()
        proc.wait(60)
    finally:
        proc.kill()
    assert proc.returncode == 130 and err.strip() in ("mien synth: interrupted", "mien: interrupted"), err
    assert not (tmp_path / "o.png").exists()
