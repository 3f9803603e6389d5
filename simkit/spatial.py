"""Batched rotation and spatial-vector math. Quaternions are (..., 4) arrays (w, x, y, z),
Hamilton product, mapping local to world. Spatial motion vectors are [omega; v_O] and spatial
forces [n_O; f], both taken at the world origin (Featherstone 2008, ch. 2)."""
from __future__ import annotations

import numpy as np

# Coefficient matrices: a product that is linear (or bilinear) in its inputs becomes one
# matmul of a (B, n, k) array with a constant (k, m) matrix — one NumPy call where the
# formula written out would take ten or twenty. Keep the batch axis separate (3-D @ 2-D):
# NumPy then runs one small BLAS product per biped, and a biped's bits do not depend on B.
# (A product's bits also depend on its operands' memory layout, as NumPy picks BLAS or its own
# loop by strides: the step gathers with `ndarray.take`, which returns C order, and keeps
# transposed intermediates out of products.)


def _shape(a: np.ndarray, b: np.ndarray) -> tuple:
    """The broadcast shape of a and b (np.broadcast_shapes costs microseconds: skip it when equal)."""
    return a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b on the last axis, (..., 3); cheaper than np.cross on small batches."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(_shape(a, b))                # (np.stack costs more than the math)
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b, (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(_shape(a, b))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_right_matrix(b: np.ndarray) -> np.ndarray:
    """(..., 4, 4) M(b) with a ⊗ b = M(b) @ a, so one matmul composes many quaternions."""
    w, x, y, z = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack((w, -x, -y, -z, x, w, z, -y, y, -z, w, x, z, y, -x, w), axis=-1).reshape(b.shape + (4,))


def _right_basis() -> np.ndarray:
    return np.stack([quat_right_matrix(e).reshape(16) for e in np.eye(4)])


QUAT_RIGHT_BASIS = _right_basis()
"""(4, 16): M(b) flattened = b @ QUAT_RIGHT_BASIS (M as in quat_right_matrix)."""


def _quat_to_mat_coefficients() -> np.ndarray:
    K = np.zeros((4, 4, 3, 3))              # R_kl = sum_ij K[i, j, k, l] q_i q_j, for |q| = 1
    w, x, y, z = range(4)
    for i, sign in ((w, 1), (x, 1), (y, -1), (z, -1)):
        K[i, i, 0, 0] = sign
    for i, sign in ((w, 1), (x, -1), (y, 1), (z, -1)):
        K[i, i, 1, 1] = sign
    for i, sign in ((w, 1), (x, -1), (y, -1), (z, 1)):
        K[i, i, 2, 2] = sign
    for (k, l), (a, b, sign_ab), (c, d, sign_cd) in (
            ((0, 1), (x, y, 1), (w, z, -1)), ((1, 0), (x, y, 1), (w, z, 1)),
            ((0, 2), (x, z, 1), (w, y, 1)), ((2, 0), (x, z, 1), (w, y, -1)),
            ((1, 2), (y, z, 1), (w, x, -1)), ((2, 1), (y, z, 1), (w, x, 1))):
        K[a, b, k, l] = K[b, a, k, l] = sign_ab      # 2 x y = x y + y x, exactly
        K[c, d, k, l] = K[d, c, k, l] = sign_cd
    return K.reshape(16, 9)


QUAT_TO_MAT = _quat_to_mat_coefficients()
"""(16, 9): R flattened = (q_i q_j flattened) @ QUAT_TO_MAT, for unit quaternions."""


def _skew_basis() -> np.ndarray:
    K = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        K[k, i, j], K[k, j, i] = -1.0, 1.0          # [v]x[i, j] = -v_k for (i, j, k) cyclic
    return K.reshape(3, 9)


SKEW = _skew_basis()
"""(3, 9): [v]x flattened = v @ SKEW."""


def _cross6_bases() -> tuple[np.ndarray, np.ndarray]:
    S = SKEW.reshape(3, 3, 3)
    crm = np.zeros((6, 6, 6))               # crm(v) = [[w]x 0; [v]x [w]x], v = [w; v]
    crm[:3, :3, :3] = crm[:3, 3:, 3:] = S
    crm[3:, 3:, :3] = S
    crf = -crm.transpose(0, 2, 1)           # crf(v) = -crm(v)^T
    return crm.reshape(6, 36), crf.reshape(6, 36)


MOTION_CROSS, FORCE_CROSS = _cross6_bases()
"""(6, 36) each: the 6x6 matrices of a x_m . and a x_f . flattened, = a @ MOTION_CROSS etc."""


def skew_of(v: np.ndarray) -> np.ndarray:
    """[v]x for v (B, n, 3) -> (B, n, 3, 3), one matmul."""
    return (v @ SKEW).reshape(v.shape + (3,))


def mats_of_quats(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions q (B, n, 4) -> (B, n, 3, 3), one matmul."""
    B, n = q.shape[:2]
    return ((q[..., :, None] * q[..., None, :]).reshape(B, n, 16) @ QUAT_TO_MAT).reshape(B, n, 3, 3)


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions with w >= 0 (Shepperd's method)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack((
        np.stack((1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]), -1),
        np.stack((m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]), -1),
        np.stack((m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]), -1),
        np.stack((m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22), -1),
    ), -2)
    pick = np.argmax(np.stack((tr, m00, m11, m22), -1), axis=-1)
    q = np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by quaternions q (..., 4)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def axis_angle_quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by `angle` (...,) about unit `axis` (..., 3)."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def quat_integrate(q: np.ndarray, omega_local: np.ndarray, h: float) -> np.ndarray:
    """q ⊗ exp(h·omega/2), renormalised (MJX math.quat_integrate). q (B, n, 4), omega (B, n, 3)."""
    B, n = q.shape[:2]
    w = omega_local
    angle = np.sqrt(w[..., 0] * w[..., 0] + w[..., 1] * w[..., 1] + w[..., 2] * w[..., 2])
    half = 0.5 * (angle * h)
    dq = np.empty((B, n, 4))
    np.cos(half, out=dq[..., 0])
    np.multiply(w, (np.sin(half) / np.where(angle > 1e-12, angle, 1.0))[..., None], out=dq[..., 1:])
    out = ((dq @ QUAT_RIGHT_BASIS).reshape(B, n, 4, 4) @ q[..., None])[..., 0]    # q ⊗ dq
    norm = np.sqrt(out[..., 0] ** 2 + out[..., 1] ** 2 + out[..., 2] ** 2 + out[..., 3] ** 2)
    return out / norm[..., None]


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis·angle, shortest path) of quaternions (..., 4) -> (..., 3)."""
    v = q[..., 1:]
    s = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])
    w = q[..., 0]
    # q and -q are one rotation: take w >= 0, i.e. angle = 2 atan2(s, |w|) along sign(w) v
    scale = np.where(s > 1e-12, 2.0 * np.arctan2(s, np.abs(w)) / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * (scale * np.where(w < 0, -1.0, 1.0))[..., None]


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (differences) wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def heading_angle(q: np.ndarray) -> np.ndarray:
    """Yaw about world +y of orientations q (..., 4): the twist part of a swing-twist split."""
    return 2.0 * np.arctan2(q[..., 2], q[..., 0])
