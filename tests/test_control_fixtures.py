"""Fixtures for the controller tests: a bipV2 skeleton, a tiny model object, the fWalk
controller typed from SimBiCon notes (docs/simbicon.md) §4.8, and synthetic kinematics.

No simulator needed: the controller only reads the model fields listed in `make_model`.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gaits.schema import (Biped, Body, Component, ConState, Controller, Feedback, Joint, PDGain,
                          Trajectory, foot_bodies)

X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

# (name, type, parent, child) in breadth-first order (SimBiCon notes §0)
_JOINTS = [
    ("pelvis_torso", "ball", "pelvis", "torso"),
    ("lHip", "ball", "pelvis", "lUpperleg"),
    ("rHip", "ball", "pelvis", "rUpperleg"),
    ("torso_head", "ball", "torso", "head"),
    ("lShoulder", "ball", "torso", "lUpperarm"),
    ("rShoulder", "ball", "torso", "rUpperarm"),
    ("lKnee", "hinge", "lUpperleg", "lLowerleg"),
    ("rKnee", "hinge", "rUpperleg", "rLowerleg"),
    ("lElbow", "hinge", "lUpperarm", "lLowerarm"),
    ("rElbow", "hinge", "rUpperarm", "rLowerarm"),
    ("lAnkle", "universal", "lLowerleg", "lFoot"),
    ("rAnkle", "universal", "rLowerleg", "rFoot"),
    ("lToeJoint", "hinge", "lFoot", "lToes"),
    ("rToeJoint", "hinge", "rFoot", "rToes"),
]
_MASS = {"pelvis": 12.9, "torso": 22.5, "head": 5.2, "lUpperarm": 2.2, "rUpperarm": 2.2,
         "lLowerarm": 1.7, "rLowerarm": 1.7, "lUpperleg": 6.6, "rUpperleg": 6.6,
         "lLowerleg": 3.2, "rLowerleg": 3.2, "lFoot": 1.0, "rFoot": 1.0, "lToes": 0.2,
         "rToes": 0.2}


def bipv2_skeleton() -> Biped:
    """bipV2's names, tree and masses (geometry is irrelevant to the controller)."""
    bodies = tuple(Body(n, m, (0.1, 0.1, 0.1)) for n, m in _MASS.items())
    axes = {"ball": (X, Y), "hinge": (X,), "universal": (X, Z)}
    joints = tuple(Joint(n, t, p, c, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), axes[t])
                   for n, t, p, c in _JOINTS)
    return Biped("bipV2", "pelvis", (0.0, 1.035, 0.0), bodies, joints)


def make_model(biped: Biped | None = None, dt: float = 0.0005):
    """The model fields the controller relies on; bodies in BFS order (body i+1 = child of joint i)."""
    biped = biped or bipv2_skeleton()
    body_names = (biped.root,) + tuple(j.child for j in biped.joints)
    bi = {n: i for i, n in enumerate(body_names)}
    return SimpleNamespace(
        biped=biped, dt=dt, body_names=body_names,
        joint_names=tuple(j.name for j in biped.joints),
        joint_parent=np.array([bi[j.parent] for j in biped.joints]),
        joint_child=np.array([bi[j.child] for j in biped.joints]),
        body_mass=np.array([biped.body(n).mass for n in body_names]),
        foot_bodies=np.array([[bi[f], bi[t]] for f, t in foot_bodies(biped)]),
        nb=len(body_names), nj=len(biped.joints))


def _c(axis, knots=(), rev=None, fb=None):
    return Component(axis, tuple(knots), rev, fb)


