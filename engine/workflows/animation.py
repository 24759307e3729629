"""Animations of a synthesis: their encoders and video frames read back (the blends from the photo's own
expression to the target are :mod:`engine.expressions.blends`).

Video goes through OpenCV's FFmpeg backend. Which codecs it can really write depends on how OpenCV was built (the
pip wheels carry no H.264 encoder), so :func:`video_codecs` probes each one by writing and decoding a tiny clip.
Frames of odd width or height are padded by one replicated row/column (4:2:0 video needs even sizes; FFmpeg would
otherwise crop them). GIFs are written by Pillow with one adaptive 256-colour palette for all frames (k-means
refined from a median cut over the first and last frames, exact nearest-colour mapping, no dithering), so the
background stays identical from frame to frame and frame 0 matches the photo to about 2 grey levels; grey photos
get the 256 grey levels themselves, i.e. exactly. The writers report their encoding through an optional
:data:`~engine.progress.ProgressCallback`, the last time once the file is complete but not yet in place: a callback
that raises then (a cancelled export) leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from engine.files.atomic import atomic_write_with
from engine.errors import ImageError, MienError
from engine.files.imageio import VIDEO_INPUT_EXTENSIONS  # noqa: F401 (the videos read_video_frames is for)
from engine.progress import ProgressCallback

ANIMATION_EXTENSIONS = (".gif", ".mp4", ".webm")
#: codec name → (FourCC, containers it goes in), in order of preference per container.
CODECS = {"h264": ("avc1", (".mp4",)), "vp9": ("VP90", (".webm", ".mp4")), "mp4v": ("mp4v", (".mp4",))}
DEFAULT_CODEC = {".mp4": "h264", ".webm": "vp9"}


# -- video ----------------------------------------------------------------------------------------------------------


@cache
def video_codecs() -> dict[str, tuple[str, ...]]:
    """Codec name → the containers this OpenCV really writes it in (a 2-frame clip written and decoded back)."""
    found: dict[str, tuple[str, ...]] = {}
    frame = np.zeros((32, 48, 3), np.uint8)
    frame[8:24, 12:36] = (40, 160, 240)
    with tempfile.TemporaryDirectory(prefix="mien-codec-") as tmp, _quiet_ffmpeg():
        for name, (fourcc, containers) in CODECS.items():
            ok = []
            for ext in containers:
                path = os.path.join(tmp, f"probe-{name}{ext}")
                if _write_frames(path, fourcc, 12.0, [frame, frame]) and _decoded_frames(path, limit=3) == (2, (32, 48)):
                    ok.append(ext)
            if ok:
                found[name] = tuple(ok)
    return found


def choose_codec(path: str | Path, codec: str | None = None) -> str:
    """The codec for a video ``path`` (``codec``, else the container's default) or a :class:`MienError` that
    says what this OpenCV cannot write and what it can.

    Parameters
    ----------
    path : str or Path
        The video to write (``.mp4`` or ``.webm``).
    codec : str or None
        ``h264``, ``vp9`` or ``mp4v``; None: the container's default.

    Returns
    -------
    str
        The codec name, one this OpenCV really writes in that container.

    Raises
    ------
    MienError
        Naming what works here when the codec cannot be written.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in DEFAULT_CODEC:
        raise MienError(f"{path}: not a video format; use .mp4 or .webm (or .gif)")
    name = codec or DEFAULT_CODEC[ext]
    if name not in CODECS:
        raise MienError(f"unknown codec {name!r}; expected one of {', '.join(CODECS)}")
    if ext not in CODECS[name][1]:
        raise MienError(f"{path}: {name} does not go in {ext}; use {' or '.join(CODECS[name][1])}")
    have = video_codecs()
    if ext in have.get(name, ()):
        return name
    if name == "h264":
        offers = [f"-o {path.with_suffix('.webm').name} (VP9, plays in browsers)" if ".webm" in have.get("vp9", ()) else "",
                  "--codec vp9 (VP9 in MP4: Chrome, Firefox, Edge)" if ".mp4" in have.get("vp9", ()) else "",
                  "--codec mp4v (MPEG-4 Part 2: desktop players, not browsers)" if ".mp4" in have.get("mp4v", ()) else ""]
        raise MienError(f"{path}: this OpenCV {cv2.__version__} cannot encode H.264 (its FFmpeg has no H.264 "
                        f"encoder); use {'; or '.join(o for o in offers if o) or 'a .gif'}")
    raise MienError(f"{path}: this OpenCV {cv2.__version__} cannot write {name} in {ext}; it writes: "
                    + (", ".join(f"{n} ({'/'.join(e)})" for n, e in have.items()) or "no video at all"))


def even_size(width: int, height: int) -> tuple[int, int]:
    """The frame size a 4:2:0 video needs: odd sides grow by one pixel (padding, never cropping).

    Parameters
    ----------
    width : int
        Frame width.
    height : int
        Frame height.

    Returns
    -------
    tuple of (int, int)
        Width and height rounded up to even.
    """
    return width + width % 2, height + height % 2


def pad_to_even(frame: np.ndarray) -> np.ndarray:
    """``frame`` with a replicated last column / row where its width / height is odd.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3)
        An 8-bit BGR frame.

    Returns
    -------
    ndarray
        The frame itself when both sides are even, else padded by one replicated row and/or column.
    """
    h, w = frame.shape[:2]
    if w % 2 == 0 and h % 2 == 0:
        return frame
    return cv2.copyMakeBorder(frame, 0, h % 2, 0, w % 2, cv2.BORDER_REPLICATE)


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float, codec: str | None = None,
                progress: ProgressCallback | None = None) -> int:
    """Write 8-bit BGR ``frames`` as ``path`` (.mp4 / .webm) atomically; returns the number of frames written.

    The codec must be one :func:`video_codecs` found (else a :class:`MienError` naming what works here); odd sizes
    are padded to even; the written file is decoded back before it replaces ``path``.

    Parameters
    ----------
    path : str or Path
        ``.mp4`` or ``.webm``.
    frames : iterable of ndarray
        8-bit BGR frames of one size.
    fps : float
        Frames per second.
    codec : str or None
        As :func:`choose_codec` takes it.
    progress : ProgressCallback or None
        Told ``(k, n, "encoding frame k/n")`` per frame (``n`` 0 when ``frames`` has no length), then once the
        video is written and decoded back, before it replaces ``path``; raising there writes nothing.

    Returns
    -------
    int
        The number of frames written.

    Raises
    ------
    ImageError
        For no frames, frames of mixed sizes or types, or a video that does not decode back.
    """
    path = Path(path)
    name = choose_codec(path, codec)
    fourcc = CODECS[name][0]
    count = [0]
    total = len(frames) if hasattr(frames, "__len__") else 0
    report = progress or (lambda done, n, message="": None)

    def write(tmp: Path) -> None:
        it = iter(frames)
        first = next(it, None)
        if first is None:
            raise ImageError(f"{path}: no frames to write")
        size = first.shape[1::-1]

        def padded() -> Iterator[np.ndarray]:
            for f in _chain(first, it):
                if f.shape[1::-1] != size or f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
                    raise ImageError(f"{path}: frames must all be 8-bit BGR of one size ({size[0]}×{size[1]})")
                count[0] += 1
                yield np.ascontiguousarray(pad_to_even(f))
                report(count[0], total, f"encoding frame {count[0]}/{total or '?'}")

        if not _write_frames(str(tmp), fourcc, fps, padded()):
            raise ImageError(f"{path}: OpenCV could not open a {name} writer")
        with _quiet_ffmpeg():
            n, shape = _decoded_frames(str(tmp), limit=count[0] + 1)
        if n != count[0] or shape != even_size(*size)[::-1]:
            raise ImageError(f"{path}: the written {name} video does not decode back ({n} of {count[0]} frames)")
        report(count[0], count[0], f"{name} video checked, moving it into place")

    atomic_write_with(path, write, suffix=path.suffix)
    return count[0]


