"""Evaluators: run a population's rollouts serially, on a local process pool, or on Ray.

All share one interface:
    evaluator.evaluate(X (lambda, D)) -> list of lambda results, in the order of X
    evaluator.close()
    evaluator.workers                      how many chunks a population is split into
    evaluator.lost                         [LostWorker]: workers that died in the last evaluate
and take a picklable worker function `fn(spec, X_chunk (n, D)) -> list of n results`, called
with each worker's share of the population as one batch (`optimize.worker.simulate_chunk` in
production, a cheap function in tests). Rollouts must not depend on the chunking (the simulator
guarantees it per row), so every backend and worker count gives the same results.

A worker process that dies (SIGKILL, segfault, out of memory) costs only the chunks it takes
down: they are re-run, up to MAX_ATTEMPTS times in all, then the run stops with an error. Each
death is kept in `evaluator.lost` (which worker, how many rollouts were re-run) for the caller
to report. In a process pool one death breaks the whole pool, so the chunks other workers were
still running are re-run too.

Pool workers die with their driver (a watchdog on its PID: after a `kill -9` of the driver no
worker, and so no forkserver or resource tracker, is left behind) and ignore SIGINT: Ctrl-C is
the driver's to handle (it stops the workers), not a traceback in every worker.
"""
from __future__ import annotations

import multiprocessing
import os
import select
import signal
import socket
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from optimize.cluster_watch import Watchdog, descendants
from simkit.compiled.engine import warm
from simkit.types import DEFAULT_ENGINE

MAX_ATTEMPTS = 3
# fork is unsafe in a process running threads (h5py, Ray); forkserver is where there is one.
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
# The pool's queues hold named semaphores, which multiprocessing's resource tracker (a process
# the first of them starts, with this interpreter's -W options) unlinks when the driver cannot:
# after a `kill -9` of it. It then warns "There appear to be 5 leaked semaphore objects to
# clean up at shutdown" on the driver's terminal, after the shell has its prompt back: it is
# started told to keep that (and its other "resource_tracker: ..." notes) to itself.
QUIET_TRACKER = "ignore:resource_tracker:UserWarning"


def cores() -> int:
    """CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _chunks(n: int, workers: int) -> list[np.ndarray]:
    """Row indices of each worker's share: at most `workers` contiguous, near-equal chunks."""
    return [c for c in np.array_split(np.arange(n), min(workers, n)) if len(c)]


def _call(fn, spec, X):
    """A Ray task: the worker function on one chunk (fn may be any picklable callable). Its
    worker process exits when its raylet (the parent that started it) dies, rather than stay
    behind as an orphan."""
    global _WATCHED
    if _WATCHED is None:
        _WATCHED = os.getppid()
        threading.Thread(target=_exit_with, args=(_WATCHED,), name="musclegait raylet watch",
                         daemon=True).start()
    return fn(spec, X)


_WATCHED: int | None = None             # in a Ray worker: the raylet's PID, once watched


from optimize.backends import BACKENDS      # the evaluators, by the experiment's `evaluator.backend`


@dataclass(frozen=True)
class LostWorker:
    """A worker that died during an evaluation: who ("worker process 4242 (killed by SIGKILL)"),
    and how many of the population's rollouts were re-run because of it."""
    worker: str
    rerun: int

    def line(self) -> str:
        return f"lost {self.worker}; {self.rerun} rollout{'s' * (self.rerun != 1)} re-run"


def _too_many_attempts(what: str) -> MusclegaitError:
    return MusclegaitError(f"{what} died {MAX_ATTEMPTS} times running the same rollouts; "
                           "the run stops (resume it once the cause is fixed)")


class SerialEvaluator:
    """Everything in this process, the whole population as one batch."""
    workers = 1
    lost = ()                                         # it cannot lose a worker

    def __init__(self, fn, spec):
        self.fn, self.spec = fn, spec

    def evaluate(self, X) -> list:
        return list(self.fn(self.spec, np.asarray(X, float)))

    def close(self) -> None:
        pass


