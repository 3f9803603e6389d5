"""Our TOML format: write then read gives equal dataclasses; bad documents give FormatError naming
the file and the key path."""
import tomllib

import pytest
import tomli_w

from gaits import toml_io
from gaits.errors import FormatError
from gaits.library import GAITS, load_biped, load_gait
from gaits.schema import (Component, ConState, Controller, Feedback, Gait, GaitState, JointState,
                          PDGain, Trajectory)


def every_field_controller(start=None):
    """A controller with a non-default value in every field."""
    comp = Component((0.0, 0.0, 1.0), ((0.0, 0.1), (0.5, -0.2)), reverse_on="right",
                     feedback=Feedback((1.0, 0.0, 0.0), 0.5, 0.3, -0.1, 0.2, -0.3, 0.4))
    traj = Trajectory("STANCE_Ankle", (comp, Component((1.0, 0.0, 0.0))), character_frame=True,
                      strength=((0.0, 0.5), (1.0, 1.0)))
    states = (ConState(0, 0.4, 1, "timeUp", "left", "first", ((0.0, 0.1),), ((0.0, 0.2),),
                       ((0.0, 0.3),), ((0.0, 0.4), (1.0, 0.5)), (traj, Trajectory("root"))),
              ConState(1, 0.6, 0, stance="same"))
    return Controller("every", (PDGain("root", 1.0, 2.0, 3.0, (0.1, 0.2, 0.3)),
                                PDGain("lAnkle", 4.0, 5.0)), states, 10.0, 2.0, 0.5, 1, "right",
                      start)


def some_state():
    return GaitState(0.1, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.1, 0.2, 0.3),
                     tuple((j.name, JointState((1.0, 0.0, 0.0, 0.0), (0.0, -1e-05, 0.0)))
                           for j in load_biped("bipV2").joints))


def round_trip(tmp_path, obj, **kwargs):
    path = toml_io.write(obj, tmp_path / "doc.toml", header="a header\n\nline 3", **kwargs)
    assert path.read_text().startswith("# a header\n#\n# line 3\nformat = ")
    return toml_io.read(path, type(obj))


@pytest.mark.parametrize("name", GAITS)
def test_bundled_gaits_round_trip(tmp_path, name):
    gait = load_gait(name)
    assert round_trip(tmp_path, gait) == gait                       # biped inline
    assert round_trip(tmp_path, gait, biped_ref="bipV2") == gait    # biped by name


def test_round_trip_of_every_kind(tmp_path):
    biped = load_biped("bipV2")
    assert round_trip(tmp_path, biped) == biped
    state = some_state()
    assert round_trip(tmp_path, state) == state
    for controller in (every_field_controller(), every_field_controller(start=state)):
        assert round_trip(tmp_path, controller) == controller
    gait = Gait("mine", biped, every_field_controller(state), meta={"note": "kept", "n": 2})
    back = round_trip(tmp_path, gait)
    assert back == gait and back.meta == gait.meta


def test_references_to_other_files(tmp_path):
    (tmp_path / "parts").mkdir()
    toml_io.write(load_biped("bipV2"), tmp_path / "parts" / "body.toml")
    toml_io.write(some_state(), tmp_path / "parts" / "start.toml")
    data = tomllib.loads(toml_io.dumps(Gait("g", load_biped("bipV2"), every_field_controller()),
                                       biped_ref="parts/body.toml"))
    data["controller"]["start"] = "parts/start.toml"
    (tmp_path / "g.toml").write_text(tomli_w.dumps(data))
    gait = toml_io.read_gait(tmp_path / "g.toml")
    assert gait.biped == load_biped("bipV2") and gait.controller.start == some_state()


def test_files_are_compact():
    text = toml_io.dumps(load_gait("fWalk"), biped_ref="bipV2")
    assert "root_pos = [0.010356, 1.004586, 0.0]" in text
    assert "knots = [[0.020067, 0.0713], [0.538462, 0.0713], [0.966555, 0.0713]]" in text
    assert "    [0.016722, 0.887089],\n" in text                 # long knot lists: one per line
    assert max(map(len, text.splitlines())) <= 100