def _chain(first: np.ndarray, rest: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
    yield first
    yield from rest


def _write_frames(path: str, fourcc: str, fps: float, frames: Iterable[np.ndarray]) -> bool:
    """Write frames with one FourCC; False if OpenCV cannot open that writer. The size comes from the first frame."""
    writer = None
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                with _quiet_ffmpeg():
                    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*fourcc), float(fps), (w, h))
                if not writer.isOpened():
                    return False
            writer.write(f)
    finally:
        if writer is not None:
            writer.release()
    return writer is not None


def _decoded_frames(path: str, limit: int) -> tuple[int, tuple[int, int] | None]:
    """How many frames (up to ``limit``) a video decodes to, and their (height, width)."""
    cap = cv2.VideoCapture(path)
    n, shape = 0, None
    try:
        while n < limit:
            ok, f = cap.read()
            if not ok:
                break
            n, shape = n + 1, f.shape[:2]
    finally:
        cap.release()
    return n, shape


@contextlib.contextmanager
def _quiet_ffmpeg() -> Iterator[None]:
    """Silence OpenCV's log and FFmpeg's own stderr lines ('tag not supported, falling back', 'could not find a
    valid device') while a writer or reader opens: the chosen codec is reported by Mien, once."""
    previous = cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2 (embedded interpreter): just the OpenCV log level then
        saved = None
    try:
        if saved is not None:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 2)
            os.close(devnull)
        yield
    finally:
        if saved is not None:
            os.dup2(saved, 2)
            os.close(saved)
        cv2.utils.logging.setLogLevel(previous)


