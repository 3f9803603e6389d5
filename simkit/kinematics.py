"""Forward kinematics, motion subspaces, body velocities and the centre of mass (world frame)."""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from simkit import batch, spatial
from simkit.cache import per_model
from simkit.types import Model


@dataclass
class Kinematics:
    """Everything the dynamics and the controller read, for one batched state.

    R (B,nb,3,3) body orientations; quat (B,nb,4); pos (B,nb,3) body CoMs; anchor (B,nj,3)
    joint positions; S (B,nj,6,3) padded motion subspaces; S_root (B,6,6); s (B,nb,6) the
    spatial velocity each joint adds; V (B,nb,6) body spatial velocities at the world origin;
    omega (B,nb,3) and vel (B,nb,3) body angular and CoM velocities; qd_pad (B,nj,3);
    joint_quat (B,nj,4) relative orientations q_parent* q_child; skew (B,nb+nj,3,3) the
    cross-product matrices [p]x of the body CoMs, then of the joint anchors.
    """
    R: np.ndarray
    quat: np.ndarray
    pos: np.ndarray
    anchor: np.ndarray
    S: np.ndarray
    S_root: np.ndarray
    s: np.ndarray
    V: np.ndarray
    omega: np.ndarray
    vel: np.ndarray
    qd_pad: np.ndarray
    joint_quat: np.ndarray
    skew: np.ndarray

    def take(self, rows) -> "Kinematics":
        return batch.take(self, rows)


@per_model
def _tables(model: Model) -> SimpleNamespace:
    """Constants of `forward_kinematics`: every joint's rotation as a linear map of 4 features
    of q, the ancestor joints of every body, the DOF axes per joint."""
    nq, ns, nu = model.nq, len(model.scalar_q), len(model.univ_joint)
    E = spatial.QUAT_RIGHT_BASIS                         # M(e_i) flattened, i = w, x, y, z
    # features: X = [q, cos(θ/2) (ns), sin(θ/2) (ns), universal products (4, nu)]; padding
    # points at the root's w (finite, times a zero weight)
    feat = np.full((model.nj, 4), 3)
    weight = np.zeros((model.nj, 4, 16))                # feature -> M(joint quaternion)
    for k, qi in zip(model.ball_joint, model.ball_q):
        feat[k], weight[k] = np.arange(qi, qi + 4), E
    for k, s in zip(model.hinge_joint, model.hinge_scalar):       # (cos, sin·a)
        feat[k, :2] = nq + s, nq + ns + s
        weight[k, 0], weight[k, 1] = E[0], model.scalar_axis[s] @ E[1:]
    for u, (k, sb, sa) in enumerate(zip(model.univ_joint, model.univ_b, model.univ_a)):
        a, b = model.scalar_axis[sa], model.scalar_axis[sb]      # q_b ⊗ q_a, SimBiCon notes §8.2
        feat[k] = nq + 2 * ns + np.arange(4) * nu + u          # cb ca, cb sa, sb ca, sb sa
        weight[k] = E[0], a @ E[1:], b @ E[1:], np.r_[-(b @ a), np.cross(b, a)] @ E
    return SimpleNamespace(
        feat=feat, weight=weight, u_b=model.univ_b, u_a=model.univ_a,
        joint_ancestors=model.ancestors[:, 1:].copy(),   # (nb, nj): joint k on body i's path
        axes_child=model.axes_child, univ=model.univ_joint, axes_univ=model.axes_parent[model.univ_joint],
        # p[k] broadcast over the rows i of R: R p = sum_k R[:, k] p[k], whole-array products
        parent_pos=np.repeat(model.parent_pos[:, :, None], 3, axis=2),
        child_pos=np.repeat(model.child_pos[:, :, None], 3, axis=2))


def joint_quaternions(model: Model, q: np.ndarray) -> np.ndarray:
    """Relative orientations (B, nj, 4) of every joint from q (B, nq)."""
    return _joint_right_matrices(model, q)[..., 0]