class ProcessEvaluator:
    """A local `ProcessPoolExecutor` (explicit start method), one chunk per worker."""

    def __init__(self, fn, spec, workers: int = 0):
        self.fn, self.spec = fn, spec
        self.workers = workers or cores()
        self.pool = self._new_pool()
        self.lost: list[LostWorker] = []
        self._busy = False                             # an evaluation is under way

    def _new_pool(self) -> ProcessPoolExecutor:
        if QUIET_TRACKER not in sys.warnoptions:      # before the pool starts the tracker
            sys.warnoptions.append(QUIET_TRACKER)
        return ProcessPoolExecutor(self.workers,
                                   mp_context=multiprocessing.get_context(START_METHOD),
                                   initializer=worker_init, initargs=(os.getpid(),))

    def evaluate(self, X) -> list:
        X = np.asarray(X, float)
        chunks = _chunks(len(X), self.workers)
        done: dict[int, list] = {}
        self.lost = []
        self._busy = True                              # until the population is done
        for _ in range(MAX_ATTEMPTS):
            futures = {self.pool.submit(self.fn, self.spec, X[chunks[c]]): c
                       for c in range(len(chunks)) if c not in done}
            processes = list(self.pool._processes.values())   # private, but the only record
            broken = False
            for future in as_completed(futures):
                try:
                    done[futures[future]] = future.result()
                except BrokenProcessPool:                  # a worker died: this chunk re-runs
                    broken = True
            if not broken:
                self._busy = False
                return [r for c in range(len(chunks)) for r in done[c]]
            self.pool.shutdown(wait=True)                  # joins them: exit codes are known
            rerun = sum(len(chunks[c]) for c in futures.values() if c not in done)
            self.lost.append(LostWorker(_dead_workers(processes), rerun))
            self.pool = self._new_pool()
        raise _too_many_attempts("a worker process")

    def close(self) -> None:
        """Shut the pool down; workers still running rollouts (the evaluation was interrupted:
        Ctrl-C, an error) are stopped first, as they ignore SIGINT."""
        if self._busy:
            for p in list(self.pool._processes.values()):   # private, as in evaluate
                p.terminate()
        self.pool.shutdown(wait=True, cancel_futures=True)


