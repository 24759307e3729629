"""``mien gui [DATASET]``: open the main window; ``--screenshot OUT.png`` renders it offscreen and exits.

Every option of ``mien gui`` is declared here, the views' included (``--inspect PHOTO``, ``--synth PHOTO`` …), and
:func:`build_window` acts on them through the main window's typed views (``window.inspector``, ``window.synthesis``);
the main window wires the views to each other. ``--screenshot`` captures whatever view the options show.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from engine.constants import BASE_EXPRESSIONS, EXPRESSIONS, MAX_STRENGTH
from engine.errors import MienError

HELP = "open the GUI: dataset browser, guided 78-point labelling, training (--screenshot OUT.png renders offscreen)"

DEFAULT_SIZE = (1400, 900)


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


def _box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--box {text!r} is not X,Y,W,H (pixels), e.g. 330,180,120,140") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"--box {text!r}: width and height must be positive")
    return x, y, w, h


def _blend(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        name, sep, value = part.strip().partition("=")
        try:
            strength = float(value) if sep else 1.0
        except ValueError:
            raise argparse.ArgumentTypeError(f"--expression {text!r}: {value!r} is not a number") from None
        if name not in BASE_EXPRESSIONS:
            raise argparse.ArgumentTypeError(
                f"--expression {text!r}: unknown {name!r}; expected one of: {', '.join(BASE_EXPRESSIONS)}")
        if not 0 <= strength <= MAX_STRENGTH:
            raise argparse.ArgumentTypeError(f"--expression {text!r}: strength outside 0 … {MAX_STRENGTH}")
        out[name] = strength
    return out


def _like_strength(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--like-strength {text!r} is not a number") from None
    if not 0 <= value <= MAX_STRENGTH:
        raise argparse.ArgumentTypeError(f"--like-strength {text!r}: outside 0 … {MAX_STRENGTH:g}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``mien gui``."""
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

    g = p.add_argument_group("fit inspector")
    g.add_argument("--inspect", type=Path, metavar="PHOTO", help="open PHOTO in the fit inspector and fit it")
    g.add_argument("--replay", type=int, metavar="STEP", help="with --inspect: show history step STEP of the fit")
    g.add_argument("--asm", type=Path, metavar="FILE",
                   help="active shape model to use (default: the dataset's, else the bundled "
                        "resources/models/asm-face78.npz)")
    g.add_argument("--box", type=_box, metavar="X,Y,W,H",
                   help="with --inspect: start the fit from this face box instead of the detector's")

    g = p.add_argument_group("synthesis view")
    g.add_argument("--synth", type=Path, metavar="PHOTO", help="open PHOTO in the synthesis view")
    g.add_argument("--landmarks", type=Path, metavar="FILE",
                   help="landmarks of the --synth photo (default: PHOTO.pts beside it, else an ASM fit)")
    g.add_argument("--expression", type=_blend, action="append", metavar="NAME=S[,NAME=S…]",
                   help="strengths to set, e.g. happy=0.8 or happy=0.6,surprise=0.4 (repeatable)")
    g.add_argument("--source", default="auto", choices=("auto", *EXPRESSIONS), metavar="EXPR",
                   help="expression the --synth photo shows (default auto: recognised from its landmarks)")
    g.add_argument("--like", type=Path, metavar="REF",
                   help="copy the expression of REF (a photo, its landmarks beside it or fitted, or a landmark file) "
                        "onto the --synth photo")
    g.add_argument("--like-strength", type=_like_strength, default=1.0, metavar="S",
                   help=f"strength of the copied expression (0 … {MAX_STRENGTH:g}, default 1: as REF shows it)")
    g.add_argument("--region", action="append", default=[], metavar="REGION=S[,REGION=S…]",
                   help="factor per face region on top of the expression (brows, eyes, mouth, jaw; 0 … 2), "
                        "e.g. mouth=0,brows=1.5")
    g.add_argument("--before", action="store_true", help="with --screenshot: show the original (before) photo")
    g.add_argument("--zoom", choices=("fit", "face", "mouth", "eyes", "100%", "200%"),
                   help="how the --synth photo is framed (default face)")
    g.add_argument("--split", action="store_true", help="the original left of a divider, the synthesis right of it")
    g.add_argument("--overlay", choices=("landmarks", "grid", "both"), help="overlays to switch on")
    g.add_argument("--expression-model", type=Path, metavar="FILE",
                   help="expression model to use (default: the dataset's, else the bundled "
                        "resources/models/expressions-face78.npz)")


