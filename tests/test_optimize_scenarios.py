"""Robust optimization: [[scenarios]] and [scenarios.random] in the experiment, candidates x
scenarios in one batch, aggregation, the run file's scenario records, browse/show grouped by
candidate, `musclegait evaluate`, bad input."""
import json
import math

import numpy as np
import pytest

from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.run import optimize, resume
from optimize.scenarios import Aggregate, parse_scenarios, scenario_jobs, split_jobs
from storage.reader import Run

SCENARIOS = """
[[scenarios]]
name = "nominal"
[[scenarios]]
name = "shove"
pushes = [{ body = "torso", force = [250, 0, 0], start = 0.05, duration = 0.15, phase = 0.2 }]
slope_deg = 2.0
target_speed = 1.3
[[scenarios]]
name = "rnd"
[scenarios.random]
count = 2
slope_deg = [-3, 3]
friction = [0.4, 0.9]
turn = { time = [0.05, 0.2], by_deg = [-10, 10] }
noise = { q = 0.01, qd = 0.02 }
"""

EXPERIMENT = """
name = "robust"
gait = "fWalk"
duration = 0.3
seed = 3
aggregate = { kind = "cvar", fraction = 0.5 }
[objective]
feedback_torque = 1.0
target_speed = { weight = 10.0, speed = 1.0 }
[[parameters]]
select = "pd.[lr]Knee.k?"
bounds = [0.5, 2.0]
relative = "factor"
[driver]
kind = "cma"
popsize = 4
stop = { generations = 2 }
[evaluator]
backend = "serial"
[logging]
groups = ["com"]
rate_hz = 20
""" + SCENARIOS


def experiment(*overrides, text=EXPERIMENT):
    return parse_experiment(text, "robust.toml", list(overrides))


def test_scenarios_are_read_and_drawn_once_from_the_seed():
    e = experiment()
    assert [s.name for s in e.scenarios] == ["nominal", "shove", "rnd-0", "rnd-1"]
    shove = e.scenarios[1]
    (push,) = shove.conditions.pushes
    assert (push.body, push.force, push.start, push.duration, push.phase) == ("torso", (250.0, 0.0, 0.0), 0.05, 0.15, 0.2)
    assert math.isclose(shove.conditions.slope, math.radians(2.0)) and shove.target_speed == 1.3
    assert e.scenarios[0].conditions == type(shove.conditions)()             # nominal: nothing
    again, other = experiment(), experiment("seed=4")
    assert again.scenarios == e.scenarios and other.scenarios[2:] != e.scenarios[2:]
    for s in e.scenarios[2:]:
        c = s.conditions
        assert abs(math.degrees(c.slope)) <= 3 and 0.4 <= c.friction <= 0.9
        assert 0.05 <= c.turn[0] <= 0.2 and abs(math.degrees(c.turn[1])) <= 10 and c.noise[:2] == (0.01, 0.02)
    assert e.scenarios[2].conditions.noise[2] != e.scenarios[3].conditions.noise[2]


def test_a_scenario_described_reads_back_as_itself():
    import tomli_w
    e = experiment()
    text = tomli_w.dumps({"scenarios": [{"name": s.name, **s.describe()} for s in e.scenarios]})
    back = parse_scenarios(__import__("tomllib").loads(text)["scenarios"], "x", 0.3, 99)
    for a, b in zip(e.scenarios, back):
        assert a.name == b.name and a.target_speed == b.target_speed
        ca, cb = a.conditions, b.conditions
        assert ca.pushes == cb.pushes and ca.friction == cb.friction and ca.noise == cb.noise
        assert np.allclose([ca.slope, ca.heading, *(ca.turn or ())], [cb.slope, cb.heading, *(cb.turn or ())])


def test_a_random_table_alone_generates_its_scenarios():
    text = EXPERIMENT.split("[[scenarios]]")[0] + "[scenarios.random]\ncount = 3\nslope_deg = [-1, 1]\n"
    assert [s.name for s in experiment(text=text).scenarios] == ["random-0", "random-1", "random-2"]


