"""The SimBiCon readers on small inline files: what they read, and each bad input's FormatError
with its line number and keyword."""
import textwrap

import pytest

from gaits.errors import FormatError
from gaits.library import load_biped
from gaits.schema import Feedback, PDGain
from gaits.simbicon import ReadNote, read_rbs, read_rs, read_sbc

MINI_RBS = """\
# a pelvis with two legs
A_RigidBody
\tname pelvis
\tmass 10
\tmoi 0.1 0.2 0.3
\tCDP_Sphere 0 -0.05 0 0.1
\tposition 0 1 0
/End
A_RigidBody
\tname lLeg
\tmass 4
\tmoi 0.1 0.01 0.1
\tCDP_Capsule 0 0.2 0 0 -0.2 0 0.05
\tfrictionCoefficient 0.9
/End
A_RigidBody
\tname rLeg
\tmass 4
\tmoi 0.1 0.01 0.1
\tCDP_Box -0.1 -0.1 -0.1 0.1 0.1 0.1
/End
RigidBody
\tname ground
\tstatic
\tCDP_Plane 0 1 0 0 0 0
/End
ArticulatedFigure
\troot pelvis
\thingeJoint 1 0 0
\t\tname rHip
\t\tparent pelvis
\t\tchild rLeg
\t\tjointPPos -0.1 -0.05 0
\t\tjointCPos 0 0.25 0
\t\tjointLimits -1 1
\t/Joint
\tballInSocketJoint 2 0 0 0 1 0
\t\tname lHip
\t\tparent pelvis
\t\tchild lLeg
\t\tjointPPos 0.1 -0.05 0
\t\tjointCPos 0 0.25 0
\t/Joint
/ArticulatedFigure
"""


def write(tmp_path, name, text, newline="\n"):
    path = tmp_path / name
    path.write_bytes(textwrap.dedent(text).replace("\n", newline).encode())
    return path


def line_of(text, needle):
    """1-based number of the first line holding `needle`."""
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def changed_line(before, after):
    """1-based number of the first line where `after` differs from `before`."""
    pairs = zip(before.splitlines() + [None], after.splitlines())
    return next(i for i, (a, b) in enumerate(pairs, 1) if a != b)


def fails(reader, path, *args):
    with pytest.raises(FormatError) as info:
        reader(path, *args)
    assert str(path) in str(info.value)
    return info.value


# ------------------------------------------------------------------------------------ .rbs

def test_rbs_reads_the_figure_with_crlf_and_defaults(tmp_path):
    b = read_rbs(write(tmp_path, "mini.rbs", MINI_RBS, newline="\r\n"))
    assert b.name == "mini" and b.root == "pelvis" and b.root_position == (0.0, 1.0, 0.0)
    assert [j.name for j in b.joints] == ["rHip", "lHip"]        # file order within a body
    assert [x.name for x in b.bodies] == ["pelvis", "rLeg", "lLeg"]   # ground left out
    lhip = b.joint("lHip")
    assert lhip.type == "ball" and lhip.axes == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))  # normalised
    assert lhip.limits == () and b.joint("rHip").limits == (-1.0, 1.0)
    assert b.body("lLeg").friction == 0.9
    assert b.body("rLeg").friction == 1.5 and b.body("rLeg").restitution == 0.8   # originals
    assert b.body("rLeg").shapes[0].kind == "box"
    assert b.total_mass == 18


def test_rbs_ball_joint_nine_number_form(tmp_path):
    text = MINI_RBS.replace("ballInSocketJoint 2 0 0 0 1 0", "ballInSocketJoint 1 0 0 0 0 1 0 1 0")
    assert read_rbs(write(tmp_path, "a.rbs", text)).joint("lHip").axes[1] == (0.0, 1.0, 0.0)
    bad = MINI_RBS.replace("ballInSocketJoint 2 0 0 0 1 0", "ballInSocketJoint 1 0 0 0 1 0 0 0 1")
    e = fails(read_rbs, write(tmp_path, "b.rbs", bad))
    assert (e.line, e.item) == (line_of(bad, "ballInSocketJoint"), "ballInSocketJoint")