def _joint_right_matrices(model: Model, q: np.ndarray) -> np.ndarray:
    """(B, nj, 4, 4) M(q_rel) of every joint (a ⊗ q_rel = M a; column 0 is q_rel itself)."""
    t = _tables(model)
    B = q.shape[0]
    half = 0.5 * q[:, model.scalar_q]
    cs = np.empty((B, 2, half.shape[1]))
    np.cos(half, out=cs[:, 0])
    np.sin(half, out=cs[:, 1])
    prod = cs[:, :, None, t.u_b] * cs[:, None, :, t.u_a]          # (B, 2, 2, nu)
    X = np.concatenate((q, cs.reshape(B, -1), prod.reshape(B, -1)), axis=1)
    F = X.take(t.feat, axis=1)                                 # (B, nj, 4)
    return (F[:, :, None, :] @ t.weight).reshape(B, model.nj, 4, 4)


def _rotate(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """R p for R (B, n, 3, 3) and constant vectors given as p[j, k, i] = p_j[k] (n, 3, 3)."""
    return R[..., 0] * p[:, 0] + R[..., 1] * p[:, 1] + R[..., 2] * p[:, 2]


def forward_kinematics(model: Model, q: np.ndarray, qd: np.ndarray) -> Kinematics:
    """Positions, orientations, motion subspaces and velocities for q (B,nq), qd (B,nv)."""
    t = _tables(model)
    B, nb, nj = q.shape[0], model.nb, model.nj
    compose = _joint_right_matrices(model, q)             # q_child = q_parent ⊗ q_rel
    quat = np.empty((B, nb, 4))
    quat[:, 0] = q[:, 3:7]
    for s, e in model.levels:
        quat[:, s:e] = (compose[:, s - 1:e - 1] @ quat.take(model.body_parent[s:e], axis=1)[..., None])[..., 0]
    R = spatial.mats_of_quats(quat)

    # joint j: anchor = p_parent + R_parent p_j; body = anchor - R_child c_j; summed down the tree
    Rp = R.take(model.joint_parent, axis=1)
    off_parent = _rotate(Rp, t.parent_pos)
    step = off_parent - _rotate(R[:, 1:], t.child_pos)
    points = np.empty((B, nb + nj, 3))                    # body CoMs, then joint anchors
    pos, anchor = points[:, :nb], points[:, nb:]
    np.add(q[:, None, :3], t.joint_ancestors @ step, out=pos)
    np.add(pos.take(model.joint_parent, axis=1), off_parent, out=anchor)
    skew = spatial.skew_of(points)                        # [p]x of every body and anchor

    # motion subspaces: rotation axes in world (parent- or child-fixed), through the anchors
    S = np.empty((B, nj, 6, 3))                                    # [axis; anchor x axis]
    ang = np.matmul(R[:, 1:], t.axes_child, out=S[..., :3, :])
    ang[:, t.univ] += Rp[:, t.univ] @ t.axes_univ                  # parent-fixed axis b
    np.matmul(skew[:, nb:], ang, out=S[..., 3:, :])
    R0 = R[:, 0]
    S_root = np.zeros((B, 6, 6))
    S_root[:, 3:, :3] = np.eye(3)
    S_root[:, :3, 3:] = R0
    np.matmul(skew[:, 0], R0, out=S_root[:, 3:, 3:])

    qd_pad = np.concatenate((qd, np.zeros((B, 1))), axis=1).take(model.dof_index, axis=1)
    s_all = np.empty((B, nb, 6))
    s_all[:, 0] = (S_root @ qd[:, :6, None])[..., 0]
    s_all[:, 1:] = (S @ qd_pad[..., None])[..., 0]
    V = model.ancestors @ s_all
    omega = V[..., :3]
    vel = V[..., 3:] + spatial.cross(omega, pos)                    # v_CoM = v_O + omega x c
    return Kinematics(R=R, quat=quat, pos=pos, anchor=anchor, S=S, S_root=S_root, s=s_all, V=V,
                      omega=omega, vel=vel, qd_pad=qd_pad, joint_quat=compose[..., 0], skew=skew)


def center_of_mass(model: Model, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    """Whole-body CoM position and velocity, (B,3) each."""
    w = model.body_mass / model.total_mass
    return w @ kin.pos, w @ kin.vel


def stage(model: Model, data):
    """Pipeline stage: data.kin, data.com, data.com_vel of data.q, data.qd."""
    data.kin = forward_kinematics(model, data.q, data.qd)
    data.com, data.com_vel = center_of_mass(model, data.kin)
    return data
