"""`musclegait evaluate GAIT|RUN.h5 --rollout best --scenarios FILE.toml`: a candidate's survival
rate and mean outcome on a scenario set it was not optimized on (`optimize.evaluate`)."""
from __future__ import annotations

from optimize.backends import BACKENDS
from optimize.cli_values import add_engine_argument, add_rollout_argument, at_least, dumps
from optimize.progress import wanted


def add_arguments(p) -> None:
    p.add_argument("source", metavar="GAIT|RUN.h5",
                   help="a gait (built-in name or TOML file: its own parameters) or a run file")
    p.add_argument("--scenarios", required=True, metavar="FILE.toml",
                   help="[[scenarios]] / [scenarios.random], optional duration, seed, aggregate, [failures]")
    add_rollout_argument(p, "with a run file: the rollout whose candidate is judged (default best)")
    p.add_argument("--actuation", metavar="torque|SET",
                   help="with a gait: torque or a muscle set (default: the one the gait file names)")
    p.add_argument("--backend", choices=BACKENDS, default="process", help="where rollouts run")
    p.add_argument("--workers", type=at_least(0), default=0, help="worker processes (0 = every core)")
    p.add_argument("--address", help="Ray cluster to join: auto or HOST:PORT")
    add_engine_argument(p)
    p.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    # import cost: NumPy and the simulator (~0.7 s), not for --help
    from optimize.evaluate import evaluate, format_report
    report = evaluate(args.source, args.scenarios, args.rollout, actuation=args.actuation,
                      backend=args.backend, workers=args.workers, address=args.address,
                      engine=args.engine, progress=wanted(args.json))
    print(dumps(report, indent=2) if args.json else format_report(report))
    return 0
