"""Forward kinematics of one biped (= simkit.kinematics.forward_kinematics and center_of_mass).

`Kin` is the per-biped kinematics record every other kernel reads: the same quantities as
simkit.kinematics.Kinematics for one biped (no leading B), plus the centre of mass.
`forward_kinematics(T, q, qd, K)` fills one, T = `kin_tables(model)`; a batched Kin
(`make_kin_batch`, every field with a leading B) gives biped b's views with `kin_row(KB, b)`."""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from simkit.compiled.cache import kernel
from simkit.types import BALL, HINGE, UNIVERSAL


Kin = namedtuple("Kin", [
    "R",           # (nb, 3, 3) body orientations (local -> world)
    "quat",        # (nb, 4) the same as quaternions (w, x, y, z)
    "pos",         # (nb, 3) body CoMs, world
    "anchor",      # (nj, 3) joint positions, world
    "S",           # (nj, 6, 3) padded motion subspaces: per slot column [axis; anchor x axis]
    "S_root",      # (6, 6) the free root's motion subspace
    "s",           # (nb, 6) spatial velocity each joint adds (root: S_root qd[:6])
    "V",           # (nb, 6) body spatial velocities at the world origin [omega; v_O]
    "vel",         # (nb, 3) body CoM velocities
    "qd_pad",      # (nj, 3) joint velocities padded to 3 slots (0 on padding)
    "joint_quat",  # (nj, 4) relative orientations q_parent* q_child
    "com",         # (3,) whole-body CoM
    "com_vel",     # (3,) its velocity
])


def make_kin(model) -> Kin:
    """An empty Kin for one biped of `model`."""
    nb, nj = model.nb, model.nj
    return Kin(R=np.zeros((nb, 3, 3)), quat=np.zeros((nb, 4)), pos=np.zeros((nb, 3)),
               anchor=np.zeros((nj, 3)), S=np.zeros((nj, 6, 3)), S_root=np.zeros((6, 6)),
               s=np.zeros((nb, 6)), V=np.zeros((nb, 6)), vel=np.zeros((nb, 3)),
               qd_pad=np.zeros((nj, 3)), joint_quat=np.zeros((nj, 4)), com=np.zeros(3),
               com_vel=np.zeros(3))


def kin_from_numpy(kin, com, com_vel, b: int) -> Kin:
    """Biped b of a NumPy Kinematics (and its (B, 3) com, com_vel) as a Kin (copies): for
    tests of the kernels that read kinematics."""
    c = lambda a: np.ascontiguousarray(a[b], dtype=float)
    return Kin(R=c(kin.R), quat=c(kin.quat), pos=c(kin.pos), anchor=c(kin.anchor), S=c(kin.S),
               S_root=c(kin.S_root), s=c(kin.s), V=c(kin.V), vel=c(kin.vel), qd_pad=c(kin.qd_pad),
               joint_quat=c(kin.joint_quat), com=c(com), com_vel=c(com_vel))


# ---------------------------------------------------------------------------------------------
# Compiled forward kinematics

KinTables = namedtuple("KinTables", [
    "joint_type",    # (nj,) int64 BALL | HINGE | UNIVERSAL
    "joint_parent",  # (nj,) int64 parent body of joint j (its child is body j + 1)
    "jq",            # (nj, 2) int64 q index: ball quaternion start | hinge angle | universal (b, a)
    "axis",          # (nj, 2, 3) hinge: [a, 0]; universal: [a (child-fixed), b (parent-fixed)]
    "univ_dot",      # (nj,) -(b . a) of a universal joint, else 0
    "univ_cross",    # (nj, 3) b x a of a universal joint, else 0
    "parent_pos",    # (nj, 3) joint position in the parent frame
    "child_pos",     # (nj, 3) joint position in the child frame
    "axes_child",    # (nj, 3, 3) DOF axes (columns) fixed in the child frame
    "axes_parent",   # (nj, 3, 3) DOF axes (columns) fixed in the parent frame
    "parent_axes",   # (nj,) bool: the joint has parent-fixed axes (universal)
    "dof_index",     # (nj, 3) int64 qd index of each padded DOF, -1 = padding
    "mass_w",        # (nb,) body_mass / total_mass (CoM weights)
])


