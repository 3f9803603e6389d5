"""Numbers from the command line are finite and in range (one line naming the option, exit 2,
nothing written), and every `--json` output is strict JSON: no NaN or Infinity, null instead."""
import json
import math

import pytest

from optimize.cli import main
from optimize.commands.optimize_cmd import print_summary
from optimize.run import RunSummary
from storage import synthetic


def strict_json(text: str):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture
def run_file(tmp_path):
    path = tmp_path / "run.h5"
    synthetic.write_run(path, generations=1, groups=["body_poses", "com"])
    return path


SIM = ["simulate", "fWalk", "--duration", "0.2", "--out", "{tmp}/s.h5"]
CHEAP = ["--set", "duration=0.1", "--set", "driver.popsize=2", "--backend", "serial"]
BAD = [   # (argv, the option the error names); short rollouts in case one slips through
    (["simulate", "fWalk", "--duration", "nan"], "--duration"),
    (["simulate", "fWalk", "--duration", "inf"], "--duration"),
    (["simulate", "fWalk", "--duration", "0"], "--duration"),
    ([*SIM[:4], "--heading", "nan"], "--heading"),
    ([*SIM[:4], "--heading", "-inf"], "--heading"),
    ([*SIM, "--rate", "inf"], "--rate"),
    ([*SIM, "--rate", "-5"], "--rate"),
    ([*SIM, "--push", "torso,nan,0,0,0.1,0.1"], "--push"),
    ([*SIM, "--push", "torso,1,inf,0,0.1,0.1"], "--push"),
    ([*SIM, "--push", "torso,1,0,0,1,-0.1"], "--push"),
    ([*SIM, "--push", "torso,1,0,0,-1,0.1"], "--push"),
    ([*SIM, "--push", "torso,1,0,0,nan,0.1"], "--push"),
    (["optimize", *CHEAP, "--out", "{tmp}/o.h5", "--generations", "0"], "--generations"),
    (["optimize", *CHEAP, "--out", "{tmp}/o.h5", "--workers", "-1"], "--workers"),
    (["optimize", *CHEAP, "--out", "{tmp}/o.h5", "--set", "dt=nan"], "dt"),
    (["optimize", *CHEAP, "--out", "{tmp}/o.h5", "--set", "parameters.0.bounds=[0.5, inf]"],
     "bounds"),
    (["resume", "{run}", "--generations", "-3"], "--generations"),
    (["resume", "{run}", "--workers", "-2"], "--workers"),
    (["browse", "{run}", "--limit", "-1"], "--limit"),
    (["replay", "{run}", "--out", "{tmp}/r.png", "--fps", "inf"], "--fps"),
    (["replay", "{run}", "--out", "{tmp}/r.png", "--fps", "nan"], "--fps"),
    (["replay", "{run}", "--out", "{tmp}/r.png", "--time", "nan"], "--time"),
    (["replay", "{run}", "--out", "{tmp}/r.png", "--time", "-1"], "--time"),
    (["bench", "--repeat", "0"], "--repeat"),
    (["bench", "--steps", "-1"], "--steps"),
    (["bench", "--batch", "16,0"], "--batch"),
]


@pytest.mark.parametrize("argv, option", BAD, ids=[" ".join(a[:1] + a[-2:]) for a, _ in BAD])
def test_bad_numbers_are_one_line_exit_2_and_write_nothing(tmp_path, run_file, capsys, monkeypatch,
                                                          argv, option):
    monkeypatch.chdir(tmp_path)
    argv = [a.format(tmp=tmp_path, run=run_file) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"musclegait {argv[0]}: error: ") and err.count("\n") == 1, err
    assert option in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")       # the overflow is the point
def test_simulate_json_has_null_where_the_outcome_is_not_a_number(capsys):
    """A push of 10^12 N makes the state diverge: the distance and speed are NaN inside."""
    assert main(["simulate", "fWalk", "--push", "torso,1e12,0,0,0.01,0.1", "--duration", "0.1",
                 "--json"]) == 0
    out = strict_json(capsys.readouterr().out)
    assert out["failure"] == "diverged" and out["distance"] is None and out["mean_speed"] is None


def test_run_summaries_and_browser_json_are_strict(run_file, capsys):
    summary = RunSummary("r.h5", "interrupted", 0, 0, 0, math.inf, {"kp": math.nan}, {}, math.nan)
    print_summary(summary, as_json=True)
    out = strict_json(capsys.readouterr().out)
    assert (out["best_fitness"], out["best_params"], out["wall_s"]) == (None, {"kp": None}, None)
    for argv in (["browse", str(run_file), "--json"], ["show", str(run_file), "--json"]):
        assert main(argv) == 0
        strict_json(capsys.readouterr().out)


def test_bench_json_rows_are_strict(capsys):
    assert main(["bench", "--kinds", "passive,fwalk", "--batch", "1", "--steps", "2000", "--repeat", "1",
                 "--json"]) == 0
    rows = [strict_json(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["kind"], r["engine"], r["batch"]) for r in rows] == [
        ("passive", "compiled", 1), ("passive", "numpy", 1), ("fwalk", "compiled", 1), ("fwalk", "numpy", 1)]
    assert all(r["steps_per_s"] > 0 for r in rows)
    # a walking row's rate over the passive row's of the same engine
    for walk, passive in ((rows[2], rows[0]), (rows[3], rows[1])):
        assert walk["of_passive"] == walk["steps_per_s"] / passive["steps_per_s"]


def test_dumps_takes_numpy_scalars_and_non_numbers_and_plain_values_need_no_storage():
    """NumPy scalars become Python numbers and nan/inf null, as before; plain values are written
    without importing storage (h5py: 40 ms of a `simulate --json`)."""
    import subprocess
    import sys
    import numpy as np
    from optimize.cli_values import dumps
    mixed = {"f": np.float64(0.1), "i": np.int64(3), "b": [np.bool_(True), 1.5], "n": math.nan,
             "inf": np.float32(math.inf), "s": "x"}
    assert strict_json(dumps(mixed)) == {"f": 0.1, "i": 3, "b": [True, 1.5], "n": None, "inf": None, "s": "x"}
    assert dumps({"f": np.float64(0.1)}) == dumps({"f": 0.1}) == '{"f": 0.1}'
    probe = ("import sys; from optimize.cli_values import dumps; print(dumps({'a': 1.5, 'b': [None, 'x']})); "
             "print(sorted(m for m in sys.modules if m.startswith(('storage', 'h5py', 'numpy'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == ['{"a": 1.5, "b": [null, "x"]}', "[]"]
