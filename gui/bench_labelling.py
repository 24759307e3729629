"""Labelling benchmark: click-to-placed latency (document + canvas + fsynced journal), autosave, grid refresh.

A ``mien bench`` module (HELP, add_arguments, run -> dict of medians); also runnable as
``python -m gui.bench_labelling [--ckplus DIR]``. Uses an offscreen window on a temporary dataset.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import resources

HELP = "labelling GUI latency: a click placing a point, autosave of a cell, refresh of a 52×13 grid"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the benchmark."""
    p.add_argument("--ckplus", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data" /
                   "ckplus-expressions", help="CK+-style tree to import for the grid refresh (skipped if absent)")
    p.add_argument("--repeat", type=int, default=40, help="clicks / saves to time")


def _median_ms(times: list[float]) -> float:
    return statistics.median(times) * 1000.0


def run(args: argparse.Namespace) -> dict:
    """Time the labelling loop; returns medians in milliseconds."""
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest
    from PySide6.QtWidgets import QApplication

    from gui.main_window import MainWindow

    app = QApplication.instance() or QApplication([])
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        w = MainWindow()
        w.quiet = True
        w.resize(1400, 900)
        w.open_dataset(Path(tmp) / "ds", create=True)
        if args.ckplus.is_dir():
            t = time.perf_counter()
            out["import_cells"] = w.import_folder(args.ckplus)
            out["import_s"] = time.perf_counter() - t
        w.add_image("bench", "neutral", resources.path("samples", "einstein.jpg"))
        w.show()
        app.processEvents()
        times = []
        for _ in range(5):
            t = time.perf_counter()
            w.browser.refresh()
            times.append(time.perf_counter() - t)
        out["grid_cells"] = len(w.browser.people()) * 13
        out["grid_refresh_ms"] = _median_ms(times)
        w.open_image("bench", "neutral")
        canvas, doc = w.labelling.canvas, w.labelling.doc
        canvas.fit_to_window()
        app.processEvents()
        times = []
        for k in range(min(args.repeat, 60)):
            pos = canvas.viewport_pos((150.0 + 40 * (k % 10), 150.0 + 40 * (k // 10)))
            t = time.perf_counter()
            QTest.mouseClick(canvas.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, pos)
            app.processEvents()
            times.append(time.perf_counter() - t)
        out["placed"] = doc.n_done
        out["click_to_placed_ms"] = _median_ms(times)
        times = []
        for k in range(args.repeat):
            doc.nudge((1.0, 0.0), [0])
            t = time.perf_counter()
            w.flush()
            times.append(time.perf_counter() - t)
        out["autosave_flush_ms"] = _median_ms(times)
        w.close()
    return out


if __name__ == "__main__":  # pragma: no cover
    parser = argparse.ArgumentParser(description=HELP)
    add_arguments(parser)
    for key, value in run(parser.parse_args()).items():
        print(f"{key:<20} {value:.3f}" if isinstance(value, float) else f"{key:<20} {value}")