def fwalk_doc():
    return tomllib.loads(toml_io.dumps(load_gait("fWalk"), biped_ref="bipV2"))


def biped_doc():
    return tomllib.loads(toml_io.dumps(load_biped("bipV2")))


def put(data, keys, value):
    for k in keys[:-1]:
        data = data[k]
    data[keys[-1]] = value


def drop(data, keys):
    for k in keys[:-1]:
        data = data[k]
    del data[keys[-1]]


C, S0, T = "controller", ("controller", "states", 0), ("controller", "states", 0, "trajectories")


@pytest.mark.parametrize("change, key, problem", [
    (lambda d: put(d, (*S0, "speed"), 1.0), "controller.states[0].speed", "unknown key"),
    (lambda d: put(d, (C, "pd", 0, "kp"), "high"), "controller.pd[0].kp", "expected a number"),
    (lambda d: put(d, (C, "pd", 0, "kd"), True), "controller.pd[0].kd", "expected a number"),
    (lambda d: put(d, (C, "start_state"), 0.5), "controller.start_state", "expected an integer"),
    (lambda d: put(d, (C, "start", "root_pos"), [0.0, 1.0]), "controller.start.root_pos",
     "expected an array of 3 items, got 2"),
    (lambda d: put(d, (C, "pd"), {"joint": "root"}), "controller.pd", "expected an array"),
    (lambda d: put(d, (C, "pd", 1, "joint"), "spine"), "controller.pd[1].joint",
     "has no joint 'spine'"),
    (lambda d: put(d, (*T, 1, "joint"), "SWING_Wing"), "controller.states[0].trajectories[1].joint",
     "'rWing'"),
    (lambda d: drop(d, (C, "start", "joints", "lHip")), "controller.start.joints",
     "expected the joints of biped 'bipV2' in order"),
    (lambda d: drop(d, (*S0, "duration")), "controller.states[0].duration", "missing"),
    (lambda d: put(d, (*S0, "transition"), "soon"), "controller.states[0].transition",
     "expected footDown or timeUp"),
    (lambda d: put(d, (*T, 0, "components", 1, "knots"), [[0.9, 0.0], [0.1, 0.0]]),
     "controller.states[0].trajectories[0].components[1].knots", "phases must increase"),
    (lambda d: put(d, ("biped",), "bipV9"), "biped", "unknown biped 'bipV9'"),
    (lambda d: put(d, ("format",), "musclegait-biped/1"), "format",
     "expected 'musclegait-gait/1'"),
    (lambda d: put(d, (C, "pd", 0, "kp"), float("nan")), "controller.pd[0].kp",
     "must be a finite number, got nan"),
    (lambda d: put(d, (*S0, "duration"), float("inf")), "controller.states[0].duration",
     "must be a finite number, got inf"),
    (lambda d: put(d, (*T, 0, "components", 1, "knots"), [[0.1, float("-inf")]]),
     "controller.states[0].trajectories[0].components[1].knots[0][1]", "finite"),
    (lambda d: put(d, (C, "start", "root_vel", 2), float("nan")), "controller.start.root_vel[2]",
     "finite"),
    # values that read but make no controller (issue 24 §3)
    (lambda d: put(d, (C, "pd", 2, "kp"), -300.0), "controller.pd[2].kp", "must be >= 0"),
    (lambda d: put(d, (C, "pd", 2, "kd"), -30.0), "controller.pd[2].kd", "must be >= 0"),
    (lambda d: put(d, (C, "pd", 2, "max_torque"), -1.0), "controller.pd[2].max_torque", "must be >= 0"),
    (lambda d: put(d, (C, "pd", 2, "scale"), [1.0, -0.66, 1.0]), "controller.pd[2].scale", "must be >= 0"),
    (lambda d: put(d, (C, "start", "root_quat"), [0.0, 0.0, 0.0, 0.0]), "controller.start.root_quat",
     "a zero quaternion"),
    (lambda d: put(d, (C, "start", "joints", "lKnee", "quat"), [0.0, 0.0, 0.0, 0.0]),
     "controller.start.joints.lKnee.quat", "a zero quaternion"),
    (lambda d: put(d, (*T, 0, "components", 1, "axis"), [0.0, 0.0, 0.0]),
     "controller.states[0].trajectories[0].components[1].axis", "a zero rotation axis"),
    (lambda d: put(d, (*T, 1, "components", 1, "feedback", "axis"), [0.0, 0.0, 0.0]),
     "controller.states[0].trajectories[1].components[1].feedback.axis", "a zero projection axis"),
    (lambda d: put(d, (*T, 1, "components", 1, "feedback", "d_min"), 2000.0),
     "controller.states[0].trajectories[1].components[1].feedback.d_min", "d_min > d_max"),
    (lambda d: put(d, (C, "stance_hip_max_velocity"), -4.0), "controller.stance_hip_max_velocity",
     "must be >= 0"),
    (lambda d: put(d, (*T, 5, "strength"), [[0.0, 1.0], [0.5, -0.2]]),
     "controller.states[0].trajectories[5].strength", "strengths must be >= 0"),
])
def test_bad_gait_documents(tmp_path, change, key, problem):
    data = fwalk_doc()
    change(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(FormatError) as info:
        toml_io.read_gait(path)
    assert (info.value.path, info.value.item) == (str(path), key)
    assert problem in info.value.problem


@pytest.mark.parametrize("change, key, problem", [
    (lambda d: put(d, ("joints", 0, "child"), "tail"), "joints[0].child", "no body 'tail'"),
    (lambda d: put(d, ("joints", 3, "child"), "lUpperleg"), "joints[3].child",
     "already has a parent (lHip)"),
    (lambda d: put(d, ("bodies", 2, "mass"), 0.0), "bodies[2].mass", "must be > 0"),
    (lambda d: put(d, ("joints", 0, "type"), "slider"), "joints[0].type", "expected one of"),
    (lambda d: put(d, ("joints", 6, "axes"), [[1.0, 0.0, 0.0]] * 2), "joints[6].axes",
     "a hinge joint has 1 axes"),
    (lambda d: put(d, ("bodies", 0, "shapes", 0, "kind"), "cone"), "bodies[0].shapes[0].kind",
     "expected one of sphere, capsule, box"),
    (lambda d: d["joints"].insert(0, d["joints"].pop(1)), "joints", "breadth-first order"),
    (lambda d: d["bodies"].insert(0, d["bodies"].pop(1)), "bodies", "must be the first body"),
    (lambda d: put(d, ("bodies", 2, "mass"), float("nan")), "bodies[2].mass", "finite"),
    (lambda d: put(d, ("bodies", 1, "inertia", 0), float("inf")), "bodies[1].inertia[0]", "finite"),
    (lambda d: put(d, ("root_position", 1), float("nan")), "root_position[1]", "finite"),
    (lambda d: d.update(armature=-0.005), "armature", "must be >= 0"),
    (lambda d: d.update(armature=float("inf")), "armature", "finite"),
    (lambda d: put(d, ("joints", 1, "limits", 0), 2.0), "joints[1].limits",
     "lower limit is above the upper one in pair 1 (2 > 1.9)"),
    (lambda d: put(d, ("joints", 6, "limits"), [2.5, 0.0]), "joints[6].limits", "(2.5 > 0)"),
    (lambda d: put(d, ("joints", 6, "axes", 0), [0.0, 0.0, 0.0]), "joints[6].axes[0]", "a zero axis"),
])
def test_bad_biped_documents(tmp_path, change, key, problem):
    data = biped_doc()
    change(data)
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(FormatError) as info:
        toml_io.read_biped(path)
    assert (info.value.item, problem in info.value.problem) == (key, True), info.value


def test_unreadable_files(tmp_path):
    (tmp_path / "broken.toml").write_text('format = "musclegait-biped/1"\nname = \n')
    with pytest.raises(FormatError, match="not valid TOML"):
        toml_io.read_biped(tmp_path / "broken.toml")
    with pytest.raises(FormatError, match="cannot read the file"):
        toml_io.read_biped(tmp_path / "missing.toml")
