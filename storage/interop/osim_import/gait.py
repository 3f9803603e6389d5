"""A SimBiCon gait of bipV2 on an imported OpenSim body: the same controller (gains, FSM
states, splines, balance feedback) with its joints renamed by their roles.

The gait file this writes names the imported body's own joints (hip_l, knee_r, back), as a
user reading the model's files expects, and its swing and stance trajectories use the roles in
OpenSim's naming: SWING_hip targets hip_r in left stance (`gaits.schema.resolve_joint`: a
lower-case role takes its side as a suffix). bipV2's roles map onto gait2392's joints as

    lHip, rHip -> hip_l, hip_r       lKnee -> knee_l       lAnkle -> ankle_l
    lToeJoint  -> mtp_l              pelvis_torso -> back

bipV2's head, shoulders and elbows have no joint on a model whose torso carries its head and
arms (gait2392): their gains and trajectories are left out. gait2392's subtalar joint has no
bipV2 twin (bipV2's ankle is one universal joint): it gets the ankle's gains and no trajectory
(its PD holds it at its neutral angle). The start state takes each joint's relative orientation
and angular velocity from its bipV2 twin (simkit projects them onto a hinge's axis), the
subtalar at rest, and the root as bipV2's, lowered or raised so that the lowest contact point
stands where bipV2's does.
"""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

import simkit
from gaits.errors import MusclegaitError
from gaits.schema import Biped, Controller, Gait, GaitState, JointState, PDGain
from simkit import kinematics

# bipV2's role (its joint name without the side) -> gait2392's joint stem
ROLE_STEMS = {"Hip": "hip", "Knee": "knee", "Ankle": "ankle", "ToeJoint": "mtp"}
MIDLINE = {"pelvis_torso": "back"}
ADDED = {"subtalar": "Ankle"}        # gait2392's joint -> the bipV2 role whose gains it takes
SIDED = re.compile(r"(?P<side>[lr])(?P<role>[A-Z]\w*)\Z")
TRAJECTORY = re.compile(r"(?P<which>SWING_|STANCE_)(?P<role>\w+)\Z")


def joint_name(bipv2_name: str) -> str | None:
    """The imported body's joint for one of bipV2's ("lHip" -> "hip_l", "pelvis_torso" ->
    "back"), None where gait2392 has no such joint (head, arms)."""
    if bipv2_name == "root" or bipv2_name in MIDLINE:
        return MIDLINE.get(bipv2_name, bipv2_name)
    m = SIDED.match(bipv2_name)
    if m and m["role"] in ROLE_STEMS:
        return f"{ROLE_STEMS[m['role']]}_{m['side']}"
    return None


def trajectory_name(bipv2_name: str) -> str | None:
    """A trajectory's target on the imported body ("SWING_Hip" -> "SWING_hip", "pelvis_torso"
    -> "back"), None where gait2392 lacks the joint."""
    m = TRAJECTORY.match(bipv2_name)
    if m:
        stem = ROLE_STEMS.get(m["role"])
        return None if stem is None else m["which"] + stem
    return joint_name(bipv2_name)


def transfer(gait: Gait, biped: Biped, name: str | None = None) -> Gait:
    """`gait` (a torque SimBiCon gait of bipV2) on `biped` (an imported gait2392-family body)."""
    con = gait.controller
    if not isinstance(con, Controller):
        raise MusclegaitError(f"gait {gait.name!r}: only a SimBiCon gait moves onto an imported "
                              f"body, not a {type(con).__name__}")
    joints = [j.name for j in biped.joints]
    gains = {}
    for g in con.pd:
        target = joint_name(g.joint)
        if target in joints or target == "root":
            gains[target] = replace(g, joint=target)
    for j in joints:
        stem, _, side = j.rpartition("_")
        if stem in ADDED and j not in gains:
            twin = con.gain(f"{side}{ADDED[stem]}")
            if twin is not None:
                gains[j] = PDGain(j, twin.kp, twin.kd, twin.max_torque)
    missing = [j for j in joints if j not in gains]
    if missing:
        raise MusclegaitError(f"biped {biped.name!r}: no role of bipV2 maps onto its joints "
                              f"{', '.join(missing)}")
    states = tuple(replace(s, trajectories=tuple(
        replace(t, joint=trajectory_name(t.joint)) for t in s.trajectories
        if trajectory_name(t.joint) is not None)) for s in con.states)
    start = None if con.start is None else _start(con.start, gait.biped, biped)
    controller = replace(con, pd=tuple(gains[j] for j in ["root"] + joints if j in gains),
                         states=states, start=start)
    return Gait(name or gait.name, biped, controller, "torque")


def _start(start: GaitState, source: Biped, biped: Biped) -> GaitState:
    twins = {joint_name(n): js for n, js in start.joints}
    rest = JointState((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    moved = replace(start, joints=tuple((j.name, twins.get(j.name, rest)) for j in biped.joints))
    lift = _lowest_contact(source, start) - _lowest_contact(biped, moved)
    x, y, z = moved.root_pos
    return replace(moved, root_pos=(x, float(y + lift), z))


def _lowest_contact(biped: Biped, state: GaitState) -> float:
    """The height of the lowest contact sphere's bottom of `biped` in `state`."""
    model = simkit.build(biped, engine="numpy")
    s = simkit.state.from_gait_state(model, state)
    kin = kinematics.forward_kinematics(model, s.q, s.qd)
    b = model.sphere_body
    y = kin.pos[0, b, 1] + (kin.R[0, b, 1] * model.sphere_pos).sum(-1) - model.sphere_radius
    return float(np.min(y))
