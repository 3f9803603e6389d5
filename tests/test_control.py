"""The batched SimBiCon controller against hand-computed values (SimBiCon notes §4).

Sign convention under test: the returned torque acts on the joint's child body (world frame).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from gaits.schema import Component, ConState, Controller, Feedback, PDGain, Trajectory
from simkit.control import (LEFT, RIGHT, advance_control, compile_controllers, compute_torques,
                            init_control)
from test_control_fixtures import (X, Y, Z, fwalk, identity_kin, make_model, synthetic_kin)

M = make_model()
J = {n: i for i, n in enumerate(M.joint_names)}
BODY = {n: i for i, n in enumerate(M.body_names)}


def rq(angle, axis):
    return np.concatenate([[math.cos(angle / 2)], np.asarray(axis, float) * math.sin(angle / 2)])


def qmul(a, b):
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0])


def conj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotvec(q):
    q = q if q[0] >= 0 else -q
    s = np.linalg.norm(q[1:])
    return np.zeros(3) if s == 0 else q[1:] / s * 2 * math.asin(min(s, 1.0))


def rot_mat(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def const(axis, value, rev=None, fb=None):
    return Component(axis, ((0.0, float(value)),), rev, fb)


def controller(trajs=(), pd=(), name="test", duration=0.7, **kw):
    return Controller(name, tuple(pd), (ConState(0, duration, trajectories=tuple(trajs)),), **kw)


def gain(joint, kp, kd=0.0, max_torque=10000.0, scale=(1.0, 1.0, 1.0)):
    return PDGain(joint, kp, kd, max_torque, scale)


def run(ctrl, kin, stance=LEFT, phase=0.0, model=M):
    spec, params = compile_controllers(model, [ctrl] * kin.body_quat.shape[0])
    cs = init_control(spec, params)
    cs.stance = np.full(kin.body_quat.shape[0], stance)
    cs.phase = np.full(kin.body_quat.shape[0], phase)
    torque, targets = compute_torques(spec, params, cs, kin)
    return torque, targets, cs


# ------------------------------------------------------------------ PD on quaternions (§4.4)

def test_pd_torque_for_a_known_rotation_about_x():
    ctrl = controller([Trajectory("lKnee", (const(X, 0.3),))], [gain("lKnee", 300, 30)])
    kin = identity_kin(M)
    torque, targets, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], [300 * 0.3, 0, 0], atol=1e-12)
    mask = np.ones(M.nj, bool)
    mask[J["lKnee"]] = False
    assert not torque[0, mask].any()                   # no other joint has gains
    np.testing.assert_allclose(targets[0, J["lKnee"]], rq(0.3, X), atol=1e-15)

    # damping on the relative angular velocity: child 2 rad/s, parent 0.5 rad/s about z
    kin.body_omega[0, BODY["lLowerleg"]] = [0, 0, 2.0]
    kin.body_omega[0, BODY["lUpperleg"]] = [0, 0, 0.5]
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], [90.0, 0, -30 * 1.5], atol=1e-12)

    # per-axis scale, then clamp to ±scale·maxTorque, in the child frame
    ctrl = controller([Trajectory("lKnee", (const(X, 0.3),))],
                      [gain("lKnee", 300, 30, max_torque=40.0, scale=(1.0, 0.2, 0.5))])
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], [40.0, 0, -20.0], atol=1e-12)
    ctrl = controller([Trajectory("lKnee", (const(X, 0.3),))],
                      [gain("lKnee", 300, 30, max_torque=100.0, scale=(1.0, 0.2, 0.5))])
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], [90.0, 0, -22.5], atol=1e-12)


def test_pd_torque_rotates_with_the_leg_and_takes_the_short_way():
    ctrl = controller([Trajectory("lKnee", (const(X, 0.3),))], [gain("lKnee", 300)])
    kin = identity_kin(M)
    qleg = rq(0.7, np.array([0.3, 0.9, -0.2]) / np.linalg.norm([0.3, 0.9, -0.2]))
    kin.body_quat[0, BODY["lUpperleg"]] = qleg
    kin.body_quat[0, BODY["lLowerleg"]] = -qleg      # same orientation, other sign
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], rot_mat(qleg) @ [90.0, 0, 0], atol=1e-10)
    # a target 0.3 rad beyond the current angle from the other side: restoring, either sign of q
    kin.body_quat[0, BODY["lLowerleg"]] = qmul(qleg, rq(0.6, X))
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lKnee"]], rot_mat(qleg) @ [-90.0, 0, 0], atol=1e-10)


def test_character_frame_pd_targets_the_world_and_damps_absolute_velocity():
    target = rq(0.2, X)
    pelvis = rq(0.5, Y)                               # heading 0.5
    desired = qmul(pelvis, target)
    kin = identity_kin(M)
    kin.body_quat[0, 0] = pelvis
    kin.body_omega[0, BODY["lFoot"]] = [1.0, 0, 0]
    kin.body_omega[0, BODY["lLowerleg"]] = [5.0, 0, 0]     # ignored in the character frame
    ctrl = controller([Trajectory("lAnkle", (const(X, 0.2),), character_frame=True)],
                      [gain("lAnkle", 75, 10)])
    torque, targets, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lAnkle"]], 75 * rotvec(desired) - 10 * np.array([1.0, 0, 0]),
                               atol=1e-10)
    # reported target is relative to the parent (the shank, identity here)
    np.testing.assert_allclose(targets[0, J["lAnkle"]], desired, atol=1e-15)
    # parent-relative instead: the target is the relative orientation, ω relative to the shank
    ctrl = controller([Trajectory("lAnkle", (const(X, 0.2),))], [gain("lAnkle", 75, 10)])
    torque, _, _ = run(ctrl, kin)
    np.testing.assert_allclose(torque[0, J["lAnkle"]], [75 * 0.2 - 10 * (1.0 - 5.0), 0, 0], atol=1e-10)


# ------------------------------------------------------------------ root and hips (§4.7)

def _hip_setup(stance, forces, root_strength=None):
    trajs = []
    if root_strength is not None:
        trajs.append(Trajectory("root", (), strength=((0.0, root_strength),)))
    pd = [gain("root", 3000), gain("lHip", 100), gain("rHip", 100), gain("pelvis_torso", 100)]
    kin = identity_kin(M)
    kin.body_quat[0, 0] = rq(0.1, Z)                  # pelvis rolled 0.1 rad
    kin.foot_force[0, :, 1] = forces
    return run(controller(trajs, pd), kin, stance=stance)[0][0]


def test_hip_make_up_torque_split_by_foot_load():
    # root PD: q_err = rot(-0.1, z) -> torque on the pelvis (0, 0, -300); each of the three
    # pelvis children tracks identity from a parent rolled +0.1: (0, 0, +10) on the child.
    # M = -tau_root - sum = (0, 0, 300 - 30) = 270; stance share r = 300 / 400 = 0.75.
    t = _hip_setup(LEFT, [300.0, 100.0])
    np.testing.assert_allclose(t[J["lHip"]], [0, 0, 10 + 0.75 * 270], atol=1e-9)
    np.testing.assert_allclose(t[J["rHip"]], [0, 0, 10 + 0.25 * 270], atol=1e-9)
    np.testing.assert_allclose(t[J["pelvis_torso"]], [0, 0, 10], atol=1e-9)
    # the pelvis receives minus its children's torques: exactly the root PD torque
    net = -(t[J["lHip"]] + t[J["rHip"]] + t[J["pelvis_torso"]])
    np.testing.assert_allclose(net, [0, 0, -300], atol=1e-9)
    # right stance: the right hip is the stance hip and takes the stance-foot share
    t = _hip_setup(RIGHT, [100.0, 300.0])
    np.testing.assert_allclose(t[J["rHip"]], [0, 0, 10 + 0.75 * 270], atol=1e-9)
    np.testing.assert_allclose(t[J["lHip"]], [0, 0, 10 + 0.25 * 270], atol=1e-9)


def test_root_strength_scales_the_make_up_torque_and_no_contact_removes_it():
    t = _hip_setup(LEFT, [300.0, 100.0], root_strength=0.5)
    np.testing.assert_allclose(t[J["lHip"]], [0, 0, 10 + 0.75 * 270 * 0.5], atol=1e-9)
    t = _hip_setup(LEFT, [300.0, 100.0], root_strength=3.0)      # clamped to 1
    np.testing.assert_allclose(t[J["lHip"]], [0, 0, 10 + 0.75 * 270], atol=1e-9)
    t = _hip_setup(LEFT, [0.0, 0.0])                             # airborne: ratio -1, strength 0
    np.testing.assert_allclose(t[J["lHip"]], [0, 0, 10], atol=1e-9)
    np.testing.assert_allclose(t[J["rHip"]], [0, 0, 10], atol=1e-9)


def test_heading_control_sign():
    # pelvis yawed +0.2: the root PD (yaw scale 0.2) asks for -Kp·0.2·0.2 about y on the pelvis
    pd = [gain("root", 3000, scale=(1.0, 0.2, 1.0)), gain("lHip", 0), gain("rHip", 0)]
    kin = identity_kin(M)
    kin.body_quat[0, 0] = rq(0.2, Y)
    kin.foot_force[0, 0, 1] = 500.0
    ctrl = controller([], pd)
    t = run(ctrl, kin)[0][0]
    net = -(t[J["lHip"]] + t[J["rHip"]] + t[J["pelvis_torso"]])
    np.testing.assert_allclose(net, [0, -3000 * 0.2 * 0.2, 0], atol=1e-9)
    # desired heading 0.2: nothing to correct; heading control off: the current heading is kept
    spec, params = compile_controllers(M, [ctrl])
    cs = init_control(spec, params)
    params.desired_heading[:] = 0.2
    t = compute_torques(spec, params, cs, kin)[0][0]
    np.testing.assert_allclose(t, 0, atol=1e-9)
    params.desired_heading[:] = 0.0
    params.heading_control[:] = False
    t = compute_torques(spec, params, cs, kin)[0][0]
    np.testing.assert_allclose(t, 0, atol=1e-9)
    # the real fWalk: a +0.2 yaw gets a restoring yaw torque on the pelvis
    biped, fw = fwalk()
    model = make_model(biped)
    jn = list(model.joint_names)
    t = run(fw, kin, model=model)[0][0]
    net = -sum(t[jn.index(n)] for n in ("lHip", "rHip", "pelvis_torso"))
    assert net[1] == pytest.approx(-3000 * 0.2 * 0.2, rel=0.05)


def test_stance_hip_yaw_damping():
    def damp(w_pelvis, w_thigh, stance=LEFT, damping=25.0, max_torque=10000.0):
        pd = [gain("lHip", 0, max_torque=max_torque), gain("rHip", 0, max_torque=max_torque)]
        ctrl = controller([], pd, stance_hip_damping=damping, stance_hip_max_velocity=4.0)
        kin = identity_kin(M)
        kin.body_omega[0, 0, 1] = w_pelvis
        thigh = "lUpperleg" if stance == LEFT else "rUpperleg"
        kin.body_omega[0, BODY[thigh], 1] = w_thigh
        return run(ctrl, kin, stance=stance)[0][0]

    # w = 2.5 - 0.5 = 2 -> the stance thigh gets +25·2² about y (the pelvis -100)
    np.testing.assert_allclose(damp(2.5, 0.5)[J["lHip"]], [0, 100.0, 0], atol=1e-12)
    assert not damp(2.5, 0.5)[J["rHip"]].any()
    np.testing.assert_allclose(damp(0.5, 2.5)[J["lHip"]], [0, -100.0, 0], atol=1e-12)
    np.testing.assert_allclose(damp(10.0, 0.0)[J["lHip"]], [0, 25 * 16.0, 0], atol=1e-12)  # |w| <= 4
    np.testing.assert_allclose(damp(2.5, 0.5, stance=RIGHT)[J["rHip"]], [0, 100.0, 0], atol=1e-12)
    assert not damp(2.5, 0.5, damping=-1.0).any()
    np.testing.assert_allclose(damp(2.5, 0.5, max_torque=60.0)[J["lHip"]], [0, 60.0, 0], atol=1e-12)


def test_height_fade_on_pelvis_height():
    ctrl = controller([Trajectory("lKnee", (const(X, 0.3),))], [gain("lKnee", 300)])
    for h, f in ((1.0, 1.0), (0.4, 1.0), (0.3, 0.5), (0.25, 0.25), (0.2, 0.0), (0.0, 0.0)):
        t = run(ctrl, identity_kin(M, pelvis_height=h))[0][0]
        np.testing.assert_allclose(t[J["lKnee"]], [90.0 * f, 0, 0], atol=1e-12)


# ------------------------------------------------------------------ names, frames, feedback

def test_swing_stance_resolution_and_swing_hip_frame():
    trajs = [Trajectory("SWING_Knee", (const(X, 0.5),)), Trajectory("STANCE_Knee", (const(X, 0.1),)),
             Trajectory("SWING_Hip", (const(X, -0.3),)), Trajectory("STANCE_Hip", (const(X, -0.2),))]
    ctrl = controller(trajs)
    kin = identity_kin(M)
    pelvis = rq(0.25, X)                              # pelvis pitched: heading frame != pelvis frame
    kin.body_quat[0, 0] = pelvis
    for stance, sw, st in ((LEFT, "r", "l"), (RIGHT, "l", "r")):
        _, tg, _ = run(ctrl, kin, stance=stance)
        np.testing.assert_allclose(tg[0, J[sw + "Knee"]], rq(0.5, X), atol=1e-15)
        np.testing.assert_allclose(tg[0, J[st + "Knee"]], rq(0.1, X), atol=1e-15)
        # the swing hip is always character-frame: relative target = pelvis* · heading · q
        np.testing.assert_allclose(tg[0, J[sw + "Hip"]], qmul(conj(pelvis), rq(-0.3, X)), atol=1e-15)
        # a stance-hip trajectory without the flag stays parent-relative
        np.testing.assert_allclose(tg[0, J[st + "Hip"]], rq(-0.2, X), atol=1e-15)
    spec, _ = compile_controllers(M, [ctrl])
    rm = spec.states[0].row_map
    assert rm[LEFT, J["rKnee"]] == 0 and rm[RIGHT, J["lKnee"]] == 0
    assert rm[LEFT, J["lKnee"]] == 1 and rm[RIGHT, J["rKnee"]] == 1


def test_unknown_names_are_clear_errors():
    with pytest.raises(MusclegaitError, match="rFoo"):
        compile_controllers(M, [controller([Trajectory("SWING_Foo", (const(X, 0.1),))])])
    with pytest.raises(MusclegaitError, match="neck"):
        compile_controllers(M, [controller([], [gain("neck", 10)])])


def test_reverse_and_component_order():
    # q = q_3 · q_2 · q_1, with reverseTargetAngleOnStance negating in that stance only
    comps = (const(Y, 0.2, rev="left"), const(X, -0.4), const(Z, 0.3, rev="right"))
    ctrl = controller([Trajectory("torso_head", comps)])
    kin = identity_kin(M)
    _, tg, _ = run(ctrl, kin, stance=LEFT)
    expect = qmul(rq(0.3, Z), qmul(rq(-0.4, X), rq(-0.2, Y)))
    np.testing.assert_allclose(tg[0, J["torso_head"]], expect, atol=1e-15)
    _, tg, _ = run(ctrl, kin, stance=RIGHT)
    expect = qmul(rq(-0.3, Z), qmul(rq(-0.4, X), rq(0.2, Y)))
    np.testing.assert_allclose(tg[0, J["torso_head"]], expect, atol=1e-15)


def _feedback_target(stance, d, v, fb, base=0.1, heading=0.0, d_traj_x=(), v_traj_x=()):
    traj = Trajectory("SWING_Hip", (const(Z, base, rev="left", fb=fb),))
    ctrl = Controller("fb", (), (ConState(0, 0.7, d_traj_x=tuple(d_traj_x), v_traj_x=tuple(v_traj_x),
                                          trajectories=(traj,)),))
    kin = identity_kin(M)
    pelvis = rq(heading, Y)
    kin.body_quat[0, 0] = pelvis
    foot = BODY["lFoot" if stance == LEFT else "rFoot"]
    kin.body_pos[0, foot] = [0.3, 0.05, -0.2]
    kin.com[0] = kin.body_pos[0, foot] + d
    kin.com_vel[0] = v
    _, tg, _ = run(ctrl, kin, stance=stance)
    hip = J["rHip" if stance == LEFT else "lHip"]
    return qmul(pelvis, tg[0, hip])                   # the target in the world = heading · q


def test_feedback_term_with_known_d_and_v():
    fb = Feedback(X, cd=0.55, cv=0.3)
    # left stance: base reversed to -0.1, then + 0.55·0.1 + 0.3·0.2 = 0.015 about z
    got = _feedback_target(LEFT, [0.1, 0.0, 0.05], [0.2, 0.0, 1.0], fb)
    np.testing.assert_allclose(got, rq(0.015, Z), atol=1e-15)
    # clamps: d·a limited to 0.05 -> -0.1 + 0.0275 + 0.06
    fbc = Feedback(X, cd=0.55, cv=0.3, d_max=0.05)
    got = _feedback_target(LEFT, [0.1, 0.0, 0.05], [0.2, 0.0, 1.0], fbc)
    np.testing.assert_allclose(got, rq(-0.0125, Z), atol=1e-15)
    fbc = Feedback(X, cd=0.55, cv=0.3, v_min=-0.05)
    got = _feedback_target(LEFT, [0.1, 0.0, 0.05], [-0.2, 0.0, 1.0], fbc)
    np.testing.assert_allclose(got, rq(-0.1 + 0.055 - 0.015, Z), atol=1e-15)
    # right stance with d0, v0 profiles: their x is negated in right stance
    got = _feedback_target(RIGHT, [-0.1, 0.0, 0.0], [-0.2, 0.0, 1.0], fb,
                           d_traj_x=[(0.0, 0.04)], v_traj_x=[(0.0, 0.1)])
    theta = 0.1 + 0.55 * (-0.1 + 0.04) + 0.3 * (-0.2 + 0.1)
    np.testing.assert_allclose(got, rq(theta, Z), atol=1e-15)
    # d and v are taken in the character frame: heading +90°, CoM ahead in world +x
    # -> q_h* (0.1, 0, 0) = (0, 0, 0.1): no lateral offset in the character frame
    got = _feedback_target(LEFT, [0.1, 0.0, 0.0], [0.0, 0.0, 0.0], fb, heading=math.pi / 2)
    np.testing.assert_allclose(got, qmul(rq(math.pi / 2, Y), rq(-0.1, Z)), atol=1e-12)
    got = _feedback_target(LEFT, [0.0, 0.0, -0.1], [0.0, 0.0, 0.0], fb, heading=math.pi / 2)
    np.testing.assert_allclose(got, qmul(rq(math.pi / 2, Y), rq(-0.1 + 0.055, Z)), atol=1e-12)


def test_heading_ignores_pelvis_tilt():
    # pelvis = heading(0.3) · tilt about a horizontal axis: feedback sees the 0.3 heading only
    fb = Feedback(X, cd=1.0)
    traj = Trajectory("SWING_Hip", (const(Z, 0.0, fb=fb),))
    ctrl = controller([traj])
    kin = identity_kin(M)
    tilt = rq(0.4, np.array([1.0, 0.0, 1.0]) / math.sqrt(2))
    kin.body_quat[0, 0] = qmul(rq(0.3, Y), tilt)
    kin.com[0] = kin.body_pos[0, BODY["lFoot"]] + [math.cos(0.3) * 0.1, 0.0, -math.sin(0.3) * 0.1]
    _, tg, _ = run(ctrl, kin)
    world = qmul(kin.body_quat[0, 0], tg[0, J["rHip"]])
    np.testing.assert_allclose(world, qmul(rq(0.3, Y), rq(0.1, Z)), atol=1e-12)


# ------------------------------------------------------------------ strength (§4.3, §8.6)

def test_strength_persists_for_joints_without_trajectory():
    trajs = [Trajectory("SWING_Hip", (const(X, 0.0),), strength=((0.0, 0.5),)),
             Trajectory("SWING_Ankle", (const(X, 0.0),), strength=((0.0, 0.3),)),
             Trajectory("STANCE_Ankle", (const(X, 0.0),))]
    ctrl = controller(trajs, [gain("lHip", 100), gain("rHip", 100)])
    spec, params = compile_controllers(M, [ctrl])
    cs = init_control(spec, params)
    kin = identity_kin(M)
    kin.body_quat[0, BODY["rUpperleg"]] = rq(0.2, X)
    compute_torques(spec, params, cs, kin)
    s = cs.strength[0]
    assert s[J["rHip"]] == 0.5 and s[J["lHip"]] == 1.0 and s[J["rAnkle"]] == 0.3 and s[J["lAnkle"]] == 1.0
    cs.stance[:] = RIGHT
    t, _ = compute_torques(spec, params, cs, kin)
    s = cs.strength[0]
    # rHip is now the stance hip with no trajectory: it keeps 0.5; rAnkle is the stance ankle
    # whose trajectory has no strength profile: 1
    assert s[J["lHip"]] == 0.5 and s[J["rHip"]] == 0.5 and s[J["lAnkle"]] == 0.3 and s[J["rAnkle"]] == 1.0
    # the stance hip's PD torque is scaled by its persisted strength (no make-up: no contact)
    np.testing.assert_allclose(t[0, J["rHip"]], 0.5 * 100 * np.array([-0.2, 0, 0]), atol=1e-12)


# ------------------------------------------------------------------ FSM (§4.1)

def _fsm(phases, swing_force, stance_force=0.0, transition="footDown", stance=LEFT):
    ctrl = Controller("fsm", (), (ConState(0, 0.7, next_state=0, transition=transition),))
    spec, params = compile_controllers(M, [ctrl] * len(phases))
    cs = init_control(spec, params)
    cs.stance[:] = stance
    cs.phase = np.array(phases, float)
    ff = np.zeros((len(phases), 2, 3))
    ff[:, 1 - stance, 1] = swing_force
    ff[:, stance, 1] = stance_force
    return advance_control(spec, params, cs, ff, 0.0005)


def test_foot_down_transition():
    dphi = 0.0005 / 0.7
    new, swapped = _fsm([0.2, 0.6, 0.6, 0.6, 0.6, 0.9999], [30.0, 30.0, 20.0, -30.0, 10.0, 0.0],
                        stance_force=500.0)
    np.testing.assert_array_equal(swapped, [False, True, False, True, False, True])
    np.testing.assert_array_equal(new.stance, [LEFT, RIGHT, LEFT, RIGHT, LEFT, RIGHT])
    np.testing.assert_allclose(new.phase, [0.2 + dphi, 0, 0.6 + dphi, 0, 0.6 + dphi, 0], atol=1e-15)
    # not before phase 0.5, whatever the force; the stance foot's force does not count
    new, swapped = _fsm([0.499], [100.0])
    assert not swapped[0] and new.phase[0] == pytest.approx(0.499 + dphi)
    new, swapped = _fsm([0.5 - dphi / 2], [100.0])            # crosses 0.5 in this step
    assert swapped[0]
    new, swapped = _fsm([0.9], [0.0], stance_force=1000.0)
    assert not swapped[0]
    # right stance: the swing foot is the left one
    new, swapped = _fsm([0.7], [50.0], stance=RIGHT)
    assert swapped[0] and new.stance[0] == LEFT


def test_time_up_transition_ignores_forces():
    new, swapped = _fsm([0.7, 0.9999], [100.0, 0.0], transition="timeUp")
    np.testing.assert_array_equal(swapped, [False, True])


def test_stance_rules_next_state_and_start():
    def state(i, nxt, stance, value):
        return ConState(i, 0.001, next_state=nxt, transition="timeUp", stance=stance,
                        trajectories=(Trajectory("lKnee", (const(X, value),)),))
    ctrl = Controller("fsm3", (), (state(0, 1, "reverse", 0.1), state(1, 2, "same", 0.2),
                                   state(2, -1, "right", 0.3)), start_state=0, starting_stance="left")
    spec, params = compile_controllers(M, [ctrl])
    cs = init_control(spec, params)
    assert cs.state[0] == 0 and cs.stance[0] == LEFT
    seen = []
    ff = np.zeros((1, 2, 3))
    for _ in range(8):                                    # T = 0.001 s: 2 steps per state
        cs, swapped = advance_control(spec, params, cs, ff, 0.0005)
        seen.append((int(cs.state[0]), int(cs.stance[0]), bool(swapped[0])))
    assert seen[1::2] == [(1, LEFT, False), (2, RIGHT, True), (0, LEFT, True), (1, LEFT, False)]
    # bipeds in different states get their own state's targets
    spec, params = compile_controllers(M, [ctrl] * 3)
    cs = init_control(spec, params)
    cs.state = np.array([2, 0, 1])
    _, tg = compute_torques(spec, params, cs, identity_kin(M, 3))
    for b, val in enumerate((0.3, 0.1, 0.2)):
        np.testing.assert_allclose(tg[b, J["lKnee"]], rq(val, X), atol=1e-15)
    # startAtState applies the state's stance rule to the initial left stance; startingStance
    # (when given) then overrides it
    for starting, expect in ((None, RIGHT), ("left", LEFT), ("right", RIGHT)):
        c = Controller("s", (), (state(0, 0, "reverse", 0.1),), starting_stance=starting)
        spec, params = compile_controllers(M, [c])
        assert init_control(spec, params).stance[0] == expect


# ------------------------------------------------------------------ batches

def _perturbed(spec, params, rng):
    """New params (the tabulated ones are read-only) with every biped's values perturbed."""
    new = {}
    for name in ("kp", "kd", "knot_v", "fb_cd", "fb_cv", "duration", "stance_hip_damping",
                 "desired_heading"):
        a = getattr(params, name)
        new[name] = a * rng.uniform(0.7, 1.3, a.shape)
        if name == "desired_heading":
            new[name] += rng.normal(scale=0.2, size=a.shape)
    new["scale"] = params.scale * rng.uniform(0.5, 1.0, params.scale.shape)
    new["heading_control"] = params.heading_control.copy()
    new["heading_control"][::3] = False
    return dataclasses.replace(params, **new)


