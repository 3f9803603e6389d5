"""Measure stored bytes per rollout-second of each channel group, per codec, and logging cost.

    python -m optimize.bench.sizes [RUN.h5] [--rollouts 16] [--seconds 10] [--rate 100]

With RUN.h5, its logged trajectories are re-encoded; without, synthetic bipV2-sized data
(15 bodies, 14 joints, 56 muscles) is used. Each group is written as the writer writes it
(chunks of TRAJ_CHUNK_ROWS, one generation) into an in-memory HDF5 file per codec; the table
gives raw and stored bytes per rollout-second and the write time per rollout-second. Then a
full RunWriter.write_generation of `--groups` to disk is timed (the call, and the commit).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from storage import synthetic
from storage.reader import Run
from storage.schema import GROUPS, TIME, TRAJ_CHUNK_ROWS
from storage.writer import RunWriter

CODECS = {"none": {}, "lzf+shuffle": {"compression": "lzf", "shuffle": True},
          "gzip4+shuffle": {"compression": "gzip", "compression_opts": 4, "shuffle": True}}


def measure(trajectories: list[dict], rate_hz: float) -> list[dict]:
    """Per channel group present in `trajectories` (and "time"): raw and stored bytes per
    rollout-second and write microseconds per rollout-second for each codec in CODECS."""
    seconds = sum(len(t["time"]) for t in trajectories) / rate_hz
    groups = {"time": (TIME,), **GROUPS}
    rows = []
    for group, channels in groups.items():
        if not all(c.name in trajectories[0] for c in channels):
            continue
        data = {c.name: np.concatenate([t[c.name] for t in trajectories]).astype(c.dtype)
                for c in channels}
        row = {"group": group, "raw": sum(a.nbytes for a in data.values()) / seconds}
        for codec, filters in CODECS.items():
            with h5py.File(f"{group}-{codec}.h5", "w", driver="core", backing_store=False) as f:
                t0 = time.perf_counter()
                sets = [f.create_dataset(k, data=a, chunks=(TRAJ_CHUNK_ROWS, *a.shape[1:]),
                                         maxshape=(None, *a.shape[1:]), **filters)
                        for k, a in data.items()]
                f.flush()
                row[f"{codec} us"] = (time.perf_counter() - t0) / seconds * 1e6
                row[codec] = sum(ds.id.get_storage_size() for ds in sets) / seconds
        rows.append(row)
    return rows


def logging_cost(rollouts: int, seconds: float, rate_hz: float, groups) -> dict:
    """Time RunWriter.write_generation of `rollouts` synthetic bipV2-sized rollouts logging
    `groups`, to a file on disk: the call and the commit (seconds), file bytes."""
    g = synthetic.fake_geometry(15, 56)
    recs = synthetic.records(0, rollouts, g, groups, rate_hz, n_params=100,
                             term_names=["torque"], seconds=seconds)
    logged = sum(r.duration for r in recs)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cost.h5"
        with RunWriter.create(path, experiment_text="", seed=0, geometry=g,
                              param_names=[f"p{i}" for i in range(100)], term_names=["torque"],
                              groups=groups, rate_hz=rate_hz) as w:
            calls, commits = [], []
            for gen in range(3):
                for i, r in enumerate(recs):
                    r.id, r.generation = gen * rollouts + i, gen
                t0 = time.perf_counter()
                w.write_generation(gen, recs, checkpoint=({"x": np.zeros(12_500)}, {}))
                t1 = time.perf_counter()
                w.wait()
                calls.append(t1 - t0)
                commits.append(time.perf_counter() - t0)
        size = path.stat().st_size
    return {"rollout_seconds": logged, "call_s": float(np.median(calls)),
            "commit_s": float(np.median(commits)),
            "bytes_per_rollout_second": size / (3 * logged)}


def _load(path: str) -> tuple[list[dict], float]:
    run = Run(path)
    recs = [run.rollout(int(i)) for i in run.rollouts()["id"]]
    return [r.trajectory for r in recs if r.trajectory], run.meta["rate_hz"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m optimize.bench.sizes", description=__doc__.splitlines()[0])
    p.add_argument("run", nargs="?", help="measure this run file's trajectories")
    p.add_argument("--rollouts", type=int, default=16)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--groups", nargs="+", default=list(GROUPS), choices=list(GROUPS),
                   help="channel groups of the logging-cost measurement (default: all)")
    args = p.parse_args(argv)
    if args.run:
        trajs, rate = _load(args.run)
        source = f"{args.run}: {len(trajs)} rollouts at {rate:g} Hz"
    else:
        g, rate = synthetic.fake_geometry(15, 56), args.rate
        trajs = [synthetic.trajectory(g, list(GROUPS), args.seconds, rate, seed=i)
                 for i in range(args.rollouts)]
        source = f"synthetic bipV2-sized data: {len(trajs)} x {args.seconds:g} s at {rate:g} Hz"
    print(f"bytes per rollout-second ({source})\n")
    print(f"| group | raw | {' | '.join(CODECS)} | write µs/rollout-s ({', '.join(CODECS)}) |")
    print("|---|---:|" + "---:|" * len(CODECS) + "---|")
    for r in measure(trajs, rate):
        print(f"| {r['group']} | {r['raw']:.0f} | " + " | ".join(f"{r[c]:.0f}" for c in CODECS)
              + " | " + ", ".join(f"{r[c + ' us']:.0f}" for c in CODECS) + " |")
    c = logging_cost(args.rollouts, args.seconds, args.rate, args.groups)
    per = 1e6 / c["rollout_seconds"]
    print(f"\nLogging cost, synthetic bipV2-sized rollouts, {', '.join(args.groups)}; "
          f"{args.rollouts} rollouts x "
          f"{args.seconds:g} s at {args.rate:g} Hz: the call takes {c['call_s'] * 1e3:.1f} ms "
          f"({c['call_s'] * per:.0f} µs per rollout-second), committed in the background after "
          f"{c['commit_s'] * 1e3:.1f} ms ({c['commit_s'] * per:.0f} µs per rollout-second); "
          f"file {c['bytes_per_rollout_second']:.0f} bytes per rollout-second")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
