"""A `resume` on a process pool killed with `kill -9` leaves nothing on its terminal: its pool's
resource tracker, which unlinks the semaphores the killed driver could not, used to print
"There appear to be 5 leaked semaphore objects to clean up at shutdown" there after the shell
had its prompt back (3 of 3 tries before the fix; the semaphores are still unlinked)."""
import os
import subprocess
import sys
import threading
import time

import pytest

from gaits.errors import MusclegaitError
from optimize.run import optimize
from storage.reader import Run
from test_faults import CLI, TESTS
from test_optimize_run import cheap_rollouts, experiment


@pytest.mark.parametrize("attempt", range(2))
def test_a_killed_resume_leaves_no_resource_tracker_note_on_its_terminal(tmp_path, attempt):
    out = tmp_path / "run.h5"
    optimize(experiment("driver.stop.generations=1"), out, fn=cheap_rollouts)
    script = CLI.format(tests=TESTS, fn="test_optimize_run.slow_cheap_rollouts", before="")
    proc = subprocess.Popen([sys.executable, "-c", script, "resume", str(out), "--generations",
                             "30", "--backend", "process", "--workers", "2", "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.append(proc.stderr.read()), daemon=True)
    reader.start()                      # to the end: when every process holding it is gone
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if Run(out).meta["committed_generations"] >= 2:     # the pool has run a generation
                break
        except MusclegaitError:
            pass                                                 # being rebuilt or written
        time.sleep(0.05)
    assert proc.poll() is None, "the resume ended before it could be killed"
    proc.kill()
    proc.wait()
    reader.join(timeout=15)
    assert not reader.is_alive(), "a process of the killed run still holds its terminal"
    assert "resource_tracker" not in err[0] and "leaked" not in err[0], err[0]
    assert os.path.exists(out) and Run(out).meta["committed_generations"] >= 2
