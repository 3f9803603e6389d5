"""ParamSpace: names of every group, patterns, bounds modes, x -> Controller -> x."""
import dataclasses

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.schema import Controller
from optimize.params import GROUPS, ParamSpace, ParamSpec, register_group, subjects_of


@pytest.fixture(scope="module")
def fwalk():
    return load_gait("fWalk").controller


def everything():
    return [ParamSpec("pd.*", (0.5, 2.0), "factor"), ParamSpec("knot.*", (-0.2, 0.2), "offset"),
            ParamSpec("feedback.*", (-0.3, 0.3), "offset"), ParamSpec("init.*", (-0.5, 0.5), "offset")]


@pytest.fixture(scope="module")
def m56():
    from gaits.muscles import load_muscles
    return load_muscles("muscle-56", load_gait("fWalk").biped)


def test_every_shipped_group_offers_parameters_of_fwalk(fwalk, m56):
    """Through a reflex controller over fWalk: its own group and its SimBiCon base's."""
    from gaits.reflex import ReflexController
    subjects = subjects_of(ReflexController(fwalk), m56)
    assert subjects[Controller] is fwalk
    for name in ("pd", "knot", "feedback", "state", "init", "muscle", "reflex"):
        assert GROUPS[name].index(subjects[GROUPS[name].on]), name


def test_a_group_name_is_one_word():
    with pytest.raises(MusclegaitError, match="one word"):
        register_group("pd.extra", GROUPS["pd"], "a SimBiCon controller")


def test_muscle_parameters_round_trip_and_globs(fwalk, m56):
    space = ParamSpace.build(fwalk, [ParamSpec("muscle.*Hip_*.fmax", (0.5, 2.0), "factor"),
                                     ParamSpec("pd.lKnee.kp", (0.5, 2.0), "factor")], muscles=m56)
    assert len(space.names) == 13 and "muscle.lHip_ext.fmax" in space.names
    x = space.upper.copy()
    mset = space.muscles(m56, x)
    assert mset.muscle("lHip_ext").fmax == 2.0 * m56.muscle("lHip_ext").fmax
    assert mset.muscle("lKnee_ext") == m56.muscle("lKnee_ext")
    assert space.controller(fwalk, x).gain("lKnee").kp == 600.0
    assert np.array_equal(space.vector(space.controller(fwalk, x), mset), x)


def test_muscle_parameters_need_muscles_and_known_names(fwalk, m56):
    with pytest.raises(MusclegaitError, match="need muscle actuation"):
        ParamSpace.build(fwalk, [ParamSpec("muscle.*.fmax", (0.5, 2.0), "factor")])
    with pytest.raises(MusclegaitError, match="no muscle 'lWing_up'"):
        ParamSpace.build(fwalk, [ParamSpec("muscle.lWing_up.fmax", (0.5, 2.0), "factor")], muscles=m56)


def test_names_read_the_gait_values(fwalk):
    space = ParamSpace.build(fwalk, everything())
    value = dict(zip(space.names, space.x0))
    assert value["pd.lKnee.kp"] == 300.0 and value["pd.root.kd"] == 300.0
    assert value["knot.SWING_Hip.x.1"] == -0.476365         # SimBiCon notes §4.8
    assert value["feedback.SWING_Hip.z.cd"] == 0.55 and value["feedback.STANCE_Ankle.x.cv"] == 0.2
    assert value["init.root_vel.z"] == 1.07819 and value["init.heading"] == 0.005036


def test_round_trip_x_controller_x(fwalk):
    space = ParamSpace.build(fwalk, everything())
    rng = np.random.default_rng(0)
    x = space.lower + rng.random(space.dim) * (space.upper - space.lower)
    con = space.controller(fwalk, x)
    assert np.array_equal(space.vector(con), x)
    assert np.array_equal(space.vector(fwalk), space.x0)
    assert space.controller(fwalk, space.x0) == fwalk           # the start changes nothing


def test_controller_changes_only_the_named_fields(fwalk):
    space = ParamSpace.build(fwalk, [ParamSpec("pd.lHip.kd", (0.0, 100.0)),
                                     ParamSpec("knot.SWING_Knee.x.2", (-1.0, 1.0))])
    con = space.controller(fwalk, [42.0, 0.5])
    assert con.gain("lHip") == dataclasses.replace(fwalk.gain("lHip"), kd=42.0)
    assert con.gain("rHip") == fwalk.gain("rHip")
    knee = con.states[0].trajectories[2]
    assert knee.joint == "SWING_Knee"
    assert knee.components[0].knots[2] == (fwalk.states[0].trajectories[2].components[0].knots[2][0], 0.5)
    assert con.states[0].trajectories[1] == fwalk.states[0].trajectories[1]


