"""The ``mien`` entry point: discovery of subcommands, lazy option registration, one-line errors."""

import subprocess
import sys

from engine.cli import build_parser, main


def test_every_subcommand_is_listed():
    _, mods = build_parser([])
    for name in ("synth", "fit", "train-asm", "eval-asm", "train-expressions", "eval-expressions", "bench", "gui"):
        assert name in mods


def test_engine_commands_do_not_load_qt():
    code = ("import sys; from engine.cli import main\n"
            "try:\n    main(['synth', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(any(m.startswith('PySide6') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    assert out.strip().endswith("False")


def test_no_command_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out
