"""Progress of long work, for a person watching it.

`clock(seconds)` writes a duration as m:ss or h:mm:ss: every progress line's ETA and the
summaries' wall times. `ProgressLine` keeps one line on stderr rewritten in place while
simulations run (simulated seconds, rate, ETA), on a terminal only (`wanted`) and only once
the work has run `after_s` seconds: short work, `--json` and piped output stay silent.
`SimulatedTime` feeds it from a rollout in this process (`simulate`); `reporting` from the
rollouts of worker processes (`evaluate`): each batch's `Sender` (a rollout accumulator in the
worker) sends datagrams to a `Receiver` thread here, so the batches stay as large as without a
line. `optimize` instead prints one line per generation, whatever stderr is (a log a file keeps).
"""
from __future__ import annotations

import contextlib
import functools
import itertools
import os
import sys
import threading
import time


def clock(seconds: float) -> str:
    """`seconds` as m:ss, or h:mm:ss from an hour."""
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def wanted(as_json: bool = False) -> bool:
    """Whether a command shows a progress line: not with --json, and only when both stdout and
    stderr are a terminal (piped or redirected output stays as it was)."""
    return not as_json and sys.stdout.isatty() and sys.stderr.isatty()


class ProgressLine:
    """`update(done)` with the simulated seconds done of `total`; `close()` at the end clears
    the line. Shown from `after_s` seconds after it was made, redrawn at most every `every_s`;
    the rate (simulated seconds per wall second) counts from the first update, the ETA is what
    is left at that rate. update's `total` replaces the total (rollouts that fail end early:
    less is left than planned); `count` (done, of) is shown before the seconds under
    `count_name`, e.g. rollouts 12/50."""

    def __init__(self, total: float, *, count_name: str = "", stream=None, after_s: float = 2.0,
                 every_s: float = 0.25, now=time.monotonic):
        self.total, self.count_name = total, count_name
        self.stream = sys.stderr if stream is None else stream
        self.after_s, self.every_s, self.now = after_s, every_s, now
        self.next_draw = now() + after_s
        self.first = None                            # (wall time, done) at the first update
        self.width = 0                               # of the line on the screen (0: none)

    def update(self, done: float, count: tuple[int, int] | None = None,
               total: float | None = None) -> None:
        t = self.now()
        if total is not None:
            self.total = total
        if self.first is None:                       # the rate counts from here: not the
            self.first = (t, done)                   # start-up before the first report
        if t < self.next_draw or done <= self.first[1]:      # no pace to show yet
            return
        self.next_draw = t + self.every_s
        self._draw(self.text(done, t, count))

    def text(self, done: float, t: float, count=None) -> str:
        """At wall time t, e.g. simulated 4.2 of 20.0 s, 2.1x real time, ETA 0:08."""
        t0, done0 = self.first
        rate = (done - done0) / (t - t0) if t > t0 else 0.0
        eta = f"ETA {clock((self.total - done) / rate)}" if rate > 0 else "ETA -"
        counted = f"{self.count_name} {count[0]}/{count[1]}, " if count else ""
        return f"{counted}simulated {done:.1f} of {self.total:.1f} s, {rate:.1f}x real time, {eta}"

    def _draw(self, line: str) -> None:
        pad = " " * max(0, self.width - len(line))   # over the end of a longer line before
        self.stream.write(f"\r{line}{pad}")
        self.stream.flush()
        self.width = len(line)

    def close(self) -> None:
        """Clear the line (if it was shown), so that the outcome prints on a clean line."""
        if self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.width = 0


class SimulatedTime:
    """A `simkit.rollout` accumulator that hands the simulated time to a ProgressLine at every
    observation (a time comparison there unless a redraw is due); it adds no objective term."""

    windowed = True

    def __init__(self, line: ProgressLine):
        self.line = line

    def update(self, model, obs) -> None:
        self.line.update(obs.t if isinstance(obs.t, float) else float(obs.t.max()))   # (a window: its last)

    def result(self) -> dict:
        return {}


# ------------------------------------------------------------------ from worker processes

_batches = itertools.count()             # this process's batches, for the Sender's key


