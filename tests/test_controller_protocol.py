"""The controller seam (simkit.controllers): a toy family written against the protocol — a
constant-excitation controller that drives the muscles directly (tests/constant_excitation.py,
its NumPy side and its compiled kernels) — runs through `rollout`, the worker and the run file on
both engines. Its muscles follow the excitation it gives through the activation dynamics alone
(a_n = u (1 - (1 - c_a h)^n) n steps after it switches on, no delay: the controller owns its
delays); a batch of two equals its single runs bit for bit; the engines agree."""
import numpy as np
import pytest

import simkit
from constant_excitation import ON_AT, ConstantExcitation
from gaits.library import load_gait
from gaits.muscles import load_muscles
from gaits.schema import Gait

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
