"""``mien bench NAME``: run a benchmark and print its medians (``--json`` for machine-readable output).

Benchmarks are modules registered under the ``mien.benchmarks`` entry-point group (so the GUI can contribute one
without the engine importing it). Each defines ``HELP``, ``add_arguments(parser)`` and ``run(args) -> dict``.
"""

from __future__ import annotations

import argparse
import importlib
import json
from importlib.metadata import entry_points

HELP = "run a benchmark (warp, preview, …) and print median timings"


def _benchmarks() -> dict[str, str]:
    return {ep.name: ep.value for ep in sorted(entry_points(group="mien.benchmarks"), key=lambda e: e.name)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register one sub-parser per benchmark.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The ``bench`` subcommand's parser; each ``mien.benchmarks`` entry point gets a sub-parser with ``--json``
        and its own options.
    """
    sub = parser.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for name, modname in _benchmarks().items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        p.add_argument("--json", action="store_true", help="print the results as one JSON object")
        mod.add_arguments(p)
        p.set_defaults(_bench_module=modname)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark and print its results.

    Parameters
    ----------
    args : argparse.Namespace
        The options of :func:`add_arguments`; ``_bench_module`` names the benchmark's module.

    Returns
    -------
    int
        Exit code 0; the results on stdout, one ``name  value`` line each (floats to 3 decimals) or, with
        ``--json``, one JSON object.
    """
    results = importlib.import_module(args._bench_module).run(args)
    if args.json:
        print(json.dumps(results, sort_keys=True))
    else:
        width = max(map(len, results)) if results else 0
        for k, v in results.items():
            print(f"{k:<{width}}  {v:.3f}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    return 0