def worker_init(driver_pid: int) -> None:
    """Initializer of a pool worker: ignore SIGINT (the driver handles Ctrl-C and stops the
    workers), and exit as soon as the driver process is gone (a `kill -9` of it leaves no
    worker behind: the forkserver and resource tracker then end on their own)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with, args=(driver_pid,), name="musclegait driver watch",
                     daemon=True).start()


def _exit_with(pid: int, poll_s: float = 1.0) -> None:
    """Block until process `pid` ends (a pidfd where the kernel has them, else polling),
    then end this process."""
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        os._exit(1)
    except (AttributeError, OSError):             # no pidfd (Linux < 5.3, another OS)
        fd = None
    if fd is not None:
        select.select([fd], [], [])
    else:
        while True:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            except OSError:
                pass
            time.sleep(poll_s)
    os._exit(1)


def _dead_workers(processes) -> str:
    """Who broke the pool, from the exit codes of its joined processes: the pool itself ends
    the others with SIGTERM, so the dead one is any other non-zero exit."""
    def how(code):
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exit code {code}"
    dead = [p for p in processes if p.exitcode not in (None, 0, -signal.SIGTERM)]
    if not dead:
        return "a worker process"
    return ", ".join(f"worker process {p.pid} ({how(p.exitcode)})" for p in dead)


class RayEvaluator:
    """Ray tasks, one per chunk, collected with `ray.wait`; a task lost with its worker or node
    is resubmitted. address: "auto" | "HOST:PORT" joins a cluster, None starts a local Ray with
    `workers` CPUs (0 = all cores), without the dashboard, and a watchdog
    (optimize.cluster_watch) that ends its processes when this process ends, however it ends."""

    def __init__(self, fn, spec, workers: int = 0, address: str | None = None):
        try:
            import ray
        except ImportError:
            raise MusclegaitError("the ray backend needs the `ray` package (pip install ray)") from None
        self.ray = ray
        _ray_logs_to_stderr()
        if address and address != "auto":
            _check_reachable(address)
        self.watchdog = None if address or not os.path.isdir("/proc/self") else Watchdog()
        self._before = descendants(os.getpid()) if self.watchdog else set()
        try:
            if address:
                ray.init(address=address, include_dashboard=False)
            else:
                ray.init(address="local", num_cpus=workers or cores(), include_dashboard=False)
        except Exception as exc:           # ConnectionError, AuthenticationError, RuntimeError...
            self._close_watchdog()
            where = f"at {address!r}" if address else "locally"
            raise MusclegaitError(f"cannot start or join Ray {where}: "
                                  f"{str(exc).splitlines()[0]}") from None
        self._watch_cluster()
        self.workers = workers or int(ray.cluster_resources().get("CPU", 1))
        self.task = ray.remote(max_retries=0)(_call)      # lost tasks: resubmitted below
        self.fn_ref, self.spec_ref = ray.put(fn), ray.put(spec)
        self.lost: list[LostWorker] = []

    def evaluate(self, X) -> list:
        ray = self.ray
        lost = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                ray.exceptions.ObjectLostError, ray.exceptions.LocalRayletDiedError)
        X = np.asarray(X, float)
        chunks = _chunks(len(X), self.workers)
        attempts = [1] * len(chunks)
        pending = {self.task.remote(self.fn_ref, self.spec_ref, X[c]): i for i, c in enumerate(chunks)}
        done: dict[int, list] = {}
        self.lost = []
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ref)
            try:
                done[i] = ray.get(ref)
            except lost as exc:
                if attempts[i] == MAX_ATTEMPTS:
                    raise _too_many_attempts("a Ray worker") from None
                attempts[i] += 1
                self.lost.append(LostWorker(_ray_worker(exc, chunks[i]), len(chunks[i])))
                pending[self.task.remote(self.fn_ref, self.spec_ref, X[chunks[i]])] = i
        self._watch_cluster()                # the workers it started since
        return [r for i in range(len(chunks)) for r in done[i]]

    def _watch_cluster(self) -> None:
        """Hand the watchdog the processes the local cluster has started (this process's
        descendants that were not there before it)."""
        if self.watchdog:
            self.watchdog.watch(descendants(os.getpid()) - self._before)

    def _close_watchdog(self) -> None:
        if self.watchdog:
            self.watchdog.close()
            self.watchdog = None

    def close(self) -> None:
        self.ray.shutdown()
        self._close_watchdog()               # it ends what shutdown left


def _ray_logs_to_stderr() -> None:
    """What Ray forwards to the driver (its workers' output, the raylet's error messages) goes
    to stderr, never stdout, which is the command's (`--json`); of a raylet message only its
    first line (not the raylet log's tail Ray appends). Ray has no public switch for either:
    this wraps its private printer where it has one."""
    try:
        from ray._private import worker as ray_worker
        original = ray_worker.print_worker_logs
    except (ImportError, AttributeError):
        return
    if getattr(original, "_musclegait", False):
        return

    said = set()

    def to_stderr(data, print_file, *args, **kwargs):
        if data.get("pid") == "raylet":
            lines = [str(line).splitlines()[0] for line in data.get("lines", []) if str(line).strip()]
            lines = [line for line in lines if line[:80] not in said]   # said once
            said.update(line[:80] for line in lines)
            if not lines:
                return None
            data = {**data, "lines": lines}
        return original(data, sys.stderr, *args, **kwargs)
    to_stderr._musclegait = True
    ray_worker.print_worker_logs = to_stderr


def _ray_worker(exc, rows: np.ndarray) -> str:
    """The lost Ray worker in words (Ray's error does not name its process): the population
    rows it was running and Ray's error type."""
    return f"the Ray worker of rollouts {rows[0]}-{rows[-1]} ({type(exc).__name__})"


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast, with one line, when nothing listens at a Ray "HOST:PORT" address."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise MusclegaitError(f"Ray address {address!r}: expected auto or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise MusclegaitError(f"no Ray cluster answers at {address!r} ({exc.strerror or exc})") from None


def make_evaluator(backend: str, fn, spec, workers: int = 0, address: str | None = None):
    """The evaluator for an experiment's `[evaluator]` settings (or the CLI's overrides). With
    the compiled engine, worker processes load its kernels from the on-disk cache: they are
    made ready here first, so that no worker compiles them on its own."""
    if backend != "serial" and (getattr(spec, "engine", None) or DEFAULT_ENGINE) == "compiled":
        warm()
    if backend == "serial":
        return SerialEvaluator(fn, spec)
    if backend == "process":
        return ProcessEvaluator(fn, spec, workers)
    if backend == "ray":
        return RayEvaluator(fn, spec, workers, address)
    raise MusclegaitError(f"unknown backend {backend!r} (backends: {', '.join(BACKENDS)})")
