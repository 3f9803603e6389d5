"""The actuators of one biped that are not muscles, compiled (= simkit.actuation, to rounding):
the passive-mode joints' springs and the controller torques' projection on the DOFs.
`spring_tables(model)`, `torque_tables(model)` are their compiled models; the `*_batch`
wrappers are for tests and benchmarks."""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from simkit import actuation
from simkit.compiled.cache import kernel
from simkit.passive_kernel import quat_to_rotvec
from simkit.kinematics_kernel import kin_row


_f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)

SpringTables = namedtuple("SpringTables", [
    "v",            # (n_s,) int64 qd index of each sprung scalar DOF
    "iq",           # (n_s,) int64 its q index
    "k", "b", "rest",   # (n_s,) stiffness, damping, rest angle
    "joint",        # (n_p,) int64 joint of each sprung ball
    "bv",           # (n_p,) int64 first qd index of its angular velocity
    "ball_k", "ball_b",  # (n_p,)
    "rest_conj",    # (n_p, 4) conjugate of its rest orientation
])


def spring_tables(model) -> SpringTables:
    """The compiled model of `spring_forces` (model.springs; empty tables when None)."""
    s = model.springs
    if s is None:
        e, ei = np.zeros(0), np.zeros(0, np.int64)
        return SpringTables(v=ei, iq=ei.copy(), k=e, b=e.copy(), rest=e.copy(), joint=ei.copy(),
                            bv=ei.copy(), ball_k=e.copy(), ball_b=e.copy(), rest_conj=np.zeros((0, 4)))
    return SpringTables(
        v=_i(model.scalar_v[s.scalar]), iq=_i(model.scalar_q[s.scalar]), k=_f(s.scalar_k),
        b=_f(s.scalar_b), rest=_f(s.scalar_rest), joint=_i(model.ball_joint[s.ball]),
        bv=_i(model.ball_v[s.ball]), ball_k=_f(s.ball_k), ball_b=_f(s.ball_b),
        rest_conj=_f(np.asarray(s.ball_rest, float).reshape(-1, 4) * np.array([1.0, -1.0, -1.0, -1.0])))


@kernel
def spring_forces(T, q, qd, K, out):
    """Spring–dampers of one biped's passive-mode joints: q (nq,), qd (nv,), K its Kin
    (joint_quat); writes out (nv,) (zero on the other DOFs).
    = simkit.actuation.spring_forces (zeros where the NumPy stage gives None)."""
    for v in range(out.shape[0]):
        out[v] = 0.0
    for i in range(T.v.shape[0]):
        v = T.v[i]
        out[v] = -T.k[i] * (q[T.iq[i]] - T.rest[i]) - T.b[i] * qd[v]
    jq = K.joint_quat
    for i in range(T.joint.shape[0]):
        j, v = T.joint[i], T.bv[i]
        aw, ax, ay, az = T.rest_conj[i, 0], T.rest_conj[i, 1], T.rest_conj[i, 2], T.rest_conj[i, 3]
        bw, bx, by, bz = jq[j, 0], jq[j, 1], jq[j, 2], jq[j, 3]
        r0, r1, r2 = quat_to_rotvec(aw * bw - ax * bx - ay * by - az * bz,
                                    aw * bx + ax * bw + ay * bz - az * by,
                                    aw * by - ax * bz + ay * bw + az * bx,
                                    aw * bz + ax * by - ay * bx + az * bw)
        k, bb = -T.ball_k[i], T.ball_b[i]
        out[v] = k * r0 - bb * qd[v]
        out[v + 1] = k * r1 - bb * qd[v + 1]
        out[v + 2] = k * r2 - bb * qd[v + 2]


@kernel
def spring_forces_batch(T, q, qd, KB, out):
    """spring_forces of every biped: q (B, nq), qd, out (B, nv)."""
    for b in range(q.shape[0]):
        spring_forces(T, q[b], qd[b], kin_row(KB, b), out[b])


TorqueTables = namedtuple("TorqueTables", [
    "joint",   # (nv,) int64 joint whose torque DOF v takes, -1: none (root, torque_free_v)
    "slot",    # (nv,) int64 its padded slot (0..2)
])


def torque_tables(model) -> TorqueTables:
    """The compiled model of `torque_forces` (as simkit.actuation._torque_sources)."""
    src = actuation._torque_sources(model)
    none = src == model.nj * 3
    return TorqueTables(joint=_i(np.where(none, -1, src // 3)), slot=_i(np.where(none, 0, src % 3)))


@kernel
def torque_forces(T, K, torque, out):
    """Generalized forces of one biped's controller torques torque (nj, 3) (world, on each
    joint's child): out (nv,) = the projection on each DOF's world axis, 0 on the root and the
    DOFs of joints not in TORQUE mode. K its Kin (S). = simkit.actuation.torque_forces."""
    S = K.S
    for v in range(out.shape[0]):
        j = T.joint[v]
        if j < 0:
            out[v] = 0.0
        else:
            c = T.slot[v]
            out[v] = (S[j, 0, c] * torque[j, 0] + S[j, 1, c] * torque[j, 1]) + S[j, 2, c] * torque[j, 2]


@kernel
def torque_forces_batch(T, KB, torque, out):
    """torque_forces of every biped: torque (B, nj, 3), out (B, nv)."""
    for b in range(out.shape[0]):
        torque_forces(T, kin_row(KB, b), torque[b], out[b])
