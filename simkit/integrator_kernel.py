"""The semi-implicit Euler step of one biped, compiled (= simkit.integrator.integrate, to
rounding). `integrate_tables(model)` is its compiled model; `integrate_batch` is for tests."""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from simkit.compiled.cache import kernel


_f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)

IntegrateTables = namedtuple("IntegrateTables", [
    "quat_q",   # (n_quat,) int64 first q index of each quaternion (root, then balls)
    "quat_v",   # (n_quat,) int64 first qd index of its local angular velocity
    "add_q",    # (n_add,) int64 q index of each additive coordinate (root position, angles)
    "add_v",    # (n_add,) int64 its qd index
])


def integrate_tables(model) -> IntegrateTables:
    """The compiled model of `integrate` (as simkit.integrator._tables)."""
    return IntegrateTables(quat_q=_i(np.r_[3, model.ball_q]), quat_v=_i(np.r_[3, model.ball_v]),
                           add_q=_i(np.r_[0, 1, 2, model.scalar_q]),
                           add_v=_i(np.r_[0, 1, 2, model.scalar_v]))


@kernel
def integrate(T, q, qd, qdd, h):
    """One semi-implicit Euler step of length h, in place: qd (nv,) += h qdd (nv,), then
    q (nq,) with the new qd: additive coordinates += h qd, quaternions q <- q (x) exp(h w / 2),
    renormalised. = simkit.integrator.integrate (simkit.spatial.quat_integrate)."""
    for v in range(qd.shape[0]):
        qd[v] = qd[v] + h * qdd[v]
    for i in range(T.add_q.shape[0]):
        q[T.add_q[i]] += h * qd[T.add_v[i]]
    for i in range(T.quat_q.shape[0]):
        iq, iv = T.quat_q[i], T.quat_v[i]
        w0, w1, w2 = qd[iv], qd[iv + 1], qd[iv + 2]
        angle = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        half = 0.5 * (angle * h)
        sc = math.sin(half) / (angle if angle > 1e-12 else 1.0)
        bw, bx, by, bz = math.cos(half), w0 * sc, w1 * sc, w2 * sc
        aw, ax, ay, az = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
        ow = aw * bw - ax * bx - ay * by - az * bz           # q (x) dq
        ox = aw * bx + ax * bw + ay * bz - az * by
        oy = aw * by - ax * bz + ay * bw + az * bx
        oz = aw * bz + ax * by - ay * bx + az * bw
        norm = math.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)
        q[iq], q[iq + 1], q[iq + 2], q[iq + 3] = ow / norm, ox / norm, oy / norm, oz / norm


@kernel
def integrate_batch(T, q, qd, qdd, h):
    """integrate every biped in place: q (B, nq), qd, qdd (B, nv)."""
    for b in range(q.shape[0]):
        integrate(T, q[b], qd[b], qdd[b], h)
