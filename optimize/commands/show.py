"""`musclegait show RUN.h5 --rollout best|ID`: params, objective terms, failure, channels."""
from __future__ import annotations

from optimize.cli_values import add_rollout_argument, dumps


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    add_rollout_argument(parser)
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    # import cost: h5py and NumPy (~0.6 s), not for --help
    from storage import browse
    from storage.reader import Run
    d = browse.details(Run(args.run), args.rollout)
    print(dumps(d, indent=2) if args.json else browse.format_details(d))
    return 0
