"""A reader follows a live writer; a SIGKILLed writer loses nothing committed and can be resumed."""
import dataclasses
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
                                 for r in tmpl], checkpoint=b"gen %d" % gen)
        w.wait()
        print(gen, flush=True)
        if step:
            sys.stdin.readline()
"""
TEMPLATE = synthetic.records(0, N, synthetic.fake_geometry(), list(GROUPS), RATE, n_params=2,
                             term_names=["t"], seconds=SECONDS)


def generation(gen: int) -> list:
    return [dataclasses.replace(r, id=r.id + N * gen, generation=gen) for r in TEMPLATE]


def check_intact(run: Run, generations: int) -> None:
    """Every generation before `generations` reads back exactly as written."""
    assert run.meta["committed_generations"] == generations
    assert len(run.rollouts()) == N * generations
    for gen in range(generations):
        assert run.checkpoint(gen) == b"gen %d" % gen
        for want in generation(gen):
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
    with RunWriter.open_append(path) as w:        # clears the SWMR flag by rebuilding the file
        assert (w.generations, w.last_generation) == (committed, committed - 1)
        w.write_generation(committed, generation(committed), checkpoint=b"gen %d" % committed)
    check_intact(Run(path), committed + 1)
    assert [p.name for p in tmp_path.iterdir()] == ["killed.h5"]
