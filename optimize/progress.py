"""Progress of long work, for a person watching it.

`clock(seconds)` writes a duration as m:ss or h:mm:ss: every progress line's ETA and the
summaries' wall times. `ProgressLine` keeps one line on stderr rewritten in place while a
simulation runs (simulated seconds, rate, ETA), on a terminal only (`wanted`) and only once
the work has run `after_s` seconds: short work, `--json` and piped output stay silent.
`optimize` instead prints one line per generation, whatever stderr is (a log a file keeps).
"""
from __future__ import annotations

import sys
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
    the rate (simulated seconds per wall second) counts from the first update.
    `count` (done, of) adds a count before the seconds, e.g. rollouts 12/50."""

    def __init__(self, total: float, *, count_name: str = "", stream=None, after_s: float = 2.0,
                 every_s: float = 0.25, now=time.monotonic):
        self.total, self.count_name = total, count_name
        self.stream = sys.stderr if stream is None else stream
        self.after_s, self.every_s, self.now = after_s, every_s, now
        self.next_draw = now() + after_s
        self.first = None                            # (wall time, done, count) at the first update
        self.width = 0                               # of the line on the screen (0: none)

    def update(self, done: float, count: tuple[int, int] | None = None) -> None:
        t = self.now()
        if self.first is None:                       # the rate counts from here: not the
            self.first = (t, done, count[0] if count else 0)   # start-up before the first report
        if t < self.next_draw or t == self.first[0]:         # no pace to show yet
            return
        self.next_draw = t + self.every_s
        self._draw(self.text(done, t, count))

    def text(self, done: float, t: float, count=None) -> str:
        """At wall time t, e.g. simulated 4.2 of 20.0 s, 2.1x real time, ETA 0:08. With a count,
        the ETA is the count's (rollouts that fail end early: fewer seconds are left than
        the total says)."""
        t0, done0, count0 = self.first
        rate = (done - done0) / (t - t0) if t > t0 else 0.0
        left = (self.total - done) / rate if rate > 0 else None
        if count:
            per_s = (count[0] - count0) / (t - t0) if t > t0 else 0.0
            left = (count[1] - count[0]) / per_s if per_s > 0 else None
        eta = f"ETA {clock(left)}" if left is not None else "ETA -"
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

    def __init__(self, line: ProgressLine):
        self.line = line

    def update(self, model, obs) -> None:
        self.line.update(obs.t)

    def result(self) -> dict:
        return {}
