"""A reader follows a live writer; a SIGKILLed writer loses nothing committed and can be resumed."""
import dataclasses
import functools
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from storage import synthetic
from storage.reader import Run
from storage.schema import CHANNELS, GROUPS
from storage.writer import RunWriter

N, RATE, SECONDS = 6, 500.0, 1.0        # rollouts per generation; ~3 MB per generation
WRITER = f"""
import dataclasses, sys
from storage import synthetic
from storage.schema import GROUPS
from storage.writer import RunWriter
path, step = sys.argv[1], sys.argv[2] == "step"
g = synthetic.fake_geometry()
tmpl = synthetic.records(0, {N}, g, list(GROUPS), {RATE}, n_params=2, term_names=["t"],
                         seconds={SECONDS})
with RunWriter.create(path, experiment_text="", seed=0, geometry=g, param_names=["a", "b"],
                      term_names=["t"], groups=list(GROUPS), rate_hz={RATE}) as w:
    for gen in range(4 if step else 10**6):
        w.write_generation(gen, [dataclasses.replace(r, id=r.id + {N} * gen, generation=gen)
                                 for r in tmpl], checkpoint=({{}}, {{"gen": gen}}))
        w.wait()
        print(gen, flush=True)
        if step:
            sys.stdin.readline()
"""
@functools.cache
def template(groups: tuple) -> list:
    return synthetic.records(0, N, synthetic.fake_geometry(), list(groups), RATE, n_params=2,
                             term_names=["t"], seconds=SECONDS)


def generation(gen: int, groups=tuple(GROUPS)) -> list:
    """The records of generation `gen` logging `groups` (default: every group this process
    knows; the writer's own process may know fewer, without a family's module imported here)."""
    return [dataclasses.replace(r, id=r.id + N * gen, generation=gen) for r in template(tuple(groups))]


def check_intact(run: Run, generations: int) -> None:
    """Every generation before `generations` reads back exactly as written."""
    assert run.meta["committed_generations"] == generations
    assert len(run.rollouts()) == N * generations
    for gen in range(generations):
        assert run.checkpoint(gen) == ({}, {"gen": gen})
        for want in generation(gen, run.meta["groups"]):
            got = run.rollout(want.id)
            assert got.fitness == want.fitness and got.failure == want.failure
            np.testing.assert_array_equal(got.params, want.params)
            for name, values in want.trajectory.items():
                dtype = CHANNELS[name].dtype if name in CHANNELS else "f8"
                np.testing.assert_array_equal(got.trajectory[name], values.astype(dtype))


