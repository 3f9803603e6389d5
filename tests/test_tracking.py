"""The `tracking` objective term: RMS (deg) between a rollout's mean stride curves and a recorded
trial's, computed in the worker from the rollout's own states. It equals `musclegait compare`'s
RMS (storage.analysis.compare) for the same rollout; bad settings are one line at experiment load;
a rollout without a whole stride gets TRACKING_MISS; batch rows keep their own values."""
import dataclasses
import math

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from optimize.actuation import build_model, muscle_set
from optimize.experiment import parse_experiment
from optimize.objectives import TRACKING_MISS, Accumulator, Tracking
from optimize.params import ParamSpace
from storage import analysis

COORDS = ["hip_flexion", "knee_angle", "ankle_angle"]


def tracking(**settings) -> dict:
    return {"tracking": {"weight": 1.0, **Tracking.settings, **settings}}


@pytest.fixture(scope="module")
def muscle_model():
    from gaits.builtin import calibrated_gait_path
    gait = load_gait(calibrated_gait_path("fWalk", "muscle-56") or "fWalk")
    mset = muscle_set(gait, "muscle-56")
    return gait, build_model(gait, mset)


@pytest.fixture(scope="module")
def torque_model():
    gait = load_gait("fWalk")
    return gait, build_model(gait)


def test_tracking_equals_compare_rms(muscle_model):
    """A 12 s muscle-56 fWalk: the term (from the Accumulator) = the mean over hip flexion, knee
    and ankle of both sides of compare's RMS for the recorded trajectory of the same rollout."""
    gait, model = muscle_model
    acc = Accumulator(tracking(), model, 1)
    res, = simkit.rollout(model, [gait.controller], 12.0, accumulators=[acc],
                          record=simkit.Record(groups=("q_qd", "contact"), rate_hz=100.0))
    assert not res.failure
    ours = analysis.trajectory_gait(gait.biped, res.trajectory, "m56")
    out = analysis.compare(ours, analysis.reference_gait(), settle=2.0, coordinates=COORDS)
    rms = [out["coordinates"][c][s]["rms"] for c in COORDS for s in analysis.SIDES]
    assert min(out["coordinates"][c][s]["strides"] for c in COORDS for s in analysis.SIDES) >= 3
    assert res.terms["tracking"] == pytest.approx(float(np.mean(rms)), rel=1e-9, abs=1e-9)
    assert 1.0 < res.terms["tracking"] < TRACKING_MISS
    # one side, one coordinate: compare's own number for it
    acc = Accumulator(tracking(coordinates=["knee_angle_r"]), model, 1)
    simkit.rollout(model, [gait.controller], 12.0, accumulators=[acc])
    assert acc.result()["tracking"][0] == pytest.approx(out["coordinates"]["knee_angle"]["r"]["rms"],
                                                        rel=1e-9)



def test_tracking_matches_musclegait_compare_of_the_run_file(tmp_path, muscle_model):
    """The same rollout written by `simulate` (float32 channels) and read back by `run_gait`:
    compare's RMS agrees with the term to float32 rounding."""
    from optimize.simulation import simulate
    from storage.reader import Run
    gait, model = muscle_model
    path = tmp_path / "m56.h5"
    assert simulate("fWalk", 12.0, actuation="muscle-56", out=str(path), groups=("q_qd", "contact"),
                    rate_hz=100.0)["survived"]
    out = analysis.compare(analysis.run_gait(Run(str(path)), Run(str(path)).best_id()), analysis.reference_gait(), 2.0, COORDS)
    acc = Accumulator(tracking(), model, 1)
    simkit.rollout(model, [gait.controller], 12.0, accumulators=[acc])
    rms = np.mean([out["coordinates"][c][s]["rms"] for c in COORDS for s in analysis.SIDES])
    assert acc.result()["tracking"][0] == pytest.approx(rms, abs=0.05)


EXPERIMENT = """
gait = "fWalk"
[objective]
tracking = SETTING
[[parameters]]
select = "pd.lHip.kp"
bounds = [0.5, 2.0]
relative = "factor"
[driver]
kind = "cma"
stop = { generations = 1 }
"""


def test_experiment_reads_the_term():
    exp = parse_experiment(EXPERIMENT.replace("SETTING", "1.0"), "x.toml")
    assert exp.objective["tracking"]["coordinates"] == COORDS
    assert exp.objective["tracking"]["settle"] == 2.0
    exp = parse_experiment(EXPERIMENT.replace("SETTING", '{ weight = 2, coordinates = ["knee_angle_l"], '
                                                     'settle = 3 }'), "x.toml")
    assert exp.objective["tracking"] == {**Tracking.settings, "weight": 2.0,
                                         "coordinates": ["knee_angle_l"], "settle": 3.0}


@pytest.mark.parametrize("setting, problem", [
    ('{ coordinates = ["hip_flexion", "knee"] }',
     "objective.tracking.coordinates: unknown coordinate 'knee' (known: hip_flexion, hip_adduction"),
    ('{ coordinates = ["knee_angle_x"] }', "unknown coordinate 'knee_angle_x'"),
    ('{ coordinates = [] }', "no coordinates to track"),
    ('{ coordinates = "knee_angle" }', "must be list"),
    ('{ settle = -1.0 }', "objective.tracking.settle: must be >= 0"),
    ('{ reference = "/nonexistent/ik.mot" }', "objective.tracking.reference: /nonexistent/ik.mot: cannot read"),
    ('{ reference = "SHORT" }', "no whole stride"),
    ('{ reference = "BAD" }', "objective.tracking.reference:"),
])
def test_bad_settings_are_one_line(tmp_path, setting, problem):
    ik = analysis.REFERENCE_IK.read_text().splitlines()
    end = next(i for i, line in enumerate(ik) if line.strip() == "endheader")
    short = tmp_path / "short.mot"                         # 0.3 s of the trial: no whole stride
    short.write_text("\n".join(line for line in ik[:end + 22] if not line.startswith("nRows")) + "\n")
    bad = tmp_path / "bad.mot"
    bad.write_text("not a storage file\n")
    setting = setting.replace("SHORT", str(short)).replace("BAD", str(bad))
    with pytest.raises(MusclegaitError) as exc:
        parse_experiment(EXPERIMENT.replace("SETTING", setting), "x.toml")
    msg = str(exc.value)
    assert problem in msg and "\n" not in msg and msg.startswith("x.toml: objective.tracking")


