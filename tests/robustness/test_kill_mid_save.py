"""SIGKILL in the middle of writing a model or an output image, repeatedly: the file on disk is always the old or the
new complete version (engine.atomic underneath engine.model_io and engine.imageio)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from engine.imageio import read_image
from engine.model_io import load_model

ROOT = Path(__file__).resolve().parents[2]

# One process imports the engine once, then forks a writer per round; the test SIGKILLs the writer mid-loop.
# The writer alternates between two versions k = 0, 1 of the file (the first is written before "ready").
SERVER = r"""
import contextlib, os, sys
import numpy as np
from engine.cli import main
from engine.imageio import write_image
from engine.model_io import save_model

what, target, *extra = sys.argv[1:]
versions = [np.random.default_rng(k).integers(0, 256, (700, 700, 3), dtype=np.uint8) for k in (0, 1)]

def write(k):
    if what == "model":
        save_model(target, "pdm", {"scheme": "face78", "version": k}, {"a": versions[k]})
    elif what == "image":
        write_image(target, versions[k])
    elif what == "synth":  # the whole command: photo + landmarks -> output image
        assert main(["synth", extra[0], "--landmarks", extra[1], "--strength", ("0.5", "1.0")[k], "-o", target]) == 0
    elif what == "train-expressions":
        assert main(["train-expressions", extra[0], "-o", target, "--regularisation", ("0.5", "2.0")[k]]) == 0

with contextlib.redirect_stdout(sys.stderr):  # stdout is the protocol with the test
    write(0)
print("ready", flush=True)
for line in sys.stdin:
    pid = os.fork()
    if pid == 0:
        quiet = os.open(os.devnull, os.O_WRONLY)
        os.dup2(quiet, 1)
        os.dup2(quiet, 2)
        k = 1
        while True:
            write(k)
            k = 1 - k
    print(pid, flush=True)
    os.waitpid(pid, 0)
    print("reaped", flush=True)
"""


def random_versions() -> list[np.ndarray]:
    return [np.random.default_rng(k).integers(0, 256, (700, 700, 3), dtype=np.uint8) for k in (0, 1)]


def version_on_disk(what: str, target: Path, expected) -> int | None:
    """Which complete version the file holds (None: neither), read the way the engine reads it."""
    if what == "model":
        meta, arrays = load_model(target, "pdm", scheme="face78")
        k = meta["version"]
        return k if np.array_equal(arrays["a"], expected[k]) else None
    if what == "image":
        image = read_image(target)
        return next((k for k in (0, 1) if np.array_equal(image, expected[k])), None)
    if what == "synth":
        data = target.read_bytes()
        return next((k for k in (0, 1) if data == expected[k]), None)
    from engine.expression import ExpressionModel

    reg = ExpressionModel.load(target).regularisation["paper"]
    return {0.5: 0, 2.0: 1}.get(reg)


@pytest.mark.parametrize("what,name,rounds", [("model", "model.npz", 10), ("image", "out.png", 10),
                                              ("synth", "synth.png", 6), ("train-expressions", "expr.npz", 6)])
def test_sigkill_mid_write_leaves_old_or_new_version(bad, tmp_path, capsys, what, name, rounds):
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
    rng = np.random.default_rng(11)
    seen = set()
    try:
        assert proc.stdout.readline().strip() == "ready"
        for _ in range(rounds):
            proc.stdin.write("go\n")
            proc.stdin.flush()
            pid = int(proc.stdout.readline())
            time.sleep(rng.uniform(0.03, 0.3 if what in ("model", "image") else 0.5))
            os.kill(pid, signal.SIGKILL)
            assert proc.stdout.readline().strip() == "reaped"
            k = version_on_disk(what, target, expected)
            assert k is not None, "the file on disk is neither the old nor the new version"
            seen.add(k)
    finally:
        proc.kill()
        proc.wait()
    assert seen == {0, 1}  # the kills landed while new versions were being written
    # Only the target and (killed writers') hidden temporary files: never a half-written target.
    assert all(p.name == name or p.name.startswith(f".{name}.") for p in tmp_path.iterdir())
