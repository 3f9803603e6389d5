"""The controller seam (simkit.controllers): a toy family written against the protocol — a
constant-excitation controller that drives the muscles directly (tests/constant_excitation.py,
its NumPy side, its compiled kernels, its gait-file kind, parameter group and channel group) —
runs through `rollout`, the worker and the run file on both engines. Its muscles follow the
excitation it gives through the activation dynamics alone (a_n = u (1 - (1 - c_a h)^n) n steps
after it switches on, no delay: the controller owns its delays); a batch of two equals its single
runs bit for bit; the engines agree. A gait file of its kind reads and writes back; an experiment
optimizing `constant.excitation` runs generations into a run file, whose `excitation_level`
channel holds what each rollout's family gave: the candidate's value, and the excitation its
muscles logged; a process without the family's module reads it as stored."""
import subprocess
import sys

import numpy as np
import pytest

import simkit
from constant_excitation import ON_AT, ConstantExcitation
from gaits import toml_io
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import load_muscles
from gaits.schema import Gait
from optimize.experiment import parse_experiment
from optimize.params import ParamSpace, ParamSpec
from optimize.run import optimize
from storage.reader import Run

ENGINES = ("numpy", "compiled")

@pytest.fixture(scope="module", params=ENGINES)
def setup(request):
    fwalk = load_gait("fWalk")
    mset = load_muscles("elbow-pair", fwalk.biped)
    model = simkit.build(fwalk, muscles=mset, engine=request.param)
    start = fwalk.controller.start
    return model, Gait("toy", fwalk.biped, ConstantExcitation(0.5, start)), start


def test_muscles_follow_the_given_excitation_without_delay(setup):
    model, gait, start = setup
    res, = simkit.rollout(model, [gait.controller], 0.3,
                          record=simkit.Record(("activations", "excitations"), 1.0 / model.dt))
    t, a, u = res.trajectory["time"], res.trajectory["activation"], res.trajectory["excitation"]
    assert not res.failure and a.shape[1] == model.muscles.nm == 4
    on = t >= ON_AT - 1e-9
    assert (u[~on] == 0).all() and (u[on] == 0.5).all()
    n = np.cumsum(on)                           # steps since the switch (the record is per step)
    rate = model.muscles.activation_rate * model.dt
    expected = 0.5 * (1.0 - (1.0 - rate) ** n)     # a after the step's update
    np.testing.assert_allclose(a[:, 0], np.where(on, expected, 0.0), rtol=0, atol=1e-12)


def test_a_batch_equals_its_single_runs(setup):
    model, gait, start = setup
    cons = [ConstantExcitation(0.2, start), ConstantExcitation(0.9, start)]
    rec = simkit.Record(("body_poses", "activations"), 100.0)
    both = simkit.rollout(model, cons, 0.4, record=rec)
    for con, got in zip(cons, both):
        one, = simkit.rollout(model, [con], 0.4, record=rec)
        for k in ("body_pos", "activation"):
            assert np.array_equal(one.trajectory[k], got.trajectory[k])
    assert not np.array_equal(both[0].trajectory["activation"], both[1].trajectory["activation"])


def test_through_the_worker_and_the_run_file(setup, tmp_path):
    from optimize import worker
    from optimize.params import ParamSpace
    from storage.geometry import from_biped
    from storage.reader import Run
    from storage.schema import RolloutRecord
    from storage.writer import RunWriter
    model, gait, start = setup
    spec = worker.RolloutSpec("toy-gait", "elbow-pair", model.dt, 0.3, ParamSpace([]),
                              {"activation": {"weight": 1.0, "p": 2, "volume_weighted": False}},
                              {}, 1e6, (("activations",), 100.0), engine=model.engine)
    worker._MODELS[(spec.gait, spec.actuation, spec.dt, spec.engine, spec.joint_damping)] = \
        gait, model, None
    try:
        scored, = worker.simulate_chunk(spec, np.zeros((1, 0)))
    finally:
        worker._MODELS.clear()
    assert not scored.failure and 0 < scored.terms["activation"] < 0.25
    path = tmp_path / "toy.h5"
    writer = RunWriter.create(path, experiment_text="# toy\n", seed=1,
                              geometry=from_biped(gait.biped, load_muscles("elbow-pair", gait.biped).muscles,
                                                  body_names=model.body_names),
                              param_names=[], term_names=["activation"], groups=["activations"],
                              rate_hz=100.0, meta={"command": "test"})
    rec = RolloutRecord(id=0, generation=0, index=0, params=np.zeros(0), fitness=scored.fitness,
                        terms=scored.terms, failure="", failure_time=np.nan, duration=scored.duration,
                        wall_time=0.0, trajectory=scored.trajectory)
    with writer:
        writer.write_generation(0, [rec])
    writer.close()
    back = Run(path).rollout(0)
    stored = back.trajectory["activation"]                       # the run file keeps float32
    assert np.array_equal(stored, scored.trajectory["activation"].astype(stored.dtype))
    assert back.trajectory["activation"][-1, 0] == pytest.approx(0.5, abs=0.02)


def test_the_engines_agree():
    fwalk = load_gait("fWalk")
    mset = load_muscles("elbow-pair", fwalk.biped)
    con = ConstantExcitation(0.7, fwalk.controller.start)
    rec = simkit.Record(("body_poses", "activations", "muscle_forces"), 200.0)
    out = {e: simkit.rollout(simkit.build(fwalk, muscles=mset, engine=e), [con], 0.4, record=rec)[0].trajectory
           for e in ENGINES}
    for k in ("body_pos", "activation", "muscle_force"):
        a, b = out["numpy"][k], out["compiled"][k]
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(a).max()))


