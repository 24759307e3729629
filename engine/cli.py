"""The ``mien`` command line: subcommands are modules of :mod:`engine.commands` plus ``mien.commands`` entry points.

Each subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. Any
:class:`~engine.errors.MienError` (and any OS failure or lack of memory) becomes one line on stderr and exit code 2;
Ctrl+C or SIGTERM, at any moment, one line and 130 / 143.

Engine commands run inside :func:`engine.files.atomic.transaction`: a run that fails is rolled back (its new files
removed, the files it replaced restored), and no output replaces a file the run read unless ``--force`` is given
(added to every such command). A command module opts out with ``ATOMIC_OUTPUTS = False`` (a batch that should keep
each finished item, as ``batch``); plug-in commands opt in with ``ATOMIC_OUTPUTS = True``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import signal
import sys
import threading
from importlib.metadata import entry_points
from types import ModuleType


def _interrupted_early(signum, frame):  # pragma: no cover - exercised in a subprocess
    """Ctrl+C while the ``mien`` script is still importing: one line, no traceback."""
    sys.stderr.write(f"mien{' ' + sys.argv[1] if len(sys.argv) > 1 else ''}: interrupted\n")
    os._exit(128 + signal.SIGINT)


# Run as the ``mien`` script, a Ctrl+C between here and main() (the imports below) ends quietly too; imported as a
# library (tests, the GUI), nothing changes.
if os.path.basename(sys.argv[0] if sys.argv else "") == "mien" and threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, _interrupted_early)

from engine import __version__, commands  # noqa: E402
from engine.files.atomic import transaction  # noqa: E402
from engine.errors import MienError  # noqa: E402


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that cleanup runs as for Ctrl+C."""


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

    Parameters
    ----------
    argv : list of str, optional
        The command line (without the program name); the first word naming a subcommand picks the one to register
        fully. None registers all.

    Returns
    -------
    parser : argparse.ArgumentParser
        The parser; each subparser sets ``_module``.
    commands : dict of str to str
        Subcommand name to module name.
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
            if _atomic(mod, modname) and "--force" not in p._option_string_actions:
                p.add_argument("--force", action="store_true",
                               help="let an output replace a file this command reads (e.g. -o the input photo)")
        p.set_defaults(_module=modname)
    return parser, mods


def _atomic(mod: ModuleType, modname: str) -> bool:
    """Whether a command's outputs are staged in one transaction (engine commands unless they opt out)."""
    return bool(getattr(mod, "ATOMIC_OUTPUTS", modname.startswith(f"{commands.__name__}.")))


def _import(modname: str) -> ModuleType:
    return importlib.import_module(modname)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mien`` script.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; None: ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: the command's own (0 on success), 2 for an error (one line on stderr) or no command,
        130 after Ctrl+C, 143 after SIGTERM; argparse itself exits (``SystemExit``) on a usage error or ``--help``.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), "")
    with _sigterm_raises():
        try:
            return _main(argv)
        except MienError as exc:
            print(f"mien {command}: error: {exc}", file=sys.stderr)
        except OSError as exc:  # a fault outside the engine's own checks (I/O error, disk, permissions)
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"mien {command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        except MemoryError:
            print(f"mien {command}: error: out of memory", file=sys.stderr)
        except Terminated:
            print(f"mien {command}: terminated", file=sys.stderr)
            return 128 + signal.SIGTERM
        except KeyboardInterrupt:
            print(f"mien {command}: interrupted", file=sys.stderr)
            return 128 + signal.SIGINT
    return 2


def _main(argv: list[str]) -> int:
    parser, _ = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    mod = _import(args._module)
    if not _atomic(mod, args._module):
        return int(mod.run(args) or 0)
    with transaction(force=bool(getattr(args, "force", False))):  # rolled back if the command raises
        return int(mod.run(args) or 0)


@contextlib.contextmanager
def _sigterm_raises():
    """While running, SIGINT raises KeyboardInterrupt and SIGTERM :class:`Terminated` (in the main thread; elsewhere
    nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler), signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
