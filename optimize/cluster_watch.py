"""A watchdog that ends the local Ray cluster a run started, with the run, however the run ends.

Ray's raylet and GCS server end with the driver that started them, but the agents the raylet
starts (ray::DashboardAgent, ray::RuntimeEnvAgent) reparent, notice the raylet gone within
seconds, and then block trying to tell the dead GCS server of it: measured with Ray 2.61, both
are alive 30 s after a `kill -9` of the driver (Ray's publish_error_to_driver waits up to 60 s).

So the driver (optimize.evaluators.RayEvaluator) runs this file as a process of its own, in a
session of its own (a Ctrl-C at the terminal is the driver's to handle), and writes on its
stdin one `PID START` line per process of its cluster (START: the process's start time,
/proc/PID/stat field 22, so that a PID the system has since given another process is never
touched). When that pipe closes — the driver closed the evaluator, or died, even by SIGKILL —
the watchdog ends every listed process still running: SIGTERM, then SIGKILL after GRACE_S.

Standard library only: it starts in a fraction of a second and imports nothing of the project.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

GRACE_S = 2.0                    # a process's time to end on SIGTERM before SIGKILL


def start_time(pid: int) -> int | None:
    """Process `pid`'s start time (clock ticks after boot), None when it is gone or a zombie."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] == "Z" else int(fields[19])


def descendants(pid: int) -> set[int]:
    """The processes below `pid` now (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                ppid = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


class Watchdog:
    """The driver's side: start the watchdog, `watch` processes, `close` (ends what is left)."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, "-I", "-S", __file__], stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True, text=True)
        self.watched: set[int] = set()

    def watch(self, pids) -> None:
        """Add processes (the watchdog itself and those already watched are skipped)."""
        lines = []
        for pid in set(pids) - self.watched - {self.proc.pid}:
            start = start_time(pid)
            if start is not None:
                self.watched.add(pid)
                lines.append(f"{pid} {start}\n")
        if lines:
            try:
                self.proc.stdin.write("".join(lines))
                self.proc.stdin.flush()
            except OSError:              # the watchdog is gone (killed): the run goes on
                pass

    def close(self) -> None:
        """Close the pipe: the watchdog ends what is left of the watched processes, and exits."""
        try:
            self.proc.stdin.close()
        except OSError:                  # the watchdog is gone already (killed)
            pass


def end(watched: dict[int, int], grace_s: float = GRACE_S) -> None:
    """SIGTERM each watched process still running (the same start time), SIGKILL after grace_s."""
    alive = lambda: [pid for pid, start in watched.items() if start_time(pid) == start]
    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 0.0)):
        for pid in alive():
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.monotonic() + wait
        while alive() and time.monotonic() < deadline:
            time.sleep(0.05)


def main() -> None:
    watched = {}
    for line in sys.stdin:               # until the driver's end of the pipe closes
        pid, start = map(int, line.split())
        watched[pid] = start
    end(watched)


if __name__ == "__main__":
    main()