def toy_gait_file(folder, excitation=0.3):
    """A gait file of the toy's kind, its start state (fWalk's) in a file beside it."""
    toml_io.write(load_gait("fWalk").controller.start, folder / "start.toml")
    path = folder / "toy.toml"
    path.write_text(f"""format = "musclegait-gait/1"
name = "toy"
biped = "bipV2"
actuation = "elbow-pair"

[controller]
kind = "constant-excitation"
excitation = {excitation}
start = "start.toml"
""")
    return path


def test_a_gait_file_names_the_family_and_round_trips(tmp_path):
    gait = toml_io.read_gait(toy_gait_file(tmp_path))
    fwalk = load_gait("fWalk")
    assert gait.controller == ConstantExcitation(0.3, fwalk.controller.start)
    assert gait.actuation == "elbow-pair" and gait.biped == fwalk.biped
    text = toml_io.dumps(gait, biped_ref="bipV2")
    assert 'kind = "constant-excitation"' in text and "excitation = 0.3" in text
    (tmp_path / "back.toml").write_text(text)
    assert toml_io.read_gait(tmp_path / "back.toml") == gait
    with pytest.raises(MusclegaitError, match=r"controller.excitation: must be in \[0, 1\] \(got 1.5\)"):
        toml_io.read_gait(toy_gait_file(tmp_path, 1.5))
    (tmp_path / "odd.toml").write_text(text.replace("excitation = 0.3", "excitation = 0.3\ngain = 2.0"))
    with pytest.raises(MusclegaitError, match="controller.gain: unknown key"):
        toml_io.read_gait(tmp_path / "odd.toml")
    (tmp_path / "odd.toml").write_text(text.replace('"constant-excitation"', '"constant"'))
    with pytest.raises(MusclegaitError, match="controller.kind: must be simbicon or reflex or "
                                              "constant-excitation"):
        toml_io.read_gait(tmp_path / "odd.toml")


def test_its_parameter_group_reads_and_writes_the_excitation():
    con = ConstantExcitation(0.3, load_gait("fWalk").controller.start)
    space = ParamSpace.build(con, [ParamSpec("constant.*", (0.5, 2.0), "factor")])
    assert space.names == ["constant.excitation"] and space.x0[0] == 0.3
    assert space.lower[0] == 0.15 and space.upper[0] == 0.6
    assert space.controller(con, np.array([0.45])) == ConstantExcitation(0.45, con.start)
    assert space.vector(space.controller(con, np.array([0.45])))[0] == 0.45
    with pytest.raises(MusclegaitError, match="the constant parameters need a constant-excitation "
                                              "controller"):
        ParamSpace.build(load_gait("fWalk").controller, [ParamSpec("constant.*", (0.0, 1.0))])


EXPERIMENT = """name = "toy"
gait = "{gait}"
duration = 0.3
engine = "{engine}"

[objective]
activation = {{ weight = 1.0, p = 2, volume_weighted = false }}

[failures]
com_drop = false
heading = false
leg_crossing = false

[[parameters]]
select = "constant.excitation"
bounds = [0.0, 1.0]

[driver]
kind = "cma"
popsize = 3
sigma0 = 0.3
stop = {{ generations = 2 }}

[evaluator]
backend = "serial"

[logging]
groups = ["excitations", "constant_excitation"]
rate_hz = 100.0
"""


@pytest.mark.parametrize("engine", ENGINES)
def test_an_experiment_optimizes_it_into_a_run_file_with_its_channel(tmp_path, engine):
    gait = toy_gait_file(tmp_path)
    experiment = parse_experiment(EXPERIMENT.format(gait=gait, engine=engine), str(tmp_path / "toy"))
    summary = optimize(experiment, tmp_path / "toy.h5", backend="serial")
    assert summary.generations == 2 and summary.evaluations == 6
    run = Run(tmp_path / "toy.h5")
    assert run.meta["groups"] == ["excitations", "constant_excitation"]
    assert run.meta["channels"] == ["time", "excitation", "excitation_level"]
    excitations = []
    for i in range(6):
        rec = run.rollout(i)
        level, t = rec.trajectory["excitation_level"], rec.trajectory["time"]
        x = np.float32(rec.params[0])
        assert not rec.failure and level.shape == t.shape == (31,)
        assert (level[t < ON_AT - 1e-9] == 0).all() and (level[t >= ON_AT - 1e-9] == x).all()
        # what the muscles were given, by the muscle stage's own log (all 4 alike)
        assert np.array_equal(np.repeat(level[:, None], 4, axis=1), rec.trajectory["excitation"])
        excitations.append(x)
    assert len(set(excitations)) == 6                        # the optimizer's candidates differ
    # a process that never imported the family reads its channel as stored
    code = ("import sys, numpy as np; from storage.reader import Run; from storage.schema import GROUPS; "
            "assert 'constant_excitation' not in GROUPS; "
            "np.save(sys.argv[2], Run(sys.argv[1]).rollout(5).trajectory['excitation_level'])")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "toy.h5"), str(tmp_path / "level.npy")],
                   check=True, cwd=tmp_path)
    assert np.array_equal(np.load(tmp_path / "level.npy"), level)
