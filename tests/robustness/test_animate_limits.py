"""`mien animate` at its limits (issue 23: 2, 8, 13, 19): its own reference video as the output, frame rates no
writer takes, special files as the reference, and GIFs of any length in the memory of a frame or two."""

from __future__ import annotations

import gc
import os
import weakref
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

import engine.commands.animate as animate_cmd
from engine.cli import main
from engine.errors import MienError
from engine.workflows.animation import gif_palette, palette_indices, video_codecs, write_animation, write_gif


def gif_frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(cv2.cvtColor(np.asarray(im.convert("RGB")), cv2.COLOR_RGB2BGR))
        return out


@pytest.fixture
def clip(bad, tmp_path) -> Path:
    """A two-frame video of the test face (VP9 WebM, else MPEG-4)."""
    have = video_codecs()
    codec, ext = ("vp9", ".webm") if ".webm" in have.get("vp9", ()) else ("mp4v", ".mp4") if have.get("mp4v") \
        else pytest.skip("this OpenCV writes no video")
    path = tmp_path / f"ref{ext}"
    face = cv2.imread(str(bad.face))
    write_animation(path, [face, face], 5.0, codec)
    return path


def test_animate_never_overwrites_its_own_reference_video(bad, clip, tmp_path, capsys, one_error):
    before = clip.read_bytes()
    link = tmp_path / f"link{clip.suffix}"
    link.symlink_to(clip)
    for out in (clip, link):
        rc = main(["animate", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--like",
                   str(clip), "--fast", "-o", str(out)])
        line = one_error()
        assert rc == 2 and "is an input of this run" in line and "--force" in line, line
    assert clip.read_bytes() == before and link.is_symlink()
    rc = main(["animate", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--like", str(clip),
               "--fast", "--force", "-o", str(clip)])
    assert rc == 0 and clip.read_bytes() != before  # asked for: --force replaces it
    capsys.readouterr()


@pytest.mark.parametrize("ext", [".gif", ".webm", ".mp4"])
@pytest.mark.parametrize("fps", ["0.001", "1e-9", "nan", "241"])
def test_frame_rates_no_writer_takes_are_one_line(bad, tmp_path, ext, fps, one_error):
    """``--fps 0.001 -o x.gif`` was an OverflowError (GIF delays end at 655.35 s); WebM said 'could not open a
    vp9 writer'."""
    out = tmp_path / f"x{ext}"
    codec = {".gif": [], ".webm": ["--codec", "vp9"], ".mp4": ["--codec", "mp4v"]}[ext]
    rc = main(["animate", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--frames", "2",
               "--fps", fps, "--fast", *codec, "-o", str(out)])
    line = one_error()
    top = "50" if ext == ".gif" else "240"
    assert rc == 2 and f"--fps must be between 0.01 (a frame every 100 s) and {top} frames/s, got" in line, line
    assert not out.exists()


def test_the_slowest_and_fastest_frame_rates_are_written(tmp_path):
    frames = [np.full((8, 10, 3), v, np.uint8) for v in (0, 255)]
    write_gif(tmp_path / "slow.gif", frames, 0.01)
    with Image.open(tmp_path / "slow.gif") as im:
        assert im.info["duration"] == 100_000  # 100 s a frame: 10000 centiseconds
    write_gif(tmp_path / "fast.gif", frames, 50)
    with Image.open(tmp_path / "fast.gif") as im:
        assert im.info["duration"] == 20
    with pytest.raises(MienError, match="--fps must be between"):
        write_gif(tmp_path / "x.gif", frames, 0.001)
    with pytest.raises(MienError, match="a GIF plays at most 50 frames/s"):
        write_animation(tmp_path / "x.gif", frames, 60)
    have = video_codecs()
    if ".webm" in have.get("vp9", ()):
        assert write_animation(tmp_path / "slow.webm", frames, 0.01, "vp9") == 2


@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_special_file_as_the_reference_video_says_what_it_is(bad, tmp_path, kind, one_error):
    """A FIFO or a link to /dev/zero said 'no such file'."""
    ref = tmp_path / "ref.webm"
    if kind == "fifo":
        os.mkfifo(ref)
    else:
        ref.symlink_to("/dev/zero")
    rc = main(["animate", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--like", str(ref),
               "--fast", "-o", str(tmp_path / "x.gif")])
    line = one_error()
    words = "a FIFO (named pipe)" if kind == "fifo" else "a character device"
    assert rc == 2 and f"{ref}: is {words}, not a video file" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.webm"]


