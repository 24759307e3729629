"""Public engine functions document their arguments and results numpydoc-style (``Parameters`` / ``Returns``).

``DOCUMENTED`` is the list of modules held to it; add a module once its functions are done.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ENGINE = Path(__file__).resolve().parents[1] / "engine"

DOCUMENTED = [
    "procrustes",
    "pdm",
    "model_io",
    "errors",
    "progress",
    "hosvd",
    "strength",
    "validation",
    "atomic",
    "fileio",
    "imageio",
    "scheme",
    "shapes_io",
    "annotations",
    "coco",
    "imglab",
    "metadata",
    "cli",
    "fit_compare",
    "suggestions",
    "dataset",
    "expression",
    "expression_eval",
    "recognition",
    "recognition_eval",
]

_SKIP_DECORATORS = re.compile(r"^(property|(functools\.)?cached_property|\w+\.(setter|getter|deleter))$")


def _section(doc: str, name: str) -> bool:
    """Whether ``doc`` has a numpydoc section ``name`` (its heading underlined with dashes)."""
    return re.search(rf"^\s*{name}\s*\n\s*-{{{len(name)}}}\s*$", doc, re.MULTILINE) is not None


def undocumented(source: str) -> list[str]:
    """Public functions and methods of ``source`` that take arguments but lack a Parameters or Returns section.

    Parameters
    ----------
    source : str
        Python source of a module.

    Returns
    -------
    list of str
        ``"qualname: missing Section"`` per offender. Private names (leading ``_``, dunders included), methods of
        private classes, properties and argument-less functions are exempt; a function annotated ``-> None``
        needs no Returns, a generator may say Yields instead.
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
    ]


def test_every_listed_module_exists():
    missing = [m for m in DOCUMENTED if not (ENGINE / f"{m}.py").is_file()]
    assert not missing
