"""Image reading and writing with clear errors: size limits, decode checks, atomic writes."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from engine.files.atomic import atomic_write_bytes
from engine.constants import MAX_IMAGE_FILE_BYTES, MAX_IMAGE_PIXELS
from engine.errors import ImageError
from engine.files.fileio import read_bytes

if TYPE_CHECKING:
    from engine.files.metadata import PhotoMetadata

WRITE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")
#: Videos read as a sequence of frames (``--like`` a video; whatever OpenCV's FFmpeg decodes, these by name).
VIDEO_INPUT_EXTENSIONS = (".mp4", ".webm", ".mkv", ".avi", ".mov", ".m4v")


def read_image(path: str | Path, *, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Read an image as stored (grey, BGR or BGRA; 8/16-bit or float), EXIF orientation applied.

    Parameters
    ----------
    path : str or Path
        Image file (any format OpenCV decodes), at most ``MAX_IMAGE_FILE_BYTES``.
    max_pixels : int, default MAX_IMAGE_PIXELS
        Largest width × height accepted, checked on the header before decoding.

    Returns
    -------
    ndarray, shape (H, W) or (H, W, C)
        The pixels (C = 3 BGR or 4 BGRA), dtype uint8, uint16, float32 or float64.

    Raises
    ------
    ImageError
        Missing, special, empty, oversized, truncated, corrupt or unsupported image.
    """
    path = Path(path)
    data = read_bytes(path, max_bytes=MAX_IMAGE_FILE_BYTES, what="image", error=ImageError)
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
        if "CV_IO_MAX_IMAGE" in str(exc):  # OpenCV's own size check (engine/__init__.py sets its limit)
            raise ImageError(f"{path}: declared size exceeds the decoder's limit of "
                             f"{os.environ.get('OPENCV_IO_MAX_IMAGE_PIXELS', 2 ** 30)} pixels") from None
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
    """Grey-level float32 copy of an image in [0, 255] (any channel count or depth).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        Grey, BGR or BGRA; 8/16-bit or float (a float image with maximum ≤ 1 is taken as [0, 1]).

    Returns
    -------
    ndarray of float32, shape (H, W)
        Grey levels in [0, 255].
    """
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
    """8-bit BGR copy of an image, for display and overlays.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        Grey, BGR or BGRA; 8/16-bit or float (a float image with maximum ≤ 1 is taken as [0, 1]).

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        BGR pixels (alpha dropped, grey replicated); an 8-bit BGR input comes back as the same array.
    """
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
    (EXIF, ICC, DPI; :mod:`engine.files.metadata`) where the format carries it.

    Parameters
    ----------
    path : str or Path
        Output file; its extension (one of ``WRITE_EXTENSIONS``) picks the format.
    image : ndarray, shape (H, W) or (H, W, C)
        Grey, BGR or BGRA; converted to 8-bit where the format needs it.
    quality : int, default 95
        JPEG quality.
    metadata : PhotoMetadata, optional
        EXIF, ICC and DPI to carry over; None writes none.

    Raises
    ------
    ImageError
        Unsupported extension, an empty or non-image array, or one the encoder cannot take.
    MienError
        The file cannot be written (as :func:`engine.files.atomic.atomic_path`).
    """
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
        from engine.files.metadata import embed_metadata

        data = embed_metadata(data, ext, metadata, img.shape[1], img.shape[0], alpha=img.ndim == 3 and img.shape[2] == 4)
    atomic_write_bytes(path, data)


def _declared_size(data: bytes) -> tuple[int, int] | None:
    """Width and height an image header declares, read without decoding (the bomb guard), for every format
    OpenCV decodes: PNG/APNG, JPEG, GIF, TIFF/BigTIFF, WebP, BMP, JPEG 2000, AVIF, Radiance HDR, Sun raster,
    PBM/PGM/PPM/PAM and PFM. None where the header says nothing (the decoder then refuses or reads it)."""
    for test, parse in _HEADERS:
        if test(data):
            try:
                return parse(data)
            except (IndexError, ValueError):
                return None
    return None


def _png_size(data: bytes) -> tuple[int, int] | None:
    return (_be(data, 16, 4), _be(data, 20, 4)) if len(data) >= 24 else None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01, 0xFF) or 0xD0 <= marker <= 0xD7:
            i += 2 if marker != 0xFF else 1
            continue
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            return _be(data, i + 7, 2), _be(data, i + 5, 2)
        i += 2 + _be(data, i + 2, 2)
    return None


def _gif_size(data: bytes) -> tuple[int, int] | None:
    """The logical screen, widened to every frame's extent (a frame may declare more than the screen); None for
    bytes that are not a GIF's block structure (garbage after the magic: the decoder says it is unreadable)."""
    w, h = _le(data, 6, 2), _le(data, 8, 2)
    packed = data[10]
    i = 13 + (3 << ((packed & 7) + 1) if packed & 0x80 else 0)
    frames = 0
    while i < len(data):
        block = data[i]
        if block == 0x3B:  # trailer
            break
        if block == 0x21:  # extension: label, then sub-blocks
            i += 2
        elif block == 0x2C:  # image descriptor
            w = max(w, _le(data, i + 1, 2) + _le(data, i + 5, 2))
            h = max(h, _le(data, i + 3, 2) + _le(data, i + 7, 2))
            flags = data[i + 9]
            i += 10 + (3 << ((flags & 7) + 1) if flags & 0x80 else 0) + 1  # + LZW minimum code size
            frames += 1
        else:
            return (w, h) if frames else None
        while i < len(data) and data[i]:  # sub-blocks up to the terminator
            i += data[i] + 1
        i += 1
    return (w, h) if frames or i <= len(data) else None


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    """ImageWidth × ImageLength of a classic or Big TIFF's first IFD."""
    order = "little" if data[:2] == b"II" else "big"
    big = int.from_bytes(data[2:4], order) == 43
    get = (lambda o, n: int.from_bytes(data[o:o + n], order))
    ifd = get(8, 8) if big else get(4, 4)
    count_size, entry_size, value_at = (8, 20, 12) if big else (2, 12, 8)
    if ifd + count_size > len(data):
        return None
    size = {}
    for k in range(min(get(ifd, count_size), 4096)):
        e = ifd + count_size + entry_size * k
        if e + entry_size > len(data):
            break
        tag, typ = get(e, 2), get(e + 2, 2)
        if tag in (256, 257) and typ in (3, 4, 16):
            size[tag] = get(e + value_at, {3: 2, 4: 4, 16: 8}[typ])
    return (size[256], size[257]) if len(size) == 2 else None