@pytest.mark.parametrize("old, new, item, problem", [
    ("hingeJoint 1 0 0", "sliderJoint 1 0 0", "sliderJoint", "unknown joint type"),
    ("\t\tchild lLeg", "\t\tchild rLeg", "child", "already has a parent"),
    ("\t\tparent pelvis\n\t\tchild rLeg", "\t\tparent torso\n\t\tchild rLeg", "parent",
     "no A_RigidBody named 'torso'"),
    ("\tmass 4\n\tmoi 0.1 0.01 0.1\n\tCDP_Box", "\tmass 0\n\tmoi 0.1 0.01 0.1\n\tCDP_Box", "mass",
     "must be > 0"),
    ("\tmoi 0.1 0.2 0.3", "\tmoi 0.1 0 0.3", "moi", "must be > 0"),
    ("\tmass 10", "\tmass ten", "mass", "not a number"),
    ("CDP_Sphere 0 -0.05 0 0.1", "CDP_Sphere 0 -0.05 0", "CDP_Sphere", "expected 4 numbers, got 3"),
    ("jointLimits -1 1", "jointLimits -1 1 0", "jointLimits", "expected 2 numbers"),
    ("hingeJoint 1 0 0", "hingeJoint 0 0 0", "hingeJoint", "the axis is zero"),
    ("\tposition 0 1 0", "\troot pelvis", "root", "unexpected inside A_RigidBody"),
    ("\tposition 0 1 0", "\torientation 1 0 1 0", "orientation", "not supported"),
    ("\tname lLeg\n", "\tname lLeg\n\tsoftBody\n", "softBody", "unexpected"),
    ("jointLimits -1 1", "jointLimits 1 -1", "jointLimits", "lower limit is above the upper one"),
])
def test_rbs_errors_name_line_and_keyword(tmp_path, old, new, item, problem):
    assert old in MINI_RBS
    text = MINI_RBS.replace(old, new, 1)
    e = fails(read_rbs, write(tmp_path, "bad.rbs", text))
    assert (e.line, e.item) == (changed_line(MINI_RBS, text), item)
    assert problem in e.problem


def test_rbs_structure_errors(tmp_path):
    unclosed = MINI_RBS.replace("/ArticulatedFigure\n", "")
    e = fails(read_rbs, write(tmp_path, "a.rbs", unclosed))
    assert (e.line, e.item) == (line_of(unclosed, "ArticulatedFigure"), "ArticulatedFigure")
    assert "no /ArticulatedFigure" in e.problem
    loose = MINI_RBS.replace("A_RigidBody\n\tname rLeg", "A_RigidBody\n\tname arm\n\tmass 1\n"
                             "\tmoi 1 1 1\n/End\nA_RigidBody\n\tname rLeg")
    assert "arm not connected" in fails(read_rbs, write(tmp_path, "b.rbs", loose)).problem
    root_child = MINI_RBS.replace("\t\tchild rLeg", "\t\tchild pelvis").replace(
        "\t\tparent pelvis\n\t\tchild pelvis", "\t\tparent rLeg\n\t\tchild pelvis")
    e = fails(read_rbs, write(tmp_path, "c.rbs", root_child))
    assert e.item == "root" and "may not have a parent" in e.problem
    long_line = MINI_RBS.replace("# a pelvis", "# " + "x" * 200)
    assert fails(read_rbs, write(tmp_path, "d.rbs", long_line)).line == 1


def test_rbs_notes_and_skips_unknown_text(tmp_path):
    text = MINI_RBS.replace("\tmass 10", "\tmass 10\n\tsome words")
    path = write(tmp_path, "w.rbs", text)
    with pytest.warns(ReadNote) as notes:
        assert read_rbs(path).body("pelvis").mass == 10
    assert [str(n.message) for n in notes] == [f"{path}:5: ignored: some words"]
    assert (notes[0].message.line, notes[0].message.what) == (5, "ignored: some words")


def test_rbs_body_without_mass_or_moi_takes_simbicons_defaults_with_a_note(tmp_path):
    """SimBiCon 1.5's RBProperties starts every body at mass 1, moments 1 1 1 and says
    nothing; we take the same values and say so, at the body's A_RigidBody line."""
    text = MINI_RBS.replace("\tmass 4\n\tmoi 0.1 0.01 0.1\n\tCDP_Box", "\tCDP_Box")
    path = write(tmp_path, "m.rbs", text)
    with pytest.warns(ReadNote) as notes:
        leg = read_rbs(path).body("rLeg")
    assert (leg.mass, leg.inertia) == (1.0, (1.0, 1.0, 1.0))
    line = line_of(text, "\tname rLeg") - 1
    assert [str(n.message) for n in notes] == [
        f"{path}:{line}: default: body 'rLeg' has no mass line: 1 kg, as in SimBiCon",
        f"{path}:{line}: default: body 'rLeg' has no moi line: 1 1 1 kg m^2, as in SimBiCon"]


# ------------------------------------------------------------------------------------ .sbc

