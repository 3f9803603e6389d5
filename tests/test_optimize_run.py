"""The optimization loop end to end: run files, reproducibility across backends, checkpoint and
resume, Ctrl-C, killed workers, the CLI. A cheap stand-in rollout function keeps most tests
fast; the tests marked `simulator` run the real simkit rollouts (short ones)."""
import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.run import _trajectory_kept, optimize, resume
from optimize.worker import score, simulate_chunk
from storage.reader import Run

EXPERIMENT = """
name = "cheap"
gait = "fWalk"
duration = 0.3
seed = 4
[objective]
feedback_torque = 1.0
effort = 0.001
[[parameters]]
select = "pd.[lr]Knee.k?"
bounds = [0.5, 2.0]
relative = "factor"
[[parameters]]
select = "knot.SWING_Hip.x.*"
bounds = [-0.2, 0.2]
relative = "offset"
precision = 0.01
[driver]
kind = "cma"
popsize = 6
stop = { generations = 4 }
[evaluator]
backend = "serial"
[logging]
subset = "none"
"""


def experiment(*overrides):
    return parse_experiment(EXPERIMENT, "cheap.toml", list(overrides))


def cheap_rollouts(spec, X):
    """Stand-in for simulate_chunk: a smooth function of the normalized parameters, some rows
    failing (com_drop, earlier when worse) and some NaN (diverged), scored like real rollouts."""
    outcomes = []
    for x in X:
        z = (x - spec.space.x0) / spec.space.scale
        value = float(np.sum(z**2) + np.sin(7 * z).sum())
        terms = {name: value + i for i, name in enumerate(spec.objective)}
        if z[1] > 0.1:
            terms = dict.fromkeys(terms, math.nan)
        failed = z[0] > 0.1
        result = SimpleNamespace(terms=terms, failure="com_drop" if failed else "",
                                 failure_time=spec.duration / (1 + abs(value)) if failed else math.nan,
                                 duration=spec.duration, trajectory=None)
        outcomes.append(score(result, spec, 0.0))
    return outcomes


ROLLOUT_FNS = {"cheap": cheap_rollouts, "real": simulate_chunk}


