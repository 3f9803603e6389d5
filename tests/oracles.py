"""Pinocchio built from a simkit Model and coordinate conversions; OpenSim models opened and posed."""
from __future__ import annotations

import numpy as np

from simkit import spatial
from simkit.types import BALL, HINGE


def pinocchio_model(model):
    import pinocchio as pin
    pm = pin.Model()
    pm.gravity = pin.Motion(np.array([0.0, -model.gravity, 0.0]), np.zeros(3))
    jid_of_body = {}

    def inertia(b, com):
        return pin.Inertia(model.body_mass[b], np.asarray(com, float), np.diag(model.body_inertia[b]))

    root = pm.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    pm.appendBodyToJoint(root, inertia(0, np.zeros(3)), pin.SE3.Identity())
    jid_of_body[0] = root
    for j in range(model.nj):
        parent, child = model.joint_parent[j], model.joint_child[j]
        # joint frames sit at the joint anchors, aligned with the child body frame
        origin_parent = np.zeros(3) if parent == 0 else -model.child_pos[parent - 1]
        place = pin.SE3(np.eye(3), origin_parent + model.parent_pos[j])
        t = model.joint_type[j]
        if t == BALL:
            jid = pm.addJoint(jid_of_body[parent], pin.JointModelSpherical(), place, model.joint_names[j])
        elif t == HINGE:
            axis = model.axes_child[j][:, 0]
            jid = pm.addJoint(jid_of_body[parent], pin.JointModelRevoluteUnaligned(axis), place, model.joint_names[j])
        else:
            b, a = model.axes_parent[j][:, 0], model.axes_child[j][:, 1]
            jb = pm.addJoint(jid_of_body[parent], pin.JointModelRevoluteUnaligned(b), place, model.joint_names[j] + "_b")
            jid = pm.addJoint(jb, pin.JointModelRevoluteUnaligned(a), pin.SE3.Identity(), model.joint_names[j])
        pm.appendBodyToJoint(jid, inertia(child, -model.child_pos[j]), pin.SE3.Identity())
        jid_of_body[child] = jid
    pm.armature = model.armature.copy()
    return pm


def to_pinocchio(model, q, qd, tau):
    """One state (nq,), (nv,), (nv,) in simkit coordinates -> Pinocchio's."""
    qp = q.copy()
    R = spatial.quat_to_mat(q[3:7])
    qp[3:7] = q[[4, 5, 6, 3]]
    for s in model.ball_q:
        qp[s:s + 4] = q[[s + 1, s + 2, s + 3, s]]
    vp = qd.copy()
    vp[:3] = R.T @ qd[:3]
    tp = tau.copy()
    tp[:3] = R.T @ tau[:3]
    return qp, vp, tp


def from_pinocchio_acc(model, q, qd, a_pin):
    """Pinocchio's accelerations -> simkit's (root linear acceleration in world)."""
    R = spatial.quat_to_mat(q[3:7])
    v_loc = R.T @ qd[:3]
    out = a_pin.copy()
    out[:3] = R @ (a_pin[:3] + np.cross(qd[3:6], v_loc))
    return out


def random_state(model, rng):
    """A random state (q, qd) of `model`: the root moved, every ball and the root turned at random,
    hinge and universal angles in [-1.5, 1.5] rad, velocities ~N(0, 2)."""
    q = model.q_ref.copy()
    q[:3] += rng.normal(size=3) * 0.3
    for s in np.r_[3, model.ball_q]:
        v = rng.normal(size=4)
        q[s:s + 4] = v / np.linalg.norm(v)
    q[model.scalar_q] = rng.uniform(-1.5, 1.5, len(model.scalar_q))
    return q, rng.normal(size=model.nv) * 2.0


def open_opensim_model(path):
    """(model, state) of an .osim file, its system initialised."""
    import opensim as osim
    model = osim.Model(str(path))
    return model, model.initSystem()


def set_opensim_pose(model, state, names, values):
    """Set the named coordinates (OpenSim's units) and realize the positions."""
    cs = model.getCoordinateSet()
    for n, v in zip(names, values):
        cs.get(n).setValue(state, float(v), False)
    model.realizePosition(state)