def rs_text(joints, heading=0.0):
    return f"# state\n{heading}\n0 1 0\n1 0 0 0\n0 0 1\n0 0 0\n" + "1 0 0 0\n0 0 0\n" * joints


MINI_SBC = """\
PDParams
#   name Kp Kd MaxTorque ScaleX ScaleY ScaleZ
    root\t3000 300 10000 1 0.2 1
    lHip\t300 30 10000 1 0.66 1
    lKnee 100
/PDParams
PDParams
    lHip 250 25 5000 1 1 1
/PDParams
stanceHipDamping 25
stanceHipMaxVelocity 3
rootPredictiveTorqueScale 0.5
ConState 0
\tdescription a test state
\tnextState 0
\ttransitionOn timeUp
\tstateStance reverse
\ttime0.6
\tdTrajX
\t\t0 0.1
\t\t1 0.2
\t/dTrajX
\ttrajectory SWING_Hip
\tcharacterFrameRelative
\t\tstrengthTrajectory
\t\t\t0 1
\t\t/strengthTrajectory
\t\tcomponent
\t\t\trotationAxis 2 0 0
\t\t\treverseTargetAngleOnStance left
\t\t\tfeedback linear
\t\t\t\tfeedbackProjectionAxis 0 0 1
\t\t\t\tcd -0.3
\t\t\t\tcv -0.2
\t\t\t\tdMax 0.5
\t\t\t/feedback
\t\t\tbaseTrajectory
\t\t\t\t0.1 -0.2
\t\t\t\t0.5 -0.4
\t\t\t/baseTrajectory
\t\t/component
\t/trajectory
\ttrajectory torso_head
\t\tcomponent
\t\t\trotationAxis 0 1 0
\t\t\tbaseTrajectory
\t\t\t/baseTrajectory
\t\t/component
\t/trajectory
/ConState
startAtState 0
startingStance left
loadCharacterState ../somewhere/else/state.rs
"""


@pytest.fixture
def bip():
    return load_biped("bipV2")


@pytest.fixture
def sbc_dir(tmp_path, bip):
    (tmp_path / "state.rs").write_text(rs_text(len(bip.joints), heading=0.25))
    return tmp_path


def test_sbc_reads_gains_states_and_start(sbc_dir, bip):
    c = read_sbc(write(sbc_dir, "mini.sbc", MINI_SBC, newline="\r\n"), bip)
    assert c.name == "mini"
    assert [g.joint for g in c.pd] == ["root", "lHip", "lKnee"]
    assert c.gain("lHip") == PDGain("lHip", 250.0, 25.0, 5000.0, (1.0, 1.0, 1.0))  # overridden
    moi = bip.body("lLowerleg").inertia                                           # 2-field form
    assert c.gain("lKnee") == PDGain("lKnee", 100.0, 10.0, 10000.0,
                                     tuple(m / max(moi) for m in moi))
    assert (c.stance_hip_damping, c.stance_hip_max_velocity,
            c.root_predictive_torque_scale) == (25.0, 3.0, 0.5)
    (s,) = c.states
    assert (s.index, s.duration, s.next_state, s.transition, s.stance, s.description) == \
        (0, 0.6, 0, "timeUp", "reverse", "a test state")        # `time0.6`: prefix match
    assert s.d_traj_x == ((0.0, 0.1), (1.0, 0.2)) and s.v_traj_z == ()
    hip, head = s.trajectories
    assert hip.joint == "SWING_Hip" and hip.character_frame and hip.strength == ((0.0, 1.0),)
    (comp,) = hip.components
    assert comp.axis == (1.0, 0.0, 0.0) and comp.reverse_on == "left"
    assert comp.feedback == Feedback((0.0, 0.0, 1.0), cd=-0.3, cv=-0.2, d_max=0.5)
    assert comp.knots == ((0.1, -0.2), (0.5, -0.4))
    assert head.components[0].knots == () and not head.character_frame
    assert c.start_state == 0 and c.starting_stance == "left"
    assert c.start.heading == 0.25                     # found by its name next to the .sbc
    assert [name for name, _ in c.start.joints] == [j.name for j in bip.joints]


def test_sbc_start_stance_follows_the_order_of_start_keywords(sbc_dir, bip):
    # startAtState enters a `reverse` state (left -> right); a later startingStance resets it
    swapped = MINI_SBC.replace("startAtState 0\nstartingStance left",
                               "startingStance left\nstartAtState 0")
    assert read_sbc(write(sbc_dir, "a.sbc", swapped), bip).starting_stance == "right"