def read_video_frames(path: str | Path, limit: int | None = None) -> Iterator[np.ndarray]:
    """The frames of a video file as 8-bit BGR arrays (a clear :class:`ImageError` if it cannot be opened).

    Parameters
    ----------
    path : str or Path
        A video file.
    limit : int or None
        Stop after this many frames; None: all.

    Yields
    ------
    ndarray, shape (H, W, 3)
        Each frame, 8-bit BGR.

    Raises
    ------
    ImageError
        When the file is missing, not a regular file (a FIFO, a device) or not a readable video.
    """
    import stat

    from engine.files.atomic import note_input
    from engine.files.fileio import file_kind

    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ImageError(f"{path}: no such file") from None
    except OSError as exc:
        raise ImageError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):  # a FIFO would block the decoder, /dev/zero never end
        raise ImageError(f"{path}: is {file_kind(st.st_mode)}, not a video file; refused")
    note_input(path, st)  # never overwritten by this run's output
    with _quiet_ffmpeg():
        cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ImageError(f"{path}: not a readable video")
    try:
        n = 0
        while limit is None or n < limit:
            ok, frame = cap.read()
            if not ok:
                break
            n += 1
            yield frame
    finally:
        cap.release()


# -- GIF ------------------------------------------------------------------------------------------------------------


def gif_palette(frames: list[np.ndarray], n_colours: int = 256, *, sample: int = 50_000,
                n_iter: int = 8, seed: int = 0, progress: ProgressCallback | None = None) -> np.ndarray:
    """A (k, 3) uint8 RGB palette for BGR ``frames``: the distinct grey levels if every frame is grey and has at
    most ``n_colours`` of them, else a median cut of the first and last frames refined by k-means (Lloyd).

    Parameters
    ----------
    frames : list of ndarray
        8-bit BGR frames.
    n_colours : int, default 256
        Palette size at most.
    sample : int, default 50000
        Pixels the k-means sees.
    n_iter : int, default 8
        k-means iterations.
    seed : int, default 0
        For the pixel sample.
    progress : ProgressCallback or None
        Told ``(k, n_iter + 1, …)`` after the median cut and after each k-means iteration.

    Returns
    -------
    ndarray of uint8, shape (k, 3)
        RGB palette colours.
    """
    from PIL import Image
    from scipy.spatial import cKDTree

    ends = [frames[0], frames[-1]] if len(frames) > 1 else [frames[0]]
    if all(_is_grey(f) for f in ends):
        levels = np.unique(np.concatenate([f[:, :, 0].ravel() for f in ends]))
        if len(levels) <= n_colours:
            return np.repeat(levels[:, None], 3, axis=1).astype(np.uint8)
    rgb = np.concatenate([cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in ends], axis=0)
    report = progress or (lambda done, n, message="": None)
    start = Image.fromarray(rgb).quantize(n_colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    report(1, n_iter + 1, "palette: median cut")
    k = len(set(start.getdata())) if rgb.shape[0] * rgb.shape[1] < n_colours else n_colours
    centres = np.asarray(start.getpalette()[:3 * k], float).reshape(-1, 3)
    px = rgb.reshape(-1, 3).astype(np.float64)
    rng = np.random.default_rng(seed)
    pts = px[rng.choice(len(px), min(len(px), sample), replace=False)]
    for it in range(n_iter):
        _, lab = cKDTree(centres).query(pts)
        counts = np.bincount(lab, minlength=len(centres))
        used = counts > 0
        for c in range(3):
            centres[used, c] = np.bincount(lab, weights=pts[:, c], minlength=len(centres))[used] / counts[used]
        report(it + 2, n_iter + 1, f"palette: refinement {it + 1}/{n_iter}")
    return np.unique(np.clip(np.round(centres), 0, 255).astype(np.uint8), axis=0)


def _is_grey(bgr: np.ndarray) -> bool:
    return bool((bgr[:, :, 0] == bgr[:, :, 1]).all() and (bgr[:, :, 1] == bgr[:, :, 2]).all())


def palette_indices(frame: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """(h, w) uint8 index of the nearest palette colour (RGB Euclidean) of each pixel of a BGR frame.

    Parameters
    ----------
    frame : ndarray, shape (H, W, 3)
        An 8-bit BGR frame.
    palette : ndarray of uint8, shape (k, 3)
        RGB colours (:func:`gif_palette`).

    Returns
    -------
    ndarray of uint8, shape (H, W)
        Palette index per pixel.
    """
    from scipy.spatial import cKDTree

    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB).reshape(-1, 3)
    packed = (rgb[:, 0].astype(np.int32) << 16) | (rgb[:, 1].astype(np.int32) << 8) | rgb[:, 2]
    colours, inverse = np.unique(packed, return_inverse=True)  # photos have far fewer colours than pixels
    uniq = np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], axis=1).astype(np.float64)
    _, nearest = cKDTree(palette.astype(np.float64)).query(uniq)
    return nearest.astype(np.uint8)[inverse.ravel()].reshape(frame.shape[:2])


