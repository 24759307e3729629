"""The folder of real bad files the robustness tests run the CLI on: images, shapes, datasets and model files.

Everything is made here from the bundled Einstein sample (downscaled, so every command stays fast), once per session.
"""

from __future__ import annotations

import io
import json
import pickle
import shutil
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

import resources
from engine.constants import EXPRESSIONS
from engine.shapes.shapes_io import read_landmarks, write_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")
SCALE = 0.4  # 1024×817 → 410×327: the ASM works in its own frame, the warp gets ~6× cheaper
BOMB_SIDE = 30000


# ------------------------------------------------------------------------------------------------ file makers


def png_bytes(image: np.ndarray) -> bytes:
    return cv2.imencode(".png", image)[1].tobytes()


def jpeg_bytes(image: np.ndarray, quality: int = 95) -> bytes:
    return cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()


def with_exif_orientation(jpeg: bytes, orientation: int) -> bytes:
    """A JPEG with an APP1 EXIF segment holding only the orientation tag."""
    ifd = struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack("<I", 0)
    app1 = b"Exif\x00\x00" + b"II*\x00" + struct.pack("<I", 8) + ifd
    return jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + jpeg[2:]


def png_declaring(width: int, height: int) -> bytes:
    """A tiny valid PNG whose IHDR (with a correct CRC) declares ``width × height``."""
    data = bytearray(png_bytes(np.zeros((1, 1), np.uint8)))
    ihdr = bytearray(data[12:29])
    ihdr[4:8] = width.to_bytes(4, "big")
    ihdr[8:12] = height.to_bytes(4, "big")
    data[12:29] = ihdr
    data[29:33] = zlib.crc32(bytes(ihdr)).to_bytes(4, "big")
    return bytes(data)


def jpeg_declaring(width: int, height: int) -> bytes:
    """A small JPEG whose SOF0 frame header declares ``width × height``."""
    data = bytearray(jpeg_bytes(np.zeros((8, 8), np.uint8)))
    i = data.index(b"\xff\xc0")
    data[i + 5:i + 7] = height.to_bytes(2, "big")
    data[i + 7:i + 9] = width.to_bytes(2, "big")
    return bytes(data)


def webp_declaring(width: int, height: int) -> bytes:
    """A small lossy WebP whose VP8 frame header declares ``width × height`` (14 bits each)."""
    data = bytearray(cv2.imencode(".webp", np.full((8, 8, 3), 90, np.uint8), [cv2.IMWRITE_WEBP_QUALITY, 80])[1].tobytes())
    assert data[12:16] == b"VP8 "
    data[26:28] = width.to_bytes(2, "little")
    data[28:30] = height.to_bytes(2, "little")
    return bytes(data)


