"""The command line starts fast: `--help` loads no command and no NumPy, a command loads only its
own module, and each still parses its own arguments."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from optimize.cli import COMMANDS, main

# What a fresh interpreter has imported after main(argv): the command modules and NumPy.
PROBE = """
import json, sys
from optimize.cli import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
print(json.dumps({{"code": code, "modules": sorted(m for m in sys.modules
                   if m.startswith("optimize.commands.") or m == "numpy")}}))
"""


def imported_by(argv: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], capture_output=True,
                         text=True, check=True).stdout
    return json.loads(out.splitlines()[-1])


def test_help_lists_every_command_and_imports_none_of_them():
    probe = imported_by(["--help"])
    assert probe == {"code": 0, "modules": []}


def test_a_commands_help_imports_that_command_only():
    probe = imported_by(["browse", "--help"])
    assert probe["code"] == 0
    assert probe["modules"] == ["optimize.commands.browse"]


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
