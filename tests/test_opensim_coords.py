"""OpenSim coordinates without OpenSim: names mean what they say on our kinematics, q <->
coordinates round trips, and the export commands' bad input (one line, exit 2, nothing written)."""
from dataclasses import replace

import numpy as np
import pytest

import simkit
from gaits import toml_io
from gaits.errors import MusclegaitError
from gaits.library import load_biped
from gaits.schema import Muscle, MuscleSet, ViaPoint
from optimize.cli import main
from simkit.kinematics import forward_kinematics
from storage.interop import opensim_coords
from storage.interop.opensim_model import model_xml

BIPED = load_biped("bipV2")
LAYOUT = opensim_coords.layout(BIPED)
SIM = simkit.build(BIPED)
X, Y, Z = 0, 1, 2                         # x left, y up, z forward


def kinematics(coords):
    return forward_kinematics(SIM, opensim_coords.q_of(LAYOUT, coords), np.zeros((len(coords), SIM.nv)))


def moved(name, body, angle=0.3):
    """Displacement of `body`'s CoM when coordinate `name` goes from 0 to `angle`."""
    c = np.zeros((2, len(LAYOUT.names)))
    c[:, LAYOUT.names.index("pelvis_ty")] = 1.0
    c[1, LAYOUT.names.index(name)] = angle
    pos = kinematics(c).pos[:, SIM.body_index(body)]
    return pos[1] - pos[0]


def test_the_14_joints_get_anatomical_names():
    assert LAYOUT.names == [
        "pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz",
        "lumbar_extension", "lumbar_bending", "lumbar_rotation",
        "hip_flexion_l", "hip_adduction_l", "hip_rotation_l",
        "hip_flexion_r", "hip_adduction_r", "hip_rotation_r",
        "neck_extension", "neck_bending", "neck_rotation",
        "arm_add_l", "arm_flex_l", "arm_rot_l", "arm_add_r", "arm_flex_r", "arm_rot_r",
        "knee_angle_l", "knee_angle_r", "elbow_flex_l", "elbow_flex_r",
        "subtalar_angle_l", "ankle_angle_l", "subtalar_angle_r", "ankle_angle_r",
        "mtp_angle_l", "mtp_angle_r"]


def test_positive_coordinates_move_the_body_as_their_names_say():
    assert moved("hip_flexion_l", "lLowerleg")[Z] > 0 and moved("hip_flexion_r", "rLowerleg")[Z] > 0
    assert moved("hip_adduction_l", "lLowerleg")[X] < 0 < moved("hip_adduction_r", "rLowerleg")[X]
    assert moved("hip_rotation_l", "lToes")[X] < 0 < moved("hip_rotation_r", "rToes")[X]   # internal
    assert moved("knee_angle_l", "lFoot")[Z] < 0 and moved("knee_angle_r", "rFoot")[Z] < 0
    assert moved("ankle_angle_l", "lToes")[Y] > 0 and moved("ankle_angle_r", "rToes")[Y] > 0
    assert moved("mtp_angle_l", "lToes")[Y] > 0 and moved("mtp_angle_r", "rToes")[Y] > 0
    assert moved("lumbar_extension", "head")[Z] < 0 and moved("neck_extension", "head")[Z] < 0
    assert moved("lumbar_bending", "head")[X] < 0                      # to the right
    assert moved("lumbar_rotation", "lUpperarm")[Z] < 0                # turning left
    assert moved("elbow_flex_l", "lLowerarm")[Z] > 0 and moved("elbow_flex_r", "rLowerarm")[Z] > 0
    assert moved("arm_add_l", "lLowerarm")[Y] < 0 and moved("arm_add_r", "rLowerarm")[Y] < 0
    assert moved("arm_flex_l", "lLowerarm")[Z] > 0 and moved("arm_flex_r", "rLowerarm")[Z] > 0
    assert moved("pelvis_tilt", "head")[Z] < 0                         # posterior tilt
    assert moved("pelvis_list", "head")[X] < 0                         # to the right
    assert moved("pelvis_tx", "head", 0.1) == pytest.approx([0, 0, 0.1])
    assert moved("pelvis_tz", "head", 0.1) == pytest.approx([-0.1, 0, 0])


def test_subtalar_is_inversion_and_arm_rot_internal_rotation():
    c = np.zeros((4, len(LAYOUT.names)))
    for row, name in enumerate(("subtalar_angle_l", "subtalar_angle_r")):
        c[row, LAYOUT.names.index(name)] = 0.3
    c[2:, LAYOUT.names.index("elbow_flex_l")] = c[2:, LAYOUT.names.index("elbow_flex_r")] = 1.5
    c[3, [LAYOUT.names.index("arm_rot_l"), LAYOUT.names.index("arm_rot_r")]] = 0.5
    kin = kinematics(c)
    sole = lambda row, foot: kin.R[row, SIM.body_index(foot)] @ [0.0, -1.0, 0.0]  # noqa: E731
    assert sole(0, "lFoot")[X] < 0 < sole(1, "rFoot")[X]                # soles face the midline
    for forearm in ("lLowerarm", "rLowerarm"):                          # bent forward, it drops
        i = SIM.body_index(forearm)
        assert kin.pos[3, i, Y] < kin.pos[2, i, Y] - 0.05


