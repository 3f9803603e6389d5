"""The progress line of long work: on a terminal only, from 2 s on, with a rate and an ETA that
agree with the work's pace; nothing when piped or with --json."""
from __future__ import annotations

import io
import json
import os
import pty
import select
import subprocess
import sys

import pytest

from optimize.progress import ProgressLine, clock, wanted


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_clock_writes_minutes_and_hours():
    assert [clock(s) for s in (0, 59.4, 61, 3599, 3600, 3725)] == \
        ["0:00", "0:59", "1:01", "59:59", "1:00:00", "1:02:05"]


def test_the_line_waits_then_shows_the_pace_and_what_is_left():
    now, out = FakeClock(), io.StringIO()
    line = ProgressLine(20.0, stream=out, now=now)
    now.t += 0.5                          # start-up: the first report comes 0.5 s in
    line.update(0.0)
    for _ in range(2):                    # 2 simulated seconds per wall second, up to 1.5 s
        now.t += 0.5
        line.update(2 * (now.t - 100.5))
    assert out.getvalue() == ""           # short work says nothing
    now.t = 100.5 + 4.0                   # 2.0 s after it was made, 4 s into the work: 8 of 20 s
    line.update(8.0)
    # the rate counts from the first report (2 s/s), the ETA is what is left at that rate (6 s)
    assert out.getvalue() == "\rsimulated 8.0 of 20.0 s, 2.0x real time, ETA 0:06"
    now.t += 0.1                          # redrawn at most every 0.25 s
    line.update(8.2)
    assert out.getvalue().count("\r") == 1
    now.t += 0.5                          # 9.2 s simulated in 4.6 s: 2 s/s, 5.4 s left
    line.update(9.2)
    last = out.getvalue().split("\r")[-1]
    assert last == "simulated 9.2 of 20.0 s, 2.0x real time, ETA 0:05"
    width = len(last)
    line.close()                          # cleared: the outcome prints on a clean line
    assert out.getvalue().endswith("\r" + " " * width + "\r")


def test_a_count_names_what_it_counts():
    now, out = FakeClock(), io.StringIO()
    line = ProgressLine(50.0, count_name="rollouts", stream=out, after_s=0.0, now=now)
    line.update(0.0, count=(0, 5))
    now.t += 2.0
    line.update(20.0, count=(2, 5))
    assert out.getvalue().split("\r")[-1] == "rollouts 2/5, simulated 20.0 of 50.0 s, 10.0x real time, ETA 0:03"


def test_a_line_never_shown_is_not_cleared():
    out = io.StringIO()
    line = ProgressLine(10.0, stream=out)
    line.update(1.0)
    line.close()
    assert out.getvalue() == ""


def test_not_wanted_with_json_or_off_a_terminal():
    assert not wanted(as_json=True)
    assert not wanted() or (sys.stdout.isatty() and sys.stderr.isatty())


# ------------------------------------------------------------------ the commands, end to end

# 60 s of walking: longer than 2 s of wall time at 20x real time (a quiet machine) too
SIMULATE = [sys.executable, "-m", "optimize.cli", "simulate", "fWalk", "--duration", "300"]   # ~5 s


def on_a_terminal(argv: list[str]) -> tuple[str, int]:
    """(what argv wrote, exit status) with stdout and stderr both a pseudo-terminal, read until
    argv exits (not until the pty closes: a worker pool's processes may hold it a while)."""
    pid, fd = pty.fork()
    if pid == 0:                          # the child: its stdio is the pty
        os.execv(argv[0], argv)
    out, status = bytearray(), None
    while status is None:
        ready = select.select([fd], [], [], 0.1)[0]
        if ready and (data := _read(fd)):
            out.extend(data)
            continue
        done, code = os.waitpid(pid, os.WNOHANG)
        if done:
            status = code
            while select.select([fd], [], [], 0.1)[0] and (data := _read(fd)):
                out.extend(data)
    os.close(fd)
    return out.decode(), os.waitstatus_to_exitcode(status)


def _read(fd: int) -> bytes:
    try:
        return os.read(fd, 4096)
    except OSError:                       # EIO: every process closed the pty
        return b""


@pytest.mark.timeout(300)
def test_simulate_shows_a_progress_line_on_a_terminal_and_clears_it():
    text, code = on_a_terminal(SIMULATE)
    assert code == 0
    drawn = [part for part in text.split("\r") if part.startswith("simulated ")]
    assert drawn, text                    # longer than 2 s: the line was drawn
    for part in drawn:
        done, _, total = part.split(",")[0].removeprefix("simulated ").removesuffix(" s").partition(" of ")
        assert 0 <= float(done) <= float(total) == 300.0
        assert "x real time, ETA " in part
    summary = text[text.index("fWalk (torque)"):]
    assert summary.startswith("fWalk (torque): survived over 300.00 s")   # on a cleared line
    assert "simulated " not in summary


@pytest.mark.timeout(300)
def test_simulate_piped_or_json_shows_no_progress():
    piped = subprocess.run(SIMULATE, capture_output=True, text=True, check=True)
    assert "\r" not in piped.stdout + piped.stderr and piped.stderr == ""
    assert piped.stdout.startswith("fWalk (torque): survived")
    text, code = on_a_terminal(SIMULATE + ["--json"])
    assert code == 0 and "simulated " not in text
    assert json.loads(text.splitlines()[0])["simulated"] == pytest.approx(300.0)