def kin_tables(model) -> KinTables:
    """The compiled model of `forward_kinematics` (constants as simkit.kinematics._tables)."""
    nj = model.nj
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
    i = lambda a: np.ascontiguousarray(a, dtype=np.int64)
    jq = np.full((nj, 2), -1)
    axis = np.zeros((nj, 2, 3))
    udot, ucross = np.zeros(nj), np.zeros((nj, 3))
    for k, qi in zip(model.ball_joint, model.ball_q):
        jq[k, 0] = qi
    for k, s in zip(model.hinge_joint, model.hinge_scalar):
        jq[k, 0] = model.scalar_q[s]
        axis[k, 0] = model.scalar_axis[s]
    for k, sb, sa in zip(model.univ_joint, model.univ_b, model.univ_a):
        a, b = model.scalar_axis[sa], model.scalar_axis[sb]
        jq[k] = model.scalar_q[sb], model.scalar_q[sa]
        axis[k] = a, b
        udot[k], ucross[k] = -(b @ a), np.cross(b, a)      # as the NumPy weights
    parent_axes = np.zeros(nj, bool)
    parent_axes[model.univ_joint] = True
    unknown = sorted(set(model.joint_type.tolist()) - {BALL, HINGE, UNIVERSAL})
    if unknown:
        raise ValueError(f"joint type codes {unknown} have no compiled kinematics")
    return KinTables(joint_type=i(model.joint_type), joint_parent=i(model.joint_parent), jq=i(jq),
                     axis=f(axis), univ_dot=f(udot), univ_cross=f(ucross),
                     parent_pos=f(model.parent_pos), child_pos=f(model.child_pos),
                     axes_child=f(model.axes_child), axes_parent=f(model.axes_parent),
                     parent_axes=np.ascontiguousarray(parent_axes), dof_index=i(model.dof_index),
                     mass_w=f(model.body_mass / model.total_mass))


def make_kin_batch(model, B: int) -> Kin:
    """An empty Kin of B bipeds (every field with a leading axis B), for `forward_kinematics_batch`
    and `kin_row`."""
    k = make_kin(model)
    return Kin(*(np.zeros((B,) + a.shape) for a in k))


@kernel
def kin_row(KB, b):
    """Biped b of a batched Kin (views; see make_kin_batch)."""
    return Kin(KB.R[b], KB.quat[b], KB.pos[b], KB.anchor[b], KB.S[b], KB.S_root[b], KB.s[b],
               KB.V[b], KB.vel[b], KB.qd_pad[b], KB.joint_quat[b], KB.com[b], KB.com_vel[b])


@kernel
def quat_to_mat9(w, x, y, z):
    """The rotation matrix of (w, x, y, z) as 9 floats, row-major, as
    simkit.spatial.mats_of_quats (the homogeneous quadratic form: ww + xx - yy - zz on the
    diagonal, no normalisation)."""
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (ww + xx - yy - zz, 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), ww - xx + yy - zz, 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), ww - xx - yy + zz)


@kernel
def quat_to_mat_into(qt, R):
    """R (3, 3) of the quaternion qt (4,), as quat_to_mat9."""
    (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2],
     R[2, 0], R[2, 1], R[2, 2]) = quat_to_mat9(qt[0], qt[1], qt[2], qt[3])


@kernel(inline="always")
def _root(q, qd, K):
    """The root body: orientation and position from q, S_root = [[0, R], [I, p x R]] and its
    spatial velocity s = V = S_root qd[:6]."""
    R, quat, pos, SR = K.R, K.quat, K.pos, K.S_root
    for i in range(4):
        quat[0, i] = q[3 + i]
    quat_to_mat_into(quat[0], R[0])
    for i in range(3):
        pos[0, i] = q[i]
    for r in range(6):
        for c in range(6):
            SR[r, c] = 0.0
    p0, p1, p2 = q[0], q[1], q[2]
    for i in range(3):
        SR[3 + i, i] = 1.0
    for c in range(3):
        a0, a1, a2 = R[0, 0, c], R[0, 1, c], R[0, 2, c]
        SR[0, 3 + c], SR[1, 3 + c], SR[2, 3 + c] = a0, a1, a2
        SR[3, 3 + c], SR[4, 3 + c], SR[5, 3 + c] = _cross(p0, p1, p2, a0, a1, a2)
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += SR[r, c] * qd[c]
        K.s[0, r] = acc
        K.V[0, r] = acc


