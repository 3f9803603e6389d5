"""A disk that fills and frees while a run writes (another process filling it to the last byte
and deleting its file, over and over): the run ends in one line, never a traceback or a crash,
every generation it reported is in the file, readable with its checkpoint, and the file
resumes. (Before the writer reserved each generation's space with fallocate and built new
files in memory, 20 tries gave 6 segfaults, 3 tracebacks and a reported generation lost.)"""
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from storage.reader import Run
from test_faults import TRAJ_EXPERIMENT, cli, one_error

# Fill the disk until a write fails, hold it full a moment, delete the file, wait; repeat.
FILLER = """
import os, random, sys, time
path, r = sys.argv[1], random.Random(int(sys.argv[2]))
while True:
    try:
        with open(path, "wb") as fh:
            while True:
                fh.write(b"x" * 16384)
                fh.flush()
    except OSError:
        pass
    time.sleep(r.uniform(0, 0.02))
    try:
        os.unlink(path)
    except OSError:
        pass
    time.sleep(r.uniform(0, 0.2))
"""
POPSIZE = 6


@pytest.fixture
def flapping_disk(tmp_path):
    """A 4 MB tmpfs (needs root; skipped without), remounted fresh for each try."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()

    def fresh():
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(disk)],
                              capture_output=True)
        if done.returncode:
            pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode().strip()}")
        return disk
    yield fresh
    subprocess.run(["umount", "-l", str(disk)], capture_output=True)


@pytest.mark.slow
def test_a_disk_that_fills_and_frees_ends_the_run_in_one_line_and_loses_nothing(
        tmp_path, flapping_disk):
    experiment_file = tmp_path / "traj.toml"
    experiment_file.write_text(TRAJ_EXPERIMENT)
    ended = []
    for attempt in range(20):
        disk = flapping_disk()
        out = disk / "run.h5"
        filler = subprocess.Popen([sys.executable, "-c", FILLER, str(disk / "filler"),
                                   str(attempt)])
        try:
            done = cli(["optimize", experiment_file, "--out", out], timeout=300)
        finally:
            filler.kill()
            filler.wait()
        assert done.returncode == 2, (attempt, done.returncode, done.stderr[-3000:])
        line = one_error(done.stderr)
        assert re.match(rf"musclegait optimize: error: no space left on {disk}\b", line), line
        reported = sum(x.startswith("gen ") for x in done.stderr.splitlines())
        if not out.exists():                     # no generation committed: the file is removed
            assert reported == 0, line
            assert "no generation was committed" in line or "for a new run file" in line, line
            ended.append(0)
            continue
        run = Run(out)
        assert run.meta["committed_generations"] == reported, (attempt, line)
        rows = run.rollouts()
        assert rows["generation"].tolist() == [g for g in range(reported) for _ in range(POPSIZE)]
        assert np.isfinite(rows["fitness"]).all()
        for g in range(reported):
            assert run.checkpoint(g).attrs["fields"]["generation"] == g + 1
        subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
        again = cli(["resume", out, "--generations", "1", "--quiet"], timeout=300)
        assert again.returncode == 0, (attempt, again.stderr[-3000:])
        assert Run(out).meta["committed_generations"] == reported + 1
        ended.append(reported)
    assert sum(n > 0 for n in ended) >= 5, ended   # most tries committed generations first
