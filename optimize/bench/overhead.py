"""Share of an optimization's wall time not spent simulating (driver, transfer, logging), and
its simulation throughput per core, to compare with `musclegait bench` at the same batch.

    python -m optimize.bench.overhead RUN.h5 --workers 2

Per generation after the first (which includes starting the workers): wall = time between
generation commits; simulating = sum of the rollouts' own simulation wall times / workers.
overhead = 1 - simulating / wall. Reports the median over generations, and biped-steps per
second per core over those generations: the steps every rollout simulated (its duration / dt;
failed rollouts stop early) / (wall x workers)."""
from __future__ import annotations

import argparse
import statistics

import numpy as np

from optimize.cli_values import at_least, dumps
from optimize.experiment import parse_experiment
from storage.reader import Run


def overhead(path, workers: int) -> dict:
    run = Run(path)
    with run._open() as f:
        committed = np.asarray(f["generations/committed_at"][...])
    dt = parse_experiment(run.meta["experiment_text"]).dt
    rows = run.rollouts()
    shares, steps, wall_total = [], 0.0, 0.0
    for g in range(1, len(committed)):
        wall = committed[g] - committed[g - 1]
        gen = rows["generation"] == g
        busy = rows["wall_time"][gen].sum() / workers
        shares.append(1.0 - busy / wall)
        steps += np.round(rows["duration"][gen] / dt).sum()
        wall_total += wall
    return {"generations": len(committed), "median_overhead": statistics.median(shares) if shares else None,
            "per_generation": shares,
            "steps_per_s_per_core": steps / (wall_total * workers) if wall_total > 0 else None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--workers", type=at_least(1), required=True)
    args = p.parse_args(argv)
    print(dumps(overhead(args.run, args.workers)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