#: Frame rates an animation is written at: one frame every 100 s at the slowest (the video writers refuse rates
#: near 0.001 frames/s and a GIF frame shows for at most 655.35 s), 240 at the fastest (a GIF: 50).
MIN_FPS, MAX_FPS, MAX_GIF_FPS = 0.01, 240.0, 50.0


def check_fps(fps: float, ext: str = ".mp4") -> float:
    """``fps`` if an animation of this kind can be written at it, else a :class:`MienError` giving the range.

    Parameters
    ----------
    fps : float
        Frames per second.
    ext : str, default ".mp4"
        The animation's extension (``.gif`` plays at most 50 frames/s).

    Returns
    -------
    float
        ``fps``.

    Raises
    ------
    MienError
        ``fps`` is not a number in [``MIN_FPS``, ``MAX_FPS``] (a GIF: [``MIN_FPS``, ``MAX_GIF_FPS``]).
    """
    top = MAX_GIF_FPS if ext.lower() == ".gif" else MAX_FPS
    if not MIN_FPS <= fps <= top:  # also NaN
        if ext.lower() == ".gif" and top < fps <= MAX_FPS:
            raise MienError(f"a GIF plays at most 50 frames/s (browsers show shorter delays at 10/s), got {fps}")
        raise MienError(f"--fps must be between {MIN_FPS:g} (a frame every {1 / MIN_FPS:g} s) and {top:g} frames/s, "
                        f"got {fps}")
    return fps


