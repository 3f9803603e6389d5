"""Evaluators with cheap injected worker functions: same results on every backend and worker
count, one batch per worker, a SIGKILLed worker's chunk re-run, clear errors."""
import functools
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from optimize.cluster_watch import descendants
from optimize.evaluators import (LostWorker, ProcessEvaluator, RayEvaluator, SerialEvaluator,
                                 make_evaluator)

SPEC = {"center": np.array([0.5, -1.0, 2.0])}


def cheap(spec, X):
    """A stand-in rollout: one value per row, independent of the batch."""
    return [float(np.sum(np.sin(3 * (x - spec["center"])) ** 2)) for x in X]


def batch_size(spec, X):
    return [len(X)] * len(X)


def kill_first_call(marker, spec, X):
    """SIGKILLs its own worker process the first time any worker runs it (marker file)."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        return cheap(spec, X)
    time.sleep(0.2)                                   # let the other chunk run meanwhile
    os.kill(os.getpid(), signal.SIGKILL)


def kill_once_the_others_are_done(folder, inner, spec, X):
    """The first call (in any process) SIGKILLs its worker once some other call has finished,
    so only its own rows are lost; it leaves `killed-<pid>-<rows>` in folder, others `done-*`."""
    folder = Path(folder)
    try:
        os.close(os.open(folder / "first", os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        out = inner(spec, X)
        (folder / f"done-{os.getpid()}-{len(X)}").touch()
        return out
    for _ in range(200):                              # 10 s at most
        if any(folder.glob("done-*")):
            break
        time.sleep(0.05)
    (folder / f"killed-{os.getpid()}-{len(X)}").touch()
    os.kill(os.getpid(), signal.SIGKILL)


def killed_worker(folder):
    """(pid, rows) of the call that killed itself."""
    (marker,) = Path(folder).glob("killed-*")
    _, pid, rows = marker.name.split("-")
    return int(pid), int(rows)


def always_die(spec, X):
    os.kill(os.getpid(), signal.SIGKILL)


def raise_value_error(spec, X):
    raise ValueError("bad rollout function")


X = np.random.default_rng(1).normal(size=(7, 3))


def evaluate(evaluator, X=X):
    try:
        return evaluator.evaluate(X)
    finally:
        evaluator.close()


def test_serial_equals_process_with_one_and_two_workers():
    serial = evaluate(SerialEvaluator(cheap, SPEC))
    assert serial == cheap(SPEC, X)
    assert evaluate(ProcessEvaluator(cheap, SPEC, workers=1)) == serial
    assert evaluate(ProcessEvaluator(cheap, SPEC, workers=2)) == serial


def test_each_worker_gets_its_share_as_one_batch():
    assert evaluate(SerialEvaluator(batch_size, None)) == [7] * 7
    assert evaluate(ProcessEvaluator(batch_size, None, workers=2)) == [4] * 4 + [3] * 3
    assert evaluate(ProcessEvaluator(batch_size, None, workers=9)) == [1] * 7


def test_a_sigkilled_worker_s_rollouts_are_rerun(tmp_path):
    fn = functools.partial(kill_first_call, str(tmp_path / "killed"))
    evaluator = ProcessEvaluator(fn, SPEC, workers=2)
    try:
        assert evaluator.evaluate(X) == cheap(SPEC, X)
        assert (tmp_path / "killed").exists()
        assert evaluator.evaluate(X) == cheap(SPEC, X)          # the recreated pool goes on
    finally:
        evaluator.close()


def test_a_lost_worker_is_named_with_the_count_of_rollouts_re_run(tmp_path):
    fn = functools.partial(kill_once_the_others_are_done, str(tmp_path), cheap)
    evaluator = ProcessEvaluator(fn, SPEC, workers=2)
    try:
        assert evaluator.evaluate(X) == cheap(SPEC, X)
        pid, rows = killed_worker(tmp_path)
        assert rows in (3, 4)                                   # 7 rows in two chunks
        assert evaluator.lost == [LostWorker(f"worker process {pid} (killed by SIGKILL)", rows)]
        assert evaluator.lost[0].line() == (f"lost worker process {pid} (killed by SIGKILL); "
                                            f"{rows} rollouts re-run")
        assert evaluator.evaluate(X) == cheap(SPEC, X) and evaluator.lost == []   # per call
    finally:
        evaluator.close()
    assert SerialEvaluator(cheap, SPEC).lost == ()


def test_a_worker_that_always_dies_stops_the_run_with_one_line():
    with pytest.raises(MusclegaitError, match="died 3 times") as err:
        evaluate(ProcessEvaluator(always_die, None, workers=2))
    assert "\n" not in str(err.value)


def test_exceptions_of_the_worker_function_propagate():
    with pytest.raises(ValueError, match="bad rollout function"):
        evaluate(ProcessEvaluator(raise_value_error, None, workers=1))


def test_make_evaluator_backends():
    assert isinstance(make_evaluator("serial", cheap, SPEC), SerialEvaluator)
    e = make_evaluator("process", cheap, SPEC, workers=2)
    assert isinstance(e, ProcessEvaluator) and e.workers == 2
    e.close()
    with pytest.raises(MusclegaitError, match="unknown backend"):
        make_evaluator("mpi", cheap, SPEC)


def ray_can_import_this_module():
    """Ray workers do not see pytest's sys.path: send this module's functions by value."""
    from ray import cloudpickle
    cloudpickle.register_pickle_by_value(sys.modules[__name__])


def test_ray_equals_serial():
    pytest.importorskip("ray")
    ray_can_import_this_module()
    assert evaluate(RayEvaluator(cheap, SPEC, workers=2)) == cheap(SPEC, X)


def test_ray_resubmits_the_task_of_a_sigkilled_worker(tmp_path):
    pytest.importorskip("ray")
    ray_can_import_this_module()
    fn = functools.partial(kill_once_the_others_are_done, str(tmp_path), cheap)
    evaluator = RayEvaluator(fn, SPEC, workers=2)
    try:
        assert evaluator.evaluate(X) == cheap(SPEC, X)
        _, rows = killed_worker(tmp_path)
        first = 0 if rows == 4 else 4                           # chunks: rows 0-3 and 4-6
        assert evaluator.lost == [LostWorker(f"the Ray worker of rollouts {first}-{first + rows - 1} "
                                             "(WorkerCrashedError)", rows)]
    finally:
        evaluator.close()


@pytest.mark.parametrize("address", ["127.0.0.1:{port}", "nohost.invalid:6379", "not-an-address"])
def test_a_ray_address_that_does_not_answer_is_one_clear_error(address):
    pytest.importorskip("ray")
    with socket.socket() as s:                      # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(MusclegaitError) as err:
        RayEvaluator(cheap, SPEC, address=address.format(port=port))
    assert "\n" not in str(err.value) and time.monotonic() - start < 10
    assert "Ray" in str(err.value)


# --- workers and their driver ----------------------------------------------------------------

def slow(seconds, X):
    time.sleep(seconds)
    return [0.0] * len(X)


# A driver evaluating `slow` on a pool of two; it prints its workers' PIDs, and on Ctrl-C how
# long closing the pool took.
DRIVER = """
import signal, sys, time
import numpy as np
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, {tests!r})
from optimize.evaluators import ProcessEvaluator
from test_optimize_evaluators import slow
evaluator = ProcessEvaluator(slow, 0.0, workers=2)
evaluator.evaluate(np.zeros((2, 3)))
print(" ".join(map(str, evaluator.pool._processes)), flush=True)
evaluator.spec = {seconds!r}
try:
    while True:
        evaluator.evaluate(np.zeros((2, 3)))
