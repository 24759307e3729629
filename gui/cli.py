"""``mien gui [DATASET]``: open the main window; ``--screenshot OUT.png`` renders it offscreen and exits.

Views beyond the dataset browser and the labelling canvas plug in through :data:`PLUGINS`: each listed module may
define ``add_arguments(parser)`` (its own options, e.g. ``--synth PHOTO``) and ``install(window, args)`` (create its
view with ``window.add_view(name, widget)`` and act on its options, e.g. ``window.show_view(name)``). Adding a view
to the command line is one line in that table; ``--screenshot`` then captures whatever view ``install`` shows.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from engine.errors import MienError

HELP = "open the GUI: dataset browser, guided 78-point labelling, training (--screenshot OUT.png renders offscreen)"

#: Modules that add views to the main window (see the module docstring). Order = tab order.
PLUGINS: tuple[str, ...] = ("gui.inspector_view", "gui.synthesis_view")

DEFAULT_SIZE = (1400, 900)


def _plugins() -> list:
    return [importlib.import_module(m) for m in PLUGINS]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} is not WIDTHxHEIGHT, e.g. 1400x900") from None
    if not (200 <= w <= 8000 and 200 <= h <= 8000):
        raise argparse.ArgumentTypeError(f"size {text!r} out of range 200…8000 per side")
    return w, h


def _cell(text: str) -> tuple[str, str]:
    person, sep, expression = text.partition("/")
    if not sep or not person or not expression:
        raise argparse.ArgumentTypeError(f"--image {text!r} is not PERSON/EXPRESSION, e.g. S010/neutral")
    return person, expression


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``mien gui`` (the plugins' options included)."""
    p.add_argument("dataset", nargs="?", metavar="DATASET",
                   help="dataset folder (<person>/<expression>.pts + image); created if it does not exist")
    p.add_argument("--image", type=_cell, metavar="PERSON/EXPRESSION", help="open this cell in the labelling view")
    p.add_argument("--view", metavar="NAME", help="view to show first (tab name, e.g. Dataset, Label)")
    p.add_argument("--screenshot", type=Path, metavar="OUT.png",
                   help="render the window offscreen to OUT.png and exit (nothing is edited)")
    p.add_argument("--demo", action="store_true",
                   help="first fill DATASET (a new folder) with a demo dataset made from the bundled samples")
    p.add_argument("--size", type=_size, default=DEFAULT_SIZE, metavar="WxH",
                   help=f"window size (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]})")
    for mod in _plugins():
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p)


def build_window(args: argparse.Namespace):
    """The main window set up as the options say (dataset, cell, plugins, first view); needs a QApplication."""
    from gui.main_window import MainWindow

    window = MainWindow()
    window.resize(*args.size)
    if args.demo:
        from gui.demo import build_demo

        if not args.dataset:
            raise MienError("--demo needs a DATASET folder to create")
        if Path(args.dataset).exists() and any(Path(args.dataset).iterdir()):
            raise MienError(f"--demo: {args.dataset} is not empty; give a new folder")
        build_demo(Path(args.dataset))
    if args.dataset:
        window.open_dataset(Path(args.dataset), create=True)
    if args.image:
        window.open_image(*args.image)
    for mod in _plugins():
        if hasattr(mod, "install"):
            mod.install(window, args)
    if args.view:
        window.show_view(args.view)
    return window


def screenshot(window, out: Path) -> None:
    """Show ``window``, let it lay out and paint, and save it as a PNG."""
    from PySide6.QtWidgets import QApplication

    window.show()
    for _ in range(3):
        QApplication.processEvents()
    window.prepare_screenshot()
    QApplication.processEvents()
    image = window.grab()
    out.parent.mkdir(parents=True, exist_ok=True)
    if not image.save(str(out)):
        raise MienError(f"{out}: could not write the screenshot (use a .png path in a writable folder)")


def run(args: argparse.Namespace) -> int:
    """Open the GUI (or render a screenshot and exit)."""
    if args.screenshot is not None and args.screenshot.suffix.lower() != ".png":
        raise MienError(f"--screenshot {args.screenshot}: the output must be a .png file")
    if args.screenshot is not None:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("Mien")
    window = build_window(args)
    if args.screenshot is not None:
        screenshot(window, args.screenshot)
        window.close()
        print(f"wrote {args.screenshot}")
        return 0
    window.show()
    return int(app.exec())
