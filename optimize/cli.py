"""`musclegait` subcommands: thin wrappers over library functions.

Each subcommand lives in `optimize/commands/<module>.py` with `add_arguments(parser)` and
`run(args) -> int`; only the command that runs is imported, and heavy imports (cma, ray, pyvista,
the simulator) happen inside its `run`, so `--help` is fast.
"""
from __future__ import annotations

import argparse
import gc
import importlib
import os
import sys

from gaits.errors import MusclegaitError

# One BLAS thread per process: worker processes are one per core, and a multi-threaded BLAS
# spinning on a busy core costs more than the NumPy engine's small products gain from it
# (measured: 3x the CPU time of the muscle stage at B = 256 on 2 loaded cores). `main` sets them
# (the command line's process and the workers it starts inherit them), not the import.
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Before numpy loads (its BLAS reads these once): one thread, unless the user set one."""
    for var in BLAS_THREADS:
        os.environ.setdefault(var, "1")

# subcommand -> (module under optimize.commands, one-line help)
COMMANDS = {
    "simulate": ("simulate", "simulate one rollout of a gait and print its outcome"),
    "optimize": ("optimize_cmd", "run an optimization experiment (CMA-ES or random search)"),
    "resume": ("resume", "continue an optimization run from its checkpoint"),
    "browse": ("browse", "summary and rollout table of a run file"),
    "show": ("show", "details of one rollout"),
    "evaluate": ("evaluate", "survival rate and mean outcome of a gait or rollout on a scenario set"),
    "plot": ("plot", "plots of a run or a rollout (PNG/SVG)"),
    "export": ("export", "export a rollout to CSV or OpenSim .mot/.sto"),
    "compare": ("compare", "a rollout's gait cycles against recorded human walking (OpenSim .mot)"),
    "export-osim": ("export_osim", "write a biped and its muscles as an OpenSim model (.osim)"),
    "import-osim": ("import_osim", "a biped and its muscles from a scaled OpenSim model (.osim)"),
    "replay": ("replay", "3D replay of a rollout with PyVista"),
    "serve": ("serve", "web result browser: rollouts, plots, 3D replay, live (read-only)"),
    "import-simbicon": ("import_simbicon", "convert SimBiCon .rbs/.sbc/.rs files to our TOML"),
    "bench": ("bench", "simulator speed, side by side with MuJoCo"),
}


class OneLineErrors(argparse.ArgumentParser):
    """argparse's usage errors as one line, like every other error of the command line."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser, with the arguments of `command` only: the other commands are
    listed by name and help, their modules not imported (importing all of them to build every
    parser cost 0.3 s of each start)."""
    parser = OneLineErrors(prog="musclegait", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == command:
            mod = importlib.import_module(f"optimize.commands.{module}")
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def command_named(argv: list[str]) -> str | None:
    """The command `argv` runs: its first word that is not an option (the top level has none
    but --help)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    """Run the command of `argv` (None: this process's command line, which then ends)."""
    code = run_command(sys.argv[1:] if argv is None else argv)
    if argv is None:
        # frozen, the objects NumPy, Numba and the kernels made are not walked by the
        # interpreter's last collections (0.2 s of a compiled command's exit, measured); the
        # memory goes back with the process (and h5py and Ray close what they opened at exit)
        gc.freeze()
    return code


def run_command(argv: list[str]) -> int:
    one_blas_thread()
    try:
        args = build_parser(command_named(argv)).parse_args(argv)
    except SystemExit as exc:                    # --help, or a usage error (printed, one line)
        return exc.code
    try:
        return int(args._run(args) or 0)
    except MusclegaitError as exc:
        print(f"musclegait {args.command}: error: {exc}", file=sys.stderr)
        if getattr(exc, "hard_exit", False):     # HDF5 failed a write half-way (disk full):
            sys.stdout.flush()                   # the run file is as a killed writer leaves
            sys.stderr.flush()                   # it; finalizing HDF5 now could crash
            os._exit(2)
        return 2
    except BrokenPipeError:                      # e.g. `musclegait show ... | head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"musclegait {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