def test_patterns_and_later_entries_override(fwalk):
    space = ParamSpace.build(fwalk, [ParamSpec("pd.*.k?", (0.5, 2.0), "factor"),
                                     ParamSpec("pd.root.*", (0.9, 1.1), "factor", precision=1.0)])
    assert len(space.names) == 30 and space.names[:2] == ["pd.root.kp", "pd.root.kd"]
    root = space.params[0]
    assert (root.lo, root.hi, root.precision) == pytest.approx((2700.0, 3300.0, 1.0))


def test_bounds_modes_start_and_scale(fwalk):
    p, = ParamSpace.build(fwalk, [ParamSpec("feedback.SWING_Hip.x.cd", (0.5, 2.0), "factor")]).params
    assert (p.lo, p.hi, p.start, p.scale) == pytest.approx((-0.6, -0.15, -0.3, 0.45))  # flipped
    p, = ParamSpace.build(fwalk, [ParamSpec("pd.lKnee.kp", (-50.0, 50.0), "offset", start=320.0,
                                            scale=10.0)]).params
    assert (p.lo, p.hi, p.start, p.scale) == (250.0, 350.0, 320.0, 10.0)


@pytest.mark.parametrize("spec, message", [
    (ParamSpec("pd.lKnee.kp", (0.0, 100.0)), "the gait's value 300 is outside the bounds [0, 100]"),
    (ParamSpec("pd.lKnee.kp", (0.0, 400.0), start=500.0), "start 500 is outside"),
    (ParamSpec("init.root_pos.z", (0.5, 2.0), "factor"), "empty range [0, 0]"),
    (ParamSpec("pd.lKnee.kp", (290.5, 290.9), start=290.7, precision=1.0), "no multiple of precision 1"),
    (ParamSpec("pd.lKnee.kq", (0.0, 1.0)), "no gain 'kq' in pd parameters of fWalk (have: kd, kp)"),
    (ParamSpec("knot.SWING_Hip.x.6", (0.0, 1.0)), "no knot '6'"),
    (ParamSpec("feedback.SWING_Knee.x.cd", (0.0, 1.0)), "no trajectory 'SWING_Knee' in feedback"),
])
def test_errors_name_the_parameter(fwalk, spec, message):
    with pytest.raises(MusclegaitError, match="parameters") as err:
        ParamSpace.build(fwalk, [spec])
    assert message in str(err.value)


def test_other_states_and_ambiguous_axes_by_index(fwalk):
    state = dataclasses.replace(fwalk.states[0], index=1)
    two = dataclasses.replace(fwalk, states=(fwalk.states[0], state))
    names = GROUPS["knot"].index(two)
    assert "knot.SWING_Hip@1.x.0" in names and "knot.SWING_Hip.x.0" in names
    traj = fwalk.states[0].trajectories[1]
    twin = dataclasses.replace(traj, components=(traj.components[1], traj.components[1]))
    odd = dataclasses.replace(fwalk, states=(dataclasses.replace(fwalk.states[0], trajectories=(twin,)),))
    assert sorted(GROUPS["knot"].index(odd))[:2] == ["knot.SWING_Hip.0.0", "knot.SWING_Hip.0.1"]


def test_state_durations_set_the_phase_rate(fwalk):
    """`state.<i>.duration` writes the FSM state's T: in the first step the phase is t / T."""
    import simkit
    from gaits.library import load_gait
    space = ParamSpace.build(fwalk, [ParamSpec("state.*.duration", (0.8, 1.3), "factor")])
    assert space.names == [f"state.{s.index}.duration" for s in fwalk.states]
    slow = space.controller(fwalk, space.x0 * 1.25)
    assert [s.duration for s in slow.states] == [1.25 * s.duration for s in fwalk.states]
    assert np.allclose(space.vector(slow), space.x0 * 1.25)
    model = simkit.build(load_gait("fWalk"))
    rec = simkit.Record(("controller",), 100.0)
    for con in (fwalk, slow):
        r, = simkit.rollout(model, [con], 0.1, record=rec)
        T = con.states[con.start_state].duration
        assert r.trajectory["phase"][-1] == pytest.approx(0.1 / T, rel=1e-6)
