"""`musclegait optimize [EXPERIMENT.toml]`: run an optimization experiment into a run file.

Progress goes to stderr, one line per generation; the outcome to stdout (text, or `--json`).
Without a file it runs the embedded quickstart experiment. `--seed` and `--generations` become
overrides stored with the experiment (they change the results); the evaluator options do not
(every backend gives the same results).
"""
from __future__ import annotations

import functools
import sys

from optimize.backends import BACKENDS
from optimize.cli_values import add_engine_argument, at_least, dumps
from optimize.progress import clock


def add_evaluator_arguments(p) -> None:
    p.add_argument("--backend", choices=BACKENDS, help="where rollouts run (default: the experiment's)")
    p.add_argument("--workers", type=at_least(0), help="worker processes / Ray CPUs (0 = every core)")
    p.add_argument("--address", help="Ray cluster to join: auto or HOST:PORT")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--quiet", action="store_true", help="no progress lines")
    out.add_argument("--json", action="store_true", help="print the outcome as JSON")


def add_arguments(p) -> None:
    p.add_argument("experiment", nargs="?", help="experiment TOML file (default: the quickstart experiment)")
    p.add_argument("--generations", type=at_least(1), help="stop after N generations")
    p.add_argument("--seed", type=int, help="random seed of the driver")
    p.add_argument("--out", help="run file to create (default: runs/<name>-<UTC time>.h5)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an experiment value, e.g. driver.popsize=8 (TOML value)")
    add_engine_argument(p, "the experiment's engine, else compiled")
    add_evaluator_arguments(p)


def _number(value: float | None) -> str:
    """A fitness in the line's column: "-" while no rollout finished."""
    return f"{'-' if value is None else f'{value:.6g}':<11}"


def progress_line(r) -> str:
    """One generation as a line: gen, evals, the best finished candidate so far, the median of
    the generation's finished rollouts (never a failed one's penalty), failed rollouts of all
    by reason, the survival rate across scenarios (with scenarios), rollouts/s, ETA."""
    total = f"/{r.generations}" if r.generations else ""
    failed = sum(r.failures.values())
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(r.failures.items()))
    survived = ""
    if r.survived is not None:
        ok, n = r.survived
        survived = f"  survived {ok}/{n} scenario rollouts ({ok / n:.0%})"
    line = (f"gen {r.generation + 1:>4}{total}  evals {r.evaluations:>6}  best {_number(r.best)} "
            f"median {_number(r.median)} failed {failed}/{r.rollouts}"
            f"{f' ({reasons})' if reasons else ''}{survived}  {r.rollouts_per_s:.1f} rollouts/s")
    return line + (f"  ETA {clock(r.eta_s)}" if r.eta_s is not None else "")


def print_progress(report, quiet: bool = False) -> None:
    """The progress line (unless quiet), after one line per worker lost in the generation
    (always: it explains a slower generation and the count `browse` shows)."""
    for lost in report.lost:
        print(f"gen {report.generation + 1}: {lost.line()}", file=sys.stderr, flush=True)
    if not quiet:
        print(progress_line(report), file=sys.stderr, flush=True)


def progress_printer(args):
    """The progress callback for the evaluator options parsed by add_evaluator_arguments."""
    return functools.partial(print_progress, quiet=args.quiet)


def print_summary(summary, as_json: bool) -> None:
    if as_json:
        print(dumps(vars(summary), indent=2))
        return
    if summary.new_generations == 0 and summary.stop != "interrupted":
        print(f"{summary.path}: already stopped ({summary.stop}) after {summary.generations} "
              "generations; `musclegait resume RUN.h5 --generations N` runs N more")
        return
    head = "interrupted" if summary.stop == "interrupted" else f"stopped: {summary.stop}"
    evals = (f"candidates {summary.evaluations} x {summary.scenarios} scenarios" if summary.scenarios
             else f"rollouts {summary.evaluations}")
    print(f"{summary.path}: {head}; generations {summary.generations}, {evals}, "
          f"best fitness {summary.best_fitness:.6g} ({clock(summary.wall_s)})")
    if summary.failures:
        print("failures: " + ", ".join(f"{k} {v}" for k, v in sorted(summary.failures.items())))
    if summary.rerun_rollouts:
        print(f"re-run after a worker died: {summary.rerun_rollouts} rollouts")
    if summary.stop == "interrupted":
        print(f"continue with: musclegait resume {summary.path}")
    elif summary.generations:
        print(f"best rollout: musclegait show {summary.path} --rollout best")


def run(args) -> int:
    # import cost: NumPy and the simulator (~0.7 s), not for --help
    from optimize.experiment import load_experiment
    from optimize.run import optimize
    overrides = list(args.set)
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.generations is not None:
        overrides.append(f"driver.stop.generations={args.generations}")
    if args.engine is not None:                     # stored with the experiment, as --seed
        overrides.append(f'engine="{args.engine}"')
    experiment = load_experiment(args.experiment, overrides)
    summary = optimize(experiment, args.out, backend=args.backend, workers=args.workers,
                       address=args.address, progress=progress_printer(args))
    print_summary(summary, args.json)
    return 130 if summary.stop == "interrupted" else 0

