"""Import contracts: the engine never imports Qt or gui; gui does no numerics of its own."""

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_engine_sources_never_import_qt_or_gui():
    offenders = {str(p.relative_to(ROOT)): sorted(imported_names(p) & {"PySide6", "PyQt5", "PyQt6", "shiboken6", "gui"})
                 for p in (ROOT / "engine").rglob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_importing_every_engine_module_loads_no_qt():
    import engine

    mods = [m.name for m in pkgutil.walk_packages(engine.__path__, "engine.")]
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'shiboken6', 'gui')]\n"
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_gui_holds_no_numerics():
    offenders = {}
    for p in (ROOT / "gui").rglob("*.py"):
        text = p.read_text(encoding="utf-8")
        bad = sorted(imported_names(p) & {"scipy", "sklearn"})
        bad += [w for w in ("np.linalg", "numpy.linalg", "np.fft") if w in text]
        if bad:
            offenders[str(p.relative_to(ROOT))] = bad
    assert offenders == {}


def test_every_widget_class_is_named_view_panel_or_dialog():
    import importlib
    import inspect
    import pkgutil

    from PySide6.QtWidgets import QMainWindow, QWidget

    import gui

    bad = []
    for info in pkgutil.iter_modules(gui.__path__, "gui."):
        mod = importlib.import_module(info.name)
        for name, cls in inspect.getmembers(mod, inspect.isclass):
            if cls.__module__ != mod.__name__ or not issubclass(cls, QWidget) or issubclass(cls, QMainWindow):
                continue
            if not name.lstrip("_").endswith(("View", "Panel", "Dialog")):
                bad.append(f"{mod.__name__}.{name}")
    assert bad == []
