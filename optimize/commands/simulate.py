"""`musclegait simulate GAIT [--actuation torque|SET]`: one rollout of a gait on its own actuation
(or the one given), its outcome printed (the rollout itself: `optimize.simulation.simulate`)."""
from __future__ import annotations

import math

from gaits.builtin import GAITS, MUSCLE_SETS
from gaits.errors import MusclegaitError
from optimize.cli_values import add_engine_argument, dumps, finite, positive
from optimize.progress import wanted
from optimize.simulation import SIMULATE_FAILURES, simulate


def add_arguments(p):
    p.add_argument("gait", help=f"a built-in gait ({', '.join(GAITS)}) or a gait TOML file")
    p.add_argument("--actuation", metavar="torque|SET",
                   help=f"torque, a built-in muscle set ({', '.join(MUSCLE_SETS)}) or a muscle-set "
                        "TOML (default: the one the gait file names, else torque)")
    p.add_argument("--duration", type=positive, default=10.0, help="seconds to simulate (default 10)")
    p.add_argument("--heading", type=finite, default=0.0, help="target heading, rad about +y (0 = +z)")
    p.add_argument("--push", action="append", default=[], metavar="BODY,FX,FY,FZ,T0,DT",
                   help="a push: force (N, world) on BODY from T0 for DT seconds; repeatable")
    p.add_argument("--out", help="write the rollout to this run file (.h5) for browse/plot/replay")
    p.add_argument("--rate", type=positive, default=100.0, help="logging rate for --out (Hz, at most 2000: once a step)")
    p.add_argument("--groups", help="channel groups to log with --out, comma-separated (default: "
                                    "body_poses,com,feedback_torques,controller,contact; also q_qd)")
    p.add_argument("--failures", default=",".join(SIMULATE_FAILURES),
                   help="failure criteria, comma-separated (default com_drop,heading,diverged; also "
                        "leg_crossing, non_foot_contact, self_collision)")
    p.add_argument("--metrics", action="store_true",
                   help="also measure the gait: step length, cadence, stance-foot slip, toe clearance "
                        "(and, muscle-driven, the cost of transport)")
    add_engine_argument(p)
    p.add_argument("--json", action="store_true", help="print the outcome as JSON")


def parse_push(text: str):
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from simkit import Push
    parts = text.split(",")
    if len(parts) != 6:
        raise MusclegaitError(f"--push {text!r}: expected BODY,FX,FY,FZ,T0,DT")
    try:
        fx, fy, fz, t0, dt = map(float, parts[1:])
    except ValueError:
        raise MusclegaitError(f"--push {text!r}: FX,FY,FZ,T0,DT must be numbers") from None
    if not all(map(math.isfinite, (fx, fy, fz, t0, dt))):
        raise MusclegaitError(f"--push {text!r}: FX,FY,FZ,T0,DT must be finite numbers")
    if t0 < 0 or dt <= 0:
        raise MusclegaitError(f"--push {text!r}: the start T0 must be >= 0 and the duration DT > 0")
    return Push(parts[0], (fx, fy, fz), t0, dt)


def run(args) -> int:
    pushes = [parse_push(p) for p in args.push]
    groups = None if args.groups is None else [g.strip() for g in args.groups.split(",") if g.strip()]
    failures = [f.strip() for f in args.failures.split(",") if f.strip()]
    outcome = simulate(args.gait, args.duration, args.heading, pushes, args.out, args.rate, groups,
                       args.actuation, failures, args.metrics, engine=args.engine,
                       progress=wanted(args.json))
    if args.json:
        print(dumps(outcome))
        return 0
    status = "survived" if outcome["survived"] else f"FAILED ({outcome['failure']} at {outcome['failure_time']:.2f} s)"
    label = outcome['actuation'] + (f", gains of {outcome['calibrated']}" if outcome["calibrated"] else "")
    print(f"{outcome['gait']} ({label}): {status} over {outcome['simulated']:.2f} s of {outcome['duration']:.2f} s")
    print(f"  distance {outcome['distance']:.2f} m, mean forward speed {outcome['mean_speed']:.2f} m/s, "
          f"{outcome['steps']} steps")
    print(f"  mean feedback torque (the report's objective) {outcome['feedback_torque']:.1f} N m")
    print(f"  lowest COM {outcome['min_com_ratio']:.3f} x start, largest heading deviation "
          f"{math.degrees(outcome['max_heading_deviation']):.1f} deg")
    if "metrics" in outcome:
        m = outcome["metrics"]
        print(f"  step length {m['step_length']:.3f} m, cadence {m['cadence']:.0f} steps/min, "
              f"stance-foot slip {100 * m['slip']:.2f} cm, toe clearance {100 * m['toe_clearance']:.2f} cm")
        if "cost_of_transport" in m:
            print(f"  cost of transport {m['cost_of_transport']:.2f} J/(kg m) (Umberger 2010, basal rate)")
    print(f"  {outcome['wall_time']:.1f} s wall ({outcome['realtime_factor']:.2f} x real time)"
          + (f"; written to {outcome['out']}" if outcome.get("out") else ""))
    return 0