def _fixed_models(args: argparse.Namespace) -> dict[str, object]:
    """The models named on the command line (they win over the dataset's)."""
    models: dict[str, object] = {}
    if getattr(args, "asm", None):
        from engine.fitting.asm import ActiveShapeModel

        models["asm"] = ActiveShapeModel.load(args.asm)
    if getattr(args, "expression_model", None):
        from engine.expressions.expression import ExpressionModel

        models["expression"] = ExpressionModel.load(args.expression_model)
    return models


def _inspect(window, args: argparse.Namespace) -> None:
    view = window.inspector
    view.open_photo(args.inspect)
    if args.box is not None:
        view.fit_in_box(args.box)
    view.wait_for_fit()
    if args.replay is not None and view.fit is not None:
        view.replay.setValue(args.replay)
    window.show_view(window.INSPECTOR)


def _synthesise(window, args: argparse.Namespace) -> None:
    view = window.synthesis
    view.open_photo(args.synth, args.landmarks, source=args.source)
    for blend in args.expression or []:
        view.set_strengths(blend)
    if getattr(args, "like", None) is not None:
        view.copy_expression_from(args.like, wait=True)
        if view.state.params.like is None:  # the reason is in the status line: say it as the one-line error
            raise MienError(view.status.text())
        view.state.set_like_strength(args.like_strength)
    if getattr(args, "region", None):
        from engine.expressions.regions import parse_regions

        view.state.set_regions(parse_regions(args.region))
    if args.overlay in ("landmarks", "both"):
        view.landmarks_box.setChecked(True)
    if args.overlay in ("grid", "both"):
        view.grid_box.setChecked(True)
    window.show_view(window.SYNTHESIS)
    if getattr(args, "zoom", None):
        view.wait_for_preview()  # the mouth and the eyes are framed as asked and as the frame shows them
        view.zoom_to(args.zoom)
    if getattr(args, "split", False):
        view.set_split(True)
    view.wait_for_preview()
    if args.before:
        view.set_before(True)


def build_window(args: argparse.Namespace):
    """The main window set up as the options say (models, dataset, cell, photos to inspect or synthesise, first
    view); needs a QApplication."""
    from gui.main_window import MainWindow

    window = MainWindow()
    window.resize(*args.size)
    window.use_fixed_models(**_fixed_models(args))
    if args.demo:
        if not args.dataset:
            raise MienError("--demo needs a DATASET folder to create")
        if Path(args.dataset).exists() and any(Path(args.dataset).iterdir()):
            raise MienError(f"--demo: {args.dataset} is not empty; give a new folder")
        # Built off the GUI thread under a progress dialog; the window opens the dataset when it is ready (a
        # screenshot, --image or --view wait for it).
        window.build_demo(Path(args.dataset), wait=bool(args.image or args.screenshot or args.view))
    elif args.dataset:
        window.open_dataset(Path(args.dataset), create=True)
    if args.image:
        window.open_image(*args.image)
    if getattr(args, "inspect", None):
        _inspect(window, args)
    if getattr(args, "synth", None):
        _synthesise(window, args)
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
    if getattr(args, "region", None):
        from engine.expressions.regions import parse_regions

        parse_regions(args.region)  # a bad --region is one line before any window opens
    if getattr(args, "like", None) is not None and not getattr(args, "synth", None):
        raise MienError("--like copies an expression onto the --synth photo: give --synth PHOTO too")
    if args.screenshot is not None:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    from PySide6.QtWidgets import QApplication

    if QApplication.instance() is None and args.screenshot is None:
        from gui.platform_check import platform_problem

        problem = platform_problem()  # Qt would print its own plugin message and abort
        if problem:
            raise MienError(problem)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("Mien")
    window = build_window(args)
    if args.screenshot is not None:
        screenshot(window, args.screenshot)
        window.close()
        print(f"wrote {args.screenshot}")
        return 0
    window.show()
    from gui.signals import quit_on_signals

    quitter = quit_on_signals(app, window)  # Ctrl+C / kill: save and quit with one line
    try:
        return int(app.exec())
    finally:
        quitter.uninstall()
