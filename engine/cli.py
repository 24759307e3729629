"""The ``mien`` command line: subcommands are modules of :mod:`engine.commands` plus ``mien.commands`` entry points.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. Any
:class:`~engine.errors.MienError` becomes one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from importlib.metadata import entry_points
from types import ModuleType

from engine import __version__, commands
from engine.errors import MienError


def _command_modules() -> dict[str, str]:
    """Subcommand name → module name, engine commands first, then plugins (e.g. ``gui``)."""
    found = {m.name.replace("_", "-"): f"{commands.__name__}.{m.name}"
             for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")}
    for ep in entry_points(group="mien.commands"):
        found.setdefault(ep.name, ep.value)
    return dict(sorted(found.items()))


def build_parser(argv: list[str] | None = None) -> tuple[argparse.ArgumentParser, dict[str, str]]:
    """The argument parser: every subcommand listed, only the one named in ``argv`` given its options.

    Registering a command's options may be costly (``gui`` imports Qt for its views' options), so the other
    commands are listed with their one-line help alone; ``argv=None`` registers every command fully.
    """
    parser = argparse.ArgumentParser(prog="mien", description="Facial expression synthesis on real photos.")
    parser.add_argument("--version", action="version", version=f"mien {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    mods = _command_modules()
    chosen = next((a for a in argv if a in mods), None) if argv is not None else None
    for name, modname in mods.items():
        mod = _import(modname)
        p = sub.add_parser(name, help=getattr(mod, "HELP", ""), description=getattr(mod, "HELP", ""))
        if argv is None or name == chosen:
            mod.add_arguments(p)
        p.set_defaults(_module=modname)
    return parser, mods


def _import(modname: str) -> ModuleType:
    return importlib.import_module(modname)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mien`` script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser, _ = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    try:
        return int(_import(args._module).run(args) or 0)
    except MienError as exc:
        print(f"mien {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mien {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