def test_a_gif_is_written_as_its_frames_come_and_none_is_kept(tmp_path):
    """With its palette given, the GIF writer holds no frame it has encoded: each is released (and on disk) before
    the next is asked for, so 10000 frames need no more memory than two."""
    rng = np.random.default_rng(3)
    base = rng.integers(0, 256, (60, 80, 3), np.uint8)
    palette = gif_palette([base])
    alive, sizes = [], []
    target = tmp_path / "long.gif"

    def frames():
        for k in range(12):
            f = base.copy()
            f[10 + k:20 + k, 5:15 + 2 * k] = 255 - f[10 + k:20 + k, 5:15 + 2 * k]
            gc.collect()
            alive.append(sum(r() is not None for r in refs))
            tmp = [p for p in tmp_path.iterdir() if p.name.startswith(".long.gif.")]
            sizes.append(tmp[0].stat().st_size if tmp else 0)
            refs.append(weakref.ref(f))
            yield f

    refs: list[weakref.ref] = []
    assert write_gif(target, frames(), 10.0, palette=palette) == 12
    assert max(alive) <= 1, alive  # at most the frame just encoded (the writer's loop variable) survives
    assert all(b > a for a, b in zip(sizes[1:], sizes[2:])), sizes  # each frame was on disk before the next


def test_the_streamed_gif_decodes_to_every_frame_exactly(tmp_path):
    """Each frame is written as the box where it changed (a corner, the middle, nothing at all): decoded, every frame
    is its palette colours exactly, as Pillow's own writer gives them."""
    rng = np.random.default_rng(5)
    a = rng.integers(0, 256, (37, 53, 3), np.uint8)
    b = a.copy()
    b[-3:, -4:] = 0  # bottom-right corner
    c = b.copy()
    c[10:20, 20:30] = 255
    frames = [a, b, b, c, a]  # an unchanged frame, and back to the first
    palette = gif_palette(frames)
    write_gif(tmp_path / "s.gif", iter(frames), 4.0, palette=palette)
    expected = [cv2.cvtColor(palette[palette_indices(f, palette)], cv2.COLOR_RGB2BGR) for f in frames]
    got = gif_frames(tmp_path / "s.gif")
    assert len(got) == 5 and all(np.array_equal(g, e) for g, e in zip(got, expected))
    write_gif(tmp_path / "list.gif", frames, 4.0)  # no palette: made from the first and last frames
    assert all(np.array_equal(g, e) for g, e in zip(gif_frames(tmp_path / "list.gif"), expected))
    with pytest.raises(MienError, match="no frames"):
        write_gif(tmp_path / "none.gif", iter([]), 4.0, palette=palette)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["list.gif", "s.gif"]


def test_the_way_back_is_rendered_again_when_it_would_not_fit(bad, tmp_path, capsys, monkeypatch):
    """--bounce kept every frame for the way back; past the buffer they are rendered anew, to the same pixels."""
    args = ["animate", str(bad.face), "--landmarks", str(bad.face_pts), "--from", "neutral", "--frames", "4",
            "--bounce", "--fast"]
    assert main(args + ["-o", str(tmp_path / "kept.gif")]) == 0
    rendered = []
    from engine.workflows import workflow

    original = workflow.Renderer.render

    def counting(self, *a, **kw):
        rendered.append(1)
        return original(self, *a, **kw)

    monkeypatch.setattr(workflow.Renderer, "render", counting)
    monkeypatch.setattr(animate_cmd, "BOUNCE_BUFFER_BYTES", 0)
    assert main(args + ["-o", str(tmp_path / "again.gif")]) == 0
    assert len(rendered) == 4 + 2  # the 2 inner frames twice
    assert (tmp_path / "kept.gif").read_bytes() == (tmp_path / "again.gif").read_bytes()
    assert len(gif_frames(tmp_path / "again.gif")) == 6
    capsys.readouterr()
