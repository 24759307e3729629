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
SERVER = r"""
import os, sys
import numpy as np
from engine.imageio import write_image
from engine.model_io import save_model

what, target = sys.argv[1], sys.argv[2]
versions = [np.random.default_rng(k).integers(0, 256, (700, 700, 3), dtype=np.uint8) for k in (0, 1)]

def write(k):
    if what == "model":
        save_model(target, "pdm", {"scheme": "face78", "version": k}, {"a": versions[k]})
    else:
        write_image(target, versions[k])

write(0)
print("ready", flush=True)
for line in sys.stdin:
    pid = os.fork()
    if pid == 0:
        k = 1
        while True:
            write(k)
            k = 1 - k
    print(pid, flush=True)
    os.waitpid(pid, 0)
    print("reaped", flush=True)
"""


def versions() -> list[np.ndarray]:
    return [np.random.default_rng(k).integers(0, 256, (700, 700, 3), dtype=np.uint8) for k in (0, 1)]


@pytest.mark.parametrize("what,name", [("model", "model.npz"), ("image", "out.png")])
def test_sigkill_mid_write_leaves_old_or_new_version(tmp_path, what, name):
    target = tmp_path / name
    expected = versions()
    proc = subprocess.Popen([sys.executable, "-c", SERVER, what, str(target)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, cwd=ROOT, text=True)
    rng = np.random.default_rng(11)
    seen = set()
    try:
        assert proc.stdout.readline().strip() == "ready"
        for _ in range(10):
            proc.stdin.write("go\n")
            proc.stdin.flush()
            pid = int(proc.stdout.readline())
            time.sleep(rng.uniform(0.03, 0.3))
            os.kill(pid, signal.SIGKILL)
            assert proc.stdout.readline().strip() == "reaped"
            if what == "model":
                meta, arrays = load_model(target, "pdm", scheme="face78")  # complete and valid
                k = meta["version"]
                np.testing.assert_array_equal(arrays["a"], expected[k])
            else:
                image = read_image(target)
                k = next((k for k in (0, 1) if np.array_equal(image, expected[k])), None)
                assert k is not None, "the image on disk is neither version"
            seen.add(k)
    finally:
        proc.kill()
        proc.wait()
    assert seen == {0, 1}  # the kills landed while new versions were being written
    # Only the target and (killed writers') hidden temporary files: never a half-written target.
    assert all(p.name == name or p.name.startswith(f".{name}.") for p in tmp_path.iterdir())
