"""Animations: the blends from the photo to the target, video that decodes at the photo's size (odd sides padded,
never cropped), GIFs whose frame 0 is the photo, and `mien animate` end to end."""

import cv2
import numpy as np
import pytest
from PIL import Image

import resources
import engine.workflows.animation as animation
from engine.expressions.blends import animation_blends, source_blend
from engine.workflows.animation import (choose_codec, gif_palette, pad_to_even, read_video_frames, video_codecs,
                                        write_animation)
from engine.cli import main
from engine.errors import MienError
from engine.files.imageio import read_image, to_bgr8
from engine.shapes.shapes_io import read_landmarks

EINSTEIN = resources.path("samples", "einstein.jpg")
EINSTEIN_PTS = resources.path("samples", "einstein.pts")
ASTRONAUT = resources.path("samples", "astronaut.png")


def _gif_frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(cv2.cvtColor(np.asarray(im.convert("RGB")), cv2.COLOR_RGB2BGR))
        return out, im.info


def _grey(bgr):
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(float)


def test_blends_go_from_the_photos_own_expression_to_the_target():
    assert source_blend("neutral") == {} and source_blend("sad-extreme") == {"sad": 1.0}
    blends = animation_blends("happy-moderate", {"surprise": 1.0}, 5)
    assert blends[0] == {"happy": 0.5, "surprise": 0.0} and blends[-1] == {"happy": 0.0, "surprise": 1.0}
    assert blends[2] == pytest.approx({"happy": 0.25, "surprise": 0.5})
    same = animation_blends("happy-moderate", {"happy": 1.2}, 3)
    assert [b["happy"] for b in same] == pytest.approx([0.5, 0.85, 1.2])
    with pytest.raises(MienError, match="at least 2 frames"):
        animation_blends("neutral", {"happy": 1}, 1)


def test_the_first_frame_is_the_photo():
    from engine.expressions.expression import load_default_expression_model
    from engine.warping.synthesis import SynthesisSession

    image = read_image(EINSTEIN)
    session = SynthesisSession(image, read_landmarks(EINSTEIN_PTS), load_default_expression_model(), source="happy-moderate")
    first = session.render(animation_blends("happy-moderate", {"surprise": 1.0}, 4)[0], exact=True).image
    assert np.abs(first.astype(int) - image).max() <= 1


def test_odd_sized_video_is_padded_never_cropped(tmp_path):
    codec = "vp9" if ".webm" in video_codecs().get("vp9", ()) else pytest.skip("this OpenCV writes no VP9")
    base = cv2.resize(to_bgr8(read_image(ASTRONAUT))[60:260, 180:360], (33, 21), interpolation=cv2.INTER_AREA)
    frames = [np.roll(base, k, axis=1) for k in range(4)]
    out = tmp_path / "odd.webm"
    assert write_animation(out, frames, 10.0, codec) == 4
    back = list(read_video_frames(out))
    assert len(back) == 4 and back[0].shape == (22, 34, 3)  # one replicated row and column more, nothing less
    assert cv2.PSNR(back[0][:21, :33], frames[0]) > 28
    assert np.abs(back[0][:21, 33].astype(int) - frames[0][:, 32]).mean() < 12  # the pad repeats the edge
    assert pad_to_even(np.zeros((4, 6, 3), np.uint8)).shape == (4, 6, 3)


def test_mp4_without_h264_says_so_and_offers_webm(monkeypatch, tmp_path):
    monkeypatch.setattr(animation, "video_codecs", lambda: {"vp9": (".webm", ".mp4"), "mp4v": (".mp4",)})
    with pytest.raises(MienError, match=r"cannot encode H\.264.*anim\.webm \(VP9, plays in browsers\)"):
        choose_codec(tmp_path / "anim.mp4")
    assert choose_codec(tmp_path / "anim.mp4", "vp9") == "vp9"
    assert choose_codec(tmp_path / "anim.webm") == "vp9"
    with pytest.raises(MienError, match="does not go in .webm"):
        choose_codec(tmp_path / "anim.webm", "h264")
    monkeypatch.setattr(animation, "video_codecs", lambda: {"h264": (".mp4",)})
    assert choose_codec(tmp_path / "anim.mp4") == "h264"


def test_h264_where_this_opencv_writes_it(tmp_path):
    """Runs only where OpenCV can encode H.264; elsewhere the probe must agree that it cannot open the writer."""
    if ".mp4" not in video_codecs().get("h264", ()):
        writer = cv2.VideoWriter(str(tmp_path / "probe.mp4"), cv2.VideoWriter_fourcc(*"avc1"), 10.0, (32, 32))
        assert not writer.isOpened() or _decodes_nothing(tmp_path / "probe.mp4", writer)
        pytest.skip(f"OpenCV {cv2.__version__} here has no H.264 encoder (the probe and a direct try agree)")
    frames = [np.full((31, 45, 3), 40 * k, np.uint8) for k in range(3)]
    assert write_animation(tmp_path / "a.mp4", frames, 10.0) == 3
    assert next(read_video_frames(tmp_path / "a.mp4")).shape == (32, 46, 3)