except KeyboardInterrupt:
    start = time.monotonic()
    evaluator.close()
    print(f"closed in {{time.monotonic() - start:.2f}} s", flush=True)
"""


def start_driver(seconds: float):
    proc = subprocess.Popen([sys.executable, "-c", DRIVER.format(tests=os.path.dirname(__file__),
                                                                seconds=seconds)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, set(map(int, proc.stdout.readline().split()))


def running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def ignores_sigint(pid: int) -> bool:
    """Whether process pid ignores SIGINT (its SigIgn mask in /proc)."""
    try:
        line = next(l for l in Path(f"/proc/{pid}/status").read_text().splitlines() if l.startswith("SigIgn:"))
    except (OSError, StopIteration):
        return False
    return bool(int(line.split()[1], 16) >> (signal.SIGINT - 1) & 1)


needs_proc = pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="reads /proc")


@needs_proc
def test_pool_workers_forkserver_and_resource_tracker_end_with_a_sigkilled_driver():
    proc, workers = start_driver(0.2)
    family = descendants(proc.pid)
    assert workers <= family and len(family) >= len(workers) + 2    # forkserver, tracker
    proc.kill()
    proc.wait()                                         # (its pipes: the orphans hold them)
    proc.stdout.close()
    proc.stderr.close()
    deadline = time.monotonic() + 15
    while any(map(running, family)) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = sorted(p for p in family if running(p))
    for pid in left:                                    # leave none behind, either way
        os.kill(pid, signal.SIGKILL)
    assert left == []


@needs_proc
def test_pool_workers_ignore_sigint_it_is_the_driver_s():
    evaluator = ProcessEvaluator(cheap, SPEC, workers=2)
    try:
        assert evaluator.evaluate(X) == cheap(SPEC, X)
        workers = list(evaluator.pool._processes)
        deadline = time.monotonic() + 20.0   # a worker that got no chunk may still be starting
        while not all(map(ignores_sigint, workers)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(map(ignores_sigint, workers))        # its initializer's doing
        for pid in workers:                             # idle, as between two generations
            os.kill(pid, signal.SIGINT)
        time.sleep(1.0)
        assert all(map(running, workers))
        assert evaluator.evaluate(X) == cheap(SPEC, X) and evaluator.lost == []
    finally:
        evaluator.close()


def test_ctrl_c_stops_the_workers_of_an_interrupted_evaluation_at_once():
    proc, _ = start_driver(60.0)                        # rollouts of a minute each
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    seconds = float(out.split("closed in ")[1].split()[0])
    assert seconds < 10 and "Traceback" not in err, err
