"""Soft joint limits and joint damping of one biped, compiled (= simkit.passive.stage, to
rounding). `passive_tables(model)` is its compiled model; `passive_forces_batch` is for tests."""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from simkit.compiled.cache import kernel
from simkit.kinematics_kernel import kin_row


_f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)

PassiveTables = namedtuple("PassiveTables", [
    "scalar_q",      # (n_s,) int64 q index of each hinge/universal angle
    "scalar_v",      # (n_s,) int64 its qd index
    "lo", "hi",      # (n_s,) its stops (rad, +-inf if none)
    "ball_joint",    # (n_ball,) int64 joint of each ball
    "ball_v",        # (n_ball,) int64 first qd index of its angular velocity
    "ball_lo", "ball_hi",   # (n_ball, 3) stops on its limit axes
    "axes",          # (n_ball, 3, 3) the limit axes (columns, child frame)
    "damping",       # (nv,) joint damping
    "stiffness",     # float model.limit_stiffness
    "limit_damping",  # float model.limit_damping
])


def passive_tables(model) -> PassiveTables:
    """The compiled model of `passive_forces` (as simkit.passive._tables)."""
    balls = model.ball_joint
    return PassiveTables(
        scalar_q=_i(model.scalar_q), scalar_v=_i(model.scalar_v),
        lo=_f(model.limit_lo[model.scalar_joint, model.scalar_slot]),
        hi=_f(model.limit_hi[model.scalar_joint, model.scalar_slot]),
        ball_joint=_i(balls), ball_v=_i(model.ball_v), ball_lo=_f(model.limit_lo[balls]),
        ball_hi=_f(model.limit_hi[balls]), axes=_f(model.limit_axes[balls]),
        damping=_f(model.damping), stiffness=float(model.limit_stiffness),
        limit_damping=float(model.limit_damping))


@kernel
def _push_back(x, xd, lo, hi, k, b):
    """-k (x - stop) - b xd beyond a stop, else 0 (= simkit.passive._push_back, nan kept)."""
    m = lo if x < lo else x
    m = hi if m > hi else m
    beyond = x - m
    return -k * beyond - b * xd * (1.0 if beyond != 0.0 else 0.0)


@kernel
def quat_to_rotvec(w, x, y, z):
    """Rotation vector (3 floats) of the quaternion (w, x, y, z), shortest path
    (= simkit.spatial.quat_to_rotvec)."""
    s = math.sqrt(x * x + y * y + z * z)
    if s > 1e-12:
        scale = 2.0 * math.atan2(s, abs(w)) / s
    else:
        scale = 2.0
    if w < 0:
        scale = -scale
    return x * scale, y * scale, z * scale


@kernel
def passive_forces(T, q, qd, K, out):
    """Soft joint limits plus joint damping of one biped: q (nq,), qd (nv,), K its Kin
    (joint_quat); writes out (nv,). = simkit.passive.stage (joint_limit_forces +
    damping_forces)."""
    k, bl = T.stiffness, T.limit_damping
    for v in range(out.shape[0]):
        out[v] = -T.damping[v] * qd[v]
    for i in range(T.scalar_q.shape[0]):
        v = T.scalar_v[i]
        out[v] = _push_back(q[T.scalar_q[i]], qd[v], T.lo[i], T.hi[i], k, bl) + out[v]
    jq = K.joint_quat
    for i in range(T.ball_joint.shape[0]):
        j, v = T.ball_joint[i], T.ball_v[i]
        r0, r1, r2 = quat_to_rotvec(jq[j, 0], jq[j, 1], jq[j, 2], jq[j, 3])
        w0, w1, w2 = qd[v], qd[v + 1], qd[v + 2]
        A = T.axes[i]
        t0 = t1 = t2 = 0.0
        for c in range(3):
            ang = r0 * A[0, c] + r1 * A[1, c] + r2 * A[2, c]
            rate = w0 * A[0, c] + w1 * A[1, c] + w2 * A[2, c]
            tau = _push_back(ang, rate, T.ball_lo[i, c], T.ball_hi[i, c], k, bl)
            t0 += tau * A[0, c]
            t1 += tau * A[1, c]
            t2 += tau * A[2, c]
        out[v] = t0 + out[v]
        out[v + 1] = t1 + out[v + 1]
        out[v + 2] = t2 + out[v + 2]


@kernel
def passive_forces_batch(T, q, qd, KB, out):
    """passive_forces of every biped: q (B, nq), qd, out (B, nv)."""
    for b in range(q.shape[0]):
        passive_forces(T, q[b], qd[b], kin_row(KB, b), out[b])
