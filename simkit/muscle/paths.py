"""Via-point paths: MTU lengths and velocities, moment arms, and the forces along the path
(report §4.2, eq. 7–9; §5 steps 2, 6 and 8).

Arrays here are component-major, (3, B, n) or (6, B, n): a component is then one contiguous
(B, n) block, so the elementwise work (cross products, dot products over components) runs on
contiguous memory. Gathers and scatters are products with static matrices of the MuscleModel.
Row b of a batch must equal its single run bit for bit, and OpenBLAS sums a row of a 2-D
product (k B, n) @ (n, m) in an order that depends on k B; so a 2-D product is used only where
each output is at most two terms of ±1 (exact in any order), the others are stacked (one BLAS
call of one shape per biped) or sequential sums (`np.add.reduceat`).

Everything is per segment (the line between two consecutive via points of a muscle): with x its
first point, e its unit direction and T the tension, the segment pulls its first body with the
spatial force (at the world origin) T w, w = [x × e; e], and its second body with -T w (the
moment of -T e at the second point x + L e is the same, since e × e = 0). By virtual power the
segment's rate of lengthening is then w . (V_second - V_first), V the bodies' spatial velocities."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Paths:
    """Per segment (nS), component-major: start (3, B, nS) its first point (world); wrench
    (6, B, nS) the spatial force at the world origin of a unit tension on its first body,
    [start × e; e] with e the unit direction first point -> second. length, velocity (B, nm):
    l_MTU (the segments' lengths summed) and its rate."""
    start: np.ndarray
    wrench: np.ndarray
    length: np.ndarray
    velocity: np.ndarray

    @property
    def e(self) -> np.ndarray:
        """(3, B, nS) unit segment directions."""
        return self.wrench[3:]


def _cross(a, b, out=None):
    """Cross product of component-major arrays (3, ...) of one shape."""
    out = np.empty(a.shape) if out is None else out
    np.multiply(a[1], b[2], out=out[0])
    out[0] -= a[2] * b[1]
    np.multiply(a[2], b[0], out=out[1])
    out[1] -= a[0] * b[2]
    np.multiply(a[0], b[1], out=out[2])
    out[2] -= a[1] * b[0]
    return out


def component_dot(a, b):
    """(B, n) dot products over the components of (k, B, n) arrays (einsum: no temporary)."""
    return np.einsum("kbn,kbn->bn", a, b)


def per_muscle(mm, per_seg: np.ndarray) -> np.ndarray:
    """(B, nm) sums over each muscle's segments of (B, nS) values."""
    return per_seg if mm.one_to_one else np.add.reduceat(per_seg, mm.seg_start, axis=1)


def muscle_paths(mm, kin) -> Paths:
    """Points x = p_b + R_b r (one product per biped gives each segment's first point and its
    second point less the first, d); l_MTU = sum over segments of |d|, its rate = sum of
    w . (V_second - V_first)."""
    B, nb = kin.pos.shape[:2]
    nS = mm.body_to_seg.shape[1]
    pose = np.empty((B, 3, nb, 4))                       # [R_b row i | p_b,i] per body
    pose[..., :3] = kin.R.transpose(0, 2, 1, 3)
    pose[..., 3] = kin.pos.transpose(0, 2, 1)
    ends = np.empty((3, B, 2 * nS))
    np.matmul(pose.reshape(B, 3, nb * 4), mm.pose_to_ends, out=ends.transpose(1, 0, 2))
    start, d = ends[..., :nS], ends[..., nS:]
    L = np.sqrt(component_dot(d, d))                                # (B, nS)
    w = np.empty((6, B, nS))
    np.divide(d, L, out=w[3:])
    _cross(start, w[3:], out=w[:3])
    dV = (kin.V.transpose(2, 0, 1).reshape(6 * B, nb) @ mm.body_to_seg).reshape(6, B, nS)  # ±1: exact
    return Paths(start=start, wrench=w, length=per_muscle(mm, L),
                 velocity=per_muscle(mm, component_dot(w, dV)))


def crossing_arms(mm, kin, paths: Paths) -> np.ndarray:
    """(3, B, nx) moment arm of every crossing, r = sigma (p_s - j_c) x e_s (report eq. 7): the
    torque on joint c's child per newton of tension."""
    start, e = paths.start, paths.e
    if not mm.one_to_one:
        start, e = start.take(mm.cross_seg, axis=2), e.take(mm.cross_seg, axis=2)
    r = _cross(start - kin.anchor.take(mm.cross_joint, axis=1).transpose(2, 0, 1), e)
    r *= mm.cross_sign
    return r


def generalized_arms(model, mm, kin, arms: np.ndarray) -> np.ndarray:
    """(B, nm, nv) moment arm of every muscle about every DOF: the crossing arms (3, B, nx)
    projected on the DOFs' world axes (= -dl_MTU/dq by virtual work)."""
    B = arms.shape[1]
    axes = kin.S[:, mm.cross_joint, :3, :]                          # (B, nx, 3, 3) DOF axes
    per_dof = (arms.transpose(1, 2, 0)[..., None] * axes).sum(2)    # (B, nx, 3)
    out = np.zeros((B, mm.nm, model.nv + 1))
    dof = model.dof_index[mm.cross_joint]                           # (nx, 3), -1 = padding
    for slot in range(3):
        np.add.at(out, (slice(None), mm.cross_muscle, dof[:, slot]), per_dof[:, :, slot])
    return out[:, :, :-1]


def path_wrenches(mm, paths: Paths, tension: np.ndarray) -> np.ndarray:
    """(B, nb, 6) spatial forces (world, at the origin) of tensions (B, nm) along the paths:
    +T w on each segment's first body, -T w on its second (report §5 step 8; zero where both
    points are on one body)."""
    f = paths.wrench * (tension if mm.one_to_one else tension.take(mm.seg_muscle, axis=1))  # (6, B, nS)
    return np.matmul(f.transpose(1, 0, 2), mm.seg_to_body).transpose(0, 2, 1)