# ------------------------------------------------------------------ optimize's generation line

def test_the_generation_line_shows_finished_rollouts_never_a_penalty(tmp_path):
    """best and median are the finished rollouts' (read back from the run file), the failed
    ones a count of all; a generation where none finished shows "-"."""
    import numpy as np
    from optimize.commands.optimize_cmd import progress_line
    from optimize.run import optimize
    from storage.reader import Run
    from test_optimize_run import cheap_rollouts, experiment
    reports = []
    optimize(experiment(), tmp_path / "run.h5", fn=cheap_rollouts, progress=reports.append)
    r = Run(tmp_path / "run.h5").rollouts()
    best = None
    assert len(reports) == 4
    for g, report in enumerate(reports):
        rows = r["generation"] == g
        ok = rows & (r["failure"] == "")
        assert sum(report.failures.values()) == int(np.sum(rows & ~ok)) and report.rollouts == 6
        if ok.any():
            assert report.median == float(np.median(r["fitness"][ok]))
            best = min(best if best is not None else np.inf, float(r["fitness"][ok].min()))
        else:
            assert report.median is None
        assert report.best == best
        line = progress_line(report)
        assert f"failed {int(np.sum(rows & ~ok))}/6" in line
        assert f"median {'-' if report.median is None else f'{report.median:.6g}'}" in line
    penalty = experiment().penalty
    assert any(report.failures for report in reports)        # the test has failed rollouts...
    for report in reports:                                    # ...none of which is shown
        assert all(abs(float(word) - penalty) > 1e3 for word in progress_line(report).split()
                   if word.replace(".", "").replace("e+", "").isdigit())


# ------------------------------------------------------------------ from worker processes

def test_a_batch_tells_the_driver_its_rollout_seconds():
    """What a Sender says adds up: 3 rollouts of 1 s, one failing at 0.5 s, simulated 2.5
    rollout-seconds; the line counts the failed one done and shrinks the total to 2.5 s."""
    import time
    from types import SimpleNamespace
    from optimize.progress import Receiver, Sender
    out = io.StringIO()
    receiver = Receiver(ProgressLine(3.0, count_name="rollouts", stream=out, after_s=0.0,
                                     every_s=0.0), jobs=3, duration=1.0)
    sender = Sender(receiver.address, rows=3, duration=1.0, every_s=0.0)
    for t, alive in ((0.0, 3), (0.5, 3), (0.75, 2), (1.0, 2)):
        sender.update(None, SimpleNamespace(t=t, rows=list(range(alive))))
        time.sleep(0.05)
    sender.result()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and list(receiver.batches.values()) != [(2.5, 0.0, 3, 0)]:
        time.sleep(0.05)
    (key, word), = receiver.batches.items()
    assert word == (2.5, 0.0, 3, 0) and key.startswith(f"{os.getpid()}.")
    receiver._draw()
    assert out.getvalue().split("\r")[-1].startswith("rollouts 3/3, simulated 2.5 of 2.5 s, ")
    receiver.close()
    assert out.getvalue().endswith("\r")                 # cleared at the end


SCENARIOS = """
duration = 1.0
seed = 3
[[scenarios]]
name = "pushed"
[scenarios.random]
count = 6
pushes = [{ body = "torso", force = [[-300, 300], 0, 0], phase = [0, 1], start = [0.2, 0.5], duration = 0.1 }]
"""


@pytest.mark.timeout(600)
def test_the_progress_line_leaves_evaluate_s_outcomes_as_they_are(tmp_path):
    from optimize.evaluate import evaluate
    (tmp_path / "s.toml").write_text(SCENARIOS)
    plain = evaluate("fWalk", str(tmp_path / "s.toml"), workers=2)
    shown = evaluate("fWalk", str(tmp_path / "s.toml"), workers=2, progress=True)
    assert shown == plain


EVALUATE = [sys.executable, "-m", "optimize.cli", "evaluate", "fWalk", "--scenarios",
            "experiments/scenarios/heldout_pushes_slopes.toml", "--workers", "2"]   # 50 x 5 s


@pytest.mark.timeout(600)
def test_evaluate_shows_rollouts_and_seconds_on_a_terminal():
    text, code = on_a_terminal(EVALUATE)
    assert code == 0
    drawn = [part for part in text.split("\r") if part.startswith("rollouts ")]
    assert drawn, text
    counts, totals = [], []
    for part in drawn:
        count, seconds, pace, eta = part.split(", ")
        done, of = map(int, count.removeprefix("rollouts ").split("/"))
        simulated, total = map(float, seconds.removeprefix("simulated ").removesuffix(" s").split(" of "))
        assert of == 50 and 0 <= done <= 50 and 0 < simulated <= total <= 250.0
        assert pace.endswith("x real time") and eta.startswith("ETA ")
        counts.append(done), totals.append(total)
    assert counts == sorted(counts)                      # rollouts end, none comes back
    assert totals == sorted(totals, reverse=True)        # failures shorten what is left
    assert text[text.index("fWalk under 50 scenarios"):].count("rollouts ") == 0
