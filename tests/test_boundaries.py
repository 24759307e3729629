"""Import contracts: the engine never imports Qt or gui; gui does no numerics of its own; imports run one way down
the pipeline, with no circles."""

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


# -- one direction of dependency ------------------------------------------------------------------------------------

#: The engine's folders in pipeline order, lowest first. A module may import modules of its own folder and of any
#: lower layer; never a layer above it, nor another folder of its own layer (``commands`` and ``benchmarks`` are
#: side by side: neither builds on the other). The base is ``engine/__init__.py`` and the modules beside it that
#: every layer shares; ``engine/cli.py`` is the top.
LAYERS = (
    ("base",),  # engine/__init__.py, constants.py, errors.py, progress.py
    ("files",),  # bytes on disk: atomic writes, bounded reads, image and model containers, photo metadata
    ("shapes",),  # landmarks: schemes, annotation formats, datasets, Procrustes, the point distribution model
    ("fitting",),  # photo → landmarks: detectors, the ASM, a photo's face read beside it or fitted
    ("expressions",),  # landmarks → target landmarks: the HOSVD model, strength, recognition, copies, regions
    ("warping",),  # target landmarks → pixels: RBF and face-aware warps, the mouth and eye layers, synthesis
    ("workflows",),  # many frames, many photos: animations, batches, tracking, one photo fitted and rendered
    ("commands", "benchmarks"),  # one module per `mien` subcommand and per `mien bench` benchmark
    ("cli",),  # the entry point
)
BASE_MODULES = {"engine", "engine.constants", "engine.errors", "engine.progress"}
#: Import circles that other branches are removing, each allowed only as exactly this set of modules. The lead
#: deletes an entry when merging the branch that fixes it; a circle that is gone fails here until its entry is.
KNOWN_CIRCLES = {
}


