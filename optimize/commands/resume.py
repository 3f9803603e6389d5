"""`musclegait resume RUN.h5`: continue an optimization run from its last committed generation.

Without `--generations` it runs until the stored experiment's stop rules (after Ctrl-C or a
killed optimizer); with `--generations N` exactly N more generations (to extend a finished run).
The continuation is bit-identical to a run that was never interrupted. A file in which no
generation was committed (the optimizer killed during its first) runs its stored experiment
from the start, with its stored seed. The file is checked whole before anything is written; a
damaged one, or one of format 1 (whose checkpoints are pickles, never loaded), is one line.
"""
from __future__ import annotations

from optimize.cli_values import at_least
from optimize.commands.optimize_cmd import add_evaluator_arguments, print_summary, progress_printer


def add_arguments(p) -> None:
    p.add_argument("run_file", metavar="RUN.h5", help="run file written by musclegait optimize")
    p.add_argument("--generations", type=at_least(1), help="run N more generations")
    add_evaluator_arguments(p)


def run(args) -> int:
    # import cost: NumPy and the simulator (~0.7 s), not for --help
    from optimize.run import resume
    summary = resume(args.run_file, args.generations, backend=args.backend, workers=args.workers,
                     address=args.address, progress=progress_printer(args))
    print_summary(summary, args.json)
    return 130 if summary.stop == "interrupted" else 0