@kernel(inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    """a x b."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@kernel(inline="always")
def _mat_vec(R, i, x, y, z):
    """R[i] v, each row summed left to right."""
    return (R[i, 0, 0] * x + R[i, 0, 1] * y + R[i, 0, 2] * z,
            R[i, 1, 0] * x + R[i, 1, 1] * y + R[i, 1, 2] * z,
            R[i, 2, 0] * x + R[i, 2, 1] * y + R[i, 2, 2] * z)


@kernel(inline="always")
def _joint_rotation(T, j, q):
    """The joint's relative orientation q_rel (w, x, y, z) from its coordinates."""
    jt = T.joint_type[j]
    if jt == BALL:
        i0 = T.jq[j, 0]
        return q[i0], q[i0 + 1], q[i0 + 2], q[i0 + 3]
    if jt == HINGE:
        half = 0.5 * q[T.jq[j, 0]]
        ch, sh = np.cos(half), np.sin(half)
        return ch, sh * T.axis[j, 0, 0], sh * T.axis[j, 0, 1], sh * T.axis[j, 0, 2]
    # UNIVERSAL (codes checked by kin_tables): q_b (x) q_a
    hb, ha = 0.5 * q[T.jq[j, 0]], 0.5 * q[T.jq[j, 1]]
    cb, sb, ca, sa = np.cos(hb), np.sin(hb), np.cos(ha), np.sin(ha)
    f0, f1, f2, f3 = cb * ca, cb * sa, sb * ca, sb * sa
    return (f0 + f3 * T.univ_dot[j],
            f1 * T.axis[j, 0, 0] + f2 * T.axis[j, 1, 0] + f3 * T.univ_cross[j, 0],
            f1 * T.axis[j, 0, 1] + f2 * T.axis[j, 1, 1] + f3 * T.univ_cross[j, 1],
            f1 * T.axis[j, 0, 2] + f2 * T.axis[j, 1, 2] + f3 * T.univ_cross[j, 2])


@kernel(inline="always")
def _place_child(T, j, K, rw, rx, ry, rz):
    """Body b = j + 1: quat = q_parent (x) q_rel, R, the joint's anchor = pos_parent +
    R_parent p_j and pos = anchor - R_child c_j. Returns the anchor."""
    R, quat, pos = K.R, K.quat, K.pos
    p, b = T.joint_parent[j], j + 1
    aw, ax, ay, az = quat[p, 0], quat[p, 1], quat[p, 2], quat[p, 3]
    bw = aw * rw - ax * rx - ay * ry - az * rz
    bx = aw * rx + ax * rw + ay * rz - az * ry
    by = aw * ry - ax * rz + ay * rw + az * rx
    bz = aw * rz + ax * ry - ay * rx + az * rw
    quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3] = bw, bx, by, bz
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = quat_to_mat9(bw, bx, by, bz)
    R[b, 0, 0], R[b, 0, 1], R[b, 0, 2] = c00, c01, c02
    R[b, 1, 0], R[b, 1, 1], R[b, 1, 2] = c10, c11, c12
    R[b, 2, 0], R[b, 2, 1], R[b, 2, 2] = c20, c21, c22
    o0, o1, o2 = _mat_vec(R, p, T.parent_pos[j, 0], T.parent_pos[j, 1], T.parent_pos[j, 2])
    k0, k1, k2 = _mat_vec(R, b, T.child_pos[j, 0], T.child_pos[j, 1], T.child_pos[j, 2])
    s0, s1, s2 = o0 - k0, o1 - k1, o2 - k2
    x0, x1, x2 = pos[p, 0], pos[p, 1], pos[p, 2]
    n0, n1, n2 = x0 + o0, x1 + o1, x2 + o2
    K.anchor[j, 0], K.anchor[j, 1], K.anchor[j, 2] = n0, n1, n2
    pos[b, 0], pos[b, 1], pos[b, 2] = x0 + s0, x1 + s1, x2 + s2
    return n0, n1, n2


