"""Public engine functions document their arguments and results numpydoc-style (``Parameters`` / ``Returns``).

``DOCUMENTED`` is every module of the engine, found on disk.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ENGINE = Path(__file__).resolve().parents[1] / "engine"

#: Every engine module (paths under engine/ without .py): a new one is held to the rule from its first commit.
DOCUMENTED = sorted(p.relative_to(ENGINE).with_suffix("").as_posix() for p in ENGINE.rglob("*.py"))

_SKIP_DECORATORS = re.compile(r"^(property|(functools\.)?cached_property|\w+\.(setter|getter|deleter))$")


def _section(doc: str, name: str) -> bool:
    """Whether ``doc`` has a numpydoc section ``name`` (its heading underlined with dashes)."""
    return re.search(rf"^\s*{name}\s*\n\s*-{{{len(name)}}}\s*$", doc, re.MULTILINE) is not None


def _sections(doc: str) -> list[tuple[str, list[str]]]:
    """The numpydoc sections of ``doc`` in order: (heading, the lines under its dashes)."""
    lines = doc.split("\n")
    heads = [i for i in range(len(lines) - 1)
             if lines[i].strip() and re.fullmatch(r"-{3,}", lines[i + 1].strip()) and
             len(lines[i + 1].strip()) == len(lines[i].strip())]
    return [(lines[i].strip(), lines[i + 2:(heads[k + 1] if k + 1 < len(heads) else len(lines))])
            for k, i in enumerate(heads)]


def _documented_names(body: list[str]) -> list[str]:
    """Parameter names of a Parameters section: its least-indented lines, ``name : type`` or ``a, b : type``."""
    entries = [ln for ln in body if ln.strip()]
    if not entries:
        return []
    base = min(len(ln) - len(ln.lstrip()) for ln in entries)
    heads = [ln.strip().split(" : ")[0] for ln in entries if len(ln) - len(ln.lstrip()) == base]
    return [name.strip().lstrip("*") for head in heads for name in head.split(",")]


def _undescribed(body: list[str]) -> list[str]:
    """Entries of a section (its least-indented lines) not followed by an indented description."""
    entries = [ln for ln in body if ln.strip()]
    if not entries:
        return ["(empty section)"]
    base = min(len(ln) - len(ln.lstrip()) for ln in entries)
    return [ln.strip() for ln, nxt in zip(entries, entries[1:] + [""])
            if len(ln) - len(ln.lstrip()) == base and (not nxt or len(nxt) - len(nxt.lstrip()) <= base)]


_ORDER = ("Parameters", "Returns", "Yields", "Raises", "Warns", "See Also", "Notes", "Examples")


def undocumented(source: str) -> list[str]:
    """Public functions and methods of ``source`` that take arguments but lack a Parameters or Returns section.

    Parameters
    ----------
    source : str
        Python source of a module.

    Returns
    -------
    list of str
        One line per problem: a missing Parameters or Returns section, sections out of numpydoc order, an entry
        without a description, or a Parameters section that names an argument the function lacks or leaves one
        out. Private names (leading
        ``_``, dunders included), methods of private classes, properties and argument-less functions are exempt;
        a function annotated ``-> None`` needs no Returns, a generator may say Yields instead.
    """
    problems: list[str] = []

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                visit(node.body, f"{prefix}{node.name}.")
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
                decorators = [ast.unparse(d) for d in node.decorator_list]
                if any(_SKIP_DECORATORS.match(d) for d in decorators):
                    continue
                a = node.args
                args = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
                args += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
                if prefix and args[:1] in (["self"], ["cls"]) and "staticmethod" not in decorators:
                    args = args[1:]
                if not args:
                    continue
                doc = ast.get_docstring(node) or ""
                name = prefix + node.name
                if not _section(doc, "Parameters"):
                    problems.append(f"{name}: missing Parameters")
                sections = _sections(doc)
                known = [h for h, _ in sections if h in _ORDER]
                if known != sorted(known, key=_ORDER.index):
                    problems.append(f"{name}: sections out of numpydoc order ({', '.join(known)})")
                for heading, body in sections:
                    if heading in ("Parameters", "Returns", "Yields", "Raises"):
                        bare = _undescribed(body)
                        if bare:
                            problems.append(f"{name}: {heading} entry without a description: {bare[0]}")
                    if heading == "Parameters":
                        names = _documented_names(body)
                        extra = [n for n in names if n not in args]
                        missing = [n for n in args if n not in names]
                        if extra:
                            problems.append(f"{name}: documents no such argument {', '.join(extra)}")
                        if missing:
                            problems.append(f"{name}: leaves out argument {', '.join(missing)}")
                returns_none = node.returns is not None and ast.unparse(node.returns) == "None"
                if not returns_none and not (_section(doc, "Returns") or _section(doc, "Yields")):
                    problems.append(f"{name}: missing Returns")

    visit(ast.parse(source).body, "")
    return problems


@pytest.mark.parametrize("module", DOCUMENTED)
def test_public_functions_have_parameters_and_returns(module):
    problems = undocumented((ENGINE / f"{module}.py").read_text(encoding="utf-8"))
    assert not problems, f"engine/{module}.py:\n  " + "\n  ".join(problems)


def test_the_check_catches_what_it_should_and_spares_what_it_should():
    source = '''
from dataclasses import dataclass

def bare(x):
    """One line only."""

def no_returns(x):
    """Summary.

    Parameters
    ----------
    x : int
        A number.
    """
    return x

def done(x):
    """Summary.

    Parameters
    ----------
    x : int
        A number.

    Returns
    -------
    int
        ``x``.
    """
    return x

def procedure(x) -> None:
    """Summary.

    Parameters
    ----------
    x : int
        A number.
    """

def stale(x, y):
    """Summary.

    Returns
    -------
    int
        ``x``.

    Parameters
    ----------
    x, z : int
        Numbers.
    """
    return x

def terse(x):
    """Summary.

    Parameters
    ----------
    x : int

    Returns
    -------
    int
        ``x``.
    """
    return x

def no_args():
    """Nothing to document."""

def _private(x):
    pass

class Model:
    def method(self, y):
        """Summary."""

    @classmethod
    def load(cls):
        """No arguments but cls."""

    @property
    def size(self):
        """A property."""

    def __call__(self, z):
        pass

class _Hidden:
    def method(self, y):
        pass
'''
    assert sorted(undocumented(source)) == [
        "Model.method: missing Parameters", "Model.method: missing Returns",
        "bare: missing Parameters", "bare: missing Returns", "no_returns: missing Returns",
        "stale: documents no such argument z", "stale: leaves out argument y",
        "stale: sections out of numpydoc order (Returns, Parameters)",
        "terse: Parameters entry without a description: x : int",
    ]


def test_every_listed_module_exists():
    missing = [m for m in DOCUMENTED if not (ENGINE / f"{m}.py").is_file()]
    assert not missing


def test_the_rule_covers_the_whole_engine():
    """The module list is found on disk: an empty or partial scan would pass every check above vacuously."""
    on_disk = {p for p in ENGINE.rglob("*.py")}
    assert len(DOCUMENTED) == len(on_disk) > 60 and "cli" in DOCUMENTED and "commands/synth" in DOCUMENTED
