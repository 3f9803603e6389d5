"""`musclegait compare RUN.h5 [--rollout best|ID] [--reference IK.mot] [--reference-grf GRF.mot]
[--json] [--out FIG.png]`: one rollout's gait cycles against recorded human walking (default: the
shipped OpenSim example trial subject01, `gaits/reference/`; `storage.analysis`), per side: hip
flexion, adduction, rotation, knee, ankle, subtalar, pelvis tilt and list, lumbar extension
(`storage.analysis.COMPARED`; what either record lacks is listed as not compared); with
muscle activations or excitations logged, each leg muscle's timing against walking people's EMG
windows and gait2392's CMC excitations (`storage.muscle_timing`)."""
from __future__ import annotations

from gaits.errors import MusclegaitError

from optimize.cli_values import add_rollout_argument, dumps, non_negative


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    add_rollout_argument(parser)
    parser.add_argument("--reference", metavar="IK.mot",
                        help="recorded coordinates (gait2392 names; default: subject01 walk 1)")
    parser.add_argument("--reference-grf", metavar="GRF.mot",
                        help="its ground forces, for the reference's heel strikes and vertical "
                             "force (default: subject01's with the default reference; without "
                             "it, events from kinematics)")
    parser.add_argument("--reference-signs", choices=("auto", "gait2392", "musclegait"),
                        default="auto", help="the reference's sign convention: gait2392 (knee "
                                             "flexion < 0) or musclegait (an `export --format "
                                             "mot`: knee flexion > 0); auto: from the knee's sign")
    parser.add_argument("--events", choices=("contact", "stance", "kinematics"), default="contact",
                        help="our heel strikes: contact forces (default), the controller's stance "
                             "swaps, or kinematics (Zeni et al. 2008)")
    parser.add_argument("--settle", type=non_negative, default=2.0, metavar="SECONDS",
                        help="use our strides starting after this time (default 2 s)")
    parser.add_argument("--json", action="store_true", help="strict JSON instead of text")
    parser.add_argument("--out", metavar="FIG.png", help="write a gait-cycle figure (PNG/SVG/PDF)")


def run(args) -> int:
    # import cost: NumPy and the simulator (~0.4 s), not for --help
    from storage import analysis, muscle_timing
    if args.reference_grf and not args.reference:
        raise MusclegaitError("--reference-grf needs --reference (the trial's coordinates)")
    result = analysis.compare_run(args.run, args.rollout, args.reference, args.reference_grf,
                                  settle=args.settle, events=args.events,
                                  convention=args.reference_signs)
    if args.out:
        result["figure"] = str(analysis.plot_comparison(result, args.out))
    shown = {k: v for k, v in result.items() if k not in ("curves", "muscle_curves")}
    if args.json:
        print(dumps(shown))
    else:
        print("\n".join(analysis.summary_lines(result) + muscle_timing.summary_lines(result)))
        if args.out:
            print(f"wrote {result['figure']}")
    return 0