def _webp_size(data: bytes) -> tuple[int, int] | None:
    chunk = data[12:16]
    if chunk == b"VP8X":
        return 1 + _le(data, 24, 3), 1 + _le(data, 27, 3)
    if chunk == b"VP8 ":
        return _le(data, 26, 2) & 0x3FFF, _le(data, 28, 2) & 0x3FFF
    if chunk == b"VP8L":
        bits = _le(data, 21, 4)
        return 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
    return None


def _bmp_size(data: bytes) -> tuple[int, int] | None:
    if _le(data, 14, 4) == 12:  # OS/2 BITMAPCOREHEADER: 16-bit sizes
        return _le(data, 18, 2), _le(data, 20, 2)
    signed = (lambda o: abs(int.from_bytes(data[o:o + 4], "little", signed=True)))
    return signed(18), signed(22)


def _boxes(data: bytes, start: int = 0, end: int | None = None):
    """ISO base media / JP2 boxes ``(type, content start, content end)`` between ``start`` and ``end``."""
    end = len(data) if end is None else end
    i = start
    while i + 8 <= end:
        size, kind, head = _be(data, i, 4), data[i + 4:i + 8], 8
        if size == 1:
            size, head = _be(data, i + 8, 8), 16
        elif size == 0:
            size = end - i
        if size < head:
            return
        yield kind, i + head, min(i + size, end)
        i += size


def _jp2_size(data: bytes) -> tuple[int, int] | None:
    """JPEG 2000: the JP2 'ihdr' box (height, width), or a raw codestream's SIZ marker."""
    if data[:4] == b"\xff\x4f\xff\x51":
        return _be(data, 8, 4) - _be(data, 16, 4), _be(data, 12, 4) - _be(data, 20, 4)
    for kind, a, b in _boxes(data):
        if kind == b"jp2h":
            for sub, c, _ in _boxes(data, a, b):
                if sub == b"ihdr":
                    return _be(data, c + 4, 4), _be(data, c, 4)
        if kind == b"jp2c" and data[a:a + 4] == b"\xff\x4f\xff\x51":
            return _be(data, a + 8, 4) - _be(data, a + 16, 4), _be(data, a + 12, 4) - _be(data, a + 20, 4)
    return None


def _avif_size(data: bytes) -> tuple[int, int] | None:
    """AVIF/HEIF: the largest 'ispe' (image spatial extents) property in the 'meta' box."""
    for kind, a, b in _boxes(data):
        if kind == b"meta":
            sizes = []
            stack = [(a + 4, b)]  # 'meta' is a full box: version and flags first
            while stack:
                lo, hi = stack.pop()
                for sub, c, d in _boxes(data, lo, hi):
                    if sub == b"ispe":
                        sizes.append((_be(data, c + 4, 4), _be(data, c + 8, 4)))
                    elif sub in (b"iprp", b"ipco"):
                        stack.append((c, d))
            return (max(w for w, _ in sizes), max(h for _, h in sizes)) if sizes else None
    return None


