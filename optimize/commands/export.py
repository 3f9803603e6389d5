"""`musclegait export RUN.h5 --rollout ID --format csv|mot|sto`: one rollout to CSV/OpenSim."""
from __future__ import annotations

from pathlib import Path

FORMATS = ("csv", "mot", "sto")


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    parser.add_argument("--rollout", default="best", metavar="best|ID",
                        help="rollout id, or best (default)")
    parser.add_argument("--format", choices=FORMATS, default="csv",
                        help="csv: chosen channels; mot: joint angles (deg); sto: activations")
    parser.add_argument("--channels", nargs="+", metavar="CHANNEL",
                        help="CSV channels (default: all logged)")
    parser.add_argument("--out", metavar="FILE",
                        help="output (default RUN-rollout<ID>.<format> in the current folder)")


def run(args) -> int:
    from storage import export
    from storage.browse import resolve_rollout
    from storage.reader import Run
    run_ = Run(args.run)
    rollout = resolve_rollout(run_, args.rollout)
    out = args.out or f"{Path(args.run).stem}-rollout{rollout}.{args.format}"
    if args.format == "csv":
        out = export.write_csv(run_, rollout, out, args.channels)
    else:
        out = {"mot": export.write_mot, "sto": export.write_sto}[args.format](run_, rollout, out)
    print(f"wrote {out}")
    return 0
