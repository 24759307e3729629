"""SIGKILL in the middle of writing a model, an image, a landmark file or a whole command's output: the file on disk is
always the old or the new complete version (engine.files.atomic underneath engine.files.model_io, engine.files.imageio
and engine.shapes.shapes_io).

Deterministic: the writer reports each stage of the atomic write on the pipe (``engine.files.atomic.stage_hook``) and
waits there; the test kills it inside the stage it chose — the temporary file just created, half written (the
writer's chunk is made small so every file has a half), written, fsynced, renamed — and knows which version the
file must hold: the previous one until the rename, the new one after it. No sleeps, no luck.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine.files.imageio import read_image
from engine.files.model_io import load_model
from engine.shapes.shapes_io import read_landmarks

ROOT = Path(__file__).resolve().parents[2]

# One process imports the engine once and writes version 0, then forks a writer per round: "go K STAGE" makes the
# child write version K and stop at STAGE, where it reports and waits to be killed.
SERVER = r"""
import contextlib, os, signal, sys
import numpy as np
import engine.files.atomic as atomic
from engine.cli import main
from engine.files.imageio import write_image
from engine.files.model_io import save_model
from engine.shapes.shapes_io import write_landmarks

what, target, *extra = sys.argv[1:]
atomic.CHUNK = 1 << 15  # 32 KiB writes: every file has a "partial" stage
versions = [np.random.default_rng(k).integers(0, 256, (300, 300, 3), dtype=np.uint8) for k in (0, 1)]

def write(k):
    if what == "model":
        save_model(target, "pdm", {"scheme": "face78", "version": k}, {"a": versions[k]})
    elif what == "image":
        write_image(target, versions[k])
    elif what == "landmarks":
        write_landmarks(target, np.full((5000, 2), float(k)))
    elif what == "synth":  # the whole command: photo + landmarks -> output image
        assert main(["synth", extra[0], "--landmarks", extra[1], "--strength", ("0.5", "1.0")[k], "-o", target]) == 0
    elif what == "train-expressions":
        assert main(["train-expressions", extra[0], "-o", target, "--regularisation", ("0.5", "2.0")[k]]) == 0

with contextlib.redirect_stdout(sys.stderr):  # stdout is the protocol with the test
    write(0)
print("ready", flush=True)
for line in sys.stdin:
    _, k, stage = line.split()
    pid = os.fork()
    if pid == 0:
        def hook(at, target_, tmp):
            if at == stage:
                os.write(1, f"at {at}\n".encode())
                while True:
                    signal.pause()
        atomic.stage_hook = hook
        quiet = os.open(os.devnull, os.O_WRONLY)
        os.dup2(quiet, 2)
        with contextlib.redirect_stdout(sys.stderr):
            write(int(k))
        os.write(1, b"finished without reaching the stage\n")
        os._exit(1)
    os.write(1, f"{pid}\n".encode())  # one write: the child's "at STAGE" line cannot land inside it
    os.waitpid(pid, 0)
    print("reaped", flush=True)
"""


def random_versions() -> list[np.ndarray]:
    return [np.random.default_rng(k).integers(0, 256, (300, 300, 3), dtype=np.uint8) for k in (0, 1)]


def version_on_disk(what: str, target: Path, expected) -> int | None:
    """Which complete version the file holds (None: neither), read the way the engine reads it."""
    if what == "model":
        meta, arrays = load_model(target, "pdm", scheme="face78")
        k = meta["version"]
        return k if np.array_equal(arrays["a"], expected[k]) else None
    if what == "image":
        image = read_image(target)
        return next((k for k in (0, 1) if np.array_equal(image, expected[k])), None)
    if what == "landmarks":
        pts = read_landmarks(target)
        return int(pts[0, 0]) if pts.shape == (5000, 2) and np.unique(pts).size == 1 else None
    if what == "synth":
        data = target.read_bytes()
        return next((k for k in (0, 1) if data == expected[k]), None)
    from engine.expressions.expression import ExpressionModel

    reg = ExpressionModel.load(target).regularisation["paper"]
    return {0.5: 0, 2.0: 1}.get(reg)


STAGES = ("open", "partial", "written", "synced", "replaced")


@pytest.mark.parametrize("what,name,stages", [
    ("model", "model.npz", STAGES), ("image", "out.png", STAGES), ("landmarks", "labels.pts", STAGES),
    ("synth", "synth.png", ("partial", "synced", "replaced")),  # whole commands: the stages around the rename
    ("train-expressions", "expr.npz", ("partial", "replaced"))])
def test_sigkill_mid_write_leaves_old_or_new_version(bad, tmp_path, capsys, what, name, stages):
    from engine.cli import main

    target = tmp_path / name
    extra = {"synth": [bad.face, bad.face_pts], "train-expressions": [bad.good_dataset]}.get(what, [])
    expected = random_versions()
    if what == "synth":  # the two outputs, rendered here first
        expected = []
        for k, s in enumerate(("0.5", "1.0")):
            assert main(["synth", str(bad.face), "--landmarks", str(bad.face_pts), "--strength", s,
                         "-o", str(bad.root / f"kill-v{k}.png")]) == 0
            expected.append((bad.root / f"kill-v{k}.png").read_bytes())
        capsys.readouterr()
    proc = subprocess.Popen([sys.executable, "-c", SERVER, what, str(target), *map(str, extra)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, cwd=ROOT, text=True)
    on_disk, killed = 0, []
    try:
        assert proc.stdout.readline().strip() == "ready"
        for round_, stage in enumerate(stages * 2):  # every stage with either version as the new one
            new = 1 - on_disk
            proc.stdin.write(f"go {new} {stage}\n")
            proc.stdin.flush()
            lines = [proc.stdout.readline().strip() for _ in range(2)]  # the pid and "at STAGE", in either order
            assert f"at {stage}" in lines, lines
            pid = int(next(ln for ln in lines if ln.isdigit()))
            os.kill(pid, signal.SIGKILL)
            assert proc.stdout.readline().strip() == "reaped"
            if stage == "replaced":
                on_disk = new
            k = version_on_disk(what, target, expected)
            assert k == on_disk, f"killed at {stage!r} (round {round_}): the file holds {k}, expected {on_disk}"
            killed.append(stage)
    finally:
        proc.kill()
        proc.wait()
    assert killed == list(stages * 2)
    # Only the target and (killed writers') hidden temporary files: never a half-written target.
    assert all(p.name == name or p.name.startswith(f".{name}.") for p in tmp_path.iterdir())
    # The next write into the folder (here, by this process) removes what the killed writers left.
    from engine.files.atomic import atomic_write_text

    atomic_write_text(tmp_path / "after.txt", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["after.txt", name])