def test_sbc_finds_the_state_relative_to_itself(tmp_path, bip):
    (tmp_path / "states").mkdir()
    (tmp_path / "states" / "s.rs").write_text(rs_text(len(bip.joints), heading=0.5))
    text = MINI_SBC.replace("../somewhere/else/state.rs", "states/s.rs")
    assert read_sbc(write(tmp_path, "a.sbc", text), bip).start.heading == 0.5


@pytest.mark.parametrize("old, new, item, problem", [
    ("stanceHipDamping 25", "nextState 0", "nextState", "unexpected inside the controller"),
    ("\t\t\t\tcd -0.3", "\t\t\t\ttime 0.3", "time", "unexpected inside feedback"),
    ("\t\t\t\t0.5 -0.4", "\t\t\t\t0.05 -0.4", "baseTrajectory", "phases must increase"),
    ("\t\t\t\t0.5 -0.4", "\t\t\t\t0.5 up", "baseTrajectory", "not a number"),
    ("\t\t\t\t0.5 -0.4", "\t\t\t\t0.5 -0.4 3", "baseTrajectory", "expected 2 numbers, got 3"),
    ("\t\t1 0.2", "\t\t1", "dTrajX", "expected 2 numbers, got 1"),
    ("rotationAxis 2 0 0", "rotationAxis 2 0", "rotationAxis", "expected 3 numbers"),
    ("lHip 250 25 5000 1 1 1", "lHip 250 25 5000", "lHip", "expected 1 or 6 numbers, got 3"),
    ("root\t3000 300 10000 1 0.2 1", "root 3000", "root", "expected 6 numbers, got 1"),
    ("lKnee 100", "lWing 100", "lWing", "no joint named 'lWing'"),
    ("trajectory SWING_Hip", "trajectory SWING_Wing", "trajectory", "'rWing'"),
    ("ConState 0", "ConState 1", "ConState", "expected state 0"),
    ("startAtState 0", "startAtState 1", "startAtState", "state 1 is not defined"),
    ("stateStance reverse", "stateStance both", "stateStance", "left | right | reverse | same"),
    ("transitionOn timeUp", "transitionOn soon", "transitionOn", "footDown | timeUp"),
    ("feedback linear", "feedback quadratic", "feedback", "expected linear"),
    ("time0.6", "time -1", "time", "must be > 0"),
    ("loadCharacterState ../somewhere/else/state.rs", "loadCharacterState nowhere.rs",
     "loadCharacterState", "cannot find 'nowhere.rs'"),
    ("lHip\t300 30 10000 1 0.66 1", "lHip\t-300 30 10000 1 0.66 1", "lHip", "must be >= 0"),
    ("lHip\t300 30 10000 1 0.66 1", "lHip\t300 -30 10000 1 0.66 1", "lHip", "must be >= 0"),
    ("lKnee 100", "lKnee -100", "lKnee", "must be >= 0"),
    ("stanceHipMaxVelocity 3", "stanceHipMaxVelocity -3", "stanceHipMaxVelocity", "must be >= 0"),
])
def test_sbc_errors_name_line_and_keyword(sbc_dir, bip, old, new, item, problem):
    assert old in MINI_SBC
    text = MINI_SBC.replace(old, new, 1)
    e = fails(read_sbc, write(sbc_dir, "bad.sbc", text), bip)
    assert (e.line, e.item) == (changed_line(MINI_SBC, text), item)
    assert problem in e.problem


def test_sbc_block_errors(sbc_dir, bip):
    unclosed = MINI_SBC.replace("\t\t/component\n\t/trajectory\n\ttrajectory torso_head",
                                "\t\t/component\n\ttrajectory torso_head")
    e = fails(read_sbc, write(sbc_dir, "a.sbc", unclosed), bip)
    assert (e.line, e.item) == (line_of(unclosed, "trajectory torso_head"), "trajectory")
    assert "unexpected inside trajectory" in e.problem
    truncated = MINI_SBC[:MINI_SBC.index("/ConState")]
    e = fails(read_sbc, write(sbc_dir, "b.sbc", truncated), bip)
    assert (e.line, e.item) == (line_of(truncated, "ConState 0"), "ConState")
    assert "no /ConState before the end of the file" in e.problem
    e = fails(read_sbc, write(sbc_dir, "c.sbc", MINI_SBC[:MINI_SBC.index("ConState 0")]), bip)
    assert (e.line, e.item, e.problem) == (None, "ConState", "the controller has no ConState")


