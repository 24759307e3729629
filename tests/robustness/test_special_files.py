"""Special files and bombs: FIFOs and /dev/zero where an image, a landmark file or a model is expected, image headers
declaring billions of pixels in every format OpenCV decodes, model members declaring a gigabyte, values no float
holds. Each ends in one line naming the file, exit code 2, at once, with nothing written.

The special-file cases run in one child process with its address space capped (4 GB) and an alarm per case, so a
regression shows as a failed case (``hung`` or ``MemoryError``) instead of a hung or swapping test run.
"""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

import resources
from tests.robustness.bad_files import BOMBS
from engine.errors import ImageError, ModelError, ParseError
from engine.files.imageio import _declared_size, read_image
from engine.files.model_io import load_model

ROOT = Path(__file__).resolve().parents[2]

DRIVER = r"""
import contextlib, io, json, resource, signal, sys, time
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
from engine.cli import main

def hung(signum, frame):
    raise TimeoutError("hung")

signal.signal(signal.SIGALRM, hung)
for line in sys.stdin:
    args = json.loads(line)
    err = io.StringIO()
    t0 = time.monotonic()
    signal.alarm(20)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(args)
        outcome = None
    except BaseException as exc:  # what the user would have seen: a traceback
        rc, outcome = None, type(exc).__name__
    signal.alarm(0)
    print(json.dumps({"rc": rc, "err": err.getvalue(), "raised": outcome, "s": time.monotonic() - t0}), flush=True)
"""


def run_cases(cases: list[list[str]]) -> list[dict]:
    """Run each command line in the capped child; one result per case."""
    proc = subprocess.run([sys.executable, "-c", DRIVER], input="".join(json.dumps([str(a) for a in c]) + "\n"
                                                                          for c in cases),
                          capture_output=True, text=True, cwd=ROOT, timeout=600)
    results = [json.loads(ln) for ln in proc.stdout.splitlines()]
    assert len(results) == len(cases), proc.stderr[-2000:]
    return results


@pytest.fixture(scope="module")
def special(tmp_path_factory, bad):
    """FIFOs and /dev/zero symlinks standing where inputs are expected."""
    root = tmp_path_factory.mktemp("special")
    for name in ("fifo.jpg", "fifo.pts", "fifo.npz"):
        os.mkfifo(root / name)
    for name in ("zero.png", "zero.pts", "zero.npz"):
        (root / name).symlink_to("/dev/zero")
    flat = root / "flat"
    flat.mkdir()
    os.mkfifo(flat / "a.jpg")
    (flat / "a.pts").write_bytes(bad.face_pts.read_bytes())
    ds = root / "dataset"
    import shutil

    shutil.copytree(bad.good_dataset, ds)
    (ds / "p1" / "happy-extreme.pts").unlink()
    (ds / "p1" / "happy-extreme.pts").symlink_to("/dev/zero")
    return root


