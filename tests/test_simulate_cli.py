"""`musclegait simulate` end to end: the JSON outcome, a run file that the browser reads, errors."""
import json

import numpy as np
import pytest

from optimize.cli import main
from storage.reader import Run


def test_simulate_prints_the_outcome_as_json(capsys):
    assert main(["simulate", "fWalk", "--duration", "0.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("survived", "failure", "failure_time", "distance", "mean_speed", "steps",
                "min_com_ratio", "max_heading_deviation"):
        assert key in out
    assert out["survived"] and out["failure"] is None and out["failure_time"] is None
    assert 0.5 < out["mean_speed"] < 1.5                  # fWalk starts at ~1.08 m/s forward
    assert out["min_com_ratio"] > 0.95


def test_simulate_out_writes_a_run_file_the_browser_reads(tmp_path, capsys):
    path = tmp_path / "fwalk.h5"
    assert main(["simulate", "fWalk", "--duration", "0.3", "--rate", "50", "--out", str(path)]) == 0
    run = Run(path)
    traj = run.rollout(0).trajectory
    assert len(traj["time"]) == 16                        # 0 .. 0.3 s at 50 Hz
    assert traj["body_pos"].shape[1:] == (15, 3)
    assert np.all(np.diff(traj["com"][:, 2]) > 0)         # walking forward (+z)
    assert main(["browse", str(path), "--json"]) == 0


def test_the_command_lines_own_process_writes_a_whole_run_file(tmp_path, capsys):
    """Run as its own process, main() leaves its objects out of the exit's collections
    (gc.freeze): the run file is still whole, and the outcome the same as in-process."""
    import subprocess
    import sys
    path = tmp_path / "fwalk.h5"
    argv = ["simulate", "fWalk", "--duration", "0.3", "--rate", "50", "--json"]
    out = subprocess.run([sys.executable, "-m", "optimize.cli", *argv, "--out", str(path)],
                         capture_output=True, text=True, check=True, timeout=900).stdout
    traj = Run(path).rollout(0).trajectory
    assert len(traj["time"]) == 16 and traj["body_pos"].shape[1:] == (15, 3)
    assert main(argv) == 0
    timing = ("wall_time", "realtime_factor", "out")
    own, here = json.loads(out), json.loads(capsys.readouterr().out)
    assert {k: v for k, v in own.items() if k not in timing} == {k: v for k, v in here.items() if k not in timing}


def test_simulate_out_logs_the_chosen_groups(tmp_path):
    path = tmp_path / "q.h5"
    assert main(["simulate", "fWalk", "--duration", "0.1", "--out", str(path), "--groups", "q_qd"]) == 0
    traj = Run(path).rollout(0).trajectory
    assert set(traj) == {"time", "q", "qd"} and traj["q"].shape[1] == 41


@pytest.mark.parametrize("args, message", [
    (["simulate", "noSuchGait"], "noSuchGait"),
    (["simulate", "fWalk", "--push", "torso,1,2"], "BODY,FX,FY,FZ,T0,DT"),
    (["simulate", "fWalk", "--push", "tail,1,0,0,0,0.1"], "no body 'tail'"),
    (["simulate", "fWalk", "--duration", "-1"], "--duration"),
    (["simulate", "fWalk", "--out", "{tmp}/x.h5", "--groups", "com,muscles"], "muscles"),
    (["simulate", "fWalk", "--duration", "0.1", "--out", "{tmp}/missing/dir/run.h5"], "no such directory"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    args = [a.format(tmp=tmp_path) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "missing").exists()


def test_a_simulate_that_fails_leaves_no_run_file_and_the_retry_writes_it(tmp_path, monkeypatch):
    import simkit
    path = tmp_path / "run.h5"
    rollout = simkit.rollout

    def broken(*args, **kwargs):
        raise ValueError("the simulator failed")
    monkeypatch.setattr(simkit, "rollout", broken)
    with pytest.raises(ValueError, match="the simulator failed"):
        main(["simulate", "fWalk", "--duration", "0.05", "--out", str(path)])
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(simkit, "rollout", rollout)
    assert main(["simulate", "fWalk", "--duration", "0.05", "--out", str(path)]) == 0
    assert Run(path).meta["n_rollouts"] == 1
