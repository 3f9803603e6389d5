"""What batching across scenarios does to rollouts per second per core.

    python -m optimize.bench.scenarios [EXPERIMENT.toml] [--popsize 16] [--workers 2]
                                      [--repeat 3] [--set key=value ...]

One worker's share of a generation of popsize candidates x S scenarios, simulated in this
process two ways, alternately, `--repeat` times: batched (the popsize * S / workers jobs as one
`simulate_chunk` batch, what the evaluators do) and one scenario per candidate (S batches of
popsize / workers: each candidate simulated once per batch, the batch size of an optimization
without scenarios). Times are CPU seconds of this process (time.process_time), so other load
on the machine disturbs them less than wall time; both ways must give the same rollouts, bit
for bit (checked). Prints rollouts and biped-steps per CPU second, and their ratio.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from optimize.experiment import load_experiment
from optimize.run import prepare
from optimize.scenarios import scenario_jobs
from optimize.worker import model_for, simulate_chunk

DEFAULT = "experiments/fwalk_robust_cma.toml"


def measure(experiment, popsize: int, workers: int, repeat: int) -> dict:
    setup = prepare(experiment)
    spec = dataclasses.replace(setup.spec, record=None)
    S = len(spec.scenarios)
    per_worker = max(1, popsize // workers)
    rng = np.random.default_rng(0)
    X = np.clip(setup.space.x0 + 0.1 * setup.space.scale * rng.standard_normal((per_worker, setup.space.dim)),
                setup.space.lower, setup.space.upper)
    jobs = scenario_jobs(X, S)                                  # (per_worker * S, D + 1)
    model_for(spec)                                             # build the model outside the timing
    cpu = {"batched": [], "per_scenario": []}
    for _ in range(repeat):
        t = time.process_time()
        batched = simulate_chunk(spec, jobs)
        cpu["batched"].append(time.process_time() - t)
        t = time.process_time()
        split = [simulate_chunk(spec, jobs[jobs[:, -1] == s]) for s in range(S)]
        cpu["per_scenario"].append(time.process_time() - t)
    one_by_one = [split[s][k] for k in range(per_worker) for s in range(S)]
    same = all(a.fitness == b.fitness and a.failure == b.failure and a.duration == b.duration
               for a, b in zip(batched, one_by_one))
    steps = sum(round(o.duration / spec.dt) for o in batched)   # biped-steps simulated
    out = {"candidates": per_worker, "scenarios": S, "rollouts": len(jobs),
           "batch_batched": len(jobs), "batch_per_scenario": per_worker,
           "biped_steps": steps, "identical": same,
           "survived": sum(not o.failure for o in batched)}
    for way, secs in cpu.items():
        best = min(secs)
        out[way] = {"cpu_s": secs, "rollouts_per_cpu_s": len(jobs) / best,
                    "steps_per_cpu_s": steps / best}
    out["ratio"] = out["batched"]["rollouts_per_cpu_s"] / out["per_scenario"]["rollouts_per_cpu_s"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m optimize.bench.scenarios", description=__doc__.splitlines()[0])
    p.add_argument("experiment", nargs="?", default=DEFAULT)
    p.add_argument("--popsize", type=int, default=16)
    p.add_argument("--workers", type=int, default=2, help="workers the generation is split across")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    r = measure(load_experiment(args.experiment, args.set), args.popsize, args.workers, args.repeat)
    print(f"{r['candidates']} candidates x {r['scenarios']} scenarios = {r['rollouts']} rollouts "
          f"({r['biped_steps']} biped-steps, {r['survived']} survived), identical both ways: {r['identical']}")
    for way, batch in (("batched", r["batch_batched"]), ("per_scenario", r["batch_per_scenario"])):
        w = r[way]
        print(f"  {way:>12}: batches of {batch:>4}  {w['rollouts_per_cpu_s']:7.3f} rollouts/CPU-s  "
              f"{w['steps_per_cpu_s']:8.0f} steps/CPU-s  (CPU s per repeat: "
              f"{', '.join(f'{s:.1f}' for s in w['cpu_s'])})")
    print(f"  batched / per scenario: {r['ratio']:.2f}x")
    return 0 if r["identical"] else 1


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    from optimize.cli import one_blas_thread
    one_blas_thread()                 # for the workers it starts, as the CLI
    with threadpool_limits(1):        # numpy is loaded already: limit its BLAS here
        sys.exit(main())