def write_gif(path: str | Path, frames: Iterable[np.ndarray], fps: float, *,
              palette: np.ndarray | None = None, progress: ProgressCallback | None = None) -> int:
    """Write 8-bit BGR ``frames`` as a looping GIF with one adaptive palette, atomically; returns the frame count.

    The frames are encoded one at a time as they come (each as the box where it differs from the frame before;
    nothing is disposed): given a ``palette``, an animation of any length needs the memory of a frame or two.
    Without one, the palette is made from the first and last frames, so all are held first.

    Parameters
    ----------
    path : str or Path
        The ``.gif`` to write.
    frames : iterable of ndarray
        8-bit BGR frames of one size.
    fps : float
        Frames per second (GIF delays are whole centiseconds), in [``MIN_FPS``, ``MAX_GIF_FPS``].
    palette : ndarray of uint8, shape (k, 3), optional
        RGB colours, k ≤ 256 (:func:`gif_palette` of the first and last frames); None: made from ``frames``.
    progress : ProgressCallback or None
        Told how the encoding goes (the palette when it is made here, each frame written, the file complete), the
        last time once the file is complete, before it replaces ``path``; raising there writes nothing.

    Returns
    -------
    int
        The number of frames written.

    Raises
    ------
    ImageError
        For no frames, mixed sizes, or sides over 65535 px.
    MienError
        A frame rate out of range.
    """
    from PIL import GifImagePlugin, Image

    path = Path(path)
    check_fps(fps, ".gif")
    delay = max(2, int(100.0 / fps + 0.5))  # GIF delays are centiseconds; browsers slow down < 2 cs
    report = progress or (lambda done, n, message="": None)
    n_iter = 8
    made = palette is None
    if made:
        frames = [np.ascontiguousarray(f) for f in frames]
    total = len(frames) if hasattr(frames, "__len__") else 0  # 0: not known ahead (a stream)
    steps = (n_iter + 1 if made else 0) + total + 1 if total else 0  # the palette, each frame, the file
    if made and frames:
        _check_gif_frame(path, frames[0], frames[0].shape)
        palette = gif_palette([frames[0], frames[-1]], n_iter=n_iter,
                              progress=lambda k, n, message="": report(k, steps, message))
    first = n_iter + 1 if made else 0
    count = 0

    def write(tmp: Path) -> None:
        nonlocal count
        flat = np.zeros((256, 3), np.uint8)
        flat[:len(palette)] = palette
        gce = b"\x21\xf9\x04" + bytes([1 << 2]) + delay.to_bytes(2, "little") + b"\x00\x00"  # disposal 1: keep
        previous, size = None, None
        with open(tmp, "wb") as fh:
            for frame in frames:
                size = size or frame.shape
                _check_gif_frame(path, frame, size)
                index = palette_indices(frame, palette)
                if previous is None:
                    h, w = index.shape
                    fh.write(b"GIF89a" + w.to_bytes(2, "little") + h.to_bytes(2, "little") + b"\xf7\x00\x00"
                             + flat.tobytes() + b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00")  # loop forever
                    box = (0, 0, w, h)
                else:
                    box = _changed_box(previous, index)
                x0, y0, x1, y1 = box
                im = Image.fromarray(np.ascontiguousarray(index[y0:y1, x0:x1]), mode="P")
                im.putpalette(flat.ravel().tobytes())
                fh.write(gce + b"".join(GifImagePlugin.getdata(im, offset=(x0, y0))))
                fh.flush()  # on disk now: nothing of the frame stays in this process
                previous = index
                count += 1
                report(first + count, steps, f"encoding frame {count}/{total or '?'}")
            if previous is None:
                raise ImageError(f"{path}: no frames to write")
            fh.write(b"\x3b")
        report(steps or first + count + 1, steps or first + count + 1, "GIF written, moving it into place")

    if palette is None:
        raise ImageError(f"{path}: no frames to write")
    atomic_write_with(path, write, suffix=".gif")
    return count


def _check_gif_frame(path: Path, frame: np.ndarray, size: tuple[int, ...]) -> None:
    if frame.shape != size or frame.dtype != np.uint8 or len(size) != 3 or size[2] != 3:
        raise ImageError(f"{path}: frames must all be 8-bit BGR of one size")
    if max(size[:2]) > 65535:
        raise ImageError(f"{path}: {size[1]}×{size[0]} is too large for a GIF (65535 px a side at most)")


def _changed_box(previous: np.ndarray, index: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of the pixels that differ from the frame before (one pixel where none does)."""
    diff = previous != index
    rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
    if not len(rows):
        return 0, 0, 1, 1
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def write_animation(path: str | Path, frames: Iterable[np.ndarray], fps: float, codec: str | None = None, *,
                    palette: np.ndarray | None = None, progress: ProgressCallback | None = None) -> int:
    """Write frames as ``.gif``, ``.mp4`` or ``.webm`` (by extension); returns the number of frames written.

    Parameters
    ----------
    path : str or Path
        ``.gif``, ``.mp4`` or ``.webm``.
    frames : iterable of ndarray
        8-bit BGR frames of one size (streamed: video always, a GIF when given its ``palette``).
    fps : float
        Frames per second, in [``MIN_FPS``, ``MAX_FPS``] (a GIF: at most 50).
    codec : str or None
        For video, as :func:`choose_codec` takes it; must be None for a GIF.
    palette : ndarray of uint8, shape (k, 3), optional
        A GIF's palette (:func:`write_gif`); None for video.
    progress : ProgressCallback or None
        The encoding's progress (:func:`write_gif`, :func:`write_video`); raising stops it and writes nothing.

    Returns
    -------
    int
        The number of frames written.

    Raises
    ------
    MienError
        For an unsupported format, a frame rate out of range, or a codec given for a GIF.
    """
    ext = Path(path).suffix.lower()
    if ext not in ANIMATION_EXTENSIONS:
        raise ImageError(f"{path}: unsupported animation format {ext or '(none)'}; use .gif, .mp4 or .webm")
    check_fps(fps, ext)
    if ext == ".gif":
        if codec is not None:
            raise MienError("--codec applies to .mp4 / .webm, not to a GIF")
        return write_gif(path, frames, fps, palette=palette, progress=progress)
    return write_video(path, frames, fps, codec, progress)
