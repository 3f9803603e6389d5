"""`musclegait plot RUN.h5 KIND`: convergence, joints, torques, muscles, metabolics, reflexes
(a reflex controller's law terms), grf or gaitcycle (against a recorded trial, `--reference`),
to PNG/SVG."""
from __future__ import annotations

from pathlib import Path

KINDS = ("convergence", "joints", "torques", "muscles", "metabolics", "reflexes", "grf", "gaitcycle")

from optimize.cli_values import add_rollout_argument


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    parser.add_argument("kind", choices=KINDS, metavar="KIND", help=", ".join(KINDS))
    add_rollout_argument(parser, "rollout for joints/torques/muscles/metabolics/reflexes/grf/gaitcycle "
                             "(default best)")
    parser.add_argument("--out", metavar="FILE.png|.svg",
                        help="output (default RUN-KIND.png in the current folder)")
    parser.add_argument("--joints", nargs="+", metavar="JOINT", help="joints to plot (default all)")
    parser.add_argument("--muscles", nargs="+", metavar="MUSCLE",
                        help="muscles to plot (default all)")
    parser.add_argument("--compare", nargs="+", default=[], metavar="RUN.h5",
                        help="more runs drawn in the convergence plot")
    parser.add_argument("--reference", metavar="IK.mot",
                        help="gaitcycle only: the recorded trial's coordinates (gait2392 names; "
                             "default: subject01 walk 1, as `musclegait compare`)")
    parser.add_argument("--reference-grf", metavar="GRF.mot",
                        help="gaitcycle only: its ground forces, for the reference's heel strikes "
                             "(default: subject01's with the default reference; without it, "
                             "events from kinematics)")


def run(args) -> int:
    # import cost: h5py and NumPy (~0.6 s), not for --help
    from storage import plots
    from storage.browse import resolve_rollout
    from storage.reader import Run
    run_ = Run(args.run)
    stem = Path(args.run).stem
    if args.kind == "convergence":
        out = plots.convergence([run_, *map(Run, args.compare)],
                                args.out or f"{stem}-convergence.png")
    else:
        rollout = resolve_rollout(run_, args.rollout)
        out = args.out or f"{stem}-rollout{rollout}-{args.kind}.png"
        extra = {"joints": (args.joints,), "torques": (args.joints,), "muscles": (args.muscles,),
                 "metabolics": (args.muscles,), "reflexes": (args.muscles,),
                 "gaitcycle": (args.reference, args.reference_grf)}.get(args.kind, ())
        out = plots.KINDS[args.kind](run_, rollout, out, *extra)
    print(f"wrote {out}")
    return 0
