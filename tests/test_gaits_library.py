"""The built-in bipV2 biped and its seven gaits: loading by name or path, and facts derived from
the files (SimBiCon notes §1, §4.8; docs/simbicon.md)."""
import pytest

from gaits.errors import MusclegaitError
from gaits.library import GAIT_DIR, GAITS, load_biped, load_gait

BFS_ORDER = ["pelvis_torso", "lHip", "rHip", "torso_head", "lShoulder", "rShoulder", "lKnee",
             "rKnee", "lElbow", "rElbow", "lAnkle", "rAnkle", "lToeJoint", "rToeJoint"]
DURATIONS = {"fWalk": 0.7, "iWalk": 0.5, "bWalk": 0.6, "fJog": 0.4, "fJollyJog": 0.4,
             "sadWalk": 0.7, "stylizedWalk": 0.7}


def reference_pose(biped):
    """World CoM of every body with all orientations the identity."""
    pos = {biped.root: biped.root_position}
    for j in biped.joints:
        pos[j.child] = tuple(p + a - b for p, a, b in zip(pos[j.parent], j.parent_pos, j.child_pos))
    return pos


def vertical_extent(biped):
    pos = reference_pose(biped)
    ys = []
    for body in biped.bodies:
        for s in body.shapes:
            ends = (s.a[1], s.b[1]) if s.kind != "sphere" else (s.a[1],)
            ys += [pos[body.name][1] + y + sign * s.radius for y in ends for sign in (-1, 1)]
    return min(ys), max(ys)


def test_bipv2_facts():
    b = load_biped("bipV2")
    assert (len(b.bodies), len(b.joints), b.root) == (15, 14, "pelvis")
    assert b.total_mass == pytest.approx(70.4)
    assert [j.name for j in b.joints] == BFS_ORDER
    assert [x.name for x in b.bodies[1:]] == [j.child for j in b.joints]
    dofs = {"ball": 3, "hinge": 1, "universal": 2}
    assert sum(dofs[j.type] for j in b.joints) == 28
    assert {j.name for j in b.joints if j.type == "universal"} == {"lAnkle", "rAnkle"}
    assert b.joint("rAnkle").axes == ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0))   # the file's (a, b)
    bottom, top = vertical_extent(b)
    assert (bottom, top - bottom) == (pytest.approx(0.0, abs=1e-12), pytest.approx(1.845))
    pos = reference_pose(b)
    hip, knee, ankle = (tuple(p + o for p, o in zip(pos[b.joint(n).parent], b.joint(n).parent_pos))
                        for n in ("lHip", "lKnee", "lAnkle"))
    assert (hip[1], knee[1], ankle[1]) == pytest.approx((0.985, 0.515, 0.055))


@pytest.mark.parametrize("name", GAITS)
def test_every_gait_loads_by_any_case_and_by_path(name):
    gait = load_gait(name)
    assert gait.name == gait.controller.name == name
    assert load_gait(name.upper()) == gait == load_gait(GAIT_DIR / f"{name.lower()}.toml")
    assert gait.biped == load_biped("BIPV2")
    (state,) = gait.controller.states
    assert (state.duration, state.next_state, state.stance) == (DURATIONS[name], 0, "reverse")
    assert (gait.controller.start_state, gait.controller.starting_stance) == (0, "left")
    assert [n for n, _ in gait.controller.start.joints] == BFS_ORDER
    header = (GAIT_DIR / f"{name.lower()}.toml").read_text().splitlines()[0]
    assert header.startswith("# Figures from SimBiCon 1.5")


def test_fwalk_figures():
    c = load_gait("fwalk").controller
    assert c.gain("root").kp == 3000 and c.gain("lHip").scale == (1.0, 0.66, 1.0)
    assert (c.stance_hip_damping, c.stance_hip_max_velocity) == (25.0, 4.0)
    assert c.start.root_vel[2] == 1.07819 and c.start.heading == 0.005036
    swing_hip = c.states[0].trajectories[1]
    assert swing_hip.joint == "SWING_Hip"
    assert [(x.feedback.cd, x.feedback.cv) for x in swing_hip.components if x.feedback] == \
        [(-0.3, -0.3), (0.55, 0.3)]


def test_gaits_tuple_and_unknown_names():
    assert GAITS == ("fWalk", "iWalk", "bWalk", "fJog", "fJollyJog", "sadWalk", "stylizedWalk")
    with pytest.raises(MusclegaitError, match="unknown gait 'xWalk': expected one of fWalk, "
                                              "iWalk, bWalk, fJog, fJollyJog, sadWalk, stylizedWalk"):
        load_gait("xWalk")
    with pytest.raises(MusclegaitError, match="unknown biped 'bip3': expected one of bipV2"):
        load_biped("bip3")
