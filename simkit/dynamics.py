"""Forward dynamics by the articulated-body algorithm in the world frame (Featherstone;
Pinocchio's abaWorldConvention), swept level by level over the tree.

Every non-root joint is padded to 3 DOF: padded columns of S are zero and their D diagonal
is 1, so one closed-form 3x3 inverse serves ball, universal and hinge joints alike."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from simkit import spatial
from simkit.cache import per_model
from simkit.kinematics import Kinematics
from simkit.types import Model


@per_model
def _tables(model: Model) -> SimpleNamespace:
    """Constants of `aba`: per level the one-hot that sums children into their parents, which
    padded DOF is real, the body constants broadcast to the shapes they multiply (NumPy's inner
    loops then run over whole arrays, not 3-element rows)."""
    valid = model.dof_index >= 0
    nb = model.nb
    levels = []                                     # deepest first: bodies s:e, joints, parents
    for (s, e), onehot in zip(reversed(model.levels), reversed(model.level_parent_sum)):
        par = model.body_parent[s:e]
        levels.append((s, e, slice(s - 1, e - 1), par, int(par.min()), int(par.max()) + 1, onehot.copy()))
    return SimpleNamespace(
        levels=tuple(levels), valid=valid,
        dof=model.dof_index[valid],
        parent_fixed=np.isin(np.arange(model.nj), model.univ_joint).astype(float)[:, None],
        inertia=np.ascontiguousarray(np.broadcast_to(model.body_inertia[:, None, :], (nb, 3, 3))),
        mass=np.ascontiguousarray(np.broadcast_to(model.body_mass[:, None, None], (nb, 3, 3))),
        mass_block=model.body_mass_block, base=np.r_[0.0, 0.0, 0.0, 0.0, model.gravity, 0.0][:, None])


def spatial_inertias(model: Model, kin: Kinematics, out: np.ndarray | None = None) -> np.ndarray:
    """Body inertias at the world origin, (B, nb, 6, 6) (written into out[..., :6] when given):
    I = [[Ic - m[c]x[c]x, m[c]x], [-m[c]x, m 1]] with Ic = R diag(I) R^T."""
    t = _tables(model)
    R = kin.R
    B, nb = R.shape[:2]
    if out is None:
        out = np.empty((B, nb, 6, 6))
    Rt = np.ascontiguousarray(R.swapaxes(-1, -2))   # matmul is slow on transposed views
    skew = kin.skew[:, :nb]
    m_skew = t.mass * skew
    out[..., :3, :3] = (R * t.inertia) @ Rt - m_skew @ skew
    out[..., :3, 3:6] = m_skew
    np.negative(m_skew, out=out[..., 3:, :3])
    out[..., 3:, 3:6] = t.mass_block
    return out


def bias_accelerations(model: Model, kin: Kinematics) -> np.ndarray:
    """Velocity-product accelerations c = Sdot qd per body, (B, nb, 6).

    A child-fixed axis turns with the child, a parent-fixed one with the parent, so for joint
    j: c = (V_parent + s_pf) x_m s, s = S qd and s_pf the part of s along parent-fixed axes
    (only a universal joint's axis b; s_pf x s_pf = 0). Free root: [0; pdot x omega]."""
    t = _tables(model)
    B = kin.s.shape[0]
    left = kin.V.take(model.joint_parent, axis=1)
    left += kin.S[..., 0] * (kin.qd_pad[..., :1] * t.parent_fixed)
    crm = (left @ spatial.MOTION_CROSS).reshape(B, model.nj, 6, 6)
    c = np.empty_like(kin.s)
    c[:, 1:] = (crm @ kin.s[:, 1:, :, None])[..., 0]
    c[:, 0, :3] = 0.0
    c[:, 0, 3:] = (spatial.skew_of(kin.vel[:, :1]) @ kin.omega[:, :1, :, None])[:, 0, :, 0]
    return c


def _minor_index() -> np.ndarray:
    """(4, 9) entries of D whose products give the adjugate: adj[3i + j] = D[g0] D[g1] -
    D[g2] D[g3] = the (j, i) cofactor."""
    idx = np.zeros((4, 9), int)
    for i in range(3):
        for j in range(3):
            i1, i2, j1, j2 = (i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3
            idx[:, 3 * i + j] = 3 * j1 + i1, 3 * j2 + i2, 3 * j1 + i2, 3 * j2 + i1
    return idx


_MINORS = _minor_index()
_MANY = 200          # matrices from which the component-first layout is faster


def _inv3(D: np.ndarray) -> np.ndarray:
    """Inverses of (..., 3, 3) matrices: adjugate / determinant. The same arithmetic in two
    layouts (the bits do not depend on which runs): few matrices gather their entries per
    matrix, many gather whole component rows."""
    n = D.size // 9
    if n < _MANY:
        D9 = D.reshape(n, 9)
        g = D9.take(_MINORS, axis=1)                             # (n, 4, 9)
        adj = g[:, 0] * g[:, 1]
        adj -= g[:, 2] * g[:, 3]
        p = D9[:, :3] * adj[:, ::3]
        det = p[:, 0] + p[:, 1] + p[:, 2]
        return (adj / det[:, None]).reshape(D.shape)
    F = np.ascontiguousarray(D.reshape(n, 9).T)                   # (9, n)
    g = F[_MINORS]                                                # (4, 9, n)
    adj = g[0] * g[1]
    adj -= g[2] * g[3]
    det = F[0] * adj[0] + F[1] * adj[3] + F[2] * adj[6]
    # C order again: matmul takes another code path (other bits) on a transposed layout
    return np.ascontiguousarray((adj / det).T).reshape(D.shape)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A^-1 b for (B, n, n), (B, n, 1): one LU per biped in one call; a singular A (a state
    gone non-finite) gives NaN for its own row only, so the rollout can fail it as diverged."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        out = np.full(b.shape, np.nan)
        for i in range(A.shape[0]):
            try:
                out[i] = np.linalg.solve(A[i:i + 1], b[i:i + 1])[0]
            except np.linalg.LinAlgError:
                pass
        return out


CHUNK = 256          # bipeds per ABA sweep: its ~5 kB per biped of temporaries stay in cache


def aba(model: Model, kin: Kinematics, tau: np.ndarray, f_ext: np.ndarray,
        armature: np.ndarray | None = None) -> np.ndarray:
    """Joint accelerations qdd (B, nv).

    tau (B, nv) generalized forces; f_ext (B, nb, 6) external spatial forces at the world
    origin; armature (nv,) added to the joint-space inertia diagonal (default: the model's
    armature plus h x damping, which makes joint damping implicit). Batches larger than CHUNK
    run as CHUNK-row sweeps (rows are independent: the bits are the same)."""
    B = tau.shape[0]
    if B <= CHUNK:
        return _aba(model, kin, tau, f_ext, armature)
    out = np.empty((B, model.nv))
    for s in range(0, B, CHUNK):
        rows = slice(s, s + CHUNK)
        out[rows] = _aba(model, kin.take(rows), tau[rows], f_ext[rows], armature)
    return out


def _aba(model: Model, kin: Kinematics, tau: np.ndarray, f_ext: np.ndarray,
         armature: np.ndarray | None) -> np.ndarray:
    """`aba` for one chunk of rows.

    Each body carries X = [IA | p] (6 x 7), its articulated inertia and bias force, so that
    one product per level eliminates a joint from both (Featherstone 2008, table 7.1): with
    SX = S^T X = [U^T | S^T p] and its last column turned into -u = S^T p - tau,
    Z = D^-1 SX = [K | -k], the parent receives X - K^T SX = [IA - U D^-1 U^T | p + U D^-1 u];
    on the way down qdd = k - K a_parent. The velocity-product accelerations c enter once, as
    forces: a body's acceleration is a = a_hat + c_hat, c_hat the sum of c down its path (what
    it has at qdd = 0), so I a + p = I a_hat + (p + I c_hat) and the sweeps run with c = 0."""
    t = _tables(model)
    B, nb, nj = tau.shape[0], model.nb, model.nj
    X = np.empty((B, nb, 6, 7))
    I = spatial_inertias(model, kin, out=X)[..., :6]
    c_hat = model.ancestors @ bias_accelerations(model, kin)          # (B, nb, 6)
    vc = np.empty((B, nb, 6, 2))                                    # [v, c_hat] columns
    vc[..., 0], vc[..., 1] = kin.V, c_hat
    h = I @ vc                                                      # I v, I c_hat
    crf = (kin.V @ spatial.FORCE_CROSS).reshape(B, nb, 6, 6)
    X[..., 6] = (crf @ h[..., :1])[..., 0] + h[..., 1] - f_ext      # v x* I v + I c_hat - f
    tau_pad = np.concatenate((tau, np.zeros((B, 1))), axis=1).take(model.dof_index, axis=1)[..., None]
    if armature is None:
        arm_diag = model.implicit_armature
    else:
        arm_diag = np.where(t.valid, np.append(armature, 1.0)[model.dof_index], 1.0)[..., None] * np.eye(3)
    St_all = np.ascontiguousarray(kin.S.swapaxes(-1, -2))    # (B, nj, 3, 6)

    saved = []
    for s, e, jj, par, ps, pe, onehot in t.levels:
        S = kin.S[:, jj]
        SX = St_all[:, jj] @ X[:, s:e]
        Dinv = _inv3(SX[..., :6] @ S + arm_diag[jj])
        SX[..., 6:] -= tau_pad[:, jj]
        Z = Dinv @ SX
        K = Z[..., :6]
        Xp = X[:, s:e] - K.swapaxes(-1, -2) @ SX
        X[:, ps:pe] += (onehot @ Xp.reshape(B, e - s, 42)).reshape(B, pe - ps, 6, 7)
        saved.append((s, e, jj, par, S, K, -Z[..., 6:]))

    # root: a free joint, S0 invertible, so its acceleration is IA0^-1 (f0 - p0) (gravity as a
    # fictitious base acceleration); f0 = S0^-T tau0 = [R0 tau_ang + p0 x tau_lin; tau_lin]
    R0, skew0 = kin.R[:, 0], kin.skew[:, 0]
    X0 = X[:, 0]
    r = -X0[..., 6:]
    r[:, :3] += R0 @ tau[:, 3:6, None] + skew0 @ tau[:, :3, None]
    r[:, 3:] += tau[:, :3, None]
    a = np.empty((B, nb, 6, 1))
    a[:, 0] = _solve(X0[..., :6], r)
    d = a[:, 0] - t.base                                # S0 qdd0 = a_hat0 - a_base
    out = np.empty((B, model.nv))
    out[:, 3:6] = (R0.swapaxes(-1, -2) @ d[:, :3])[..., 0]
    out[:, :3] = (d[:, 3:] - skew0 @ d[:, :3])[..., 0]

    qdd_pad = np.empty((B, nj, 3, 1))
    for s, e, jj, par, S, K, k in reversed(saved):
        a_l = a.take(par, axis=1)
        qdd = np.subtract(k, K @ a_l, out=qdd_pad[:, jj])
        np.add(a_l, S @ qdd, out=a[:, s:e])
    out[:, t.dof] = qdd_pad[:, t.valid, 0]
    return out


def stage(model: Model, data):
    """Pipeline stage: data.qdd (B, nv) under every named force of data: generalized
    qfrc_passive + qfrc_control + qfrc_spring, spatial f_contact + f_applied + f_muscle
    (None terms are absent)."""
    qfrc = _sum(data.qfrc_passive, data.qfrc_control, data.qfrc_spring)
    f_ext = _sum(data.f_contact, data.f_applied, data.f_muscle)
    data.qdd = aba(model, data.kin, qfrc, f_ext)
    return data


def _sum(first: np.ndarray, *rest) -> np.ndarray:
    for term in rest:
        if term is not None:
            first = first + term
    return first