@kernel(inline="always")
def _joint_motion(T, j, qd, K, n0, n1, n2):
    """The joint's motion subspace columns [axis; anchor x axis] (padded slots zero), its
    padded velocities and spatial velocity s_b, and the child's V_b = V_parent + s_b."""
    R, S, s, V, qpad = K.R, K.S, K.s, K.V, K.qd_pad
    p, b = T.joint_parent[j], j + 1
    v = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for c in range(3):
        d = T.dof_index[j, c]
        if d < 0:
            qpad[j, c] = 0.0
            for r in range(6):
                S[j, r, c] = 0.0
            continue
        g0, g1, g2 = _mat_vec(R, b, T.axes_child[j, 0, c], T.axes_child[j, 1, c], T.axes_child[j, 2, c])
        if T.parent_axes[j]:
            e0, e1, e2 = _mat_vec(R, p, T.axes_parent[j, 0, c], T.axes_parent[j, 1, c], T.axes_parent[j, 2, c])
            g0 += e0
            g1 += e1
            g2 += e2
        h0, h1, h2 = _cross(n0, n1, n2, g0, g1, g2)
        S[j, 0, c], S[j, 1, c], S[j, 2, c] = g0, g1, g2
        S[j, 3, c], S[j, 4, c], S[j, 5, c] = h0, h1, h2
        w = qd[d]
        qpad[j, c] = w
        v = (v[0] + g0 * w, v[1] + g1 * w, v[2] + g2 * w, v[3] + h0 * w, v[4] + h1 * w, v[5] + h2 * w)
    for r in range(6):
        s[b, r] = v[r]
        V[b, r] = V[p, r] + v[r]


@kernel(inline="always")
def _com(T, K):
    """The bodies' CoM velocities vel = V[3:] + ω x pos, and the whole-body CoM and its velocity."""
    V, pos, vel = K.V, K.pos, K.vel
    c0 = c1 = c2 = u0 = u1 = u2 = 0.0
    for i in range(K.R.shape[0]):
        x0, x1, x2 = pos[i, 0], pos[i, 1], pos[i, 2]
        w0, w1, w2 = _cross(V[i, 0], V[i, 1], V[i, 2], x0, x1, x2)
        y0, y1, y2 = V[i, 3] + w0, V[i, 4] + w1, V[i, 5] + w2
        vel[i, 0], vel[i, 1], vel[i, 2] = y0, y1, y2
        m = T.mass_w[i]
        c0 += m * x0
        c1 += m * x1
        c2 += m * x2
        u0 += m * y0
        u1 += m * y1
        u2 += m * y2
    K.com[0], K.com[1], K.com[2] = c0, c1, c2
    K.com_vel[0], K.com_vel[1], K.com_vel[2] = u0, u1, u2


@kernel
def forward_kinematics(T, q, qd, K):
    """Fill every field of the Kin K of one biped from q (nq,), qd (nv,): R (nb, 3, 3), quat
    (nb, 4), pos (nb, 3), anchor (nj, 3), S (nj, 6, 3), S_root (6, 6), s, V (nb, 6), vel (nb, 3),
    qd_pad (nj, 3), joint_quat (nj, 4), com, com_vel (3,). T: kin_tables(model).
    = simkit.kinematics.forward_kinematics + center_of_mass (to rounding)."""
    _root(q, qd, K)
    for j in range(T.joint_parent.shape[0]):          # parents before children
        rw, rx, ry, rz = _joint_rotation(T, j, q)
        K.joint_quat[j, 0], K.joint_quat[j, 1], K.joint_quat[j, 2], K.joint_quat[j, 3] = rw, rx, ry, rz
        n0, n1, n2 = _place_child(T, j, K, rw, rx, ry, rz)
        _joint_motion(T, j, qd, K, n0, n1, n2)
    _com(T, K)


@kernel
def forward_kinematics_batch(T, q, qd, KB):
    """forward_kinematics of every biped: q (B, nq), qd (B, nv), KB a batched Kin
    (make_kin_batch)."""
    for b in range(q.shape[0]):
        forward_kinematics(T, q[b], qd[b], kin_row(KB, b))
