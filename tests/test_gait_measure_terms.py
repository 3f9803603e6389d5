"""The `toe_clearance` and `slip` objective terms: computed in the worker from the rollout's own
states, they equal `storage.gait_metrics` (what `simulate --metrics` prints) on the recorded
trajectory of the same rollout; a rollout without a measured step gets MEASURE_MISS; batch rows
keep their own values; bad settings are one line at experiment load."""
import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from optimize.actuation import build_model
from optimize.experiment import parse_experiment
from optimize.objectives import MEASURE_MISS, Accumulator
from optimize.run import prepare
from storage.gait_metrics import gait_metrics
from storage.geometry import from_biped

OBJECTIVE = {"toe_clearance": {"weight": 1.0, "clearance": 0.05},
             "slip": {"weight": 1.0, "allowed": 0.0}, "cadence": {"weight": 1.0, "cadence": 98.0}}


@pytest.fixture(scope="module")
def fwalk():
    gait = load_gait("fWalk")
    return gait, build_model(gait)


def test_terms_equal_gait_metrics_of_the_record(fwalk):
    gait, model = fwalk
    acc = Accumulator(OBJECTIVE, model, 1)
    res, = simkit.rollout(model, [gait.controller], 4.0, accumulators=[acc],
                          record=simkit.Record(("body_poses", "com", "controller", "contact"), 100.0))
    assert not res.failure
    m = gait_metrics(res.trajectory, from_biped(gait.biped, body_names=model.body_names))
    assert m["steps"] >= 5 and 0 < m["toe_clearance"] < 0.05 and m["slip"] > 0
    assert res.terms["toe_clearance"] == pytest.approx(100 * (0.05 - m["toe_clearance"]), rel=1e-9)
    assert res.terms["slip"] == pytest.approx(100 * m["slip"], rel=1e-9)
    assert res.terms["cadence"] == pytest.approx(abs(m["cadence"] - 98.0), rel=1e-9)


def test_batch_rows_keep_their_own_values_and_a_fall_misses(fwalk):
    gait, model = fwalk
    acc = Accumulator(OBJECTIVE, model, 2)
    short = simkit.rollout(model, [gait.controller] * 2, 0.3, accumulators=[acc])
    assert all(not r.failure for r in short)
    assert list(acc.result()["slip"]) == [MEASURE_MISS, MEASURE_MISS]      # no step after the first
    pair = Accumulator(OBJECTIVE, model, 2)
    one = Accumulator(OBJECTIVE, model, 1)
    simkit.rollout(model, [gait.controller] * 2, 3.0, accumulators=[pair], desired_heading=np.array([0.0, 0.3]))
    simkit.rollout(model, [gait.controller], 3.0, accumulators=[one], desired_heading=0.3)
    assert pair.result()["slip"][1] == one.result()["slip"][0]
    assert pair.result()["toe_clearance"][1] == one.result()["toe_clearance"][0]


BASE = 'gait = "fWalk"\n[[parameters]]\nselect = "pd.lKnee.kp"\nbounds = [0.5, 2]\nrelative = "factor"\n[driver]\nkind = "cma"\nstop = { generations = 1 }\n'


def test_bad_settings_are_one_line():
    with pytest.raises(MusclegaitError, match="objective.toe_clearance.height: unknown key"):
        parse_experiment(BASE + '[objective]\ntoe_clearance = { height = 0.01 }\n')
    with pytest.raises(MusclegaitError, match="joint_damping: is the passive viscosity of muscle-driven"):
        parse_experiment('joint_damping = 2.0\nactuation = "torque"\n' + BASE + '[objective]\nslip = 1.0\n')
    with pytest.raises(MusclegaitError, match="joint_damping: .*muscle-driven joints .the gait's actuation is torque"):
        prepare(parse_experiment('joint_damping = 2.0\n' + BASE + '[objective]\nslip = 1.0\n'))   # fWalk's
    with pytest.raises(MusclegaitError, match=r"joint_damping: must be in \[0, 100\]"):
        parse_experiment('joint_damping = -1.0\nactuation = "muscle-56"\n' + BASE + '[objective]\nslip = 1.0\n')


def test_joint_damping_replaces_the_sets_in_every_model_the_run_builds():
    """An experiment's joint_damping reaches the workers' model (muscle-driven DOFs) and the
    muscle set `export --format gait` writes; the torque-driven DOFs keep theirs."""
    from optimize.run import prepare
    from optimize.worker import model_for
    text = 'joint_damping = 2.5\nactuation = "muscle-56-but-hips"\n' + BASE + '[objective]\nslip = 1.0\n'
    setup = prepare(parse_experiment(text))
    _, model, mset = model_for(setup.spec)
    _, plain, _ = model_for(setup.spec.__class__(**{**setup.spec.__dict__, "joint_damping": None}))
    assert mset.joint_damping == 2.5
    changed = model.damping != plain.damping
    assert changed.any() and (model.damping[changed] == 2.5).all()
    assert (plain.damping[changed] == 10.0).all()
    # wang2012 gives each muscle-driven joint its own damping (10): replaced as well
    setup = prepare(parse_experiment(text.replace("muscle-56-but-hips", "wang2012")))
    _, model, mset = model_for(setup.spec)
    assert {a.damping for a in mset.actuation if a.mode == "muscle"} == {2.5}
    knees = [int(model.dof_index[model.joint_index(k), 0]) for k in ("lKnee", "rKnee")]
    assert list(model.damping[knees]) == [2.5, 2.5]


def test_simulate_metrics_give_a_muscle_gaits_cost_of_transport(tmp_path):
    """`simulate --metrics` of a muscle-driven gait prints its cost of transport: the logged
    metabolic power (Umberger 2010) plus its basal 1.2 W/kg, over body mass x forward speed
    (observed every 5 ms, logged here at the same rate: equal to 1 %); a torque-driven gait has
    none."""
    from optimize.simulation import simulate
    from storage.reader import Run
    out = simulate("fWalk", duration=2.0, actuation="muscle-56-damping-2", metrics=True,
                   out=tmp_path / "m.h5", rate_hz=200.0, groups=["metabolics", "com"])
    rec = Run(tmp_path / "m.h5").rollout(0, ["metabolic_power", "com_vel"])
    mass = float(np.sum(Run(tmp_path / "m.h5").geometry()["body_mass"]))
    power = rec.trajectory["metabolic_power"].astype(float).sum(1).mean() + 1.2 * mass
    speed = rec.trajectory["com_vel"][:, 2].astype(float).mean()
    assert out["metrics"]["cost_of_transport"] == pytest.approx(power / (mass * speed), rel=0.01)
    assert 3 < out["metrics"]["cost_of_transport"] < 15
    assert "cost_of_transport" not in simulate("fWalk", duration=0.5, metrics=True)["metrics"]
