"""A photo's metadata that outputs keep: EXIF (orientation normalised), ICC colour profile and resolution (DPI).

Read with Pillow (headers only, no pixel decoding); written into the bytes OpenCV encoded, without re-encoding:
JPEG (APP0 density, APP1 EXIF, APP2 ICC), PNG (``pHYs``, ``iCCP``, ``eXIf`` before the image data) and WebP
(``VP8X`` + ``ICCP`` / ``EXIF`` chunks). TIFF gets the DPI (OpenCV writes it); BMP gets nothing.

:func:`engine.files.imageio.read_image` applies the EXIF orientation to the pixels, so the EXIF written back says
*orientation 1* (else viewers would turn the upright pixels again), its pixel dimensions are the output's, and the
embedded thumbnail (the photo *before* the edit) is dropped.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: EXIF tags rewritten on output.
ORIENTATION, EXIF_IFD, PIXEL_X, PIXEL_Y = 0x0112, 0x8769, 0xA002, 0xA003
_TYPE_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8}
_ICC_CHUNK = 65519  # bytes of profile per JPEG APP2 segment (65535 − 2 length − 12 "ICC_PROFILE\0" − 2 counters)


@dataclass(frozen=True)
class PhotoMetadata:
    """What a photo says about itself beyond its pixels. ``exif`` is the TIFF-structured block (``II*\\0…`` /
    ``MM\\0*…``, no ``Exif\\0\\0`` prefix), ``icc_profile`` the raw profile, ``dpi`` (x, y) dots per inch."""

    exif: bytes | None = None
    icc_profile: bytes | None = None
    dpi: tuple[float, float] | None = None

    @property
    def empty(self) -> bool:
        """Whether there is nothing to keep."""
        return self.exif is None and self.icc_profile is None and self.dpi is None


def read_metadata(path: str | Path) -> PhotoMetadata:
    """The EXIF, ICC profile and DPI of an image file; an empty record where it has none or they are unreadable.

    Metadata never fails a run: the pixels were read and checked by :func:`engine.files.imageio.read_image`, and a
    photo whose metadata cannot be parsed is written without it.

    Parameters
    ----------
    path : str or Path
        Image file.

    Returns
    -------
    PhotoMetadata
        Its EXIF (TIFF-structured), ICC profile and DPI, each None where absent or unreadable.
    """
    try:
        from PIL import Image

        with Image.open(path) as im:  # lazy: parses the header, decodes no pixels
            info = dict(im.info)
            exif = info.get("exif")
    except Exception:  # noqa: BLE001 — Pillow raises many types on odd files; the pixels are read elsewhere
        return PhotoMetadata()
    if isinstance(exif, (bytes, bytearray)) and exif[:6] == b"Exif\x00\x00":
        exif = bytes(exif[6:])
    exif = bytes(exif) if isinstance(exif, (bytes, bytearray)) and exif[:4] in (b"II*\x00", b"MM\x00*") else None
    icc = info.get("icc_profile")
    icc = bytes(icc) if isinstance(icc, (bytes, bytearray)) and icc else None
    dpi = _dpi(info.get("dpi"))
    return PhotoMetadata(exif, icc, dpi)


def _dpi(value) -> tuple[float, float] | None:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        return None
    return (x, y) if np.isfinite([x, y]).all() and 0 < x < 1e6 and 0 < y < 1e6 else None


# -- EXIF normalisation ---------------------------------------------------------------------------------------------


def normalised_exif(exif: bytes, width: int, height: int) -> bytes | None:
    """``exif`` with orientation 1, the pixel dimensions ``width`` × ``height`` and no thumbnail; ``None`` if it
    cannot be parsed (a wrong orientation kept would turn the photo).

    Values are patched in place, so every other tag (maker notes with absolute offsets included) stays byte for
    byte.

    Parameters
    ----------
    exif : bytes
        TIFF-structured EXIF block (no ``Exif\\0\\0`` prefix).
    width, height : int
        Pixel dimensions of the output image.

    Returns
    -------
    bytes or None
        The patched block, or None if it cannot be parsed.
    """
    if len(exif) < 8 or exif[:4] not in (b"II*\x00", b"MM\x00*"):
        return None
    order = "<" if exif[:2] == b"II" else ">"
    out = bytearray(exif)
    try:
        ifd0 = struct.unpack_from(order + "I", out, 4)[0]
        entries = _ifd_entries(out, order, ifd0)
        for tag, typ, count, pos in entries:
            if tag == ORIENTATION and typ == 3 and count == 1:
                struct.pack_into(order + "H", out, pos + 8, 1)
            elif tag == EXIF_IFD and typ in (4, 13) and count == 1:
                sub = struct.unpack_from(order + "I", out, pos + 8)[0]
                for stag, styp, scount, spos in _ifd_entries(out, order, sub):
                    value = width if stag == PIXEL_X else height if stag == PIXEL_Y else None
                    if value is None or scount != 1:
                        continue
                    if styp == 3 and value < 65536:
                        struct.pack_into(order + "H", out, spos + 8, value)
                    elif styp == 4:
                        struct.pack_into(order + "I", out, spos + 8, value)
        struct.pack_into(order + "I", out, ifd0 + 2 + 12 * len(entries), 0)  # no IFD1: the stale thumbnail goes
    except struct.error:
        return None
    return bytes(out)


def _ifd_entries(data: bytearray, order: str, offset: int) -> list[tuple[int, int, int, int]]:
    """(tag, type, count, entry offset) of every entry of the IFD at ``offset``; :class:`struct.error` if it
    leaves the data."""
    n = struct.unpack_from(order + "H", data, offset)[0]
    if offset + 2 + 12 * n + 4 > len(data):
        raise struct.error("IFD runs past the end of the EXIF block")
    out = []
    for k in range(n):
        pos = offset + 2 + 12 * k
        tag, typ, count = struct.unpack_from(order + "HHI", data, pos)
        out.append((tag, typ, count, pos))
    return out


def exif_orientation(exif: bytes | None) -> int | None:
    """The orientation tag (1–8) of a TIFF-structured EXIF block, or None.

    Parameters
    ----------
    exif : bytes or None
        TIFF-structured EXIF block.

    Returns
    -------
    int or None
        The orientation value, or None if absent or unparseable.
    """
    if not exif or exif[:4] not in (b"II*\x00", b"MM\x00*"):
        return None
    order = "<" if exif[:2] == b"II" else ">"
    try:
        for tag, typ, count, pos in _ifd_entries(bytearray(exif), order, struct.unpack_from(order + "I", exif, 4)[0]):
            if tag == ORIENTATION and typ == 3:
                return struct.unpack_from(order + "H", exif, pos + 8)[0]
    except struct.error:
        return None
    return None


# -- embedding into encoded bytes -----------------------------------------------------------------------------------


def embed_metadata(data: bytes, ext: str, meta: PhotoMetadata | None, width: int, height: int,
                   *, alpha: bool = False) -> bytes:
    """``data`` (an image OpenCV encoded as ``ext``, ``width`` × ``height``) with ``meta`` written into it.

    Parameters
    ----------
    data : bytes
        Encoded image.
    ext : str
        Its extension (``.jpg``/``.jpeg``, ``.png`` and ``.webp`` carry metadata; others come back unchanged).
    meta : PhotoMetadata or None
        What to embed; None or empty returns ``data`` unchanged.
    width, height : int
        The encoded image's pixel dimensions (for the EXIF and WebP headers).
    alpha : bool, default False
        WebP only: the image has an alpha channel.

    Returns
    -------
    bytes
        The encoded image with the metadata, not re-encoded.
    """
    if meta is None or meta.empty:
        return data
    exif = normalised_exif(meta.exif, width, height) if meta.exif else None
    ext = ext.lower()
    if ext in (".jpg", ".jpeg") and data[:2] == b"\xff\xd8":
        return _embed_jpeg(data, exif, meta.icc_profile, meta.dpi)
    if ext == ".png" and data[:8] == b"\x89PNG\r\n\x1a\n":
        return _embed_png(data, exif, meta.icc_profile, meta.dpi)
    if ext == ".webp" and data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return _embed_webp(data, exif, meta.icc_profile, width, height, alpha)
    return data


def _segment(marker: int, payload: bytes) -> bytes:
    return bytes((0xFF, marker)) + struct.pack(">H", len(payload) + 2) + payload


def _embed_jpeg(data: bytes, exif: bytes | None, icc: bytes | None, dpi) -> bytes:
    """SOI, JFIF (with the density), EXIF, ICC, then the encoder's segments after its own APP0."""
    rest = data[2:]
    if rest[:2] == b"\xff\xe0":  # the encoder's JFIF APP0: replaced (it says 'no density')
        rest = rest[2 + struct.unpack(">H", rest[2:4])[0]:]
    if dpi is not None:
        x, y = (min(max(int(round(v)), 1), 65535) for v in dpi)
        jfif = b"JFIF\x00\x01\x01" + struct.pack(">BHHBB", 1, x, y, 0, 0)
    else:
        jfif = b"JFIF\x00\x01\x01" + struct.pack(">BHHBB", 0, 1, 1, 0, 0)
    out = [b"\xff\xd8", _segment(0xE0, jfif)]
    if exif is not None and len(exif) + 8 <= 65533:
        out.append(_segment(0xE1, b"Exif\x00\x00" + exif))
    if icc:
        parts = [icc[i:i + _ICC_CHUNK] for i in range(0, len(icc), _ICC_CHUNK)]
        if len(parts) < 256:
            out += [_segment(0xE2, b"ICC_PROFILE\x00" + bytes((k + 1, len(parts))) + p) for k, p in enumerate(parts)]
    return b"".join(out) + rest


