"""A local Ray cluster that a `--backend ray` run started ends with its driver: 10 s after the
driver is killed (SIGKILL: no cleanup of its own runs) or closes, no process of the cluster is
left (Ray's agents otherwise outlive a killed driver by a minute: optimize.cluster_watch)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_optimize_evaluators import descendants, needs_proc, running

pytest.importorskip("ray")

# A driver that starts a local Ray cluster of two workers, evaluates on it, says READY, then
# waits: on "close" it closes the evaluator and exits.
DRIVER = """
import sys
sys.path.insert(0, {tests!r})
import numpy as np
from ray import cloudpickle
import test_optimize_evaluators as helpers
cloudpickle.register_pickle_by_value(helpers)     # Ray workers do not see the tests' folder
from optimize.evaluators import RayEvaluator
evaluator = RayEvaluator(helpers.cheap, helpers.SPEC, workers=2)
assert evaluator.evaluate(helpers.X) == helpers.cheap(helpers.SPEC, helpers.X)
print("READY", flush=True)
if sys.stdin.readline().strip() == "close":
    evaluator.close()
"""


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "?"


@needs_proc
@pytest.mark.parametrize("end", ["kill", pytest.param("close", marks=pytest.mark.slow)])
def test_no_process_of_a_local_ray_cluster_outlives_its_driver(end):
    proc = subprocess.Popen([sys.executable, "-c", DRIVER.format(tests=os.path.dirname(__file__))],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    family = set()
    try:
        assert proc.stdout.readline().strip() == "READY"
        family = descendants(proc.pid)
        names = [cmdline(p) for p in family]
        assert any("raylet" in n for n in names) and any(n.startswith("ray::") for n in names), names
        if end == "kill":
            proc.kill()
        else:
            proc.stdin.write("close\n")
            proc.stdin.flush()
        proc.wait(timeout=60)
        deadline = time.monotonic() + 10.0
        while any(map(running, family)) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = sorted(p for p in family if running(p))
        assert left == [], [cmdline(p) for p in left]
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in family:
            if running(pid):                 # leave none behind, either way
                os.kill(pid, signal.SIGKILL)