def test_batch_rows_equal_single_runs_bit_for_bit():
    biped, ctrl = fwalk()
    model = make_model(biped)
    B = 8
    rng = np.random.default_rng(7)
    spec, params = compile_controllers(model, [ctrl] * B)
    params = _perturbed(spec, params, rng)
    cs = init_control(spec, params)
    cs.stance = rng.integers(0, 2, B)
    cs.phase = rng.uniform(0, 1.1, B)
    cs.strength = rng.uniform(0.5, 1.0, (B, model.nj))
    kin = synthetic_kin(model, B, seed=3)
    kin.foot_force[1] = 0.0
    single = []
    for b in range(B):
        kb = type(kin)(**{k: v[b:b + 1].copy() for k, v in vars(kin).items()})
        cb = cs.take([b])
        tb, gb = compute_torques(spec, params.take([b]), cb, kb)
        nb_, sw = advance_control(spec, params.take([b]), cb, kb.foot_force, 0.0005)
        single.append((tb, gb, cb.strength, nb_, sw))
    torque, targets = compute_torques(spec, params, cs, kin)
    new, swapped = advance_control(spec, params, cs, kin.foot_force, 0.0005)
    for b, (tb, gb, sb, nb_, sw) in enumerate(single):
        np.testing.assert_array_equal(torque[b], tb[0])
        np.testing.assert_array_equal(targets[b], gb[0])
        np.testing.assert_array_equal(cs.strength[b], sb[0])
        np.testing.assert_array_equal(new.phase[b], nb_.phase[0])
        assert new.stance[b] == nb_.stance[0] and swapped[b] == sw[0]


