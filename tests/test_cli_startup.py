"""The command line starts fast: `--help` loads no command and no NumPy, a command's `--help` only
its own module (no NumPy either), and each still parses its own arguments."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from optimize.cli import COMMANDS, main

# What a fresh interpreter has imported after main(argv): the command modules and the heavy
# packages (NumPy and what imports it: 0.1-0.4 s of a start).
PROBE = """
import json, sys
from optimize.cli import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
print(json.dumps({{"code": code, "modules": sorted(m for m in sys.modules
                   if m.startswith("optimize.commands.") or m in HEAVY)}}))
"""
HEAVY = ("numpy", "numba", "h5py", "simkit", "storage")     # what no --help needs


def imported_by(argv: list[str]) -> dict:
    code = f"HEAVY = {HEAVY!r}\n" + PROBE.format(argv=argv)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                         text=True, check=True).stdout
    return json.loads(out.splitlines()[-1])


def test_help_lists_every_command_and_imports_none_of_them():
    probe = imported_by(["--help"])
    assert probe == {"code": 0, "modules": []}


@pytest.mark.parametrize("name", COMMANDS)
def test_a_commands_help_imports_that_command_only_and_no_numpy(name):
    probe = imported_by([name, "--help"])
    assert probe["code"] == 0
    own = f"optimize.commands.{COMMANDS[name][0]}"
    # resume shares optimize's evaluator options
    assert set(probe["modules"]) - {own} <= ({"optimize.commands.optimize_cmd"} if name == "resume" else set())


def test_help_names_every_command(capsys):
    assert main(["--help"]) == 0
    listed = capsys.readouterr().out
    for name, (_, help_) in COMMANDS.items():
        assert name in listed
        assert help_.split()[0] in listed


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_builds_its_own_arguments(name, capsys):
    assert main([name, "--help"]) == 0
    assert capsys.readouterr().out.startswith(f"usage: musclegait {name} ")


def test_an_unknown_command_or_argument_is_one_line(capsys):
    assert main(["nosuchcommand"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'nosuchcommand'" in err
    assert main(["simulate", "fWalk", "--nosuchoption"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unrecognized arguments: --nosuchoption" in err