def test_aggregators_against_hand_values():
    F = np.array([[1.0, 4.0, 2.0, 8.0], [3.0, 3.0, 3.0, 3.0]])
    assert Aggregate("mean")(F).tolist() == [3.75, 3.0]
    assert Aggregate("worst")(F).tolist() == [8.0, 3.0]
    assert Aggregate("cvar", 0.5)(F).tolist() == [6.0, 3.0]                 # mean of 8 and 4
    assert Aggregate("cvar", 0.3)(F).tolist() == [6.0, 3.0]                 # ceil(1.2) = 2 worst
    assert Aggregate("cvar", 0.1)(F).tolist() == [8.0, 3.0]                 # at least one


def test_jobs_are_candidates_times_scenarios_candidate_major():
    X = np.arange(6.0).reshape(3, 2)
    J = scenario_jobs(X, 4)
    assert J.shape == (12, 3) and J[:4, :2].tolist() == [[0.0, 1.0]] * 4
    Xb, s = split_jobs(J)
    assert np.array_equal(Xb, np.repeat(X, 4, 0)) and s.tolist() == [0, 1, 2, 3] * 3


def table(path):
    """Every column of the rollouts, bit for bit (bytes, so that nan equals nan)."""
    r = Run(path).rollouts()
    return {k: r[k].tobytes() for k in ("id", "candidate", "scenario", "fitness", "rollout_fitness",
                                        "failure_time", "duration", "terms", "params")} | \
        {"failure": r["failure"].tolist()}


def test_every_candidate_runs_under_every_scenario_and_is_told_their_aggregate(tmp_path):
    out = tmp_path / "run.h5"
    reports = []
    summary = optimize(experiment(), out, progress=reports.append)
    run = Run(out)
    e = experiment()
    assert [s["name"] for s in run.scenarios()] == [s.name for s in e.scenarios]
    assert [s["conditions"] for s in run.scenarios()] == [s.describe() for s in e.scenarios]
    assert run.aggregate() == "cvar 0.5"
    r = run.rollouts()
    assert len(r) == 2 * 4 * 4 and r["scenario"].tolist() == [0, 1, 2, 3] * 8
    assert r["candidate"].tolist() == [c for c in range(8) for _ in range(4)]
    per = r["rollout_fitness"].reshape(8, 4)
    assert np.array_equal(r["fitness"].reshape(8, 4)[:, 0], e.aggregate(per))   # the driver's value
    assert summary.best_fitness == e.aggregate(per).min() and summary.scenarios == 4
    failed = int(np.sum(r["failure"][:16] != ""))
    assert reports[0].survived == (16 - failed, 16)
    rec = run.rollout(5)
    assert (rec.candidate, rec.scenario, rec.rollout_fitness) == (1, 1, r["rollout_fitness"][5])


def test_a_scenarios_target_speed_is_what_the_speed_term_aims_at():
    """The same rollout scored against the objective's 1.0 m/s and the scenario's 1.3 m/s:
    both terms are (v - target)² of one mean speed v."""
    import dataclasses
    from optimize.run import prepare
    from optimize.worker import simulate_chunk
    setup = prepare(experiment())
    shove = setup.spec.scenarios[1]
    spec = dataclasses.replace(setup.spec, record=None,
                               scenarios=(shove, dataclasses.replace(shove, target_speed=None)))
    own, default = (o.terms["target_speed"] for o in simulate_chunk(spec, scenario_jobs(setup.space.x0[None], 2)))
    v = [1.0 + sign * math.sqrt(default) for sign in (1, -1)]
    assert min(abs((x - 1.3) ** 2 - own) for x in v) < 1e-12 and own != default


def test_scenario_rollouts_are_the_same_on_every_worker_count_and_after_resume(tmp_path):
    optimize(experiment(), tmp_path / "serial.h5")
    optimize(experiment(), tmp_path / "process.h5", backend="process", workers=3)
    def ctrl_c(report):
        raise KeyboardInterrupt
    optimize(experiment(), tmp_path / "cut.h5", progress=ctrl_c)
    assert Run(tmp_path / "cut.h5").meta["committed_generations"] == 1
    resume(tmp_path / "cut.h5")
    a = table(tmp_path / "serial.h5")
    assert a == table(tmp_path / "process.h5") == table(tmp_path / "cut.h5")
    for rid in (0, 13, 30):
        t = [Run(tmp_path / f).rollout(rid).trajectory["com"] for f in ("serial.h5", "process.h5", "cut.h5")]
        assert np.array_equal(t[0], t[1]) and np.array_equal(t[0], t[2])


