"""`mien batch` at its limits (issue 23: 9, 12, 15, 16, 17, 18, 19): scheduler addresses that are malformed, silent
or not Dask's, a worker count above the cores, a parent killed under its pool, folders of earlier batches inside the
input, and the wording of what it refuses. Every failure is one line, and a batch that fails before any work leaves
nothing in its output folder."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import engine.workflows.batch_dask as batch_dask
from engine.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def photos(bad, tmp_path) -> Path:
    """One face photo with its landmarks beside it."""
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / f"a{bad.face.suffix}").write_bytes(bad.face.read_bytes())
    (folder / "a.pts").write_bytes(bad.face_pts.read_bytes())
    return folder


@pytest.fixture
def listener():
    """A TCP port on localhost where something listens: ``serve(reply)`` answers each connection with ``reply``
    bytes (None: never answers, the connection stays open)."""
    server = socket.create_server(("127.0.0.1", 0))
    conns: list[socket.socket] = []
    stop = threading.Event()

    def serve(reply: bytes | None) -> str:
        def loop():
            while not stop.is_set():
                try:
                    conn, _ = server.accept()
                except OSError:
                    return
                conns.append(conn)
                if reply is not None:
                    conn.sendall(reply)

        threading.Thread(target=loop, daemon=True).start()
        return f"tcp://127.0.0.1:{server.getsockname()[1]}"

    yield serve
    stop.set()
    server.close()
    for c in conns:
        c.close()


@pytest.mark.parametrize("address,words", [
    ("udp://127.0.0.1:8786", "unknown address scheme 'udp'; expected tcp://HOST:PORT"),
    ("inproc://x", "an inproc:// scheduler lives inside one process; expected tcp://HOST:PORT"),
    ("inproc://192.0.2.2/1/1", "an inproc:// scheduler lives inside one process"),
    ("tcp://127.0.0.1", "expected tcp://HOST:PORT"),
    ("tcp://127.0.0.1:99999", "expected tcp://HOST:PORT"),
    ("tcp://127.0.0.1:8786/path", "expected tcp://HOST:PORT"),
])
def test_scheduler_addresses_dask_cannot_use_are_one_line(photos, tmp_path, address, words, one_error):
    """udp:// and inproc:// were ValueError tracebacks from Dask."""
    out = tmp_path / "out"
    rc = main(["batch", str(photos), "-o", str(out), "--fast", "--scheduler", address])
    line = one_error()
    assert rc == 2 and f"--scheduler {address!r}: " in line and words in line, line
    assert not out.exists()


@pytest.mark.parametrize("reply,words", [
    (None, "accepted the connection but did not answer within 0.5 s"),
    (b"\xff" * 64 + b"garbage" * 100, "did not answer as a Dask scheduler (Maximum allowed dimension exceeded)"),
    (b"\x00" * 4096, "did not answer as a Dask scheduler"),
])
def test_a_listener_that_is_no_scheduler_fails_in_time_and_leaves_nothing(photos, tmp_path, capsys, monkeypatch,
                                                                         listener, reply, words, one_error):
    """Something listening that never answers held the batch past 120 s despite its timeout; garbage was reported as
    'out of memory' or a traceback. Either way OUT/.mien-batch.json was written first, so a corrected rerun with
    other settings was refused."""
    monkeypatch.setattr(batch_dask, "SCHEDULER_TIMEOUT", 0.5)
    address = listener(reply)
    out = tmp_path / "out"
    out.mkdir()  # it exists already, empty: it stays so
    rc = main(["batch", str(photos), "-o", str(out), "--fast", "--scheduler", address])
    line = one_error()
    assert rc == 2 and address in line and words in line and "out of memory" not in line, line
    assert list(out.iterdir()) == []
    rc = main(["batch", str(photos), "-o", str(out), "--fast", "--workers", "1", "--expressions", "sad=1"])
    assert rc == 0 and (out / "a_sad1.png").is_file(), capsys.readouterr().err  # other settings: not refused


