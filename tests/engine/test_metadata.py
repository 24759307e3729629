"""Photo metadata survives: EXIF (orientation normalised), ICC profile and DPI, through write_image and mien synth."""

import struct

import numpy as np
import pytest
from PIL import Image, ImageCms

import resources
from engine.cli import main
from engine.files.imageio import read_image, write_image
from engine.files.metadata import PhotoMetadata, exif_orientation, normalised_exif, read_metadata

ICC = ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()


def _exif(orientation: int, width: int, height: int) -> bytes:
    ex = Image.Exif()
    ex[0x0112] = orientation
    ex[0x010F] = "MienCam"
    sub = ex.get_ifd(0x8769)
    sub[0x9003] = "2024:01:02 03:04:05"
    sub[0xA002] = width
    sub[0xA003] = height
    return ex.tobytes()


@pytest.fixture
def tagged_jpeg(tmp_path, rng):
    """A 90×60 JPEG stored sideways (EXIF orientation 6: turn 90° clockwise to view), with ICC and 300 dpi."""
    path = tmp_path / "tagged.jpg"
    pixels = np.zeros((60, 90, 3), np.uint8)
    pixels[:, :30] = (250, 20, 20)  # the stored left third is red: after the turn it is the top third
    Image.fromarray(pixels).save(path, exif=_exif(6, 90, 60), icc_profile=ICC, dpi=(300, 300), quality=95)
    return path


def test_read_metadata(tagged_jpeg, tmp_path):
    meta = read_metadata(tagged_jpeg)
    assert exif_orientation(meta.exif) == 6 and meta.icc_profile == ICC and meta.dpi == (300, 300)
    assert read_metadata(resources.path("samples", "einstein.jpg")).dpi == (72, 72)
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"\xff\xd8\xff\xe1\x00\x10Exif\x00\x00garbage")
    assert read_metadata(broken) == PhotoMetadata()  # unreadable metadata is no metadata, never an error


@pytest.mark.parametrize("ext", [".jpg", ".png", ".webp"])
def test_outputs_keep_exif_icc_and_dpi(tagged_jpeg, tmp_path, ext):
    image = read_image(tagged_jpeg)
    assert image.shape[:2] == (90, 60) and image[:20, :, 2].mean() > 200  # turned upright: red on top
    out = tmp_path / f"out{ext}"
    write_image(out, image, metadata=read_metadata(tagged_jpeg))
    with Image.open(out) as im:
        exif = im.getexif()
        assert im.size == (60, 90)
        assert im.info["icc_profile"] == ICC
        if ext != ".webp":  # WebP has no resolution field
            assert im.info["dpi"] == pytest.approx((300, 300), abs=0.01)
    assert exif[0x0112] == 1  # the pixels are upright now: a viewer must not turn them again
    assert exif[0x010F] == "MienCam"
    sub = exif.get_ifd(0x8769)
    assert sub[0x9003] == "2024:01:02 03:04:05" and (sub[0xA002], sub[0xA003]) == (60, 90)
    again = read_image(out)
    assert again.shape == image.shape  # and Mien itself reads it the same way up
    if ext != ".jpg":
        assert np.array_equal(again, image)


def test_tiff_keeps_dpi(tagged_jpeg, tmp_path):
    out = tmp_path / "out.tif"
    write_image(out, read_image(tagged_jpeg), metadata=read_metadata(tagged_jpeg))
    with Image.open(out) as im:
        assert im.info["dpi"] == pytest.approx((300, 300))


def test_normalised_exif_patches_in_place_and_drops_the_thumbnail():
    raw = bytearray(_exif(8, 640, 480)[6:])  # Pillow prefixes "Exif\0\0"
    order = "<" if raw[:2] == b"II" else ">"
    ifd0 = struct.unpack_from(order + "I", raw, 4)[0]
    n = struct.unpack_from(order + "H", raw, ifd0)[0]
    struct.pack_into(order + "I", raw, ifd0 + 2 + 12 * n, 8)  # pretend IFD0 links to a thumbnail IFD
    out = normalised_exif(bytes(raw), 480, 640)
    assert len(out) == len(raw)  # patched in place: every other byte (maker notes …) stays where it was
    assert exif_orientation(out) == 1 and struct.unpack_from(order + "I", out, ifd0 + 2 + 12 * n)[0] == 0
    assert sum(a != b for a, b in zip(out, raw)) <= 8
    assert normalised_exif(b"II*\x00\xff\xff\x00\x00", 1, 1) is None  # IFD offset beyond the data
    assert normalised_exif(b"not exif", 1, 1) is None


def test_synth_keeps_the_photos_metadata(tmp_path, capsys):
    src = tmp_path / "einstein.jpg"
    with Image.open(resources.path("samples", "einstein.jpg")) as im:
        im.save(src, exif=_exif(1, *im.size), icc_profile=ICC, dpi=(150, 150), quality=95)
    out = tmp_path / "happy.jpg"
    rc = main(["synth", str(src), "--landmarks", str(resources.path("samples", "einstein.pts")), "--fast",
               "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    meta = read_metadata(out)
    assert meta.icc_profile == ICC and meta.dpi == (150, 150) and exif_orientation(meta.exif) == 1


@pytest.mark.parametrize("ext", [".png", ".webp", ".jpg"])
@pytest.mark.parametrize("orientation", range(1, 9))
def test_every_format_is_turned_upright_as_pillow_turns_it(tmp_path, rng, ext, orientation):
    """PNG (eXIf chunk) and WebP (EXIF chunk) are read upright like JPEG; Pillow's exif_transpose is the truth."""
    from PIL import ImageOps

    path = tmp_path / f"o{orientation}{ext}"
    pixels = np.zeros((6, 10, 3), np.uint8)
    pixels[:3, :4] = (250, 20, 20)  # one corner red, another green: every turn and flip tells apart
    pixels[4:, 7:] = (20, 240, 20)
    kw = {"quality": 100, "subsampling": 0} if ext == ".jpg" else {"lossless": True} if ext == ".webp" else {}
    Image.fromarray(pixels).save(path, exif=_exif(orientation, 10, 6), **kw)
    with Image.open(path) as im:
        upright = np.asarray(ImageOps.exif_transpose(im).convert("RGB"))[:, :, ::-1]
    got = read_image(path)
    assert got.shape == upright.shape
    assert np.abs(got.astype(int) - upright).max() <= (40 if ext == ".jpg" else 0)


def test_a_png_whose_exif_chunk_is_cut_short_is_read_as_stored(tmp_path):
    """A broken eXIf chunk (no TIFF header, or an IFD past its end) never turns the pixels, never fails the read."""
    path = tmp_path / "bad.png"
    Image.fromarray(np.arange(60, dtype=np.uint8).reshape(6, 10)).save(path, exif=b"MM\x00*\x00\x00\xff\xff")
    assert np.array_equal(read_image(path), np.arange(60, dtype=np.uint8).reshape(6, 10))
