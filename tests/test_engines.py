"""The two engines (simkit.engine): the compiled step against the NumPy reference over whole
rollouts, batch = single runs bit for bit on the compiled engine, one code for two CPU targets,
and the engine choice as users make it (build, experiment, command line)."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import GAITS, load_gait
from optimize.actuation import build_model, muscle_set
from optimize.cli import main
from simkit import Conditions, Push

CHANNELS = ("q_qd", "com", "feedback_torques", "contact", "controller")


def both(gait, duration, actuation="torque", groups=CHANNELS, **kw):
    """{engine: RolloutResult} of one rollout of `gait` on each engine."""
    mset = muscle_set(gait, actuation)
    if mset is not None:
        groups = groups + ("activations", "muscle_forces")
    rec = simkit.Record(groups=groups, rate_hz=200)
    return {e: simkit.rollout(build_model(gait, mset, engine=e), [gait.controller], duration,
                              record=rec, **kw)[0] for e in ("numpy", "compiled")}


POSITIONS = ("q", "com", "joint_quat", "target_quat", "body_pos", "body_quat", "time", "stance")


def assert_close(res, tol, what=""):
    """Positions within tol of the largest value (at least 1); velocities and forces within
    100 tol: a lightly loaded foot's friction chatters at a rate that doubles a difference per
    step for a few steps (measured on iWalk's swing ankle), then saturates."""
    a, b = res["numpy"].trajectory, res["compiled"].trajectory
    assert a.keys() == b.keys()
    for k in a:
        scale = max(1.0, float(np.abs(a[k]).max()))
        err = float(np.abs(a[k].astype(float) - b[k].astype(float)).max()) / scale
        limit = tol if k in POSITIONS else 100 * tol
        assert err <= limit, f"{what} {k}: relative difference {err:.2e} > {limit:.0e}"


@pytest.mark.parametrize("name", GAITS)
def test_each_gait_agrees_with_numpy_over_its_first_half_second(name):
    """Rounding differs (sums in other orders), so only the first 0.5 s: chaos amplifies it."""
    gait = load_gait(name)
    res = both(gait, 0.5)
    assert_close(res, 1e-8, name)
    assert res["numpy"].steps == res["compiled"].steps


@pytest.mark.parametrize("actuation", ["muscle-56", "wang2012"])
def test_muscle_gaits_agree_with_numpy(actuation):
    from gaits.builtin import calibrated_gait_path
    path = calibrated_gait_path("fWalk", actuation)
    gait = load_gait(path or "fWalk")
    assert_close(both(gait, 0.5, actuation), 1e-8, actuation)


def test_conditions_agree_with_numpy():
    """A slope with other friction, a phase push, a time push, a turn, start-state noise."""
    gait = load_gait("fWalk")
    rec = simkit.Record(groups=CHANNELS, rate_hz=200)
    conds = [Conditions(slope=np.radians(2.5), slope_direction=0.3, friction=0.6),
             Conditions(pushes=(Push("torso", (120.0, 0.0, 0.0), 0.1, 0.1, phase=0.3),
                                Push("pelvis", (0.0, 0.0, 80.0), 0.2, 0.1))),
             Conditions(heading=0.1, turn=(0.2, -0.2)),
             Conditions(noise=(0.01, 0.05, 3), friction=0.5)]
    out = {e: simkit.rollout(simkit.build(gait, engine=e), [gait.controller] * 4, 0.5, record=rec,
                             conditions=conds) for e in ("numpy", "compiled")}
    for i in range(4):
        assert_close({e: out[e][i] for e in out}, 1e-8, f"conditions {i}")


def scaled_gains(controller, factor):
    pd = tuple(dataclasses.replace(g, kp=g.kp * factor, kd=g.kd * factor) for g in controller.pd)
    return dataclasses.replace(controller, pd=pd)


@pytest.mark.parametrize("actuation", ["torque", "muscle-56"])
def test_compiled_batch_rows_equal_single_runs_bit_for_bit(actuation):
    """Rows with other gains, muscles and conditions, some failing early (dropped mid-run)."""
    gait = load_gait("fWalk")
    mset = muscle_set(gait, actuation)
    model = build_model(gait, mset, engine="compiled")
    factors = [0.2, 0.95, 1.0, 1.05, 3.0]
    batch = [scaled_gains(gait.controller, f) for f in factors]
    conds = [Conditions(), Conditions(slope=0.03, friction=0.7), Conditions(heading=0.2, turn=(0.4, 0.0)),
             Conditions(pushes=(Push("torso", (200.0, 0.0, 0.0), 0.3, 0.1, phase=0.5),)),
             Conditions(noise=(0.02, 0.1, 5))]
    groups = ("q_qd", "controller") + (("activations",) if mset else ())
    rec = simkit.Record(groups=groups, rate_hz=100)
    from optimize.failures import FAILURES, make_monitors
    mon = make_monitors({n: FAILURES[n].settings for n in ("com_drop", "heading", "diverged")}, model)
    many = simkit.rollout(model, batch, 1.5, record=rec, conditions=conds, monitors=mon)
    assert len({r.failure for r in many}) > 1            # some rows stop early, some do not
    for i in range(len(batch)):
        one = simkit.rollout(model, [batch[i]], 1.5, record=rec, conditions=[conds[i]], monitors=mon)[0]
        assert (one.failure, one.failure_time, one.steps) == (many[i].failure, many[i].failure_time, many[i].steps)
        for k, v in one.trajectory.items():
            assert np.array_equal(v, many[i].trajectory[k]), (i, k)


def _distance(env: dict) -> str:
    code = ("import simkit, json; from gaits.library import load_gait; g = load_gait('fWalk'); "
            "r = simkit.rollout(simkit.build(g, engine='compiled'), [g.controller], 1.0)[0]; "
            "print(json.dumps([r.stats['distance'].hex(), r.stats['mean_speed'].hex()]))")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True,
                         text=True, timeout=900, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_compiled_results_do_not_depend_on_the_cpu_target_or_blas_kernel(tmp_path):
    """The same bits with Numba generating code for the host CPU and for a generic x86-64 (no
    FMA, no AVX), and under another OpenBLAS kernel (which changes the NumPy engine's last bits):
    no fast-math, no contraction, no BLAS in the step."""
    host = _distance({})
    assert _distance({"OPENBLAS_CORETYPE": "Sandybridge"}) == host
    assert _distance({"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path)}) == host


def test_the_registry_holds_every_engine_name_and_the_default():
    from simkit.engine import ENGINES, engine_of
    from simkit.types import DEFAULT_ENGINE, ENGINE_NAMES
    assert tuple(ENGINES) == ENGINE_NAMES and DEFAULT_ENGINE in ENGINES
    assert engine_of(None) is ENGINES[DEFAULT_ENGINE]
    assert all(ENGINES[n].name == n for n in ENGINE_NAMES)
    assert simkit.build(load_gait("fWalk")).engine == DEFAULT_ENGINE


def test_unknown_engine_is_one_line(capsys):
    with pytest.raises(MusclegaitError, match="unknown engine 'gpu'"):
        simkit.build(load_gait("fWalk"), engine="gpu")
    assert main(["simulate", "fWalk", "--duration", "0.01", "--engine", "gpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown engine 'gpu'" in err[0] and "numpy" in err[0]


def test_simulate_reports_its_engine(capsys):
    for engine in ("numpy", "compiled"):
        assert main(["simulate", "fWalk", "--duration", "0.2", "--engine", engine, "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["engine"] == engine and out["survived"]


def test_experiment_engine_key():
    from optimize.experiment import load_experiment
    assert load_experiment(None, ['engine="numpy"']).engine == "numpy"
    with pytest.raises(MusclegaitError, match="engine"):
        load_experiment(None, ['engine="fast"'])


def test_a_run_records_its_engine_and_resume_keeps_it(tmp_path):
    """The engine is part of a run: recorded in its meta, used again by resume (files written
    before the compiled engine existed ran on NumPy, and resume on NumPy)."""
    from optimize.experiment import stored_experiment
    from storage.reader import Run
    out = tmp_path / "numpy.h5"
    args = ["optimize", "--out", str(out), "--generations", "1", "--backend", "serial", "--quiet",
            "--set", "duration=0.3", "--set", "driver.popsize=4"]
    assert main(args + ["--engine", "numpy"]) == 0
    meta = Run(out).meta
    assert meta["meta"]["engine"] == "numpy" and stored_experiment(meta, out).engine == "numpy"
    assert main(["resume", str(out), "--generations", "1", "--quiet", "--backend", "serial"]) == 0
    assert Run(out).meta["committed_generations"] == 2
    assert main(args[:2] + [str(tmp_path / "default.h5")] + args[3:]) == 0
    assert Run(tmp_path / "default.h5").meta["meta"]["engine"] == "compiled"
    old = dict(meta, meta={k: v for k, v in meta["meta"].items() if k != "engine"})
    assert stored_experiment(old, out).engine == "numpy"
