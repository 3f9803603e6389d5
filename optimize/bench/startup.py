"""Where a command's start goes: `musclegait --help`, `musclegait simulate` whole, and its parts.

    python -m optimize.bench.startup [--gait fWalk] [--actuation torque|SET] [--duration 1]
                                     [--repeat 5] [--json]

Every round starts fresh interpreters, since a start is what is measured: `musclegait --help`,
`musclegait simulate GAIT --actuation A --duration D --json` (wall time of each process), and a
probe that takes that command's steps one at a time in the same order, timing each:

    cli          importing the command line and building the `simulate` parser
    imports      NumPy, the simulator and what the command's rollout imports
    gait TOML    reading the gait (the shipped calibration for A, if any)
    muscle TOML  reading the muscle set (none for torque)
    model        building the model
    numba        the compiled engine's modules: Numba and the kernels' (import only)
    engine start the rest of the engine's start: the kernels' key, loading the step from the
                 cache, building the batch, the first call
    steps        D seconds of steps in one call (no observation)
    rollout      the command's rollout of D seconds (steps, observations every 5 ms, monitors,
                 objective), the engine already started
    interpreter  the probe's wall time not in a part: Python's start and exit

Reports each row's median over the rounds with its range, and the load average before and
after (other work on the machine moves every row). The kernels must be cached (run the
command once first): a build is reported, not timed."""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from optimize.cli_values import at_least, dumps, positive

PROBE = """
import json, sys, time
t = time.perf_counter
parts = {{}}
def timed(name, start):
    parts[name] = t() - start
    return t()
s = t()
from optimize.cli import build_parser, one_blas_thread
one_blas_thread()
args = build_parser("simulate").parse_args(["simulate", {gait!r}, "--actuation", {actuation!r}])
s = timed("cli", s)
import numpy as np
import simkit
from gaits.builtin import gait_for
from gaits.library import load_gait
from optimize import failures, objectives, progress
from optimize.actuation import build_model, muscle_set
from optimize.simulation import simulate
from simkit.state import reference_state
s = timed("imports", s)
gait = load_gait(gait_for(args.gait, args.actuation)[0])
s = timed("gait TOML", s)
muscles = muscle_set(gait, args.actuation)
s = timed("muscle TOML", s)
model = build_model(gait, muscles)
s = timed("model", s)
from simkit.compiled import engine as compiled
compiled.kernels()
s = timed("numba", s)
start = reference_state(model, 1)
sim = simkit.engine.start(model, simkit.make_params(model, [gait.controller]), start.q, start.qd)
s = timed("engine start", s)
sim.run(int(round({duration!r} / model.dt)))
s = timed("steps", s)
parts["rollout"] = simulate(args.gait, {duration!r}, actuation=args.actuation)["wall_time"]
print(json.dumps({{"parts": parts, "built": sim.built, "bytecode": not sys.dont_write_bytecode}}))
import gc
gc.freeze()                       # as the command's main() ends
"""

ROWS = ("cli", "imports", "gait TOML", "muscle TOML", "model", "numba", "engine start", "steps",
        "rollout", "interpreter")


def _wall(argv: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {out.returncode}: {out.stderr.strip()[-500:]}")
    return wall, out.stdout


def one_round(gait: str, actuation: str, duration: float) -> dict:
    """Walls of `--help`, of the command, and the probe's parts (seconds) in fresh processes."""
    row = {"musclegait --help": _wall([sys.executable, "-m", "optimize.cli", "--help"])[0]}
    wall, out = _wall([sys.executable, "-c", PROBE.format(gait=gait, actuation=actuation, duration=duration)])
    probe = json.loads(out.splitlines()[-1])
    if probe["built"]:
        raise SystemExit(f"the kernels were built in this round, not loaded: run `musclegait simulate "
                         f"{gait} --actuation {actuation} --duration 1` once, then this again")
    row.update(probe["parts"])
    row["interpreter"] = wall - sum(v for k, v in probe["parts"].items() if k != "rollout") - probe["parts"]["rollout"]
    row["simulate"] = _wall([sys.executable, "-m", "optimize.cli", "simulate", gait, "--actuation", actuation,
                             "--duration", str(duration), "--json"])[0]
    row["bytecode"] = probe["bytecode"]
    return row


def startup(gait: str = "fWalk", actuation: str = "torque", duration: float = 1.0, repeat: int = 5) -> dict:
    load = os.getloadavg()[0]
    rounds = [one_round(gait, actuation, duration) for _ in range(repeat)]
    names = ("musclegait --help",) + ROWS + ("simulate",)
    table = {n: {"median": statistics.median(r[n] for r in rounds),
                 "min": min(r[n] for r in rounds), "max": max(r[n] for r in rounds)} for n in names}
    return {"gait": gait, "actuation": actuation, "duration": duration, "rounds": repeat,
            "load_before": load, "load_after": os.getloadavg()[0],
            "bytecode_cached": rounds[0]["bytecode"], "seconds": table}


def format_table(result: dict) -> str:
    lines = [f"{result['gait']} on {result['actuation']}, {result['duration']:g} s, median of "
             f"{result['rounds']} rounds (min-max), load average {result['load_before']:.1f} -> "
             f"{result['load_after']:.1f}; bytecode "
             + ("cached" if result["bytecode_cached"] else "compiled at every start (PYTHONDONTWRITEBYTECODE)")]
    probe_rows = set(ROWS)
    for name, s in result["seconds"].items():
        label = f"  {name}" if name in probe_rows else name
        lines.append(f"{label:<22} {1000 * s['median']:8.0f} ms   ({1000 * s['min']:.0f}-{1000 * s['max']:.0f})")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gait", default="fWalk")
    p.add_argument("--actuation", default="torque")
    p.add_argument("--duration", type=positive, default=1.0)
    p.add_argument("--repeat", type=at_least(1), default=5)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    result = startup(args.gait, args.actuation, args.duration, args.repeat)
    print(dumps(result) if args.json else format_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