class Sender:
    """A `simkit.rollout` accumulator in a worker: every `every_s` of wall time, and once its
    batch of `rows` rollouts of `duration` s is done, it sends the Receiver at `address` (a Unix
    datagram socket) "key simulated left rows running": the rollout-seconds simulated, those
    left to the rollouts still running, and how many run (none once the batch is done: a
    rollout that failed is done). Sending never blocks nor fails the rollouts: a datagram the
    socket cannot take (a full buffer, a Ray worker on another machine) is dropped."""

    def __init__(self, address: str, rows: int, duration: float, every_s: float = 0.25):
        self.address, self.rows, self.duration, self.every_s = address, rows, duration, every_s
        import socket                    # here: 7 ms of an import that simulate and optimize make
        self.key = f"{os.getpid()}.{next(_batches)}"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.t, self.alive, self.simulated, self.next_send = 0.0, rows, 0.0, 0.0

    windowed = True

    def update(self, model, obs) -> None:
        # each instant's rows were simulated since the instant before (a window: several)
        import numpy as np               # (loaded already: the observation's arrays are NumPy's)
        times, alive = np.unique(obs.t, return_counts=True) if np.ndim(obs.t) else ([obs.t], [len(obs.rows)])
        for t, n in zip(times, alive):
            self.simulated += (float(t) - self.t) * int(n)
            self.t, self.alive = float(t), int(n)
        if (now := time.monotonic()) >= self.next_send:
            self.next_send = now + self.every_s
            self._send(self.alive)

    def result(self) -> dict:
        self._send(0)
        self.sock.close()
        return {}

    def _send(self, running: int) -> None:
        left = running * (self.duration - self.t)
        message = f"{self.key} {self.simulated!r} {left!r} {self.rows} {running}"
        with contextlib.suppress(OSError):
            self.sock.sendto(message.encode(), self.address)


class Receiver:
    """The driver's end: a Unix datagram socket in a temporary folder, read by a thread that
    draws `line` from the Senders' latest word per batch: `jobs` rollouts of `duration` s in
    all, those no batch has reported yet counted as left whole."""

    def __init__(self, line: ProgressLine, jobs: int, duration: float):
        import socket                    # here: 10 ms of an import that simulate and optimize make
        import tempfile
        self.line, self.jobs, self.duration = line, jobs, duration
        self.folder = tempfile.mkdtemp(prefix="musclegait-progress-")
        self.address = os.path.join(self.folder, "socket")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.address)
        self.sock.settimeout(0.1)
        self.batches: dict[str, tuple[float, float, int, int]] = {}   # key -> Sender's word
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._listen, name="musclegait progress",
                                       daemon=True)
        self.thread.start()

    def _listen(self) -> None:
        while not self.stopped.is_set():
            with contextlib.suppress(TimeoutError):
                key, simulated, left, rows, running = self.sock.recv(256).decode().split()
                self.batches[key] = (float(simulated), float(left), int(rows), int(running))
            if self.batches:                 # the pace counts from the first batch's word
                self._draw()

    def _draw(self) -> None:
        b = self.batches.values()
        simulated = sum(s for s, _, _, _ in b)
        started = sum(n for _, _, n, _ in b)
        left = sum(rest for _, rest, _, _ in b) + max(0, self.jobs - started) * self.duration
        finished = sum(n - running for _, _, n, running in b)
        self.line.update(simulated, count=(finished, self.jobs), total=simulated + left)

    def close(self) -> None:
        self.stopped.set()
        self.thread.join()
        self.sock.close()
        with contextlib.suppress(OSError):
            os.remove(self.address)
            os.rmdir(self.folder)
        self.line.close()


@contextlib.contextmanager
def reporting(fn, on: bool, jobs: int, duration: float):
    """The worker function to hand an evaluator: `fn` itself, or (on) `fn` with a progress
    address (fn(spec, X, progress=address): optimize.worker.simulate_chunk) whose Senders
    draw a line here for `jobs` rollouts of `duration` s."""
    if not on:
        yield fn
        return
    receiver = Receiver(ProgressLine(jobs * duration, count_name="rollouts"), jobs, duration)
    try:
        yield functools.partial(fn, progress=receiver.address)
    finally:
        receiver.close()