def test_sbc_notes_and_skips_plain_text(sbc_dir, bip):
    text = MINI_SBC.replace("stanceHipDamping 25", "stanceHipDamping 25\nsome notes")
    path = write(sbc_dir, "w.sbc", text)
    with pytest.warns(ReadNote) as notes:
        read_sbc(path, bip)
    line = line_of(text, "some notes")
    assert [str(n.message) for n in notes] == [f"{path}:{line}: ignored: some notes"]


# ------------------------------------------------------------------------------------ .rs

def test_rs_reads_by_position(tmp_path, bip):
    s = read_rs(write(tmp_path, "s.rs", rs_text(14, heading=0.1), newline="\r\n"), bip)
    assert (s.heading, s.root_pos, s.root_quat, s.root_vel) == \
        (0.1, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert s.joints[0][0] == "pelvis_torso" and s.joints[0][1].quat == (1.0, 0.0, 0.0, 0.0)


def test_rs_errors(tmp_path, bip):
    e = fails(read_rs, write(tmp_path, "short.rs", rs_text(13)), bip)
    assert "ends after 13 joints" in e.problem and e.line == 6 + 2 * 13
    e = fails(read_rs, write(tmp_path, "long.rs", rs_text(15)), bip)
    assert "more lines than the 14 joints" in e.problem and e.line == 6 + 2 * 14 + 1
    e = fails(read_rs, write(tmp_path, "bad.rs", rs_text(14).replace("0 0 1\n", "0 0\n")), bip)
    assert (e.line, e.item) == (5, "root velocity") and "expected 3 numbers, got 2" in e.problem


def test_sbc_feedback_bounds_in_order(sbc_dir, bip):
    text = MINI_SBC.replace("\t\t\t\tdMax 0.5", "\t\t\t\tdMin 1\n\t\t\t\tdMax 0.5")
    e = fails(read_sbc, write(sbc_dir, "bad.sbc", text), bip)
    assert (e.line, e.item) == (line_of(text, "/feedback"), "feedback")
    assert "dMin > dMax (1 > 0.5)" in e.problem


def test_sbc_negative_strengths_are_refused(sbc_dir, bip):
    text = MINI_SBC.replace("\t\t\t0 1\n", "\t\t\t0 -1\n", 1)
    e = fails(read_sbc, write(sbc_dir, "bad.sbc", text), bip)
    assert (e.line, e.item) == (line_of(text, "/strengthTrajectory"), "strengthTrajectory")
    assert "strengths must be >= 0" in e.problem


def test_rs_zero_quaternions_are_refused(tmp_path, bip):
    e = fails(read_rs, write(tmp_path, "root.rs", rs_text(14).replace("1 0 0 0\n", "0 0 0 0\n", 1)), bip)
    assert (e.line, e.item) == (4, "root orientation") and "zero quaternion" in e.problem
    text = rs_text(14).replace("0 0 0\n1 0 0 0\n0 0 0\n1 0 0 0", "0 0 0\n1 0 0 0\n0 0 0\n0 0 0 0", 1)
    e = fails(read_rs, write(tmp_path, "joint.rs", text), bip)
    assert (e.line, e.item) == (9, "lHip orientation") and "zero quaternion" in e.problem


MUSCLE = """\tMuscle
\t\tname lHam
\t\tmaxForce 1000
\t\toptimalLength 0.1
\t\tslackLength 0.2
\t\tA_RigidBody pelvis
\t\tposition 0.1 -0.1 -0.05
\t\tA_RigidBody lLeg
\t\tposition 0 0.1 -0.05
\t\tdelay 0.005
\t/Muscle
/ArticulatedFigure
"""


@pytest.mark.parametrize("old, new, item, problem", [
    ("delay 0.005", "delay 1e6", "delay", "must be in [0, 0.1] s"),
    ("\t\tA_RigidBody lLeg\n", "\t\tA_RigidBody pelvis\n\t\tposition 0.1 -0.1 -0.05\n\t\tA_RigidBody lLeg\n",
     "position", "via points 0 and 1 coincide (on 'pelvis'"),
])
def test_rbs_muscle_blocks_refuse_what_cannot_run(tmp_path, old, new, item, problem):
    from gaits.simbicon import read_rbs_muscles
    good = MINI_RBS.replace("/ArticulatedFigure\n", MUSCLE)
    assert read_rbs_muscles(write(tmp_path, "ok.rbs", good)).muscles[0].delay == 0.005
    e = fails(read_rbs_muscles, write(tmp_path, "bad.rbs", good.replace(old, new, 1)))
    assert e.item == item and problem in e.problem