def fwalk_controller() -> Controller:
    """fWalk.sbc as listed in SimBiCon notes §4.8."""
    g = [("root", 3000, 300, 10000, (1, 0.2, 1)), ("pelvis_torso", 200, 30, 10000, (1, 0.2, 1)),
         ("lHip", 300, 30, 10000, (1, 0.66, 1)), ("rHip", 300, 30, 10000, (1, 0.66, 1)),
         ("torso_head", 200, 20, 10000, (1, 0.2, 1)), ("lShoulder", 20, 5, 10000, (0.5, 1, 1)),
         ("rShoulder", 20, 5, 10000, (0.3, 1, 1)), ("lKnee", 300, 30, 10000, (1, 0.2, 1)),
         ("rKnee", 300, 30, 10000, (1, 0.2, 1)), ("lElbow", 5, 1, 10000, (0.2, 1, 1)),
         ("rElbow", 5, 1, 10000, (0.2, 1, 1)), ("lAnkle", 75, 10, 10000, (1, 0.2, 0.2)),
         ("rAnkle", 75, 10, 10000, (1, 0.2, 0.2)), ("lToeJoint", 10, 0.5, 10000, (1, 1, 1)),
         ("rToeJoint", 10, 0.5, 10000, (1, 1, 1))]
    pd = tuple(PDGain(n, kp, kd, mt, tuple(float(s) for s in sc)) for n, kp, kd, mt, sc in g)
    one = ((0.0, 1.0),)
    trajs = (
        Trajectory("root", (
            _c(X, [(0.020067, 0.071300), (0.538462, 0.071300), (0.966555, 0.071300)]),
            _c(Z, [(0.006689, 0.037422), (0.491639, -0.030618), (0.993311, 0.034506)], "right"),
        ), strength=one),
        Trajectory("SWING_Hip", (
            _c(Y, [(0.732441, 0.0)], "left"),
            _c(X, [(0.023411, -0.091589), (0.230769, -0.476365), (0.521739, -0.218055),
                   (0.709030, -0.035635), (0.842809, -0.002125), (0.986622, -0.000708)],
               fb=Feedback(Z, cd=-0.3, cv=-0.3)),
            _c(Z, [(0.732441, -0.081375)], "left", Feedback(X, cd=0.55, cv=0.3)),
        ), character_frame=True, strength=one),
        Trajectory("SWING_Knee", (
            _c(X, [(0.016722, 0.887089), (0.250836, 0.800963), (0.428094, 0.659216),
                   (0.555184, 0.478290), (0.632107, 0.142159), (0.775920, -0.027983),
                   (0.993311, -0.031620)]),)),
        Trajectory("STANCE_Knee", (
            _c(X, [(0.046823, 0.396230), (0.207358, 0.134641), (0.662207, -0.011162),
                   (1.000000, 0.000000)]),)),
        Trajectory("SWING_Ankle", (
            _c(X, [(0.000000, 1.580395), (0.224080, 0.862791), (0.431438, -0.048689),
                   (0.688963, -0.710860), (0.986622, -0.782532)]),),
            character_frame=True, strength=one),
        Trajectory("STANCE_Ankle", (
            _c(X, [(0.016722, -0.203606), (0.551839, -0.217268), (1.000000, 0.030252)],
               fb=Feedback(Z, cd=0.2, cv=0.2)),), character_frame=True),
        Trajectory("STANCE_Shoulder", (
            _c(Z, [(0.0, 1.57), (1.0, 1.57)], "left"),
            _c(X, [(0.036789, 0.087916), (0.665552, -0.282452), (0.989967, -0.224412)]))),
        Trajectory("SWING_Shoulder", (
            _c(Z, [(0.0, 1.57), (1.0, 1.57)], "right"),
            _c(X, [(0.003344, 0.030020), (0.180602, 0.002729), (0.494983, -0.011906),
                   (0.802676, 0.068758), (0.986622, 0.078197)]))),
        Trajectory("STANCE_Elbow", (
            _c(Y, [(0.033445, 0.310933), (0.521739, 0.419418), (0.939799, 0.310933)], "left"),)),
        Trajectory("SWING_Elbow", (
            _c(Y, [(0.003344, -0.036889), (0.608696, -0.391027), (1.000000, -0.300000)], "left"),)),
        Trajectory("pelvis_torso", (
            _c(Y, [(0.010033, 0.000340), (0.505017, -0.100323), (0.986622, -0.001158)], "right"),
            _c(X, [(0.117057, -0.001063), (0.511706, 0.024454)]),
            _c(Z, [(0.000000, 0.000000), (0.280602, 0.015874), (0.990000, 0.000000)], "right"),
        ), character_frame=True),
        Trajectory("torso_head", (
            _c(Y, [(0.010033, 0.000000), (0.508361, 0.050000), (0.986622, 0.000000)], "right"),
            _c(X),
        ), character_frame=True),
    )
    state = ConState(0, 0.7, next_state=0, transition="footDown", stance="reverse",
                     description="fWalk", trajectories=trajs)
    return Controller("fWalk", pd, (state,), stance_hip_damping=25.0,
                      stance_hip_max_velocity=4.0, start_state=0, starting_stance="left")


def fwalk():
    """(biped, controller): the gait library's fWalk when it exists, else the hand-typed one."""
    try:
        from gaits.library import load_gait
        g = load_gait("fWalk")
        return g.biped, g.controller
    except ImportError:
        return bipv2_skeleton(), fwalk_controller()


def random_quats(rng, shape, spread=0.3):
    """Unit quaternions near the identity (rotation vectors with std `spread`)."""
    rv = rng.normal(scale=spread, size=shape + (3,))
    ang = np.linalg.norm(rv, axis=-1, keepdims=True)
    axis = rv / np.where(ang > 0, ang, 1.0)
    return np.concatenate((np.cos(ang / 2), np.sin(ang / 2) * axis), -1)


def synthetic_kin(model, B, seed=0, spread=0.3):
    """Plausible random kinematics for B bipeds (pelvis around 1 m, some foot load)."""
    rng = np.random.default_rng(seed)
    nb = model.nb
    pos = rng.normal(scale=0.2, size=(B, nb, 3))
    pos[:, 0, 1] = 1.0 + 0.02 * rng.normal(size=B)
    ff = np.zeros((B, 2, 3))
    ff[:, :, 1] = rng.uniform(0, 400, size=(B, 2))
    ff[:, :, 0] = rng.normal(scale=10, size=(B, 2))
    return SimpleNamespace(
        body_quat=random_quats(rng, (B, nb), spread), body_omega=rng.normal(size=(B, nb, 3)),
        body_pos=pos, com=pos[:, 0] + rng.normal(scale=0.05, size=(B, 3)),
        com_vel=rng.normal(scale=0.5, size=(B, 3)) + np.array([0.0, 0.0, 1.0]),
        foot_force=ff)


def identity_kin(model, B=1, pelvis_height=1.0):
    """Every body at the identity orientation, at rest; the pelvis at `pelvis_height`."""
    nb = model.nb
    q = np.zeros((B, nb, 4))
    q[..., 0] = 1.0
    pos = np.zeros((B, nb, 3))
    pos[:, 0, 1] = pelvis_height
    return SimpleNamespace(body_quat=q, body_omega=np.zeros((B, nb, 3)), body_pos=pos,
                           com=pos[:, 0].copy(), com_vel=np.zeros((B, 3)),
                           foot_force=np.zeros((B, 2, 3)))


@pytest.fixture
def model():
    return make_model()