def _tokens(data: bytes, n: int, start: int = 2) -> list[int]:
    """The first ``n`` whitespace-separated integers of a Netpbm header (``#`` comments skipped)."""
    text = data[start:start + 1024].decode("latin-1")
    words = [w for line in text.splitlines() for w in line.split("#", 1)[0].split()]
    return [int(w) for w in words[:n]]


def _pnm_size(data: bytes) -> tuple[int, int] | None:
    if data[:2] == b"P7":
        fields = dict(line.split(None, 1) for line in data[3:1024].decode("latin-1").splitlines()
                      if len(line.split(None, 1)) == 2)
        return int(fields["WIDTH"]), int(fields["HEIGHT"])
    w, h = _tokens(data, 2)
    return w, h


def _hdr_size(data: bytes) -> tuple[int, int] | None:
    """Radiance: the resolution line after the header's blank line, e.g. ``-Y 480 +X 640``."""
    end = data.find(b"\n\n", 0, 65536)
    if end < 0:
        return None
    words = data[end + 2:end + 66].split(b"\n", 1)[0].split()
    if len(words) != 4:
        return None
    sizes = {words[0][1:2]: int(words[1]), words[2][1:2]: int(words[3])}
    return sizes[b"X"], sizes[b"Y"]


_HEADERS = (
    (lambda d: d[:8] == b"\x89PNG\r\n\x1a\n", _png_size),
    (lambda d: d[:2] == b"\xff\xd8", _jpeg_size),
    (lambda d: d[:6] in (b"GIF87a", b"GIF89a"), _gif_size),
    (lambda d: d[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"), _tiff_size),
    (lambda d: d[:4] == b"RIFF" and d[8:12] == b"WEBP", _webp_size),
    (lambda d: d[:2] == b"BM", _bmp_size),
    (lambda d: d[:12] == b"\x00\x00\x00\x0cjP  \r\n\x87\n" or d[:4] == b"\xff\x4f\xff\x51", _jp2_size),
    (lambda d: d[4:8] == b"ftyp" and d[8:12] in (b"avif", b"avis", b"mif1", b"heic", b"heix", b"msf1"), _avif_size),
    (lambda d: d[:10] == b"#?RADIANCE" or d[:6] == b"#?RGBE", _hdr_size),
    (lambda d: d[:4] == b"\x59\xa6\x6a\x95", lambda d: (_be(d, 4, 4), _be(d, 8, 4))),
    (lambda d: d[:1] == b"P" and d[1:2] in b"1234567" and d[1:2] != b"", _pnm_size),
    (lambda d: d[:2] in (b"PF", b"Pf"), _pnm_size),
)


def _be(data: bytes, offset: int, n: int) -> int:
    if offset < 0 or offset + n > len(data):
        raise IndexError(offset)
    return int.from_bytes(data[offset:offset + n], "big")


def _le(data: bytes, offset: int, n: int) -> int:
    if offset < 0 or offset + n > len(data):
        raise IndexError(offset)
    return int.from_bytes(data[offset:offset + n], "little")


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
    """Rotate/flip the pixels as the EXIF orientation tag of a JPEG, PNG or WebP says (IMREAD_UNCHANGED ignores
    it)."""
    if data[:2] == b"\xff\xd8":
        orientation = _exif_orientation(data)
    else:
        orientation = _embedded_exif_orientation(data)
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


def _embedded_exif_orientation(data: bytes) -> int | None:
    """The EXIF orientation tag (1–8) of a PNG (``eXIf`` chunk) or WebP (``EXIF`` chunk), or None."""
    block = None
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        i = 8
        while i + 12 <= len(data):  # length, type, data, CRC
            n, kind = _be(data, i, 4), data[i + 4:i + 8]
            if kind == b"eXIf":
                block = data[i + 8:i + 8 + n]
                break
            if kind == b"IEND":
                break
            i += 12 + n
    elif data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        i = 12
        while i + 8 <= len(data):  # FourCC, little-endian size, data padded to an even length
            kind, n = data[i:i + 4], _le(data, i + 4, 4)
            if kind == b"EXIF":
                block = data[i + 8:i + 8 + n]
                break
            i += 8 + n + (n & 1)
    if not block:
        return None
    from engine.files.metadata import exif_orientation

    return exif_orientation(block[6:] if block.startswith(b"Exif\x00\x00") else block)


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