def test_no_whole_stride_is_the_large_finite_value(torque_model):
    """A 1 s rollout has no stride after settle: TRACKING_MISS (90 deg), a scored rollout, not a
    diverged one."""
    from optimize.worker import RolloutSpec, simulate_chunk
    gait, model = torque_model
    acc = Accumulator(tracking(), model, 1)
    res, = simkit.rollout(model, [gait.controller], 1.0, accumulators=[acc])
    assert res.terms["tracking"] == TRACKING_MISS == 90.0
    acc = Accumulator(tracking(settle=0.0), model, 1)      # 1 s, no settle: still no whole stride
    res, = simkit.rollout(model, [gait.controller], 1.0, accumulators=[acc])
    assert res.terms["tracking"] == TRACKING_MISS
    space = ParamSpace.build(gait.controller, list(parse_experiment(
        EXPERIMENT.replace("SETTING", "1.0"), "x.toml").parameters))
    spec = RolloutSpec("fWalk", "torque", model.dt, 1.0, space, tracking(), {}, 1e6, None)
    scored, = simulate_chunk(spec, space.x0[None])
    assert scored.failure == "" and scored.fitness == TRACKING_MISS


class _DropAt:
    """A monitor failing batch row `row` from time `t` on."""
    name = "dropped"

    def __init__(self, row, t):
        self.row, self.t = row, t

    def __call__(self, model, obs):
        return (obs.rows == self.row) & (obs.t >= self.t - 1e-9)


def test_batch_rows_keep_their_own_values(torque_model):
    """Three gains in one batch, the middle row dropped at 5 s: each row's value is that of its
    controller run alone (the dropped one for the 5 s it ran), and they differ."""
    gait, model = torque_model
    con = gait.controller
    gains = [1.0, 1.25, 0.8]
    space = ParamSpace.build(con, list(parse_experiment(EXPERIMENT.replace("SETTING", "1.0").replace(
        '"pd.lHip.kp"', '"pd.*Knee.k?"'), "x.toml").parameters))
    cons = [space.controller(con, space.x0 * g) for g in gains]
    acc = Accumulator(tracking(), model, 3)
    res = simkit.rollout(model, cons, 8.0, accumulators=[acc], monitors=[_DropAt(1, 5.0)])
    assert [r.failure for r in res] == ["", "dropped", ""] and res[1].duration == pytest.approx(5.0)
    values = [r.terms["tracking"] for r in res]
    alone = []
    for c, duration in zip(cons, (8.0, 5.0, 8.0)):
        a = Accumulator(tracking(), model, 1)
        alone.append(simkit.rollout(model, [c], duration, accumulators=[a])[0].terms["tracking"])
    np.testing.assert_allclose(values, alone, rtol=1e-6)
    assert all(math.isfinite(v) for v in values) and len(set(values)) == 3
    assert values[0] < TRACKING_MISS and values[1] < TRACKING_MISS


def test_example_experiment_loads():
    from optimize.experiment import load_experiment
    exp = load_experiment(analysis.REFERENCE_DIR.parents[1] / "experiments" / "fwalk_tracking_cma.toml")
    assert set(exp.objective) == {"tracking", "feedback_torque"}
    assert exp.objective["tracking"]["weight"] == 1.0 and exp.duration == 8.0


def test_tracking_the_pelvis_trunk_and_other_coordinates_equals_compare(torque_model):
    """The coordinates beyond hip flexion, knee and ankle, the midline ones included (one column,
    cut at each foot's heel strikes: "pelvis_tilt" is its curves over the left and the right
    strides): the term = the mean of compare's RMS over the same curves."""
    gait, model = torque_model
    names = ["pelvis_tilt", "pelvis_list", "lumbar_extension_r", "hip_rotation", "hip_adduction_l",
             "subtalar_angle_r"]
    keys = analysis.tracked_columns(names)
    assert keys[:4] == ["pelvis_tilt_l", "pelvis_tilt_r", "pelvis_list_l", "pelvis_list_r"]
    acc = Accumulator(tracking(coordinates=names), model, 1)
    res, = simkit.rollout(model, [gait.controller], 8.0, accumulators=[acc],
                          record=simkit.Record(groups=("q_qd", "contact"), rate_hz=100.0))
    assert not res.failure
    ours = analysis.trajectory_gait(gait.biped, res.trajectory, "fWalk")
    stems = list(dict.fromkeys(k.rpartition("_")[0] for k in keys))
    out = analysis.compare(ours, analysis.reference_gait(), settle=2.0, coordinates=stems)
    rms = [out["coordinates"][k.rpartition("_")[0]][k.rpartition("_")[2]]["rms"] for k in keys]
    assert out["missing"] == {} and min(m["strides"] for per in out["coordinates"].values()
                                        for m in per.values()) >= 3
    assert res.terms["tracking"] == pytest.approx(float(np.mean(rms)), rel=1e-9, abs=1e-9)
