"""Expression ids as a model knows them: the canonical order, the base of an intensity, a model's list checked."""

from __future__ import annotations

from collections.abc import Sequence

from engine.constants import EXPRESSIONS, NEUTRAL
from engine.errors import DatasetError

EXPR_INDEX = {e: k for k, e in enumerate(EXPRESSIONS)}
N0 = 0  # neutral's place in every model's expression list (canonical order, neutral first)


def check_expressions(expressions: Sequence[str] | None) -> tuple[str, ...]:
    """A model's expression list in canonical order: neutral plus at least one other, each known, none twice.

    Parameters
    ----------
    expressions : sequence of str or None
        Expression ids; None means all 13.

    Returns
    -------
    tuple of str
        The ids in canonical order (neutral first).

    Raises
    ------
    DatasetError
        An unknown or repeated id, no neutral, or neutral alone.
    """
    if expressions is None:
        return EXPRESSIONS
    out = tuple(str(e) for e in expressions)
    unknown = [e for e in out if e not in EXPR_INDEX]
    if unknown:
        raise DatasetError(f"unknown expression id(s) {', '.join(map(repr, unknown))}; expected some of: "
                           f"{', '.join(EXPRESSIONS)}")
    if len(set(out)) != len(out):
        raise DatasetError(f"an expression is listed twice: {', '.join(out)}")
    if NEUTRAL not in out or len(out) < 2:
        raise DatasetError(f"an expression model needs neutral and at least one other expression, got {', '.join(out)}")
    return tuple(sorted(out, key=EXPR_INDEX.__getitem__))


def base_of(expression: str) -> str:
    """The base expression of an expression id (``happy-extreme`` → ``happy``; ``neutral`` → ``neutral``).

    Parameters
    ----------
    expression : str
        Expression id.

    Returns
    -------
    str
        The part before the first ``-``.
    """
    return expression.split("-")[0]