def _decodes_nothing(path, writer):
    writer.write(np.zeros((32, 32, 3), np.uint8))
    writer.release()
    return not cv2.VideoCapture(str(path)).read()[0]


def test_gif_frame0_is_the_photo_and_the_background_stays_put(tmp_path):
    photo = to_bgr8(read_image(ASTRONAUT))[:300, 100:400]  # colour: face, hair, suit, background
    moved = photo.copy()
    moved[120:180, 120:200] = moved[120:180, 120:200][::-1]  # a change in the middle only
    n = write_animation(tmp_path / "a.gif", [photo, moved, photo], 8.0)
    frames, info = _gif_frames(tmp_path / "a.gif")
    assert n == 3 and len(frames) == 3 and info["loop"] == 0 and info["duration"] == 130  # 8 frames/s in whole centiseconds
    assert np.abs(_grey(frames[0]) - _grey(photo)).mean() <= 2.0  # adaptive palette, no dithering noise
    outside = np.ones(photo.shape[:2], bool)
    outside[120:180, 120:200] = False
    assert np.array_equal(frames[0][outside], frames[1][outside])  # one palette: unchanged pixels never flicker
    assert np.array_equal(frames[0], frames[2])


def test_grey_photos_get_an_exact_gif(tmp_path):
    photo = to_bgr8(read_image(EINSTEIN))[200:500, 250:550]
    assert len(gif_palette([photo])) <= 256
    write_animation(tmp_path / "g.gif", [photo, photo[::-1].copy()], 5.0)
    frames, _ = _gif_frames(tmp_path / "g.gif")
    assert np.array_equal(frames[0], photo) and np.array_equal(frames[1], photo[::-1])


def test_animate_cli_gif(tmp_path, capsys):
    out = tmp_path / "happy.gif"
    rc = main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--expression", "happy", "--frames", "3",
               "--bounce", "--fast", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    frames, _ = _gif_frames(out)
    photo = to_bgr8(read_image(EINSTEIN))
    assert len(frames) == 4 and frames[0].shape == photo.shape  # 3 frames there, 1 back (no end repeated)
    assert np.abs(frames[0].astype(int) - photo).max() <= 1
    assert np.array_equal(frames[1], frames[3])
    mouth = read_landmarks(EINSTEIN_PTS)[48:68]
    x0, y0 = mouth.min(axis=0).astype(int) - 5
    x1, y1 = mouth.max(axis=0).astype(int) + 5
    assert np.abs(_grey(frames[2])[y0:y1, x0:x1] - _grey(photo)[y0:y1, x0:x1]).mean() > 3  # the mouth moved


def test_animate_cli_refuses_before_rendering(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(animation, "video_codecs", lambda: {"vp9": (".webm",)})
    out = tmp_path / "a.mp4"
    assert main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot encode H.264" in err and "a.webm" in err and not out.exists()
    assert main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "-o", str(tmp_path / "a.avi")]) == 2
    assert "unsupported animation format" in capsys.readouterr().err
    assert main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--frames", "1",
                 "-o", str(tmp_path / "a.gif")]) == 2
    assert "--frames" in capsys.readouterr().err and not list(tmp_path.iterdir())


def _encoders():
    """(extension, codec) pairs this OpenCV writes, and the GIF."""
    return [(".gif", None)] + [(ext, name) for name, exts in video_codecs().items() for ext in exts]


@pytest.mark.parametrize("ext, codec", _encoders())
def test_encoding_reports_progress_and_a_raise_at_any_report_writes_nothing(tmp_path, ext, codec):
    """Issue 22 #3: a cancelled GUI export (its progress callback raises) wrote the GIF anyway, because encoding
    never reported. Every report of the encoder, the last one (the file complete, not yet in place) included, must
    be a point where raising leaves the folder as it was."""
    base = cv2.resize(to_bgr8(read_image(ASTRONAUT)), (48, 32), interpolation=cv2.INTER_AREA)
    frames = [np.roll(base, 3 * k, axis=1) for k in range(5)]
    reports = []
    out = tmp_path / f"a{ext}"
    assert write_animation(out, frames, 10.0, codec, progress=lambda d, n, m="": reports.append((d, n, m))) == 5
    done = [d for d, _, _ in reports]
    assert done == sorted(done) and reports[-1][0] == reports[-1][1] and "into place" in reports[-1][2]
    assert sum("encoding frame" in m for _, _, m in reports) == 5  # each frame, with its own count
    out.unlink()

    class Stop(Exception):
        pass

    for k in range(len(reports)):
        seen = []

        def stop_at(d, n, m="", k=k):
            seen.append(d)
            if len(seen) == k + 1:
                raise Stop

        with pytest.raises(Stop):
            write_animation(out, frames, 10.0, codec, progress=stop_at)
        assert list(tmp_path.iterdir()) == [], f"raising at report {k + 1} of {len(reports)} left a file"


def test_animate_detail_is_checked_before_rendering(tmp_path, capsys):
    out = tmp_path / "a.gif"
    assert main(["animate", str(EINSTEIN), "--landmarks", str(EINSTEIN_PTS), "--frames", "2", "--detail", "-1",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--detail" in err and len(err.strip().splitlines()) == 1 and not out.exists()