def test_fifos_and_dev_zero_are_refused_at_once_naming_the_file(bad, special, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    s, face, pts = special, bad.face, bad.face_pts
    synth = ["synth", face, "--landmarks", pts, "-o", out / "o.png"]
    cases = [  # (command line, the file the message must name, what it is)
        (["synth", s / "fifo.jpg", "--landmarks", pts, "-o", out / "o.png"], s / "fifo.jpg", "FIFO"),
        (["synth", face, "--landmarks", s / "fifo.pts", "-o", out / "o.png"], s / "fifo.pts", "FIFO"),
        (synth + ["--model", s / "fifo.npz"], s / "fifo.npz", "FIFO"),
        (["fit", face, "--model", s / "fifo.npz", "-o", out / "f.pts"], s / "fifo.npz", "FIFO"),
        (["eval-asm", s / "flat", "--json"], s / "flat" / "a.jpg", "FIFO"),
        (["synth", s / "zero.png", "--landmarks", pts, "-o", out / "o.png"], s / "zero.png", "character device"),
        (["fit", s / "zero.png", "-o", out / "f.pts"], s / "zero.png", "character device"),
        (["synth", face, "--landmarks", s / "zero.pts", "-o", out / "o.png"], s / "zero.pts", "character device"),
        (synth + ["--model", s / "zero.npz"], s / "zero.npz", "character device"),
        (["train-expressions", s / "dataset", "-o", out / "m.npz"], s / "dataset" / "p1" / "happy-extreme.pts",
         "outside the dataset folder"),
    ]
    results = run_cases([c for c, _, _ in cases])
    failures = []
    for (args, named, kind), r in zip(cases, results):
        lines = [ln for ln in r["err"].splitlines() if "error:" in ln]
        ok = r["raised"] is None and r["rc"] == 2 and len(lines) == 1 and str(named) in lines[0] and kind in lines[0]
        if not ok:
            failures.append((" ".join(map(str, args[:2])), r))
    assert failures == []
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("name", sorted(BOMBS))
def test_a_bomb_in_every_format_opencv_decodes_is_refused_from_its_header(tmp_path, monkeypatch, name):
    """The declared size is read from the header and refused before OpenCV is asked to decode anything."""
    import cv2

    data, declared = BOMBS[name]
    assert _declared_size(data) == declared
    path = tmp_path / name
    path.write_bytes(data)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded a bomb"))
    with pytest.raises(ImageError, match=rf"{re.escape(str(path))}: declared size {declared[0]}×{declared[1]} "
                                         "exceeds the limit"):
        read_image(path)


def test_small_images_of_every_format_still_read(tmp_path):
    """The header readers measure real files right (a wrong reading would refuse good photos)."""
    import cv2

    img = np.random.default_rng(1).integers(0, 255, (37, 53, 3), np.uint8)
    for ext in (".png", ".jpg", ".tiff", ".webp", ".bmp", ".gif", ".jp2", ".avif", ".ppm", ".pam", ".ras"):
        data = cv2.imencode(ext, img)[1].tobytes()
        assert _declared_size(data) == (53, 37), ext
        (tmp_path / f"x{ext}").write_bytes(data)
        assert read_image(tmp_path / f"x{ext}").shape[:2] == (37, 53), ext
    for ext in (".hdr", ".pfm"):
        data = cv2.imencode(ext, img.astype(np.float32) / 255)[1].tobytes()
        assert _declared_size(data) == (53, 37), ext


def test_opencv_itself_refuses_over_the_limit_when_a_header_is_not_read(tmp_path):
    """Second line of defence: importing the engine caps OpenCV's decoders (its own default lets 32000² through)."""
    code = ("import engine, cv2, numpy as np, sys\n"
            "d = np.frombuffer(open(sys.argv[1], 'rb').read(), np.uint8)\n"
            "try:\n    print(cv2.imdecode(d, cv2.IMREAD_UNCHANGED) is None)\nexcept cv2.error as e:\n"
            "    print('refused' if 'CV_IO_MAX_IMAGE_PIXELS' in str(e) else e)\n")
    path = tmp_path / "bomb.ppm"
    path.write_bytes(BOMBS["bomb.ppm"][0])
    env = {k: v for k, v in os.environ.items() if k != "OPENCV_IO_MAX_IMAGE_PIXELS"}
    res = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=ROOT, env=env)
    assert res.stdout.strip() == "refused", res.stdout + res.stderr