def test_per_biped_values_change_only_their_row():
    biped, ctrl = fwalk()
    model = make_model(biped)
    spec, params = compile_controllers(model, [ctrl] * 3)
    cs = init_control(spec, params)
    cs.phase[:] = 0.3
    kin = synthetic_kin(model, 1, seed=1)
    kin3 = type(kin)(**{k: np.repeat(v, 3, 0) for k, v in vars(kin).items()})
    t0, _ = compute_torques(spec, params, cs, kin3)
    np.testing.assert_array_equal(t0[0], t0[1])
    knot_v, kp = params.knot_v.copy(), params.kp.copy()   # tabulated: read-only, new params
    knot_v[1] += 0.05
    kp[2] *= 2
    params = dataclasses.replace(params, knot_v=knot_v, kp=kp)
    t1, _ = compute_torques(spec, params, cs, kin3)
    np.testing.assert_array_equal(t1[0], t0[0])
    assert np.abs(t1[1] - t0[1]).max() > 1.0 and np.abs(t1[2] - t0[2]).max() > 1.0


def test_structure_mismatch_is_a_clear_error():
    biped, ctrl = fwalk()
    model = make_model(biped)
    st = ctrl.states[0]
    k = next(i for i, t in enumerate(st.trajectories) if t.joint == "SWING_Knee")
    tr = st.trajectories[k]
    fewer = Trajectory(tr.joint, (Component(tr.components[0].axis, tr.components[0].knots[:-1]),),
                       tr.character_frame, tr.strength)
    other = _replace_traj(ctrl, k, fewer)
    with pytest.raises(MusclegaitError, match="SWING_Knee.*knot count"):
        compile_controllers(model, [ctrl, other])
    tilted = Trajectory(tr.joint, (Component(Z, tr.components[0].knots),), tr.character_frame, tr.strength)
    with pytest.raises(MusclegaitError, match="controller 1.*axis"):
        compile_controllers(model, [ctrl, _replace_traj(ctrl, k, tilted)])
    # other values (knot values and phases, gains) are per biped
    moved = Trajectory(tr.joint, (Component(X, tuple((t * 0.9, v + 0.1) for t, v in tr.components[0].knots)),),
                       tr.character_frame, tr.strength)
    spec, params = compile_controllers(model, [ctrl, _replace_traj(ctrl, k, moved)])
    col = spec.spline_labels.index("state0/SWING_Knee/component0")
    n = len(tr.components[0].knots)
    np.testing.assert_allclose(params.knot_t[1, col, :n], params.knot_t[0, col, :n] * 0.9)
    with pytest.raises(MusclegaitError):
        compile_controllers(model, [])


