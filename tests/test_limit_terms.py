"""The `joint_limits` and `contact_force` objective terms (SCONE's DofLimits and contact-force
limit): their values on known poses and forces, and on a real rollout against the recorded
trajectory of the same rollout; bad settings are one line at experiment load."""
from types import SimpleNamespace

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from optimize.actuation import build_model
from optimize.experiment import parse_experiment
from optimize.objectives import OBJECTIVES, Accumulator
from simkit.state import reference_state
from storage.analysis import to_gait2392
from storage.interop import opensim_coords


@pytest.fixture(scope="module")
def fwalk():
    gait = load_gait("fWalk")
    return gait, build_model(gait)


def _q_with(model, joint, slot, value):
    """The reference pose with one joint coordinate of our q set (rad)."""
    q = reference_state(model, 1).q.copy()
    j = model.joint_names.index(joint)
    q[0, model.q_index[j].start + slot] = value
    return q


def test_a_hyperextended_knee_and_a_steep_ankle_cost_their_squared_excess_in_degrees(fwalk):
    _, model = fwalk
    term = OBJECTIVES["joint_limits"](model, knee_hyperextension_deg=2.0, ankle_deg=30.0)
    lay = opensim_coords.layout(model.biped)
    obs = lambda q: SimpleNamespace(q=q)
    assert term.value(model, obs(reference_state(model, 1).q))[0] == 0.0   # standing: no excess
    knee = _q_with(model, "lKnee", 0, np.radians(-7.0))                    # 7 deg past straight
    ours = to_gait2392(dict(zip(lay.names, np.degrees(opensim_coords.coordinates(lay, knee)[0]))))
    assert ours["knee_angle_l"] == pytest.approx(7.0)                      # gait2392: > 0 hyper-extended
    assert term.value(model, obs(knee))[0] == pytest.approx((7.0 - 2.0) ** 2)
    for angle in (np.radians(40.0), np.radians(-40.0)):                    # either way past 30 deg
        ankle = _q_with(model, "rAnkle", 1, angle)
        a = to_gait2392(dict(zip(lay.names, np.degrees(opensim_coords.coordinates(lay, ankle)[0]))))
        assert abs(a["ankle_angle_r"]) == pytest.approx(40.0)
        assert term.value(model, obs(ankle))[0] == pytest.approx(10.0 ** 2)


def test_contact_force_counts_only_what_exceeds_the_limit(fwalk):
    _, model = fwalk
    term = OBJECTIVES["contact_force"](model, limit=1.5)
    weight = float(model.body_mass.sum()) * model.gravity
    ff = np.zeros((3, 2, 3))
    ff[0, :, 1] = 0.5 * weight                       # double support: 0.5 BW each
    ff[1, 0, 1] = 1.4 * weight                       # a normal heel strike
    ff[2, 1, 1] = 2.5 * weight                       # a hard one: 1 BW over
    np.testing.assert_allclose(term.value(model, SimpleNamespace(foot_force=ff)), [0.0, 0.0, 1.0])


def test_on_a_rollout_the_terms_equal_the_record(fwalk):
    """fWalk's 3 s: the terms' means equal the same quantities computed from the rollout's own
    trajectory sampled at every observation."""
    gait, model = fwalk
    objective = {"joint_limits": {"weight": 1.0, "knee_hyperextension_deg": 0.0, "ankle_deg": 10.0},
                 "contact_force": {"weight": 1.0, "limit": 1.0}}
    acc = Accumulator(objective, model, 1)
    res, = simkit.rollout(model, [gait.controller], 3.0, accumulators=[acc],
                          record=simkit.Record(("q_qd", "contact"), 200.0))
    tr = res.trajectory
    lay = opensim_coords.layout(model.biped)
    coords = to_gait2392(dict(zip(lay.names, np.degrees(opensim_coords.coordinates(lay, tr["q"].astype(float))).T)))
    knee = sum(np.maximum(coords[f"knee_angle_{s}"], 0.0) ** 2 for s in "lr")
    ankle = sum(np.maximum(np.abs(coords[f"ankle_angle_{s}"]) - 10.0, 0.0) ** 2 for s in "lr")
    weight = float(model.body_mass.sum()) * model.gravity
    force = (np.maximum(tr["foot_force"][:, :, 1].astype(float) / weight - 1.0, 0.0) ** 2).sum(1)
    assert ankle.mean() > 0 and force.mean() > 0                 # the limits do bite here
    assert res.terms["joint_limits"] == pytest.approx((knee + ankle).mean(), rel=1e-3)
    assert res.terms["contact_force"] == pytest.approx(force.mean(), rel=1e-3)


@pytest.mark.parametrize("term, setting, value", [("joint_limits", "ankle_deg", -1.0),
                                                  ("joint_limits", "knee_hyperextension_deg", float("nan")),
                                                  ("contact_force", "limit", 0.0)])
def test_bad_settings_are_one_line(term, setting, value):
    text = f'gait = "fWalk"\n[objective]\n{term} = {{ weight = 1.0, {setting} = {value} }}\n'
    with pytest.raises(MusclegaitError) as err:
        parse_experiment(text)
    assert setting in str(err.value) and "\n" not in str(err.value)