def kill_first_call(marker, spec, X, inner="cheap"):
    """SIGKILL the calling process on the first call (in any process: a marker file says it
    happened); after that, ROLLOUT_FNS[inner]."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        return ROLLOUT_FNS[inner](spec, X)
    os.kill(os.getpid(), signal.SIGKILL)


def interrupt(spec, X):
    raise KeyboardInterrupt


def broken(spec, X):
    raise ValueError("simulator bug")


def stop_after(n):
    """A progress callback that presses Ctrl-C once n generations are committed."""
    def progress(report):
        if report.generation + 1 == n:
            raise KeyboardInterrupt
    return progress


def rollouts(path):
    """What must be identical between runs: (params (N, D), fitness (N,), failures (N,))."""
    r = Run(path).rollouts()
    return r["params"], r["fitness"], r["failure"].tolist()


def same(a, b):
    return np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_a_run_logs_every_rollout_with_its_checkpoint(tmp_path):
    out = tmp_path / "run.h5"
    reports = []
    summary = optimize(experiment(), out, fn=cheap_rollouts, progress=reports.append)
    run = Run(out)
    meta, gens, rows = run.meta, run.generations(), run.rollouts()
    assert summary.stop == "generations" and summary.generations == 4 == meta["committed_generations"]
    assert len(rows) == 24 and rows["id"].tolist() == list(range(24))
    assert rows["generation"].tolist() == [g for g in range(4) for _ in range(6)]
    assert meta["param_names"][0] == "pd.lKnee.kp" and len(meta["param_names"]) == 10
    assert meta["term_names"] == ["feedback_torque", "effort"] and meta["seed"] == 4
    assert parse_experiment(meta["experiment_text"]).driver.popsize == 6
    assert np.isfinite(rows["fitness"]).all() and {"com_drop", "diverged"} <= set(rows["failure"])
    assert summary.best_fitness == rows["fitness"].min()
    assert [r.generation for r in reports] == [0, 1, 2, 3] and reports[-1].evaluations == 24
    assert [run.checkpoint(g).attrs["fields"]["generation"] for g in range(4)] == [1, 2, 3, 4]
    assert all(run.checkpoint(g).arrays["es.C"].shape == (10, 10) for g in range(4))
    assert gens["n_rollouts"].tolist() == [6] * 4


def test_two_identical_runs_store_the_same_checkpoint_state(tmp_path):
    for name in ("a.h5", "b.h5"):
        optimize(experiment(), tmp_path / name, fn=cheap_rollouts)
    a, b = Run(tmp_path / "a.h5"), Run(tmp_path / "b.h5")
    for g in range(4):
        (arrays_a, attrs_a), (arrays_b, attrs_b) = a.checkpoint(g), b.checkpoint(g)
        assert attrs_a == attrs_b and arrays_a.keys() == arrays_b.keys()
        assert all(arrays_a[k].tobytes() == arrays_b[k].tobytes() for k in arrays_a)


@pytest.mark.parametrize("kind", ["cma", "random"])
def test_two_plus_resumed_two_generations_equal_four_straight(tmp_path, kind):
    straight, split = tmp_path / "straight.h5", tmp_path / "split.h5"
    optimize(experiment(f"driver.kind={kind}", *(["driver.sigma0=0.3"] if kind == "cma" else [])),
             straight, fn=cheap_rollouts)
    exp = experiment(f"driver.kind={kind}", *(["driver.sigma0=0.3"] if kind == "cma" else []),
                     "driver.stop.generations=2")
    assert optimize(exp, split, fn=cheap_rollouts).generations == 2
    np.random.seed(12345)                                # the drivers do not use the global RNG
    summary = resume(split, generations=2, fn=cheap_rollouts)
    assert summary.generations == 4 and summary.stop == "generations"
    assert same(rollouts(straight), rollouts(split))


def test_ctrl_c_keeps_committed_generations_and_resume_finishes_the_run(tmp_path):
    straight, cut = tmp_path / "straight.h5", tmp_path / "cut.h5"
    optimize(experiment(), straight, fn=cheap_rollouts)
    summary = optimize(experiment(), cut, fn=cheap_rollouts, progress=stop_after(2))
    assert summary.stop == "interrupted" and Run(cut).meta["committed_generations"] == 2
    assert resume(cut, fn=cheap_rollouts).generations == 4          # up to the stored stop rule
    assert same(rollouts(straight), rollouts(cut))
    again = resume(cut, fn=cheap_rollouts)
    assert (again.stop, again.generations, again.new_generations) == ("generations", 4, 0)


def slow_cheap_rollouts(spec, X):
    time.sleep(0.3)
    return cheap_rollouts(spec, X)


def test_a_sigkilled_optimizer_resumes_bit_identically(tmp_path):
    straight, killed = tmp_path / "straight.h5", tmp_path / "killed.h5"
    optimize(experiment("driver.stop.generations=8"), straight, fn=cheap_rollouts)
    script = (f"import sys; sys.path.insert(0, {os.path.dirname(__file__)!r}); "
              "from test_optimize_run import experiment, optimize, slow_cheap_rollouts; "
              f"optimize(experiment('driver.stop.generations=8'), {str(killed)!r}, fn=slow_cheap_rollouts)")
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline, committed = time.monotonic() + 120, 0
    while committed < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
        try:
            committed = Run(killed).meta["committed_generations"]
        except MusclegaitError:
            pass                                       # not created yet
    proc.kill()
    proc.wait()
    assert 2 <= Run(killed).meta["committed_generations"] < 8
    assert resume(killed, fn=cheap_rollouts).generations == 8
    assert same(rollouts(straight), rollouts(killed))


def kill_in_first_generation(out, *overrides, inner="cheap"):
    """Run `optimize` in a child process that SIGKILLs itself in its first rollout call: a run
    file with no committed generation, as `kill -9` in the first generation leaves it."""
    script = (f"import functools, sys; sys.path.insert(0, {os.path.dirname(__file__)!r}); "
              "from test_optimize_run import experiment, kill_first_call, optimize; "
              f"kill = functools.partial(kill_first_call, {str(out) + '.marker'!r}, inner={inner!r}); "
              f"optimize(experiment(*{list(overrides)!r}), {str(out)!r}, fn=kill)")
    proc = subprocess.run([sys.executable, "-c", script])
    assert proc.returncode == -signal.SIGKILL
    assert Run(out).meta["committed_generations"] == 0


def test_a_run_killed_in_its_first_generation_resumes_from_the_start(tmp_path, capsys):
    straight, killed = tmp_path / "straight.h5", tmp_path / "killed.h5"
    optimize(experiment(), straight, fn=cheap_rollouts)
    kill_in_first_generation(killed)
    assert main(["optimize", "--out", str(killed)]) == 2      # refuses, pointing to resume
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"musclegait resume {killed}" in err and "from the start" in err
    summary = resume(killed, fn=cheap_rollouts)
    assert (summary.stop, summary.generations, summary.new_generations) == ("generations", 4, 4)
    a, b = rollouts(straight), rollouts(killed)
    assert same(a, b) and a[1].tobytes() == b[1].tobytes()    # fitness bit for bit


def test_optimize_out_on_an_existing_run_says_what_resume_does(tmp_path, capsys):
    out, text, sim = tmp_path / "run.h5", tmp_path / "notes.h5", tmp_path / "sim.h5"
    optimize(experiment("driver.stop.generations=2"), out, fn=cheap_rollouts)
    text.write_text("not a run\n")
    assert main(["simulate", "fWalk", "--duration", "0.05", "--out", str(sim)]) == 0
    capsys.readouterr()
    assert main(["optimize", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "2 committed generations" in err and f"musclegait resume {out}" in err
    for path, problem in [(text, "not an HDF5 file"), (sim, "simulate --out"),
                          (tmp_path, "not a file")]:
        assert main(["optimize", "--out", str(path)]) == 2
        err = capsys.readouterr().err
        assert problem in err and "resume" not in err and err.count("\n") == 1


def test_resume_of_a_simulate_file_says_it_holds_a_simulation(tmp_path, capsys):
    sim = tmp_path / "sim.h5"
    assert main(["simulate", "fWalk", "--duration", "0.05", "--out", str(sim)]) == 0
    capsys.readouterr()
    before = sim.read_bytes()
    assert main(["resume", str(sim)]) == 2
    err = capsys.readouterr().err
    assert err == (f"musclegait resume: error: {sim}: holds a simulation (`musclegait simulate "
                   "--out`, gait fWalk), not an optimization: nothing to resume (browse, plot, "
                   "replay or export it)\n")
    assert sim.read_bytes() == before


def test_same_seed_same_rollouts_on_serial_and_process_pools(tmp_path):
    results = []
    for backend, workers in [("serial", 0), ("process", 1), ("process", 2)]:
        out = tmp_path / f"{backend}{workers}.h5"
        optimize(experiment(), out, backend=backend, workers=workers, fn=cheap_rollouts)
        results.append(rollouts(out))
    assert same(results[0], results[1]) and same(results[0], results[2])


def test_same_seed_same_rollouts_on_ray(tmp_path):
    pytest.importorskip("ray")
    from ray import cloudpickle
    cloudpickle.register_pickle_by_value(sys.modules[__name__])   # pytest's sys.path is not Ray's
    optimize(experiment(), tmp_path / "serial.h5", fn=cheap_rollouts)
    optimize(experiment(), tmp_path / "ray.h5", backend="ray", workers=2, fn=cheap_rollouts)
    assert same(rollouts(tmp_path / "serial.h5"), rollouts(tmp_path / "ray.h5"))


def test_a_sigkilled_pool_worker_mid_generation_is_rerun_and_the_run_completes(tmp_path):
    optimize(experiment(), tmp_path / "serial.h5", fn=cheap_rollouts)
    fn = functools.partial(kill_first_call, str(tmp_path / "killed"))
    summary = optimize(experiment(), tmp_path / "killed.h5", backend="process", workers=2, fn=fn)
    assert (tmp_path / "killed").exists() and summary.generations == 4
    assert same(rollouts(tmp_path / "serial.h5"), rollouts(tmp_path / "killed.h5"))


def test_a_lost_pool_worker_is_said_in_one_line_and_counted_in_the_run_file(tmp_path, capsys):
    from optimize.commands.optimize_cmd import print_progress
    from storage.browse import format_summary, summary
    from test_optimize_evaluators import kill_once_the_others_are_done, killed_worker
    optimize(experiment(), tmp_path / "serial.h5", fn=cheap_rollouts)
    fn = functools.partial(kill_once_the_others_are_done, str(tmp_path), cheap_rollouts)
    reports = []
    result = optimize(experiment(), tmp_path / "killed.h5", backend="process", workers=2, fn=fn,
                      progress=reports.append)
    pid, rows = killed_worker(tmp_path)                 # popsize 6 in two chunks of 3
    assert rows == 3 and result.rerun_rollouts == 3
    assert same(rollouts(tmp_path / "serial.h5"), rollouts(tmp_path / "killed.h5"))
    assert Run(tmp_path / "killed.h5").generations()["rerun_rollouts"].tolist() == [3, 0, 0, 0]
    s = summary(Run(tmp_path / "killed.h5"))
    assert (s["rerun_rollouts"], s["rerun_by_generation"]) == (3, {0: 3})
    assert "re-run after a worker died: 3 rollouts (3 in generation 0)" in format_summary(s)
    print_progress(reports[0], quiet=True)              # said even under --quiet
    assert capsys.readouterr().err == (f"gen 1: lost worker process {pid} (killed by SIGKILL); "
                                       "3 rollouts re-run\n")
    print_progress(reports[1], quiet=True)
    assert capsys.readouterr().err == ""


def test_the_progress_of_a_generation_comes_once_it_is_committed(tmp_path, monkeypatch):
    """A progress line never names a generation that a kill right after it would lose (the
    commit made slow, so that the line would otherwise come first)."""
    from storage.writer import RunWriter
    commit, committed, seen = RunWriter._commit, [], []

    def slow_commit(self, batch):
        time.sleep(0.3)
        commit(self, batch)
        committed.append(batch["generation"])
    monkeypatch.setattr(RunWriter, "_commit", slow_commit)
    optimize(experiment("driver.stop.generations=3"), tmp_path / "run.h5", fn=cheap_rollouts,
             progress=lambda report: seen.append((report.generation, list(committed))))
    assert seen == [(0, [0]), (1, [0, 1]), (2, [0, 1, 2])]


def test_no_run_file_is_left_when_the_first_generation_never_completes(tmp_path):
    out = tmp_path / "run.h5"
    assert optimize(experiment(), out, fn=interrupt).stop == "interrupted"
    assert not out.exists()
    with pytest.raises(ValueError, match="simulator bug"):
        optimize(experiment(), out, fn=broken)
    assert not out.exists() and os.listdir(tmp_path) == []


def test_run_file_errors(tmp_path):
    out = tmp_path / "runs" / "run.h5"                   # its folder is created
    optimize(experiment("driver.stop.generations=1"), out, fn=cheap_rollouts)
    with pytest.raises(MusclegaitError, match="already exists"):
        optimize(experiment(), out, fn=cheap_rollouts)
    with pytest.raises(MusclegaitError, match="no such run file"):
        resume(tmp_path / "missing.h5", fn=cheap_rollouts)
    with pytest.raises(MusclegaitError, match="--generations must be >= 1"):
        resume(out, generations=0, fn=cheap_rollouts)
    with pytest.raises(MusclegaitError, match="--address is for the ray backend"):
        resume(out, address="auto", fn=cheap_rollouts)


def test_trajectory_subsets():
    F = np.array([3.0, 1.0, 2.0])
    assert _trajectory_kept("all", F).tolist() == [True, True, True]
    assert _trajectory_kept("best", F).tolist() == [False, True, False]
    assert _trajectory_kept("none", F).tolist() == [False, False, False]


@pytest.mark.parametrize("args, message", [
    (["optimize", "{tmp}/missing.toml"], "cannot read the experiment file"),
    (["optimize", "--set", "driver.popsize=1"], "driver.popsize: must be >= 2"),
    (["optimize", "--set", "parameters.0.select=pd.lhip.kp"], "no joint 'lhip'"),
    (["optimize", "--backend", "process", "--address", "auto"], "--address is for the ray backend"),
    (["optimize", "--backend", "ray", "--address", "127.0.0.1:1"], "no Ray cluster answers"),
    (["resume", "{tmp}/missing.h5"], "no such run file"),
])
def test_cli_errors_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    code = main([a.format(tmp=tmp_path) for a in args] + ["--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1 and err.startswith("musclegait ")
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


# --- with the real simulator -------------------------------------------------------------

def simulator():
    simkit = pytest.importorskip("simkit")
    if not hasattr(simkit, "rollout"):
        pytest.skip("simkit.rollout is not there yet")


REAL = ["duration=0.25", "driver.popsize=4", "parameters.1.select=knot.SWING_Hip.x.1"]


def test_real_rollouts_are_the_same_serially_on_two_workers_and_on_ray(tmp_path):
    simulator()
    exp = experiment(*REAL, "driver.stop.generations=1")
    optimize(exp, tmp_path / "serial.h5")
    optimize(exp, tmp_path / "process.h5", backend="process", workers=2)
    optimize(exp, tmp_path / "ray.h5", backend="ray", workers=2)
    a = rollouts(tmp_path / "serial.h5")
    assert same(a, rollouts(tmp_path / "process.h5")) and same(a, rollouts(tmp_path / "ray.h5"))
    assert np.isfinite(a[1]).all()


def test_real_resume_is_bit_identical(tmp_path):
    simulator()
    optimize(experiment(*REAL, "driver.stop.generations=3"), tmp_path / "straight.h5")
    optimize(experiment(*REAL, "driver.stop.generations=3"), tmp_path / "cut.h5", progress=stop_after(1))
    resume(tmp_path / "cut.h5", generations=2)
    assert same(rollouts(tmp_path / "straight.h5"), rollouts(tmp_path / "cut.h5"))


def test_real_run_killed_in_its_first_generation_resumes_bit_identically(tmp_path):
    simulator()
    exp = [*REAL, "driver.stop.generations=2"]
    optimize(experiment(*exp), tmp_path / "straight.h5")
    kill_in_first_generation(tmp_path / "killed.h5", *exp, inner="real")
    assert resume(tmp_path / "killed.h5").generations == 2
    a, b = rollouts(tmp_path / "straight.h5"), rollouts(tmp_path / "killed.h5")
    assert same(a, b) and a[1].tobytes() == b[1].tobytes()


def test_real_run_from_the_cli_logs_trajectories(tmp_path, capsys):
    simulator()
    out = tmp_path / "run.h5"
    code = main(["optimize", "--set", "duration=0.25", "--set", "driver.popsize=2", "--set",
                 "logging.subset=best", "--generations", "2", "--backend", "serial", "--seed", "3",
                 "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["generations"] == 2 and summary["stop"] == "generations"
    run = Run(out)
    assert run.meta["seed"] == 3
    assert run.meta["channels"] == ["time", "body_pos", "body_quat", "com", "com_vel", "torque",
                                    "foot_force", "foot_cop"]
    rows = run.rollouts()
    assert (rows["traj_length"] > 0).sum() == 2                  # each generation's best only
    best = run.best()
    assert best.trajectory["body_pos"].shape[1:] == (15, 3) and best.terms["feedback_torque"] > 0
    assert main(["resume", str(out), "--generations", "1", "--quiet"]) == 0
    assert Run(out).meta["committed_generations"] == 3


def test_a_chunk_larger_than_the_batch_limit_runs_as_batches_with_the_same_results(monkeypatch):
    """A worker runs a big chunk as consecutive simkit batches of BATCH_LIMIT (cache-sized);
    rows are independent, so the scores equal one batch's bit for bit."""
    simulator()
    from optimize import worker
    from optimize.run import prepare
    setup = prepare(experiment(*REAL))
    X = setup.space.x0 * (1 + 0.05 * np.random.default_rng(2).normal(size=(5, setup.space.dim)))
    whole = simulate_chunk(setup.spec, X)
    monkeypatch.setattr(worker, "BATCH_LIMIT", 2)
    sizes, run_batch = [], worker._rollout
    monkeypatch.setattr(worker, "_rollout", lambda spec, model, jobs, progress=None:
                        sizes.append(len(jobs)) or run_batch(spec, model, jobs, progress))
    split = simulate_chunk(setup.spec, X)
    assert sizes == [2, 2, 1]
    assert [(r.fitness, r.terms, r.failure, r.duration) for r in whole] == \
        [(r.fitness, r.terms, r.failure, r.duration) for r in split]
    assert len({r.fitness for r in whole}) == 5