def _replace_traj(ctrl, k, traj):
    st = ctrl.states[0]
    trajs = st.trajectories[:k] + (traj,) + st.trajectories[k + 1:]
    new_state = ConState(st.index, st.duration, st.next_state, st.transition, st.stance,
                         st.description, st.d_traj_x, st.d_traj_z, st.v_traj_x, st.v_traj_z, trajs)
    return Controller(ctrl.name + "'", ctrl.pd, (new_state,) + ctrl.states[1:],
                      ctrl.stance_hip_damping, ctrl.stance_hip_max_velocity,
                      ctrl.root_predictive_torque_scale, ctrl.start_state, ctrl.starting_stance,
                      ctrl.start)


def test_compiled_fwalk_values():
    biped, ctrl = fwalk()
    model = make_model(biped)
    spec, params = compile_controllers(model, [ctrl])
    jn = list(model.joint_names)
    assert params.kp[0, spec.nj] == 3000 and params.kd[0, spec.nj] == 300
    np.testing.assert_allclose(params.scale[0, spec.nj], [1, 0.2, 1])
    np.testing.assert_allclose(params.scale[0, jn.index("lHip")], [1, 0.66, 1])
    assert params.duration[0, 0] == 0.7 and params.stance_hip_damping[0] == 25.0
    col = spec.spline_labels.index("state0/SWING_Hip/component1")
    np.testing.assert_allclose(params.knot_v[0, col, :6], [-0.091589, -0.476365, -0.218055,
                                                          -0.035635, -0.002125, -0.000708])
    assert spec.fb_labels == ("state0/SWING_Hip/component1", "state0/SWING_Hip/component2",
                              "state0/STANCE_Ankle/component0")
    np.testing.assert_allclose(params.fb_cd[0], [-0.3, 0.55, 0.2])
    np.testing.assert_allclose(params.fb_cv[0], [-0.3, 0.3, 0.2])
    # toes: no trajectory and identity target; the stance hip: none either
    st = spec.states[0]
    for stance in (LEFT, RIGHT):
        for toe in ("lToeJoint", "rToeJoint"):
            assert st.row_map[stance, jn.index(toe)] == st.n_traj
        assert st.row_map[stance, jn.index("lHip" if stance == LEFT else "rHip")] == st.n_traj