def test_browse_and_show_group_rollouts_by_candidate(tmp_path, capsys):
    out = tmp_path / "run.h5"
    optimize(experiment(), out)
    capsys.readouterr()
    assert main(["browse", str(out), "--json", "--limit", "3"]) == 0
    item = json.loads(capsys.readouterr().out)["runs"][0]
    s = item["summary"]
    r = Run(out).rollouts()
    assert (s["scenarios"], s["candidates"], s["aggregate"]) == (4, 8, "cvar 0.5")
    assert math.isclose(s["survival"], float(np.mean(r["failure"] == "")))
    cands = item["candidates"]
    assert len(cands) == 3 and [c["fitness"] for c in cands] == sorted(c["fitness"] for c in cands)
    for c in cands:
        assert [o["name"] for o in c["rollouts"]] == ["nominal", "shove", "rnd-0", "rnd-1"]
        assert c["survived"] == sum(not o["failure"] for o in c["rollouts"])
    assert main(["browse", str(out)]) == 0
    text = capsys.readouterr().out
    assert "scenarios 4 (fitness: cvar 0.5 over them), candidates 8" in text
    assert f"candidate {cands[0]['candidate']} (generation" in text
    assert main(["show", str(out), "--rollout", "6", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["scenario"]["name"] == "rnd-0" and d["candidate"]["candidate"] == 1
    assert [o["id"] for o in d["candidate"]["rollouts"]] == [4, 5, 6, 7]
    assert main(["show", str(out), "--rollout", "5"]) == 0
    text = capsys.readouterr().out
    assert "scenario shove (index 1): push torso (250, 0, 0) N at phase 0.20 from 0.05 s" in text
    assert "candidate 1 (generation 0, index 1)" in text


def test_the_progress_line_shows_the_survival_rate():
    from collections import Counter
    from optimize.commands.optimize_cmd import progress_line
    from optimize.run import GenerationReport
    r = GenerationReport(0, 2, 4, 1.0, 2.0, Counter(heading=4), 10.0, None, survived=(12, 16),
                         rollouts=16)
    assert "failed 4/16 (heading 4)  survived 12/16 scenario rollouts (75%)  10.0 rollouts/s" in progress_line(r)


def test_a_run_without_scenarios_keeps_the_old_layout(tmp_path):
    import h5py
    text = EXPERIMENT.split("[[scenarios]]")[0].replace('aggregate = { kind = "cvar", fraction = 0.5 }\n', "")
    out = tmp_path / "plain.h5"
    optimize(experiment("driver.stop.generations=1", text=text), out)
    with h5py.File(out) as f:
        assert "scenarios" not in f and "scenario" not in f["rollouts"]
    r = Run(out).rollouts()
    assert r["candidate"].tolist() == r["id"].tolist() and set(r["scenario"]) == {-1}
    assert np.array_equal(r["rollout_fitness"], r["fitness"]) and Run(out).scenarios() == []


HELD_OUT = """
duration = 0.3
seed = 11
[[scenarios]]
name = "nominal"
[[scenarios]]
name = "held"
[scenarios.random]
count = 3
pushes = [{ body = "torso", force = [[-300, 300], 0, 0], phase = [0, 1], start = [0.0, 0.1], duration = 0.15 }]
slope_deg = [-3, 3]
"""


def test_evaluate_a_gait_and_a_runs_best_candidate(tmp_path, capsys):
    held = tmp_path / "held.toml"
    held.write_text(HELD_OUT)
    assert main(["evaluate", "fWalk", "--scenarios", str(held), "--backend", "serial", "--json"]) == 0
    gait = json.loads(capsys.readouterr().out)
    assert gait["scenarios"] == 4 and [o["scenario"] for o in gait["outcomes"]][:2] == ["nominal", "held-0"]
    assert gait["survived"] == sum(o["survived"] for o in gait["outcomes"])
    assert math.isclose(gait["survival_rate"], gait["survived"] / 4)
    assert math.isclose(gait["mean_fitness"], np.mean([o["fitness"] for o in gait["outcomes"]]))
    # the nominal scenario is the gait's own undisturbed rollout: simulate's objective
    assert main(["simulate", "fWalk", "--duration", "0.3", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert gait["outcomes"][0]["terms"]["feedback_torque"] == sim["feedback_torque"]
    assert main(["evaluate", "fWalk", "--scenarios", str(held), "--workers", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["outcomes"] == gait["outcomes"]
    out = tmp_path / "run.h5"
    optimize(experiment(), out)
    assert main(["evaluate", str(out), "--rollout", "best", "--scenarios", str(held), "--backend", "serial"]) == 0
    text = capsys.readouterr().out
    best = Run(out).best_id()
    assert text.startswith(f"{out} rollout {best} under 4 scenarios of {held} (0.3 s each)")
    assert "survived " in text and "held-2" in text


BAD = [
    ('pushes = [{ body = "tail", force = [1, 0, 0], start = 0.1, duration = 0.1 }]', "no body 'tail'"),
    ('pushes = [{ body = "torso", force = [1, 0, 0], start = 0.5, duration = 0.1 }]',
     "pushes[0].start: is outside the rollout [0, 0.3) s"),
    ("slope_deg = 31.0", "slope_deg: must be within ±30°"),
    ('pushes = [{ body = "torso", force = [1, 0], start = 0.1, duration = 0.1 }]', "must be [x, y, z]"),
]


@pytest.mark.parametrize("line, message", BAD)
def test_bad_scenarios_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, line, message):
    exp = tmp_path / "bad.toml"
    exp.write_text(EXPERIMENT.split("[[scenarios]]")[0] + f'[[scenarios]]\nname = "x"\n{line}\n')
    out = tmp_path / "run.h5"
    assert main(["optimize", str(exp), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()
    held = tmp_path / "held.toml"                       # the same in an evaluate file
    held.write_text(f'duration = 0.3\n[[scenarios]]\nname = "x"\n{line}\n')
    assert main(["evaluate", "fWalk", "--scenarios", str(held)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.split("[[scenarios]]")[0] + "scenarios = []\n", "an empty scenario set"),
    (lambda t: t.replace('{ kind = "cvar", fraction = 0.5 }', '"median"'), "unknown aggregator 'median'"),
    (lambda t: t.replace("count = 2", "count = 0"), "count: must be an integer in [1, 1000]"),
    (lambda t: t.replace("slope_deg = [-3, 3]", "slope_deg = [3, -3]"), "lo > hi"),
    (lambda t: t.replace("slope_deg = [-3, 3]", "slope_deg = [-3, 45]"), "must be within ±30°"),
])
def test_bad_scenario_sets_are_one_line_exit_2(tmp_path, capsys, edit, message):
    exp = tmp_path / "bad.toml"
    text = edit(EXPERIMENT)
    if "scenarios = []" in text:                        # top-level keys before the tables
        text = "scenarios = []\n" + text.replace("scenarios = []\n", "")
    exp.write_text(text)
    assert main(["optimize", str(exp), "--out", str(tmp_path / "run.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "run.h5").exists()


def test_the_shipped_held_out_set_is_new_to_the_example_experiment():
    from pathlib import Path
    from optimize.evaluate import _gait_spec, _with_scenarios
    from optimize.experiment import load_experiment
    root = Path(__file__).parents[1] / "experiments"
    train = load_experiment(root / "fwalk_robust_cma.toml").scenarios
    spec, _, _, gait = _gait_spec("fWalk", "torque")
    held, aggregate = _with_scenarios(spec, (root / "scenarios" / "heldout_pushes_slopes.toml").read_text(),
                                      "held-out", gait)
    assert len(held.scenarios) == 50 and len(train) == 16 and aggregate.kind == "mean"
    assert held.failures == load_experiment(root / "fwalk_robust_cma.toml").failures
    seen = {s.conditions for s in train}
    assert not any(s.conditions in seen for s in held.scenarios)
    for s in held.scenarios:
        (p,) = s.conditions.pushes
        assert abs(p.force[0]) <= 200 and 1.0 <= p.start <= 3.0 and abs(math.degrees(s.conditions.slope)) <= 3
