"""`musclegait browse RUN.h5 [RUN.h5 ...]`: summary and rollout table of one or more run files
(a run with scenarios: its rollouts grouped by candidate, with the outcome of each scenario)."""
from __future__ import annotations

from optimize.cli_values import at_least, dumps

SORTS = ("fitness", "id", "generation")


def add_arguments(parser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN.h5", help="run file(s); several compare")
    parser.add_argument("--sort", choices=SORTS, default="fitness",
                        help="table order (fitness: best first)")
    parser.add_argument("--limit", type=at_least(0), default=20, metavar="N",
                        help="rows per table, 0 for all (default 20)")
    parser.add_argument("--generation", type=int, help="only rollouts of this generation")
    parser.add_argument("--failure", metavar="REASON",
                        help="only rollouts that failed for REASON ('' for those that did not)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    # import cost: h5py and NumPy (~0.6 s), not for --help
    from storage import browse
    from storage.reader import Run
    from storage.candidates import candidates, format_candidates
    runs = [Run(p) for p in args.runs]
    out = []
    for r in runs:
        item = {"summary": browse.summary(r),
                "rollouts": browse.table(r, args.sort, args.limit or None, args.generation,
                                         args.failure)}
        if "scenarios" in item["summary"]:       # grouped by candidate; --limit counts candidates
            item["candidates"] = candidates(r, args.sort, args.limit or None, args.generation,
                                            args.failure)
        out.append(item)
    if args.json:
        print(dumps({"runs": out}, indent=2))
        return 0
    for item in out:
        print(browse.format_summary(item["summary"]))
        if "candidates" in item:
            print(format_candidates(item["candidates"]) if item["candidates"] else "  (no rollouts)")
        else:
            print(browse.format_table(item["rollouts"]) if item["rollouts"] else "  (no rollouts)")
        print()
    if len(out) > 1:
        print(browse.format_comparison([item["summary"] for item in out]))
    return 0
