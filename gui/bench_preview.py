"""``mien bench preview``: time from a slider value to a paint-ready preview frame, through the GUI's own code path.

An offscreen :class:`~gui.synthesis_view.SynthesisView` on the bundled Einstein photo, rescaled to ``size²`` pixels
(1 MP = 1024², 4 MP = 2048²). Each sample moves the real "happy" ``QSlider`` (``setValue`` → ``valueChanged`` →
worker thread: expression model target shape, fast warp, ``QImage``) and waits until the view has received the frame
for that value on the GUI thread. Reports the median and 95th percentile, plus the median of each stage measured
on its own (``target_ms``: expression model, ``render_ms``: engine session render = target + fast warp, ``warp_ms``:
their difference, ``qimage_ms``: wrapping the pixels) so a slow run says where the time goes, the machine's floor
of the same moments (``floor_ms``: one full-frame 1 MP ``cv2.remap`` before each slider move, the second of two; ``median_floors``,
``render_floors``: the medians over it), and a continuous
125 Hz drag (``drag_frames_per_s``: frames shown; ``drag_gui_stall_ms``: the GUI thread's longest delay serving the
drag timer beyond its period — a frozen GUI shows here).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

HELP = "time from a slider value to a paint-ready synthesis preview frame (GUI code path, offscreen)"

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "resources" / "samples" / "einstein.jpg"
DEFAULT_SIZES = (1024, 2048)
DRAG_SECONDS = 1.5  # length of the simulated continuous drag
DRAG_HZ = 125.0  # slider moves per second during it


def add_arguments(p) -> None:
    """Options of ``mien bench preview``."""
    p.add_argument("--size", type=int, metavar="PX", help="image of PX² pixels only (default: 1024 and 2048)")
    p.add_argument("--frames", type=int, default=60, metavar="N", help="slider moves timed per size (default 60)")
    p.add_argument("--photo", type=Path, default=PHOTO, help="photo with NAME.pts beside it (default Einstein)")
    p.add_argument("--model", type=Path, metavar="FILE", help="expression model (default: the bundled one)")
    p.add_argument("--refit", action="store_true",
                   help="also time the fit inspector's pinned re-fit (drop a dragged point → refitted shape shown)")


def _label(size: int) -> str:
    return f"{max(1, round(size * size / 1e6))}mp"


def _subject(photo: Path, size: int):
    """The photo and its face78 shape, resampled to about ``size²`` pixels (aspect kept)."""
    import cv2

    from engine.files.imageio import read_image
    from engine.shapes.scheme import load_scheme
    from engine.shapes.shapes_io import load_shape

    image = read_image(photo)
    shape, _ = load_shape(photo.with_suffix(".pts"), load_scheme("face78"))
    h, w = image.shape[:2]
    s = size / (h * w) ** 0.5
    out = cv2.resize(image, (round(w * s), round(h * s)), interpolation=cv2.INTER_CUBIC)
    return out, shape * [out.shape[1] / w, out.shape[0] / h]


def _percentile(values: list[float], q: float) -> float:
    v = sorted(values)
    k = (len(v) - 1) * q / 100.0
    lo, hi = int(k), min(int(k) + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


def measure(size: int, n_frames: int = 60, photo: Path = PHOTO, model=None) -> dict[str, float]:
    """Median/p95 slider → frame latency (ms) at ``size²`` pixels, and the stages' medians (the frames render the
    part of the photo the canvas shows, at its resolution: ``view_pixels``, ``view_scale``)."""
    from PySide6.QtWidgets import QApplication

    from engine.benchmarks.warp import floor_remap
    from gui.photo_view import qimage_from_array
    from gui.synthesis_view import TICKS, SynthesisView

    app = QApplication.instance() or QApplication([])
    image, shape = _subject(photo, size)
    view = SynthesisView(model=model)
    try:
        view.resize(1200, 800)
        view.set_subject(image, shape)
        view.wait_for_preview()
        slider = view.sliders["happy"]
        values = [round(TICKS * (0.05 + 1.4 * abs((k % 20) - 10) / 10)) for k in range(n_frames + 5)]
        latencies, floors = [], []
        floor = floor_remap()
        for k, v in enumerate(values):
            if v == slider.value():
                v += 1
            floor()  # the machine's floor at this moment, beside each frame (the second remap: its data cached)
            t0 = time.perf_counter()
            floor()
            floors.append(1000 * (time.perf_counter() - t0))
            t0 = time.perf_counter()
            slider.setValue(v)  # valueChanged → submit to the worker
            view.wait_for_preview()
            dt = time.perf_counter() - t0
            if view.frame.params.strengths["happy"] != v / TICKS or view.frame.result.view != view.preview_view():
                raise RuntimeError("the preview frame does not show the slider's value as the canvas shows the photo")
            if k >= 5:  # the first moves warm caches up
                latencies.append(1000 * dt)
        drag = _drag(view, slider)
        # The stages on their own, same engine objects as the worker uses.
        params = view.params()
        session = view.preview.session(params)
        shown = view.preview_view()  # what the canvas shows: the frames render that
        stages = {"target": [], "render": [], "qimage": []}
        for _ in range(max(10, n_frames // 3)):
            t0 = time.perf_counter()
            session.target_shape(params.targets())
            t1 = time.perf_counter()
            warped = session.render(params.targets(), exact=False, view=shown).image  # target + fast warp
            t2 = time.perf_counter()
            qimage_from_array(warped)
            t3 = time.perf_counter()
            stages["target"].append(1000 * (t1 - t0))
            stages["render"].append(1000 * (t2 - t1))
            stages["qimage"].append(1000 * (t3 - t2))
        app.processEvents()
    finally:
        view.close()
        view.deleteLater()
    lab = _label(size)
    out = {f"median_ms_{lab}": _percentile(latencies, 50), f"p95_ms_{lab}": _percentile(latencies, 95)}
    for name, v in stages.items():
        out[f"{name}_ms_{lab}"] = _percentile(v, 50)
    out[f"warp_ms_{lab}"] = out[f"render_ms_{lab}"] - out[f"target_ms_{lab}"]
    # the floor of the same moments (one full-frame 1 MP remap before each slider move) and the ratios to it
    out[f"floor_ms_{lab}"] = _percentile(floors[5:], 50)
    out[f"median_floors_{lab}"] = out[f"median_ms_{lab}"] / out[f"floor_ms_{lab}"]
    out[f"render_floors_{lab}"] = out[f"render_ms_{lab}"] / out[f"floor_ms_{lab}"]
    out[f"pixels_{lab}"] = int(image.shape[0] * image.shape[1])
    out[f"view_pixels_{lab}"] = shown.size[0] * shown.size[1] if shown is not None else out[f"pixels_{lab}"]
    out[f"view_scale_{lab}"] = float(shown.scale) if shown is not None else 1.0
    out.update({f"{k}_{lab}": v for k, v in drag.items()})
    return out


def _drag(view, slider, seconds: float | None = None, hz: float = DRAG_HZ) -> dict[str, float]:
    """A continuous drag: the slider moves at ``hz`` from a GUI timer for ``seconds``. Reports the frames shown per
    second and the longest the GUI thread went without serving the timer beyond its period (a freeze shows here)."""
    from PySide6.QtCore import QEventLoop, QTimer

    from gui.synthesis_view import TICKS

    seconds = DRAG_SECONDS if seconds is None else seconds
    ticks, frames = [], []

    def shown(_frame) -> None:
        frames.append(time.perf_counter())

    view.frameShown.connect(shown)
    timer = QTimer()
    timer.setInterval(round(1000 / hz))

    def tick() -> None:
        ticks.append(time.perf_counter())
        k = len(ticks)
        slider.setValue(round(TICKS * (0.05 + 1.4 * abs((k % 60) - 30) / 30)))

    timer.timeout.connect(tick)
    loop = QEventLoop()
    QTimer.singleShot(round(1000 * seconds), loop.quit)
    t0 = time.perf_counter()
    timer.start()
    loop.exec()
    timer.stop()
    t1 = time.perf_counter()
    view.wait_for_preview()
    view.frameShown.disconnect(shown)
    gaps = [b - a for a, b in zip(ticks, ticks[1:])] or [0.0]
    return {"drag_frames_per_s": sum(t0 <= t <= t1 for t in frames) / (t1 - t0), "drag_gui_stall_ms": 1000 * max(0.0, max(gaps) - 1 / hz),
            "drag_moves": len(ticks)}


def measure_refit(size: int, n_refits: int = 15, photo: Path = PHOTO) -> dict[str, float]:
    """Median/p95 time (ms) from dropping a dragged point to the pinned re-fit being shown, at ``size²`` pixels."""
    import tempfile

    import numpy as np
    from PySide6.QtWidgets import QApplication

    from engine.files.imageio import write_image
    from gui.inspector_view import InspectorView

    app = QApplication.instance() or QApplication([])
    image, shape = _subject(photo, size)
    view = InspectorView()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "photo.png"  # no labelling beside it: the inspector fits from scratch
            write_image(path, image)
            view.open_photo(path)
            lo, hi = shape.min(axis=0), shape.max(axis=0)
            view.fit_in_box((*lo, *(hi - lo)))  # the face box of the photo's labels: no detector luck involved
            if view.wait_for_fit() is None:
                raise RuntimeError(f"the inspector's first fit failed: {view.status.text()}")
            rng = np.random.default_rng(0)
            times = []
            for _ in range(n_refits + 2):
                i = int(rng.integers(0, len(view.shape)))
                x, y = view.shape[i] + rng.normal(0, 0.01 * size, 2)
                t0 = time.perf_counter()
                view.move_point(i, x, y)
                fit = view.wait_for_fit()
                times.append(1000 * (time.perf_counter() - t0))
                if not np.allclose(fit.shape[i], (x, y)):
                    raise RuntimeError(f"the pinned re-fit did not arrive: {view.status.text()}")
        app.processEvents()
    finally:
        view.close()
        view.deleteLater()
    times = times[2:]
    lab = _label(size)
    return {f"refit_median_ms_{lab}": _percentile(times, 50), f"refit_p95_ms_{lab}": _percentile(times, 95)}


def run(args) -> dict:
    """Run the benchmark at the requested sizes; returns the timings."""
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from engine.errors import MienError

    sizes = (args.size,) if args.size else DEFAULT_SIZES
    if any(s < 64 or s > 8192 for s in sizes):
        raise MienError(f"--size {args.size}: expected 64 … 8192 pixels per side")
    if args.frames < 5:
        raise MienError(f"--frames {args.frames}: expected at least 5")
    model = None
    if args.model is not None:
        from engine.expressions.expression import ExpressionModel

        model = ExpressionModel.load(args.model)
    from engine.benchmarks.warp import machine, remap_floor_ms

    results: dict = {"remap_1mp_floor_ms": remap_floor_ms(), **machine()}
    for s in sizes:
        results.update(measure(s, args.frames, args.photo, model))
        if args.refit:
            results.update(measure_refit(s, max(5, args.frames // 4), args.photo))
    results["load_average_1min_end"] = os.getloadavg()[0]
    return results