# A batch of three photos on a pool: when the first result arrives the script reports its pool's workers and waits
# to be killed (the workers then idle on their pipe, where a SIGKILLed parent left them for good).
KILLED_PARENT = r"""
import multiprocessing, os, signal, sys
import engine.workflows.batch as batch
from engine.cli import main

os.cpu_count = lambda: 2  # the cap, whatever this machine has

def first_result(self, result):
    pids = sorted(p.pid for p in multiprocessing.active_children() if p.name.startswith("SpawnProcess"))
    os.write(1, (" ".join(map(str, pids)) + "\n").encode())
    while True:
        signal.pause()

batch.BatchProgress.__call__ = first_result
main(["batch", sys.argv[1], "-o", sys.argv[2], "--workers", "1000", "--fast"])
"""


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")  # a zombie has ended; init reaps it
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads process states from /proc")
def test_a_thousand_workers_are_capped_and_die_with_their_killed_parent(tmp_path):
    """``--workers 1000`` started a process per photo (30 photos: 30 processes, 3.4 GB on 2 cores); a SIGKILLed
    batch left its pool's workers blocked in a pipe read for good (about 120 MB each)."""
    folder = tmp_path / "photos"
    folder.mkdir()
    for name in "abc":  # fail at once (not images): the pool, not the photos, is under test
        (folder / f"{name}.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    log = tmp_path / "stderr.txt"
    with open(log, "wb") as err_file:  # a file, not a pipe: workers that outlive the parent would hold a pipe open
        proc = subprocess.Popen([sys.executable, "-c", KILLED_PARENT, str(folder), str(tmp_path / "out")],
                                stdout=subprocess.PIPE, stderr=err_file, cwd=ROOT)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
    deadline = time.monotonic() + 30  # a deadline for the condition, not a sleep the result depends on
    while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [p for p in pids if not _gone(p)]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    err = log.read_text()
    assert len(pids) == 2, (pids, err)  # capped at the 2 cores, not a worker per photo
    assert "--workers 1000: capped at the 2 cores here" in err and "on 2 worker process(es)" in err, err
    assert alive == [], "pool workers outlived their killed parent"


def test_an_earlier_batch_inside_the_input_is_not_taken_as_photos(bad, photos, capsys):
    """A second batch into a new folder under the input re-processed the first batch's outputs
    (``a_happy1_happy1``)."""
    args = ["batch", str(photos), "--fast", "--workers", "1"]
    assert main(args + ["-o", str(photos / "out1")]) == 0
    capsys.readouterr()
    assert main(args + ["-o", str(photos / "out2")]) == 0
    err = capsys.readouterr().err
    assert f"warning: {photos / 'out1'}: an earlier batch's outputs (.mien-batch.json); not searched" in err, err
    assert sorted(p.name for p in (photos / "out2").iterdir()) == [".mien-batch.json", "a_happy1.png"]


def test_links_leading_out_of_the_input_are_skipped_and_named(bad, photos, tmp_path, capsys):
    outside = tmp_path / "elsewhere.png"
    outside.write_bytes(bad.face.read_bytes())
    (photos / "link.png").symlink_to(outside)
    (photos / ".store").mkdir()
    (photos / ".store" / "b.png").write_bytes(bad.face.read_bytes())
    (photos / "inside.png").symlink_to(photos / ".store" / "b.png")  # stays inside: taken
    rc = main(["batch", str(photos), "-o", str(tmp_path / "out"), "--fast", "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 0 and f"warning: {photos / 'link.png'}: a link leading out of {photos}; skipped" in err, err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".mien-batch.json", "a_happy1.png",
                                                                    "inside_happy1.png"]


def test_the_input_as_the_output_folder_says_so(photos, tmp_path, one_error):
    """``batch good -o good`` said 'no photos in good'."""
    photo = photos / "a.png"
    for given, out, where in ((photos, photos, "is the"), (photos, tmp_path, "is inside the"),
                              (photo, photos, "lies in the")):  # `batch a.png -o .` said 'no photos in a.png'
        rc = main(["batch", str(given), "-o", str(out), "--fast"])
        line = one_error()
        assert rc == 2 and f"{given}: {where} output folder {out}, whose files are never taken" in line, line
    assert sorted(p.name for p in photos.iterdir()) == ["a.png", "a.pts"]


def test_two_inputs_with_a_photo_of_the_same_name_say_so(bad, photos, tmp_path, one_error):
    """``batch good other`` said '(same name, other extension)' for two .png."""
    other = tmp_path / "other"
    other.mkdir()
    (other / "a.png").write_bytes(bad.face.read_bytes())
    (other / "a.jpg").write_bytes(b"\xff\xd8")
    rc = main(["batch", str(photos), str(other / "a.png"), "-o", str(tmp_path / "out"), "--fast"])
    line = one_error()
    assert rc == 2 and "(the same name in two inputs)" in line and "separate output folders" in line, line
    rc = main(["batch", str(other), "-o", str(tmp_path / "out"), "--fast", "--format", "png"])
    line = one_error()
    assert rc == 2 and "(same name, other extension); rename one" in line, line


# The pool's workers are killed (as the system's OOM killer would) when the first photo is done: the rest cannot be.
KILLED_WORKERS = r"""
import multiprocessing, os, signal, sys
import engine.workflows.batch as batch
from engine.cli import main

drawn = batch.BatchProgress.__call__

def first_result(self, result):
    if self.done == 0:
        for p in multiprocessing.active_children():
            if p.name.startswith("SpawnProcess"):
                os.kill(p.pid, signal.SIGKILL)
    drawn(self, result)

batch.BatchProgress.__call__ = first_result
sys.exit(main(["batch", sys.argv[1], "-o", sys.argv[2], "--workers", "2", "--fast"]))
"""


def test_a_worker_killed_under_the_batch_is_one_line(bad, tmp_path):
    """A pool worker killed by the system ended the batch in a BrokenProcessPool traceback."""
    folder = tmp_path / "photos"
    folder.mkdir()
    for name in "abcdef":  # real renders: those not started when the workers die cannot finish
        (folder / f"{name}.png").write_bytes(bad.face.read_bytes())
        (folder / f"{name}.pts").write_bytes(bad.face_pts.read_bytes())
    proc = subprocess.run([sys.executable, "-c", KILLED_WORKERS, str(folder), str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(errors) == 1 and "a worker process died (killed, or out of memory?) after" in errors[0], proc.stderr
    assert "run the same command again to resume" in errors[0]
