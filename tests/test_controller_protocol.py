"""The controller seam (simkit.controllers): a toy family written against the protocol — a
constant-excitation controller that drives the muscles directly — runs through `rollout`, the
worker and the run file. Its muscles follow the excitation it gives through the activation
dynamics alone (a_n = u (1 - (1 - c_a h)^n) n steps after it switches on, no delay: the controller owns its delays); a batch
of two equals its single runs bit for bit; the compiled engine refuses it in one line."""
import dataclasses

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import load_muscles
from gaits.schema import Gait
from simkit import batch, controllers

ON_AT = 0.1          # s: the excitation switches on here


@dataclasses.dataclass(frozen=True)
class ConstantExcitation:
    """Every muscle excited at `excitation` from ON_AT s on, 0 before; no torques."""
    excitation: float
    start: object = None


@dataclasses.dataclass(frozen=True, eq=False)
class Values:
    excitation: np.ndarray          # (B,)
    desired_heading: np.ndarray     # (B,)

    def take(self, rows):
        return batch.take(self, rows)


@dataclasses.dataclass(eq=False)
class State:
    stance: np.ndarray
    phase: np.ndarray

    def take(self, rows):
        return batch.take(self, rows)


class ConstantFamily:
    name = "constant-excitation"

    def compile(self, model, cons):
        return None, Values(np.array([c.excitation for c in cons]), np.zeros(len(cons)))

    def init(self, spec, params, B):
        return State(np.zeros(B, np.int64), np.zeros(B))

    def start(self, controller):
        return controller.start

    def stage(self, model, params, data, targets=False):
        on = params.control.excitation if data.t >= ON_AT - 1e-9 else np.zeros(data.B)
        data.torque = data.targets = None
        data.excitation = np.repeat(on[:, None], model.muscles.nm, axis=1)
        return data

    def phase_stage(self, model, params, data):
        data.swapped = np.zeros(data.B, bool)
        return data

    def with_heading(self, values, heading):
        return dataclasses.replace(values, desired_heading=heading)


controllers.register(ConstantExcitation, ConstantFamily())


@pytest.fixture(scope="module")
def setup():
    fwalk = load_gait("fWalk")
    mset = load_muscles("elbow-pair", fwalk.biped)
    model = simkit.build(fwalk, muscles=mset, engine="numpy")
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
                              {}, 1e6, (("activations",), 100.0), engine="numpy")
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


def test_the_compiled_engine_refuses_it_in_one_line(setup):
    model, gait, start = setup
    compiled = simkit.build(load_gait("fWalk"), muscles=load_muscles("elbow-pair", gait.biped))
    with pytest.raises(MusclegaitError, match="compiled engine runs SimBiCon and reflex controllers, not 'constant-excitation'"):
        simkit.rollout(compiled, [gait.controller], 0.1)