def _deflated_zeros_npy(n_bytes: int) -> tuple[bytes, int, int]:
    """A raw-deflated .npy of ``n_bytes`` of float64 zeros, its CRC-32 and size, made without holding the zeros: after
    a full flush deflate starts afresh, so one compressed MiB of zeros repeats byte for byte."""
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, {"descr": "<f8", "fortran_order": False, "shape": (n_bytes // 8,)})
    head = head.getvalue()
    chunk, n = bytes(1 << 20), n_bytes // (1 << 20)
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = comp.compress(head) + comp.flush(zlib.Z_FULL_FLUSH)
    block = comp.compress(chunk) + comp.flush(zlib.Z_FULL_FLUSH)
    crc = zlib.crc32(head)
    for _ in range(n):
        crc = zlib.crc32(chunk, crc)
    return first + block * n + comp.flush(), crc, len(head) + n * len(chunk)


def test_a_model_with_a_960_mb_extra_member_is_refused_before_inflating(tmp_path):
    path = tmp_path / "padded.npz"
    path.write_bytes(resources.path("models", "expressions-face78.npz").read_bytes())
    deflated, crc, size = _deflated_zeros_npy(960 << 20)
    with zipfile.ZipFile(path, "a") as z:  # append the pre-deflated member by hand (zipfile would deflate again)
        info = zipfile.ZipInfo("junk.npy")
        info.compress_type, info.CRC, info.compress_size, info.file_size = zipfile.ZIP_DEFLATED, crc, len(deflated), size
        info.header_offset = z.start_dir
        z.fp.seek(z.start_dir)
        z.fp.write(info.FileHeader(zip64=False) + deflated)
        z.start_dir = z.fp.tell()
        z.filelist.append(info)
        z.NameToInfo[info.filename] = info
        z._didModify = True  # noqa: SLF001 - rewrite the central directory on close
    with zipfile.ZipFile(path) as z:
        assert z.getinfo("junk.npy").file_size == size > 1e9  # a valid zip declaring the gigabyte …
    assert path.stat().st_size < 3_000_000  # … in a small file
    with pytest.raises(ModelError, match=rf"{re.escape(str(path))}: declares \d+ bytes uncompressed, over the limit"):
        load_model(path, "expression")  # refused by what it declares, never inflated


@pytest.mark.parametrize("dtype", ["<U8", "S8", "[('a', '<f8'), ('b', '<f8')]", "datetime64[s]", "complex128"])
@pytest.mark.parametrize("kind", ["expression", "asm"])
def test_model_arrays_that_are_not_numbers_are_refused(tmp_path, dtype, kind):
    from engine.fitting.asm import ActiveShapeModel
    from engine.expressions.expression import ExpressionModel
    from tests.robustness.bad_files import read_npz, write_npz

    src = resources.path("models", "expressions-face78.npz" if kind == "expression" else "asm-face78.npz")
    meta, arrays = read_npz(src)
    victim = next(k for k, v in arrays.items() if v.dtype.kind == "f" and v.ndim >= 1 and v.size > 1)
    dt = np.dtype(eval(dtype) if dtype.startswith("[") else dtype)  # noqa: S307 - a literal from this file
    arrays[victim] = np.zeros(arrays[victim].shape, dt)
    path = write_npz(tmp_path / "m.npz", meta, arrays)
    with pytest.raises(ModelError, match=rf"{re.escape(str(path))}: array '{victim}' has dtype .*expected numbers"):
        (ExpressionModel if kind == "expression" else ActiveShapeModel).load(path)


@pytest.mark.parametrize("value", ["1" + "0" * 400, "-" + "9" * 401, "1e400"])
def test_ljson_coordinates_no_float_holds_are_parse_errors(tmp_path, value):
    from engine.shapes.shapes_io import read_landmarks

    path = tmp_path / "big.ljson"
    points = ",".join(["[1.0, 2.0]"] * 5 + [f"[{value}, 3.0]"])
    path.write_text('{"version": 2, "landmarks": {"points": [' + points + ']}}')
    with pytest.raises(ParseError, match=rf"{re.escape(str(path))}: point 5 "):
        read_landmarks(path)
    path.write_text('{"version": 2, "landmarks": {"points": [[1, ' + "7" * 5000 + "]]}}")  # past Python's int limit
    with pytest.raises(ParseError, match=rf"{re.escape(str(path))}: not JSON"):
        read_landmarks(path)


def test_huge_ljson_coordinate_in_the_cli_is_one_line(bad, tmp_path, capsys):
    from engine.cli import main

    path = tmp_path / "big.ljson"
    pts = [[float(y), float(x)] for x, y in bad.face_shape]
    text = json.dumps({"version": 2, "landmarks": {"points": pts}}).replace(str(pts[3][0]), "1" + "0" * 400, 1)
    path.write_text(text)
    rc = main(["synth", str(bad.face), "--landmarks", str(path), "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err
    assert rc == 2 and str(path) in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("reader", ["image", "landmarks", "model", "scheme", "coco", "dataset.json", "batch manifest"])
def test_every_reader_refuses_a_fifo(tmp_path, reader):
    """Library level, each reader of a file from outside: a FIFO is refused with the reader's own error type. (Should
    a reader ever block on one again, a writer opens it after 10 s, so the test fails instead of hanging.)"""
    import threading
    import time

    from engine.workflows.batch import MANIFEST, BatchSettings, check_manifest, parse_expressions
    from engine.shapes.coco import read_coco
    from engine.shapes.dataset import Dataset
    from engine.errors import DatasetError, MienError, SchemeError
    from engine.shapes.scheme import load_scheme_file
    from engine.shapes.shapes_io import read_landmarks

    name = {"image": "x.png", "landmarks": "x.pts", "model": "x.npz", "scheme": "x.json", "coco": "x.json",
            "dataset.json": "dataset.json", "batch manifest": MANIFEST}[reader]
    fifo = tmp_path / name
    os.mkfifo(fifo)
    call, error = {"image": (read_image, ImageError), "landmarks": (read_landmarks, ParseError),
                   "model": (lambda p: load_model(p, "pdm"), ModelError), "scheme": (load_scheme_file, SchemeError),
                   "coco": (read_coco, ParseError), "dataset.json": (lambda p: Dataset.open(p.parent), DatasetError),
                   "batch manifest": (lambda p: check_manifest(p.parent, BatchSettings.build(parse_expressions("happy=1"))),
                                      MienError)}[reader]
    done = threading.Event()

    def rescue():
        if done.wait(10):
            return
        while not done.is_set():  # unblock a reader stuck in open() (it then reads EOF)
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                time.sleep(0.1)

    threading.Thread(target=rescue, daemon=True).start()
    try:
        with pytest.raises(error, match=rf"{re.escape(str(fifo))}: is a FIFO"):
            call(fifo)
    finally:
        done.set()
