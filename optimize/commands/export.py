"""`musclegait export RUN.h5 --rollout ID --format csv|mot|sto|gait [--model GAIT|BIPED.toml]`: one
rollout to CSV, or to OpenSim (.mot in the coordinates of `export-osim`, .sto activations), or
its candidate as a gait TOML (`optimize.candidate`)."""
from __future__ import annotations

from pathlib import Path

from gaits.errors import MusclegaitError
from optimize.cli_values import add_rollout_argument

FORMATS = ("csv", "mot", "sto", "gait")


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    add_rollout_argument(parser)
    parser.add_argument("--format", choices=FORMATS, default="csv",
                        help="csv: chosen channels; mot: OpenSim coordinates (deg, m); "
                             "sto: activations; gait: the rollout's parameters as a gait TOML "
                             "(and its muscle set, if muscle properties were optimized)")
    parser.add_argument("--channels", nargs="+", metavar="CHANNEL",
                        help="CSV channels (default: all logged)")
    parser.add_argument("--model", metavar="GAIT|BIPED.toml",
                        help="mot: the biped whose coordinates to write (default: the run's)")
    parser.add_argument("--out", metavar="FILE",
                        help="output (default RUN-rollout<ID>.<format> in the current folder)")


def run(args) -> int:
    # import cost: h5py, NumPy and the simulator (~0.8 s); the gait reader (~0.1 s); not for --help
    from gaits.library import biped_of
    from storage.interop import export
    from storage.browse import resolve_rollout
    from storage.reader import Run
    run_ = Run(args.run)
    rollout = resolve_rollout(run_, args.rollout)
    suffix = "toml" if args.format == "gait" else args.format
    out = args.out or f"{Path(args.run).stem}-rollout{rollout}.{suffix}"
    if args.model and args.format != "mot":
        raise MusclegaitError("--model applies to --format mot")
    if args.format == "csv":
        out = export.write_csv(run_, rollout, out, args.channels)
    elif args.format == "mot":
        out = export.write_mot(run_, rollout, out, biped_of(args.model) if args.model else None)
    elif args.format == "gait":
        # import cost: h5py, NumPy and the simulator (~0.8 s), not for --help
        from optimize.candidate import write_candidate
        out = ", ".join(str(p) for p in write_candidate(args.run, rollout, out))
    else:
        out = export.write_sto(run_, rollout, out)
    print(f"wrote {out}")
    return 0
