"""Image reading and writing with clear errors: size limits, decode checks, atomic writes."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from engine.atomic import atomic_write_bytes
from engine.constants import MAX_IMAGE_PIXELS
from engine.errors import ImageError

if TYPE_CHECKING:
    from engine.metadata import PhotoMetadata

WRITE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


def read_image(path: str | Path, *, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Read an image as stored (grey, BGR or BGRA; 8/16-bit or float), EXIF orientation applied."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ImageError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ImageError(f"{path}: is a folder, not an image") from None
    except OSError as exc:
        raise ImageError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise ImageError(f"{path}: empty file (0 bytes)")
    buf = np.frombuffer(data, dtype=np.uint8)
    header = _declared_size(data)
    if header is not None and header[0] * header[1] > max_pixels:
        raise ImageError(
            f"{path}: declared size {header[0]}×{header[1]} exceeds the limit of {max_pixels} pixels"
        )
    truncated = _truncation(data)
    if truncated:  # refused before decoding: libpng would print its own complaint on stderr
        raise ImageError(f"{path}: not a readable image ({truncated})")
    flags = cv2.IMREAD_UNCHANGED
    try:
        with _quiet_opencv():  # the reason goes into the one-line error, not into OpenCV's log lines
            image = cv2.imdecode(buf, flags)
    except cv2.error as exc:
        raise ImageError(f"{path}: cannot decode image ({str(exc).strip().splitlines()[-1]})") from None
    if image is None or image.size == 0:
        raise ImageError(f"{path}: not a readable image (unknown format or corrupt data)")
    if image.shape[0] * image.shape[1] > max_pixels:
        raise ImageError(f"{path}: {image.shape[1]}×{image.shape[0]} exceeds the limit of {max_pixels} pixels")
    image = _apply_exif_orientation(data, image)
    if image.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise ImageError(f"{path}: unsupported pixel type {image.dtype}")
    return np.ascontiguousarray(image)


def to_grey_float(image: np.ndarray) -> np.ndarray:
    """Grey-level float32 copy of an image in [0, 255] (any channel count or depth)."""
    img = image
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3:
        img = img[:, :, 0]
    img = img.astype(np.float32)
    if image.dtype == np.uint16:
        img *= 255.0 / 65535.0
    elif image.dtype.kind == "f" and _unit_range(img):
        img *= 255.0
    return img


def to_bgr8(image: np.ndarray) -> np.ndarray:
    """8-bit BGR copy of an image, for display and overlays."""
    img = image
    if img.dtype == np.uint16:
        img = (img / 257.0).round().astype(np.uint8)
    elif img.dtype.kind == "f":
        scale = 255.0 if _unit_range(img) else 1.0
        img = np.clip(img * scale, 0, 255).round().astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def _unit_range(img: np.ndarray) -> bool:
    """Whether a float image looks scaled to [0, 1] (not [0, 255]): its maximum is at most 1."""
    return bool(img.size) and float(img.max()) <= 1.0 + 1e-6


def write_image(path: str | Path, image: np.ndarray, *, quality: int = 95,
                metadata: "PhotoMetadata | None" = None) -> None:
    """Encode ``image`` by the path's extension and write it atomically, with the source photo's ``metadata``
    (EXIF, ICC, DPI; :mod:`engine.metadata`) where the format carries it."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITE_EXTENSIONS:
        raise ImageError(f"{path}: unsupported output format {ext or '(none)'}; use one of {', '.join(WRITE_EXTENSIONS)}")
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
        raise ImageError(f"{path}: nothing to write: expected a non-empty (H, W) or (H, W, C) image array")
    img = image
    try:
        if ext in (".jpg", ".jpeg", ".bmp", ".webp") and img.dtype != np.uint8:
            img = to_bgr8(img)
        if ext in (".jpg", ".jpeg") and img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        if ext == ".png" and img.dtype.kind == "f":
            img = to_bgr8(img)
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext in (".jpg", ".jpeg") else []
        if ext in (".tif", ".tiff") and metadata is not None and metadata.dpi is not None:
            params += [cv2.IMWRITE_TIFF_RESUNIT, 2, cv2.IMWRITE_TIFF_XDPI, int(round(metadata.dpi[0])),
                       cv2.IMWRITE_TIFF_YDPI, int(round(metadata.dpi[1]))]
        ok, buf = cv2.imencode(ext, img, params)
    except cv2.error:  # e.g. 2 or 5 channels, or a pixel type the encoder does not take
        ok = False
    if not ok:
        channels = 1 if image.ndim == 2 else image.shape[2]
        raise ImageError(f"{path}: could not encode a {image.dtype} image with {channels} channel(s) as {ext} "
                         "(grey, BGR or BGRA; 8/16-bit or float)")
    data = buf.tobytes()
    if metadata is not None:
        from engine.metadata import embed_metadata

        data = embed_metadata(data, ext, metadata, img.shape[1], img.shape[0], alpha=img.ndim == 3 and img.shape[2] == 4)
    atomic_write_bytes(path, data)