def test_q_coordinates_round_trips():
    rng = np.random.default_rng(5)
    lo, hi = np.array([c.range for c in LAYOUT.coordinates]).T
    coords = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3), size=(50, len(lo)))
    q = opensim_coords.q_of(LAYOUT, coords)
    np.testing.assert_allclose(opensim_coords.coordinates(LAYOUT, q), coords, rtol=0, atol=1e-12)
    kin = forward_kinematics(SIM, q, np.zeros((50, SIM.nv)))
    back = opensim_coords.q_from_poses(LAYOUT, SIM.body_names, kin.pos, kin.quat)
    np.testing.assert_allclose(opensim_coords.coordinates(LAYOUT, back), coords, rtol=0, atol=1e-9)


def test_euler_angles_of_a_left_handed_axis_triple():
    axes = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])   # det -1
    angles = np.array([[0.4, -1.2, 2.9], [-3.0, 0.1, -0.2]])
    R = opensim_coords.rotation(axes, angles)
    np.testing.assert_allclose(opensim_coords.euler_angles(R, axes), angles, atol=1e-12)


def renamed_joint(biped, old, new):
    joints = tuple(replace(j, name=new) if j.name == old else j for j in biped.joints)
    return replace(biped, joints=joints)


def test_other_joints_get_generic_names_in_our_terms():
    biped = renamed_joint(renamed_joint(BIPED, "lKnee", "knee_left"), "lAnkle", "ankle_left")
    names = opensim_coords.layout(biped).names
    assert "knee_left_angle" in names and "knee_angle_r" in names
    assert names.index("ankle_left_beta") + 1 == names.index("ankle_left_alpha")
    # a SimBiCon name whose axes do not fit its anatomy falls back to the generic names
    tilted = tuple(replace(j, axes=((0.0, 0.0, 1.0),)) if j.name == "lKnee" else j for j in BIPED.joints)
    assert "lKnee_angle" in opensim_coords.layout(replace(BIPED, joints=tilted)).names


def muscle(name="m", vias=(("pelvis", (0.1, 0.0, 0.05)), ("lUpperleg", (0.0, 0.1, 0.04))), **kw):
    return Muscle(name, tuple(ViaPoint(b, p) for b, p in vias), kw.get("fmax", 1000.0),
                  kw.get("l_opt", 0.1), kw.get("l_slack", 0.05))


@pytest.mark.parametrize("muscles, message", [
    ((muscle(vias=(("pelvis", (0, 0, 0)),)),), "needs at least 2 via points"),
    ((muscle(vias=(("pelvis", (0, 0, 0)), ("wing", (0, 0, 0)))),), "has no body 'wing'"),
    ((muscle(fmax=0.0),), "fmax: muscle 'm': must be > 0"),
    ((muscle(l_slack=-0.1),), "l_slack: muscle 'm': must be > 0"),
    ((muscle("bad name"),), "muscle 'bad name': not a valid OpenSim name"),
    ((muscle(), muscle()), "muscle names must be unique"),
    ((muscle(vias=(("pelvis", (0, 0, 0)), ("pelvis", (0, 0, 0)), ("lUpperleg", (0, 0.1, 0)))),),
     "muscle 'm': via points 0 and 1 coincide"),
])
def test_a_muscle_opensim_cannot_represent_is_one_line_and_no_file(tmp_path, capsys, muscles, message):
    toml_io.write(MuscleSet("bad", muscles), tmp_path / "bad.toml")
    out = tmp_path / "m.osim"
    assert main(["export-osim", "fWalk", "--muscles", str(tmp_path / "bad.toml"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "bad.toml"]
    with pytest.raises(MusclegaitError, match=message.split(": ")[-1]):       # the library call too
        model_xml(BIPED, MuscleSet("bad", muscles))


@pytest.mark.parametrize("joint, change, message", [
    ("lHip", dict(axes=((1.0, 0.0, 0.0), (0.6, 0.8, 0.0))), "ball axes not orthogonal"),
    ("lAnkle", dict(axes=((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0))), "universal axes are parallel"),
    ("rKnee", dict(name="r Knee"), "coordinate 'r Knee_angle' is not a valid OpenSim name"),
    ("rToeJoint", dict(name="lToeJoint"), "two coordinates would be named 'mtp_angle_l'"),
])
def test_a_coordinate_that_cannot_be_named_is_one_line_and_no_file(tmp_path, capsys, joint, change, message):
    biped = replace(BIPED, joints=tuple(replace(j, **change) if j.name == joint else j
                                        for j in BIPED.joints))
    toml_io.write(biped, tmp_path / "b.toml")
    out = tmp_path / "b.osim"
    assert main(["export-osim", str(tmp_path / "b.toml"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_model_xml_names_every_coordinate_once():
    text = model_xml(BIPED)
    for name in LAYOUT.names:
        assert text.count(f'<Coordinate name="{name}">') == 1