def _png_chunk(kind: bytes, payload: bytes) -> bytes:
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))


def _embed_png(data: bytes, exif: bytes | None, icc: bytes | None, dpi) -> bytes:
    """pHYs, iCCP and eXIf right after IHDR (before any image data, as the spec wants)."""
    ihdr_end = 8 + 8 + struct.unpack(">I", data[8:12])[0] + 4
    extra = []
    if dpi is not None:
        ppm = [int(round(v / 0.0254)) for v in dpi]
        extra.append(_png_chunk(b"pHYs", struct.pack(">IIB", ppm[0], ppm[1], 1)))
    if icc:
        extra.append(_png_chunk(b"iCCP", b"ICC profile\x00\x00" + zlib.compress(icc)))
    if exif is not None:
        extra.append(_png_chunk(b"eXIf", exif))
    return data[:ihdr_end] + b"".join(extra) + data[ihdr_end:]


def _riff_chunk(kind: bytes, payload: bytes) -> bytes:
    return kind + struct.pack("<I", len(payload)) + payload + (b"\x00" if len(payload) % 2 else b"")


def _embed_webp(data: bytes, exif: bytes | None, icc: bytes | None, width: int, height: int, alpha: bool) -> bytes:
    """A simple-format WebP turned extended (VP8X) so it can carry ICCP before and EXIF after the image."""
    if exif is None and not icc:
        return data
    body = data[12:]
    if body[:4] == b"VP8X":  # already extended (not what OpenCV writes): leave it as it is
        return data
    flags = (0x20 if icc else 0) | (0x10 if alpha else 0) | (0x08 if exif is not None else 0)
    vp8x = struct.pack("<B3x", flags) + (width - 1).to_bytes(3, "little") + (height - 1).to_bytes(3, "little")
    chunks = _riff_chunk(b"VP8X", vp8x) + (_riff_chunk(b"ICCP", icc) if icc else b"") + body \
        + (_riff_chunk(b"EXIF", exif) if exif is not None else b"")
    return b"RIFF" + struct.pack("<I", 4 + len(chunks)) + b"WEBP" + chunks
