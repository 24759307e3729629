"""Subcommands of the ``mien`` CLI, one module each (see :mod:`engine.cli`)."""
