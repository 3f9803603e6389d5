"""Initial states: the reference pose, and SimBiCon `.rs` reduced states (SimBiCon notes §2.3)."""
from __future__ import annotations

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import GaitState
from simkit import spatial
from simkit.types import BALL, HINGE, Model, State


def reference_state(model: Model, B: int = 1) -> State:
    """All joints at identity, at rest, pelvis at the biped's root position."""
    return State(q=np.tile(model.q_ref, (B, 1)), qd=np.zeros((B, model.nv)))


def from_gait_state(model: Model, gs: GaitState, B: int = 1, heading: float | None = None) -> State:
    """The `.rs` state as (q, qd): the root's heading is replaced by `gs.heading` (or `heading`),
    rotating its velocities too (not its position); joints from their relative quaternions
    and relative angular velocities (parent coordinates)."""
    names = [n for n, _ in gs.joints]
    if sorted(names) != sorted(model.joint_names):
        raise MusclegaitError(f"state has joints {names}, the biped has {list(model.joint_names)}")
    joints = dict(gs.joints)
    q = model.q_ref.copy()
    qd = np.zeros(model.nv)
    root_q = np.array(gs.root_quat, float)
    h_old = spatial.heading_angle(root_q)
    h_new = gs.heading if heading is None else heading
    turn = spatial.axis_angle_quat(np.array([0.0, 1.0, 0.0]), h_new - h_old)
    root_q = spatial.quat_mul(turn, root_q)
    root_q /= np.linalg.norm(root_q)
    q[:3] = gs.root_pos
    q[3:7] = root_q
    qd[:3] = spatial.quat_rotate(turn, np.array(gs.root_vel, float))
    omega = spatial.quat_rotate(turn, np.array(gs.root_omega, float))
    qd[3:6] = spatial.quat_to_mat(root_q).T @ omega
    for k, name in enumerate(model.joint_names):
        js = joints[name]
        qr = np.array(js.quat, float)
        qr /= np.linalg.norm(qr)
        w_par = np.array(js.omega, float)          # relative angular velocity, parent frame
        sl, dof = model.q_index[k], model.dof_index[k]
        if model.joint_type[k] == BALL:
            q[sl] = qr
            qd[dof] = spatial.quat_to_mat(qr).T @ w_par
        elif model.joint_type[k] == HINGE:
            axis = model.axes_child[k][:, 0]
            q[sl] = 2.0 * np.arctan2(qr[1:] @ axis, qr[0])
            qd[dof[0]] = w_par @ axis
        else:                                       # q_rel = R_b(beta) R_a(alpha), SimBiCon notes §8.2
            b, a = model.axes_parent[k][:, 0], model.axes_child[k][:, 1]
            R = spatial.quat_to_mat(qr)
            Ra = R @ a
            beta = np.arctan2(np.cross(b, a) @ Ra, a @ Ra)
            M = spatial.quat_to_mat(spatial.axis_angle_quat(b, -beta)) @ R
            alpha = np.arctan2(np.cross(a, b) @ (M @ b), b @ (M @ b))
            q[sl] = beta, alpha
            a_now = spatial.quat_rotate(spatial.axis_angle_quat(b, beta), a)
            qd[dof[0]], qd[dof[1]] = w_par @ b, w_par @ a_now
    return State(q=np.tile(q, (B, 1)), qd=np.tile(qd, (B, 1)))