def _declared_size(data: bytes) -> tuple[int, int] | None:
    """Width and height declared in a PNG/JPEG/GIF/BMP header, read without decoding (bomb guard)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                i += 1
                continue
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            seg_len = int.from_bytes(data[i + 2:i + 4], "big")
            if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                h = int.from_bytes(data[i + 5:i + 7], "big")
                w = int.from_bytes(data[i + 7:i + 9], "big")
                return w, h
            i += 2 + seg_len
        return None
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return _tiff_declared_size(data)
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP" and len(data) >= 30:
        chunk = data[12:16]
        if chunk == b"VP8X":
            return 1 + int.from_bytes(data[24:27], "little"), 1 + int.from_bytes(data[27:30], "little")
        if chunk == b"VP8 ":
            return int.from_bytes(data[26:28], "little") & 0x3FFF, int.from_bytes(data[28:30], "little") & 0x3FFF
        if chunk == b"VP8L":
            bits = int.from_bytes(data[21:25], "little")
            return 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
        return None
    if data[:2] == b"BM" and len(data) >= 26:
        return abs(int.from_bytes(data[18:22], "little", signed=True)), abs(int.from_bytes(data[22:26], "little", signed=True))
    return None


def _tiff_declared_size(data: bytes) -> tuple[int, int] | None:
    """ImageWidth × ImageLength of a (classic) TIFF's first IFD."""
    order = "little" if data[:2] == b"II" else "big"
    ifd = int.from_bytes(data[4:8], order)
    if ifd + 2 > len(data):
        return None
    size = {}
    for k in range(int.from_bytes(data[ifd:ifd + 2], order)):
        e = ifd + 2 + 12 * k
        if e + 12 > len(data):
            break
        tag, typ = int.from_bytes(data[e:e + 2], order), int.from_bytes(data[e + 2:e + 4], order)
        if tag in (256, 257) and typ in (3, 4):
            size[tag] = int.from_bytes(data[e + 8:e + (10 if typ == 3 else 12)], order)
    return (size[256], size[257]) if len(size) == 2 else None


def _truncation(data: bytes) -> str | None:
    """Why a JPEG/PNG is visibly cut short (no end-of-image marker after the last scan / no IEND chunk), or None."""
    if data[:2] == b"\xff\xd8" and data.rfind(b"\xff\xd9") < data.rfind(b"\xff\xda"):
        return "truncated JPEG: the data ends before the end-of-image marker"
    if data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-4096:]:
        return "truncated PNG: the data ends before the IEND chunk"
    return None


@contextlib.contextmanager
def _quiet_opencv():
    """Silence OpenCV's own logging (codec warnings on stderr) for the duration."""
    previous = cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cv2.utils.logging.setLogLevel(previous)


def _apply_exif_orientation(data: bytes, image: np.ndarray) -> np.ndarray:
    """Rotate/flip a JPEG's pixels as its EXIF orientation tag says (IMREAD_UNCHANGED ignores it)."""
    if data[:2] != b"\xff\xd8":
        return image
    orientation = _exif_orientation(data)
    ops = {
        2: lambda im: cv2.flip(im, 1),
        3: lambda im: cv2.rotate(im, cv2.ROTATE_180),
        4: lambda im: cv2.flip(im, 0),
        5: lambda im: cv2.flip(cv2.rotate(im, cv2.ROTATE_90_CLOCKWISE), 1),
        6: lambda im: cv2.rotate(im, cv2.ROTATE_90_CLOCKWISE),
        7: lambda im: cv2.flip(cv2.rotate(im, cv2.ROTATE_90_COUNTERCLOCKWISE), 1),
        8: lambda im: cv2.rotate(im, cv2.ROTATE_90_COUNTERCLOCKWISE),
    }
    op = ops.get(orientation)
    return op(image) if op else image


def _exif_orientation(data: bytes) -> int | None:
    """The EXIF orientation tag (1–8) of a JPEG, or None."""
    i = 2
    while i + 4 < len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        seg_len = int.from_bytes(data[i + 2:i + 4], "big")
        if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\x00\x00":
            tiff = data[i + 10:i + 2 + seg_len]
            if len(tiff) < 8:
                return None
            order = "little" if tiff[:2] == b"II" else "big"
            ifd = int.from_bytes(tiff[4:8], order)
            if ifd + 2 > len(tiff):
                return None
            n = int.from_bytes(tiff[ifd:ifd + 2], order)
            for k in range(n):
                e = ifd + 2 + 12 * k
                if e + 12 > len(tiff):
                    return None
                if int.from_bytes(tiff[e:e + 2], order) == 0x0112:
                    return int.from_bytes(tiff[e + 8:e + 10], order)
            return None
        if marker == 0xDA:
            return None
        i += 2 + seg_len
    return None