def module_files(root: Path, packages=("engine", "gui")) -> dict[str, Path]:
    """Every module of ``packages`` under ``root``: dotted name → file (a package is its ``__init__.py``)."""
    mods = {}
    for pkg in packages:
        for p in sorted((root / pkg).rglob("*.py")):
            parts = list(p.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = p
    return mods


def import_graph(root: Path, packages=("engine", "gui")) -> dict[str, dict[str, str]]:
    """``{module: {imported module: "file:line"}}`` over ``packages``: every ``import`` and ``from … import``
    wherever it stands (module level, inside functions, under ``if TYPE_CHECKING:``), relative ones resolved;
    ``from pkg import name`` is an import of ``pkg.name`` when that is a module, else of ``pkg``.

    TYPE_CHECKING-only imports count: an annotation that names a type depends on the module that defines it (a
    reader has to open it, a move has to update it); guarding the import only saves its load time at run time.
    """
    mods = module_files(root, packages)
    graph: dict[str, dict[str, str]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        where = path.relative_to(root).as_posix()
        found: dict[str, str] = {}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here[:len(here) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                while t and t not in mods and "." in t:  # `import engine.x.y` of a name: its module
                    t = t.rsplit(".", 1)[0]
                if t in mods and t != name:
                    found.setdefault(t, f"{where}:{node.lineno}")
        graph[name] = found
    return graph


def circles(graph: dict[str, dict[str, str]]) -> list[list[str]]:
    """The import circles of ``graph``: per strongly connected component of two or more modules, its shortest
    cycle through its first module (``[a, b, …, a]``), in sorted order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for start in sorted(graph):  # Tarjan, iteratively (no recursion limit)
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start), on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w), on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    components.append(comp)
    found = []
    for comp in components:
        first = min(comp)
        paths = {first: [first]}
        queue = [first]
        while queue:  # breadth first inside the component, back to `first`
            v = queue.pop(0)
            if first in graph[v]:
                found.append(paths[v] + [first])
                break
            for w in sorted(graph[v]):
                if w in comp and w not in paths:
                    paths[w] = paths[v] + [w]
                    queue.append(w)
    return sorted(found)


def layer_of(module: str) -> str | None:
    """The layer name of an engine module (its folder; ``base`` or ``cli`` beside ``engine/__init__.py``), None if
    it has none declared in :data:`LAYERS`."""
    if module in BASE_MODULES:
        return "base"
    parts = module.split(".")
    name = parts[1] if len(parts) > 1 else ""
    return name if any(name in layer for layer in LAYERS) and name != "base" else None


def layering_violations(graph: dict[str, dict[str, str]]) -> list[str]:
    """Every import of an engine module that goes up :data:`LAYERS` or sideways into another folder of its own
    layer, and every engine module in no declared layer, one line each."""
    rank = {name: k for k, layer in enumerate(LAYERS) for name in layer}
    bad = []
    for mod, imports in sorted(graph.items()):
        if not mod.startswith("engine"):
            continue
        mine = layer_of(mod)
        if mine is None:
            bad.append(f"{mod}: in no layer of LAYERS (declare where its folder sits in the pipeline)")
            continue
        for other, where in sorted(imports.items()):
            theirs = layer_of(other)
            if not other.startswith("engine") or theirs is None or theirs == mine:
                continue
            if rank[theirs] > rank[mine]:
                bad.append(f"{where}: {mod} ({mine}) imports {other} ({theirs}), a layer above it")
            elif rank[theirs] == rank[mine]:
                bad.append(f"{where}: {mod} ({mine}) imports {other} ({theirs}), a folder beside it")
    return bad


def _describe(graph, cycle: list[str]) -> str:
    return " → ".join(cycle) + "  (" + "; ".join(f"{graph[a][b]} imports {b}" for a, b in zip(cycle, cycle[1:])) + ")"


def test_no_import_circles():
    graph = import_graph(ROOT)
    found = circles(graph)
    new = [_describe(graph, c) for c in found if frozenset(c) not in KNOWN_CIRCLES]
    assert not new, "import circle(s):\n" + "\n".join(new)
    gone = [f"{sorted(k)} ({v})" for k, v in KNOWN_CIRCLES.items() if k not in {frozenset(c) for c in found}]
    assert not gone, "known circles no longer there; delete their KNOWN_CIRCLES entries: " + ", ".join(gone)


def test_engine_imports_run_down_the_pipeline():
    bad = layering_violations(import_graph(ROOT))
    assert not bad, "imports against the pipeline:\n" + "\n".join(bad)


def test_the_import_checks_find_circles_and_upward_imports(tmp_path):
    files = {
        "engine/__init__.py": "",
        "engine/errors.py": "",
        "engine/files/__init__.py": "",
        "engine/files/a.py": "def f():\n    from engine.shapes.b import g  # upward, in a function\n",
        "engine/shapes/__init__.py": "",
        "engine/shapes/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from engine.files import a\n",
        "engine/shapes/c.py": "from . import d\n",
        "engine/shapes/d.py": "from .c import x\nimport engine.errors\n",
        "engine/commands/__init__.py": "",
        "engine/commands/e.py": "import engine.benchmarks.f\n",
        "engine/benchmarks/__init__.py": "",
        "engine/benchmarks/f.py": "from engine.shapes import b\n",
        "engine/extra/__init__.py": "",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    graph = import_graph(tmp_path, ("engine",))
    assert circles(graph) == [["engine.files.a", "engine.shapes.b", "engine.files.a"],
                              ["engine.shapes.c", "engine.shapes.d", "engine.shapes.c"]]
    assert _describe(graph, circles(graph)[0]) == (
        "engine.files.a → engine.shapes.b → engine.files.a  (engine/files/a.py:2 imports engine.shapes.b; "
        "engine/shapes/b.py:3 imports engine.files.a)")
    assert layering_violations(graph) == [
        "engine/commands/e.py:1: engine.commands.e (commands) imports engine.benchmarks.f (benchmarks), a folder "
        "beside it",
        "engine.extra: in no layer of LAYERS (declare where its folder sits in the pipeline)",
        "engine/files/a.py:2: engine.files.a (files) imports engine.shapes.b (shapes), a layer above it",
    ]
