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


#: What gui/ may call of numpy: array plumbing (make, convert, stack, test, select) and display helpers (ranges of
#: slider ticks and grid lines, clamping to a view, ranking points for colours, hit-testing a click). Anything else
#: (sqrt, mean, einsum, linalg, fft, random …) is numerics and belongs in the engine.
GUI_NUMPY = {
    "ndarray", "dtype", "float32", "float64", "uint8", "uint16", "int32", "int64", "bool_", "nan", "inf",
    "array", "asarray", "ascontiguousarray", "copy", "zeros", "zeros_like", "ones", "empty", "full", "full_like",
    "arange", "linspace", "concatenate", "stack", "vstack", "hstack", "column_stack",
    "isfinite", "isnan", "isinf", "array_equal", "allclose", "flatnonzero", "nonzero", "where",
    "clip", "minimum", "maximum", "abs", "argsort", "argmin", "argmax", "nanargmax",
}
#: OpenCV in gui/ only as a file codec (the synthesis view's GIF/MP4 export).
GUI_CV2 = {"Animation", "imwriteanimation", "VideoWriter", "VideoWriter_fourcc"}
#: Where a file needs more, and why.
GUI_EXCEPTIONS = {
    "gui/bench_preview.py": {"cv2.resize", "cv2.INTER_CUBIC", "np.random"},  # a benchmark making its 1/4 MP input
}


def gui_numerics(path: Path) -> list[str]:
    """Numerics in a gui source file: scipy/sklearn imports, ``@``, numpy beyond GUI_NUMPY, cv2 beyond GUI_CV2."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = [f"import {m}" for m in sorted(imported_names(path) & {"scipy", "sklearn"})]
    aliases = {"np": "np", "numpy": "np", "cv2": "cv2"}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in ("numpy", "cv2"):
            found += [f"from {node.module} import {a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if a.name.startswith("numpy.")]
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"@ (line {node.lineno})")
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            mod = aliases[node.value.id]
            if node.attr not in (GUI_NUMPY if mod == "np" else GUI_CV2):
                found.append(f"{mod}.{node.attr}")
    allowed = GUI_EXCEPTIONS.get(path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else "", set())
    return sorted({f for f in found if f not in allowed})


def test_gui_holds_no_numerics(tmp_path):
    offenders = {str(p.relative_to(ROOT)): bad for p in (ROOT / "gui").rglob("*.py") if (bad := gui_numerics(p))}
    assert offenders == {}
    # The check finds each kind of numerics (it would pass vacuously if it matched nothing).
    probe = tmp_path / "probe.py"
    probe.write_text("import numpy as np\nimport numpy.linalg\nfrom scipy import ndimage\nimport cv2\n"
                     "a = np.sqrt(2) + np.linalg.norm(x) + (A @ B).sum()\nnp.fft.fft(a)\ncv2.remap(a)\nnp.asarray(a)\n")
    assert gui_numerics(probe) == ["@ (line 5)", "cv2.remap", "import numpy.linalg", "import scipy", "np.fft",
                                   "np.linalg", "np.sqrt"]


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