def start_writer(path, mode):
    return subprocess.Popen([sys.executable, "-c", WRITER, str(path), mode], text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def test_reader_follows_a_live_writer(tmp_path):
    path = tmp_path / "live.h5"
    proc = start_writer(path, "step")
    try:
        run = None
        for gen in range(4):
            assert int(proc.stdout.readline()) == gen
            run = run or Run(path)
            check_intact(run, gen + 1)            # the same handle sees each new generation
            if gen == 0:
                with pytest.raises(MusclegaitError, match="another process is writing"):
                    RunWriter.open_append(path)
            proc.stdin.write("\n")
            proc.stdin.flush()
        assert proc.wait(timeout=20) == 0
    finally:
        proc.kill()
    check_intact(Run(path), 4)


@pytest.mark.parametrize("delay", [0.0, 0.017, 0.041])
def test_sigkilled_writer_keeps_every_committed_generation(tmp_path, delay):
    path = tmp_path / "killed.h5"
    proc = start_writer(path, "kill")
    printed = -1
    while printed < 2:
        printed = int(proc.stdout.readline())
    time.sleep(delay)                             # lands mid-generation most of the time
    proc.kill()
    proc.wait()
    printed = max([printed, *map(int, proc.stdout.read().split())])
    run = Run(path)
    committed = run.meta["committed_generations"]
    assert committed >= printed + 1
    check_intact(run, committed)
    records = generation(committed, run.meta["groups"])
    with RunWriter.open_append(path) as w:        # clears the SWMR flag by rebuilding the file
        assert (w.generations, w.last_generation) == (committed, committed - 1)
        w.write_generation(committed, records, checkpoint=({}, {"gen": committed}))
    check_intact(Run(path), committed + 1)
    assert [p.name for p in tmp_path.iterdir()] == ["killed.h5"]


# A reader polling a file as `serve` (locking off) or a `browse` loop (locking on) does, until
# the file `stop` exists; it prints {"reads": n, "errors": [...]}.
POLLER = """
import json, os, sys
from storage.reader import Run
path, stop, locking = sys.argv[1], sys.argv[2], sys.argv[3] == "locking"
reads, errors = 0, []
print("ready", flush=True)
while not os.path.exists(stop):
    try:
        run = Run(path, locking=locking)
        run.meta, run.generations(), run.rollouts()
        reads += 1
    except Exception as exc:
        errors.append(f"{type(exc).__name__}: {exc}")
print(json.dumps({"reads": reads, "errors": errors}))
"""


def start_poller(path, stop, locking: bool):
    proc = subprocess.Popen([sys.executable, "-c", POLLER, str(path), str(stop),
                             "locking" if locking else "lockless"], text=True,
                            stdout=subprocess.PIPE)
    assert proc.stdout.readline() == "ready\n"
    return proc


def poll_result(proc, stop) -> dict:
    stop.touch()
    out, _ = proc.communicate(timeout=60)
    return json.loads(out)


@pytest.mark.parametrize("locking", [True, False], ids=["locking", "lockless"])
def test_resume_while_a_reader_polls_the_file(tmp_path, locking):
    """Each resume (open_append) waits out the locking reader's brief hold of HDF5's lock
    instead of failing "open in another process"; the lockless reader never takes a healthy
    live file for a damaged one."""
    path, stop = tmp_path / "polled.h5", tmp_path / "stop"
    g = synthetic.fake_geometry()
    with RunWriter.create(path, experiment_text="", seed=0, geometry=g, param_names=["a", "b"],
                          term_names=["t"], groups=list(GROUPS), rate_hz=RATE) as w:
        w.write_generation(0, generation(0), checkpoint=({}, {"gen": 0}))
    proc = start_poller(path, stop, locking)
    try:
        for gen in range(1, 7):
            with RunWriter.open_append(path) as w:
                w.write_generation(gen, generation(gen), checkpoint=({}, {"gen": gen}))
    finally:
        polled = poll_result(proc, stop)
    assert polled["errors"] == [] and polled["reads"] > 5
    check_intact(Run(path), 7)


def test_a_reader_retries_a_live_file_that_reads_as_damaged_once(tmp_path, monkeypatch):
    import storage.reader as reader
    path = tmp_path / "r.h5"
    synthetic.write_run(path, generations=1)
    run, real, failures = Run(path), reader._rollouts, []

    def flaky(f):                       # what a read meeting a writer's flush half-way sees
        if not failures:
            failures.append(1)
            raise OSError("Can't read data (wrong B-tree signature)")
        return real(f)
    monkeypatch.setattr(reader, "_rollouts", flaky)
    monkeypatch.setattr(reader, "_being_written", lambda p: True)
    assert len(run.rollouts()) == 3 and failures == [1]
    monkeypatch.setattr(reader, "_being_written", lambda p: False)
    failures.clear()                    # a file no writer has: damaged at once, in one line
    with pytest.raises(MusclegaitError, match="damaged run file .*wrong B-tree signature"):
        run.rollouts()


def test_resume_removes_temporary_files_that_killed_writers_left(tmp_path):
    path = tmp_path / "run.h5"
    synthetic.write_run(path, generations=1)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".run.h5.{dead.pid}.tmp"             # its writer is gone
    live = tmp_path / f".run.h5.{os.getppid()}.tmp"          # a live process's: kept
    other = tmp_path / f".other.h5.{dead.pid}.tmp"           # another run file's: kept
    for p in (stale, live, other):
        p.write_bytes(b"half a file")
    with RunWriter.open_append(path):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, live.name, other.name])