def bmp_declaring(width: int, height: int) -> bytes:
    """A small BMP whose info header declares ``width × height``."""
    data = bytearray(cv2.imencode(".bmp", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    data[18:22] = width.to_bytes(4, "little", signed=True)
    data[22:26] = height.to_bytes(4, "little", signed=True)
    return bytes(data)


def tiff_declaring(width: int, height: int) -> bytes:
    """A small TIFF whose ImageWidth/ImageLength tags declare ``width × height``."""
    data = bytearray(cv2.imencode(".tiff", np.zeros((8, 8), np.uint8))[1].tobytes())
    order = "little" if data[:2] == b"II" else "big"
    ifd = int.from_bytes(data[4:8], order)
    n = int.from_bytes(data[ifd:ifd + 2], order)
    for k in range(n):
        e = ifd + 2 + 12 * k
        tag, typ = int.from_bytes(data[e:e + 2], order), int.from_bytes(data[e + 2:e + 4], order)
        if tag in (256, 257):
            value = width if tag == 256 else height
            size = 2 if typ == 3 else 4
            data[e + 8:e + 8 + size] = value.to_bytes(size, order)
    return bytes(data)


def gif_declaring(width: int, height: int) -> bytes:
    """The 35-byte GIF of the issue: a logical screen and one frame of ``width × height``, two colours, no pixels."""
    size = struct.pack("<HH", width, height)
    return (b"GIF89a" + size + b"\x80\x00\x00" + b"\x00\x00\x00\xff\xff\xff"
            + b"," + struct.pack("<HH", 0, 0) + size + b"\x00" + b"\x02\x02\x44\x01\x00" + b";")


def _patch_be(data: bytearray, marker: bytes, offsets: dict[int, int], start: int = 0) -> None:
    i = data.index(marker, start)
    for off, value in offsets.items():
        data[i + off:i + off + 4] = value.to_bytes(4, "big")


def jp2_declaring(width: int, height: int) -> bytes:
    """A small JPEG 2000 file whose 'ihdr' box and codestream SIZ marker both declare ``width × height``."""
    data = bytearray(cv2.imencode(".jp2", np.full((64, 64, 3), 90, np.uint8))[1].tobytes())
    _patch_be(data, b"ihdr", {4: height, 8: width})
    _patch_be(data, b"\xff\x4f\xff\x51", {8: width, 12: height})  # Xsiz, Ysiz (offsets 0)
    return bytes(data)


def avif_declaring(width: int, height: int) -> bytes:
    """A small AVIF whose 'ispe' property declares ``width × height``."""
    data = bytearray(cv2.imencode(".avif", np.full((64, 64, 3), 90, np.uint8))[1].tobytes())
    _patch_be(data, b"ispe", {8: width, 12: height})
    return bytes(data)


def sun_raster_declaring(width: int, height: int) -> bytes:
    data = bytearray(cv2.imencode(".ras", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    data[4:8], data[8:12] = width.to_bytes(4, "big"), height.to_bytes(4, "big")
    return bytes(data)


def text_header_declaring(kind: str, width: int, height: int) -> bytes:
    """Netpbm (PPM, PAM), PFM and Radiance HDR headers declaring ``width × height`` over a few bytes of pixels."""
    head = {"ppm": f"P6\n{width} {height}\n255\n",
            "pgm": f"P5\n# a comment\n{width}\n{height}\n255\n",
            "pam": f"P7\nWIDTH {width}\nHEIGHT {height}\nDEPTH 3\nMAXVAL 255\nTUPLTYPE RGB\nENDHDR\n",
            "pfm": f"PF\n{width} {height}\n-1.0\n",
            "hdr": f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {height} +X {width}\n"}[kind]
    return head.encode() + bytes(64)


def bigtiff_declaring(width: int, height: int) -> bytes:
    """A BigTIFF header whose first IFD declares ``width × height`` (LONG8 values)."""
    entries = b"".join(struct.pack("<HHQQ", tag, 16, 1, v) for tag, v in ((256, width), (257, height)))
    return b"II+\x00" + struct.pack("<HHQ", 8, 0, 16) + struct.pack("<Q", 2) + entries + struct.pack("<Q", 0)


#: A bomb in every format OpenCV decodes besides those of BAD_IMAGES: (bytes, the size it declares).
BOMBS = {
    "bomb.gif": (gif_declaring(32000, 32000), (32000, 32000)),
    "bomb-frame.gif": (gif_declaring(16, 16)[:24] + struct.pack("<HH", 32000, 32000) + gif_declaring(16, 16)[28:],
                       (32000, 32000)),  # a small screen, a huge frame
    "bomb.jp2": (jp2_declaring(BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.avif": (avif_declaring(BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.ras": (sun_raster_declaring(BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.ppm": (text_header_declaring("ppm", BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.pgm": (text_header_declaring("pgm", BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.pam": (text_header_declaring("pam", BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.pfm": (text_header_declaring("pfm", BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb.hdr": (text_header_declaring("hdr", BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
    "bomb-big.tiff": (bigtiff_declaring(BOMB_SIDE, BOMB_SIDE), (BOMB_SIDE, BOMB_SIDE)),
}


def read_npz(src: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A Mien model's JSON metadata and arrays, read without pickle."""
    with np.load(src, allow_pickle=False) as npz:
        content = {k: npz[k] for k in npz.files}
    return json.loads(content.pop("__meta__").tobytes().decode("utf-8")), content


def write_npz(dst: Path, meta, arrays: dict[str, np.ndarray], *, raw_meta: bytes | None = None) -> Path:
    """Write a model file by hand (uncompressed: quick), as an attacker or a bad disk would leave it."""
    blob = raw_meta if raw_meta is not None else json.dumps(meta).encode("utf-8")
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(blob, dtype=np.uint8), **arrays)
    dst.write_bytes(buf.getvalue())
    return dst


def forge_array_header(src: bytes, member: str, shape: tuple[int, ...]) -> bytes:
    """A copy of an .npz whose ``member`` keeps its few bytes of data but declares ``shape`` (an allocation bomb)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(src)) as zin, zipfile.ZipFile(out, "w") as zout:
        for info in zin.infolist():
            body = zin.read(info)
            if info.filename == member:
                header = io.BytesIO()
                np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": shape})
                body = header.getvalue() + bytes(64)
            zout.writestr(info.filename, body)
    return out.getvalue()


# ------------------------------------------------------------------------------------------------ the folder


@dataclass
class BadFiles:
    """Paths of the generated files, by case name."""

    root: Path
    face: Path  # a valid small colour face photo
    face_pts: Path  # its 68 landmarks
    face_image: np.ndarray
    face_shape: np.ndarray
    bad_images: dict[str, tuple[Path, str]]  # name → (path, regex of the reason)
    odd_images: dict[str, Path]  # valid but unusual encodings of the face photo
    bad_shapes: dict[str, tuple[Path, str]]
    duplicated_shape: Path  # two control points at the same place (singular TPS without regularisation)
    models: dict[str, dict[str, tuple[Path, str]]]  # kind ("expression"/"asm") → case → (path, reason)
    good_dataset: Path
    datasets: dict[str, Path]

    def folder_with(self, name: str, image: Path | None = None, shape: Path | None = None, *,
                    pair: bool = False) -> Path:
        """A flat folder a.<ext> + a.pts (the face, or the given image/shape); ``pair`` adds the mirrored face as
        b.png + b.pts (ASM training needs two photos)."""
        folder = self.root / "flat" / f"{name}{'+pair' if pair else ''}"
        if folder.exists():
            return folder
        folder.mkdir(parents=True)
        img = image or self.face
        (folder / f"a{img.suffix}").write_bytes(img.read_bytes())
        (folder / "a.pts").write_bytes((shape or self.face_pts).read_bytes())
        if not pair:
            return folder
        mirrored = cv2.flip(self.face_image, 1)
        cv2.imwrite(str(folder / "b.png"), mirrored)
        mshape = self.face_shape.copy()
        mshape[:, 0] = self.face_image.shape[1] - 1 - mshape[:, 0]  # same points, left-right swapped is fine for PDM
        write_landmarks(folder / "b.pts", mshape[_IBUG_MIRROR])
        return folder


# iBUG-68 left/right permutation (jaw, brows, nose base, eyes, mouth) so a mirrored face keeps point meanings.
_IBUG_MIRROR = np.array(
    list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30] + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55] + [64, 63, 62, 61, 60, 67, 66, 65])


def _write_pts(path: Path, pts) -> Path:
    """Write a .pts file verbatim (also NaN/inf, which write_landmarks may refuse)."""
    pts = np.asarray(pts, float)
    body = "\n".join(f"{float(x)!r} {float(y)!r}" for x, y in pts)
    path.write_text(f"version: 1\nn_points: {len(pts)}\n{{\n{body}\n}}\n")
    return path


def _cut(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _make_images(root: Path, face: np.ndarray) -> tuple[dict, dict]:
    d = root / "images"
    d.mkdir()
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, (120, 160, 3), np.uint8)
    bad = {
        "zero-byte.jpg": (b"", "empty file"),
        "truncated.jpg": (jpeg_bytes(noise)[: len(jpeg_bytes(noise)) // 2], "truncated|corrupt|cannot decode"),
        "truncated.png": (png_bytes(noise)[: len(png_bytes(noise)) // 2], "truncated|corrupt|cannot decode"),
        "text.jpg": (b"this is a shopping list, not a photo\n", "not a readable image"),
        "truncated.tiff": (_cut(cv2.imencode(".tiff", noise)[1].tobytes()), "not a readable image"),
        "truncated.webp": (_cut(cv2.imencode(".webp", noise, [cv2.IMWRITE_WEBP_QUALITY, 80])[1].tobytes()),
                           "not a readable image"),
        "bomb.png": (png_declaring(BOMB_SIDE, BOMB_SIDE), "exceeds the limit"),
        "bomb.jpg": (jpeg_declaring(BOMB_SIDE, BOMB_SIDE), "exceeds the limit"),
        "bomb.tiff": (tiff_declaring(BOMB_SIDE, BOMB_SIDE), "exceeds the limit"),
        "bomb.webp": (webp_declaring(16383, 16383), "exceeds the limit"),  # WebP's largest size: 268 Mpixel
        "bomb.bmp": (bmp_declaring(BOMB_SIDE, BOMB_SIDE), "exceeds the limit"),
    }
    bad_images = {}
    for name, (data, reason) in bad.items():
        (d / name).write_bytes(data)
        bad_images[name] = (d / name, reason)
    one = d / "one-pixel.png"
    cv2.imwrite(str(one), np.full((1, 1, 3), 128, np.uint8))
    bad_images["one-pixel.png"] = (one, "outside|no face|too small")
    odd = {}
    u16 = face.astype(np.uint16) * 257
    cv2.imwrite(str(d / "face-u16.png"), u16)
    cv2.imwrite(str(d / "face-u16.tiff"), u16)
    cv2.imwrite(str(d / "face-f32.tiff"), face.astype(np.float32) / 255.0)
    cv2.imwrite(str(d / "face-grey.png"), cv2.cvtColor(face, cv2.COLOR_BGR2GRAY))
    cv2.imwrite(str(d / "face-bgra.png"), cv2.cvtColor(face, cv2.COLOR_BGR2BGRA))
    # Stored lying on its side; EXIF 6 says "rotate 90° clockwise to view", which gives the upright face back.
    (d / "face-exif6.jpg").write_bytes(with_exif_orientation(
        jpeg_bytes(cv2.rotate(face, cv2.ROTATE_90_COUNTERCLOCKWISE), 98), 6))
    for name in ("face-u16.png", "face-u16.tiff", "face-f32.tiff", "face-grey.png", "face-bgra.png", "face-exif6.jpg"):
        odd[name] = d / name
    return bad_images, odd


def _make_shapes(root: Path, shape: np.ndarray, size: tuple[int, int]) -> tuple[dict, Path]:
    d = root / "shapes"
    d.mkdir()
    h, w = size
    nan = shape.copy()
    nan[10] = np.nan
    inf = shape.copy()
    inf[20, 1] = np.inf
    collinear = np.column_stack([np.linspace(10, 200, len(shape)), np.linspace(30, 120, len(shape))])
    far = shape + np.array([50.0 * w, 0.0])
    cases = {
        "wrong-count.pts": (shape[:40], "40 points"),
        "nan.pts": (nan, "NaN"),
        "inf.pts": (inf, "infinite"),
        "all-equal.pts": (np.full_like(shape, 100.0), "degenerate|coincide"),
        "collinear.pts": (collinear, "degenerate|collinear"),
        "far-outside.pts": (far, "outside"),
    }
    out = {name: (_write_pts(d / name, pts), reason) for name, (pts, reason) in cases.items()}
    dup = shape.copy()
    dup[31] = dup[30]  # nose base point onto the nose tip
    dup[57] = dup[66]  # lower lip outer onto inner
    return out, _write_pts(d / "duplicated-points.pts", dup)


def _make_models(root: Path) -> dict:
    d = root / "models"
    d.mkdir()
    bundled = {"expression": resources.path("models", "expressions-face78.npz"),
               "asm": resources.path("models", "asm-face78.npz")}
    out: dict[str, dict[str, tuple[Path, str]]] = {}
    for kind, src in bundled.items():
        meta, arrays = read_npz(src)
        victim = next(k for k, v in arrays.items() if v.dtype.kind == "f" and v.ndim >= 1 and v.size > 1)

        def edited(**changes):
            return {**meta, **changes}

        def with_array(name, value):
            return {**arrays, name: value} if value is not None else {k: v for k, v in arrays.items() if k != name}

        nan = arrays[victim].copy()
        nan.flat[nan.size // 2] = np.nan
        cases = {
            "future-version": (edited(format_version=99), arrays, None, "format version 99"),
            "other-scheme": (edited(scheme="face22"), arrays, None, "scheme|shape|points"),
            "unknown-scheme": (edited(scheme="face99"), arrays, None, "scheme"),
            "other-kind": (edited(kind="pdm"), arrays, None, "'pdm' model"),
            "info-not-object": (edited(info=[1, 2]), arrays, None, "'info' must be a JSON object"),
            "nan-array": (meta, with_array(victim, nan), None, "NaN"),
            "wrong-shape": (meta, with_array(victim, arrays[victim].ravel()[:-1]), None, "shape"),
            "missing-array": (meta, with_array(victim, None), None, "lacks"),
            "meta-not-object": (None, arrays, b"[1, 2, 3]", "not a Mien model"),
            "meta-garbage": (None, arrays, b'{"format": "mien-mo', "corrupt"),
        }
        out[kind] = {name: (write_npz(d / f"{kind}-{name}.npz", m, a, raw_meta=raw), reason)
                     for name, (m, a, raw, reason) in cases.items()}
        data = src.read_bytes()
        rot = bytearray(data)
        rot[len(data) // 2: len(data) // 2 + 64] = bytes(64)  # a zeroed block inside the compressed data
        for name, content, reason in [
            ("truncated", data[: len(data) // 3], "corrupt|truncated|not a Mien model"),
            ("bit-rot", bytes(rot), "corrupt|truncated"),
            ("pickle", pickle.dumps({"format": "mien-model", "kind": kind}), "pickle"),
            ("empty", b"", "not a Mien model|empty"),
            ("allocation-bomb", forge_array_header(data, f"{victim}.npy", (200_000, 200_000)), "more data than it holds"),
        ]:
            (d / f"{kind}-{name}.npz").write_bytes(content)
            out[kind][name] = (d / f"{kind}-{name}.npz", reason)
    return out


def _make_datasets(root: Path, face78: np.ndarray) -> tuple[Path, dict]:
    """A good 4-person face78 dataset (shapes from the bundled expression model) and broken variants of it."""
    from engine.expressions.expression import load_default_expression_model

    model = load_default_expression_model()
    rng = np.random.default_rng(3)
    people = {}
    for k in range(4):
        person = face78 * rng.uniform(0.9, 1.1) + rng.normal(0, 1.5, face78.shape)
        people[f"p{k}"] = model.rebuild(person, "neutral", mode="paper") + rng.normal(0, 0.3, (13,) + face78.shape)

    def write(name: str, skip=(), extra=()) -> Path:
        ds = root / "datasets" / name
        for person, shapes in people.items():
            for j, e in enumerate(EXPRESSIONS):
                if (person, e) not in skip:
                    write_landmarks(ds / person / f"{e}.pts", shapes[j])
        for rel, text in extra:
            (ds / rel).parent.mkdir(parents=True, exist_ok=True)
            (ds / rel).write_text(text)
        return ds

    good = write("good")
    p0 = people["p0"]
    shape_text = (good / "p0" / "happy-extreme.pts").read_text()
    datasets = {
        "missing-expressions": write("missing-expressions", skip={("p1", "sad-moderate"), ("p2", "fear-extreme"),
                                                                   ("p3", "angry-moderate")}),
        "person-without-neutral": write("person-without-neutral", skip={("p2", "neutral")}),
        "unknown-expression-ids": write("unknown-expression-ids", extra=[("p1/grumpy.pts", shape_text),
                                                                         ("p3/Happy.pts", shape_text)]),
        "duplicate-files": write("duplicate-files", extra=[("p1/happy-extreme.csv", "x,y\n" + "\n".join(
            f"{x},{y}" for x, y in p0[1]))]),
        "nobody-angry": write("nobody-angry", skip={(p, e) for p in people for e in EXPRESSIONS if e.startswith("angry")}),
        "nobody-neutral": write("nobody-neutral", skip={(p, "neutral") for p in people}),
        "only-neutral": write("only-neutral", skip={(p, e) for p in people for e in EXPRESSIONS if e != "neutral"}),
        "bad-shape-file": write("bad-shape-file", extra=[("p2/sad-extreme.pts", "version: 1\nn_points: 3\n{\n1 2\n3 4\n5 6\n}\n")]),
        "degenerate-shape": write("degenerate-shape", extra=[("p1/surprise-extreme.pts", "version: 1\nn_points: 78\n{\n"
                                                                  + "5 5\n" * 78 + "}\n")]),
        "bad-image-in-cell": write("bad-image-in-cell", extra=[("p1/neutral.jpg", "not a photo")]),
    }
    one = root / "datasets" / "one-person"
    for j, e in enumerate(EXPRESSIONS):
        write_landmarks(one / "p0" / f"{e}.pts", p0[j])
    datasets["one-person"] = one
    outside = write("outside-path")
    secret = root / "datasets" / "secret.pts"
    secret.write_text(shape_text)
    entries = [{"person": p, "expression": e, "landmarks": f"{p}/{e}.pts"} for p in people for e in EXPRESSIONS]
    for name, path in (("outside-path", "../secret.pts"), ("outside-absolute", str(secret.resolve()))):
        ds = outside if name == "outside-path" else write(name)
        listed = [dict(e) for e in entries]
        listed[5]["landmarks"] = path
        (ds / "dataset.json").write_text(json.dumps({"format": "mien-dataset", "entries": listed}))
        datasets[name] = ds
    repeated = write("json-repeated-entry")
    listed = entries + [{"person": "p0", "expression": "neutral", "landmarks": "p1/neutral.pts"}]
    (repeated / "dataset.json").write_text(json.dumps({"format": "mien-dataset", "entries": listed}))
    datasets["json-repeated-entry"] = repeated
    return good, datasets


def make_bad_files(root: Path) -> BadFiles:
    """Write every case under ``root``."""
    from engine.shapes.scheme import load_scheme

    big = cv2.imread(str(EINSTEIN), cv2.IMREAD_COLOR)
    face = cv2.resize(big, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_AREA)
    shape = (read_landmarks(EINSTEIN_PTS) + 0.5) * SCALE - 0.5  # 0-based pixel centres scale about the corner
    cv2.imwrite(str(root / "face.png"), face)
    write_landmarks(root / "face.pts", shape)  # .pts files are 1-based
    bad_images, odd_images = _make_images(root, face)
    bad_shapes, dup = _make_shapes(root, shape, face.shape[:2])
    face78 = load_scheme("face78").coerce(shape)[0]
    good, datasets = _make_datasets(root, face78)
    for name, (path, _) in bad_shapes.items():  # each bad shape file as one cell of an otherwise good dataset
        ds = root / "datasets" / f"shape-{name}"
        shutil.copytree(good, ds)
        shutil.copy(path, ds / "p1" / "happy-extreme.pts")
        datasets[f"shape-{name}"] = ds
    return BadFiles(root, root / "face.png", root / "face.pts", face, shape, bad_images, odd_images, bad_shapes, dup,
                    _make_models(root), good, datasets)
