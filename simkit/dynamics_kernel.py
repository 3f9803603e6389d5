"""Forward dynamics of one biped by the articulated-body algorithm (= simkit.dynamics.aba).

The formulation of simkit.dynamics: world frame, every spatial quantity at the world origin,
the velocity-product accelerations entering as forces (p = v x* I v + I c_hat - f_ext, c_hat
the sum of the joints' c = Sdot qd down a body's path), the free root solved by a 6x6 LU with
partial pivoting, gravity as a fictitious base acceleration, the joints padded to 3 DOF (a
padded slot: zero column of S, 1 on D's diagonal). What it exploits:

* bodies are in breadth-first order with body i >= 1 the child of joint i - 1, so a reverse
  loop over the bodies is a leaf-to-root sweep and a forward loop a root-to-leaf one;
* a body's inertia at the origin is built from Ic = R diag(I) R^T and the CoM, and applied to
  a motion m = [w; v] as f = m (v + w x c), n = Ic w + c x f (no 6x6 product);
* IA is symmetric: U = IA S is taken along IA's rows (contiguous), D on its upper triangle;
* a joint with one real DOF (hinge) eliminates that DOF alone, D^-1 a scalar (its padded
  slots would change nothing);
* a ball joint with orthonormal axes Q and one armature value on its three DOFs is solved at
  its anchor r (`_head_ball`): S = [1; [r]x] Q and Q drops out of U D^-1 U^T, so the products
  with S become cross products with r;
* every other joint (universal; a ball with per-DOF armature) runs the padded 3-DOF step of
  the NumPy sweep.

The small loops have constant trip counts in each inlined copy (`inline="always"`), so LLVM
unrolls them. Agreement with simkit.dynamics.aba is to rounding (~1e-13 relative).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from simkit.compiled.cache import kernel
from simkit.kinematics_kernel import Kin
from simkit.types import BALL

PADDED, SINGLE, SHIFTED_BALL = 0, 1, 2      # how `aba` eliminates a joint (AbaTables.kind)

AbaTables = namedtuple("AbaTables", [
    "nb",            # int: bodies
    "nj",            # int: joints (= nb - 1)
    "nv",            # int: velocities
    "parent",        # (nb,) int64 parent body (-1 for the root)
    "kind",          # (nj,) int64 PADDED | SINGLE | SHIFTED_BALL
    "slot",          # (nj,) int64 the real slot of a SINGLE joint (0 otherwise)
    "dof",           # (nj, 3) int64 qd index of each padded slot, -1 on padding (model.dof_index)
    "arm",           # (nj, 3) float64 diagonal added to D per padded slot, 1 on padding
    "parent_fixed",  # (nj,) bool: the joint's slot 0 is fixed in the parent (universal axis b)
    "mass",          # (nb,) float64
    "inertia",       # (nb, 3) float64 principal moments about the CoM (body axes)
    "has_child",     # (nb,) bool: some joint has this body as its parent
    "gravity",       # float
])

AbaWork = namedtuple("AbaWork", [
    "IA",     # (nb, 6, 6) articulated inertias at the origin
    "p",      # (nb, 6) articulated bias forces
    "c_hat",  # (nb, 6) velocity-product accelerations summed down each body's path
    "acc",    # (nb, 6) body accelerations (with the fictitious base acceleration)
    "U",      # (nj, 3, 6) rows (IA S)^T (SHIFTED_BALL: U'^T; SINGLE: row 0)
    "Wm",     # (nj, 3, 6) rows (U D^-1)^T: K of the NumPy sweep
    "k",      # (nj, 3) D^-1 u
    "D",      # (3, 3) scratch
    "Dinv",   # (3, 3) scratch
    "LU",     # (6, 6) scratch: the root matrix, factored in place
    "r",      # (6,) scratch: the root's right-hand side, then its solution
])


def aba_tables(model, armature: np.ndarray | None = None) -> AbaTables:
    """The compiled model of the ABA. armature (nv,): added to D's diagonal instead of the
    default model.implicit_armature (armature + h damping: implicit joint damping)."""
    nj = model.nj
    dof = np.ascontiguousarray(model.dof_index, dtype=np.int64)
    if armature is None:
        arm = np.diagonal(model.implicit_armature, axis1=1, axis2=2).copy()
    else:
        arm = np.where(dof >= 0, np.append(np.asarray(armature, float), 1.0)[dof], 1.0)
    kind = np.full(nj, PADDED, np.int64)
    slot = np.zeros(nj, np.int64)
    for j in range(nj):
        real = np.flatnonzero(dof[j] >= 0)
        Q = np.asarray(model.axes_child[j], float)
        if len(real) == 1:
            kind[j], slot[j] = SINGLE, real[0]
        elif (model.joint_type[j] == BALL and len(real) == 3 and arm[j, 0] == arm[j, 1] == arm[j, 2]
              and not np.asarray(model.axes_parent[j]).any() and np.abs(Q.T @ Q - np.eye(3)).max() < 1e-14):
            kind[j] = SHIFTED_BALL
    parent_fixed = np.zeros(nj, bool)
    parent_fixed[np.asarray(model.univ_joint, np.int64)] = True
    has_child = np.zeros(model.nb, bool)
    has_child[np.asarray(model.joint_parent, np.int64)] = True
    parent = np.asarray(model.body_parent, np.int64)
    if not (parent[0] == -1 and np.array_equal(np.asarray(model.joint_child), np.arange(1, model.nb))
            and all(parent[i] < i for i in range(1, model.nb))):
        raise ValueError("bodies must be in breadth-first order, body i >= 1 the child of joint i - 1")
    c = np.ascontiguousarray
    return AbaTables(
        nb=int(model.nb), nj=int(nj), nv=int(model.nv), parent=c(parent), kind=kind, slot=slot,
        dof=dof, arm=c(arm, dtype=float), parent_fixed=parent_fixed,
        mass=c(model.body_mass, dtype=float), inertia=c(model.body_inertia, dtype=float),
        has_child=has_child, gravity=float(model.gravity))


def make_aba_work(model) -> AbaWork:
    """Scratch of `aba` for one biped."""
    nb, nj = model.nb, model.nj
    return AbaWork(IA=np.zeros((nb, 6, 6)), p=np.zeros((nb, 6)), c_hat=np.zeros((nb, 6)),
                   acc=np.zeros((nb, 6)), U=np.zeros((nj, 3, 6)), Wm=np.zeros((nj, 3, 6)),
                   k=np.zeros((nj, 3)), D=np.zeros((3, 3)), Dinv=np.zeros((3, 3)),
                   LU=np.zeros((6, 6)), r=np.zeros(6))


@kernel
def solve6(A, b):
    """A x = b for a 6x6 A by LU with partial pivoting, both overwritten (A by its factors,
    b by x). An exactly zero pivot (singular A) gives x = NaN; NaN entries propagate."""
    for col in range(6):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, 6):
            v = abs(A[r, col])
            if v > best:
                best, piv = v, r
        if best == 0.0:
            for r in range(6):
                b[r] = np.nan
            return
        if piv != col:
            for c in range(6):
                A[col, c], A[piv, c] = A[piv, c], A[col, c]
            b[col], b[piv] = b[piv], b[col]
        inv = 1.0 / A[col, col]
        for r in range(col + 1, 6):
            f = A[r, col] * inv
            for c in range(col + 1, 6):
                A[r, c] -= f * A[col, c]
            b[r] -= f * b[col]
    for r in range(5, -1, -1):
        acc = b[r]
        for c in range(r + 1, 6):
            acc -= A[r, c] * b[c]
        b[r] = acc / A[r, r]


@kernel(inline="always")
def _inv3_sym(D, out):
    """out = D^-1 for a symmetric 3x3 D: adjugate / determinant."""
    a00 = D[1, 1] * D[2, 2] - D[1, 2] * D[1, 2]
    a01 = D[0, 2] * D[1, 2] - D[0, 1] * D[2, 2]
    a02 = D[0, 1] * D[1, 2] - D[0, 2] * D[1, 1]
    a11 = D[0, 0] * D[2, 2] - D[0, 2] * D[0, 2]
    a12 = D[0, 1] * D[0, 2] - D[0, 0] * D[1, 2]
    a22 = D[0, 0] * D[1, 1] - D[0, 1] * D[0, 1]
    inv = 1.0 / (D[0, 0] * a00 + D[0, 1] * a01 + D[0, 2] * a02)
    out[0, 0] = a00 * inv
    out[1, 1] = a11 * inv
    out[2, 2] = a22 * inv
    out[0, 1] = out[1, 0] = a01 * inv
    out[0, 2] = out[2, 0] = a02 * inv
    out[1, 2] = out[2, 1] = a12 * inv


@kernel(inline="always")
def _head_padded(T, S, tau, W, i):
    """Joint j = i - 1 on its three padded slots: U = IA S (rows U[j, a]), D = S^T U + arm,
    u = tau - S^T p (0 torque on padding; u in W.k until `_tail`)."""
    j = i - 1
    A = W.IA[i]
    p, U, kk, D = W.p, W.U, W.k, W.D
    for a in range(3):
        x0, x1, x2 = S[j, 0, a], S[j, 1, a], S[j, 2, a]
        x3, x4, x5 = S[j, 3, a], S[j, 4, a], S[j, 5, a]
        for r in range(6):
            U[j, a, r] = ((A[0, r] * x0 + A[1, r] * x1) + (A[2, r] * x2 + A[3, r] * x3)) + (A[4, r] * x4 + A[5, r] * x5)
        D[a, a] = ((x0 * U[j, a, 0] + x1 * U[j, a, 1]) + (x2 * U[j, a, 2] + x3 * U[j, a, 3])
                   + (x4 * U[j, a, 4] + x5 * U[j, a, 5])) + T.arm[j, a]
        for b in range(a):
            d = ((x0 * U[j, b, 0] + x1 * U[j, b, 1]) + (x2 * U[j, b, 2] + x3 * U[j, b, 3])
                 + (x4 * U[j, b, 4] + x5 * U[j, b, 5]))
            D[a, b] = d
            D[b, a] = d
        dof = T.dof[j, a]
        t = tau[dof] if dof >= 0 else 0.0
        kk[j, a] = t - (((x0 * p[i, 0] + x1 * p[i, 1]) + (x2 * p[i, 2] + x3 * p[i, 3]))
                        + (x4 * p[i, 4] + x5 * p[i, 5]))


@kernel(inline="always")
def _single(T, S, tau, W, i):
    """Eliminate the one real DOF (slot T.slot[j]) of joint j = i - 1 into body i's parent:
    U = IA s, d = s^T U + arm, u = tau - s^T p; the parent gets IA - U U^T / d and p + U u / d."""
    j = i - 1
    par = T.parent[i]
    sl = T.slot[j]
    A = W.IA[i]
    P = W.IA[par]
    p, U, Wm, kk = W.p, W.U, W.Wm, W.k
    x0, x1, x2 = S[j, 0, sl], S[j, 1, sl], S[j, 2, sl]
    x3, x4, x5 = S[j, 3, sl], S[j, 4, sl], S[j, 5, sl]
    for r in range(6):
        U[j, 0, r] = ((A[0, r] * x0 + A[1, r] * x1) + (A[2, r] * x2 + A[3, r] * x3)) + (A[4, r] * x4 + A[5, r] * x5)
    d = ((x0 * U[j, 0, 0] + x1 * U[j, 0, 1]) + (x2 * U[j, 0, 2] + x3 * U[j, 0, 3])
         + (x4 * U[j, 0, 4] + x5 * U[j, 0, 5])) + T.arm[j, sl]
    u = tau[T.dof[j, sl]] - (((x0 * p[i, 0] + x1 * p[i, 1]) + (x2 * p[i, 2] + x3 * p[i, 3]))
                             + (x4 * p[i, 4] + x5 * p[i, 5]))
    dinv = 1.0 / d
    k = u * dinv
    kk[j, 0] = k
    for r in range(6):
        Wm[j, 0, r] = U[j, 0, r] * dinv
    for r in range(6):
        w = Wm[j, 0, r]
        for c in range(6):
            P[r, c] += A[r, c] - w * U[j, 0, c]
        p[par, r] += p[i, r] + U[j, 0, r] * k


@kernel(inline="always")
def _head_ball(T, S, anchor, tau, W, i):
    """`_head` of a ball joint j = i - 1 with orthonormal axes Q (S = [1; [r]x] Q, r its
    anchor) and one armature value alpha on its three DOFs: U D^-1 U^T = U' D'^-1 U'^T and
    U D^-1 u = U' D'^-1 u' with U' = IA [1; [r]x], D' = [1; [r]x]^T U' + alpha 1 and
    u' = Q tau - [1; [r]x]^T p: the axes drop out (Q Q^T = 1), and the products with S
    become cross products with r. Writes U', D', u' where `_head_padded` writes U, D, u."""
    j = i - 1
    A = W.IA[i]
    p, U, kk, D = W.p, W.U, W.k, W.D
    r0, r1, r2 = anchor[j, 0], anchor[j, 1], anchor[j, 2]
    # row k of U': IA[k, :3] + IA[k, 3:] x r (U'[a, k] = U'^T rows, contiguous in k)
    for k in range(6):
        g0, g1, g2 = A[k, 3], A[k, 4], A[k, 5]
        U[j, 0, k] = A[k, 0] + (g1 * r2 - g2 * r1)
        U[j, 1, k] = A[k, 1] + (g2 * r0 - g0 * r2)
        U[j, 2, k] = A[k, 2] + (g0 * r1 - g1 * r0)
    # D' column a = U'[:3, a] - r x U'[3:, a]
    for a in range(3):
        b0, b1, b2 = U[j, a, 3], U[j, a, 4], U[j, a, 5]
        e0 = U[j, a, 0] - (r1 * b2 - r2 * b1)
        e1 = U[j, a, 1] - (r2 * b0 - r0 * b2)
        e2 = U[j, a, 2] - (r0 * b1 - r1 * b0)
        if a == 0:
            D[0, 0] = e0 + T.arm[j, 0]
        elif a == 1:
            D[0, 1] = D[1, 0] = e0
            D[1, 1] = e1 + T.arm[j, 1]
        else:
            D[0, 2] = D[2, 0] = e0
            D[1, 2] = D[2, 1] = e1
            D[2, 2] = e2 + T.arm[j, 2]
    # u' = Q tau - (p_top - r x p_bot)
    t0, t1, t2 = tau[T.dof[j, 0]], tau[T.dof[j, 1]], tau[T.dof[j, 2]]
    f0, f1, f2 = p[i, 3], p[i, 4], p[i, 5]
    kk[j, 0] = (S[j, 0, 0] * t0 + S[j, 0, 1] * t1 + S[j, 0, 2] * t2) - (p[i, 0] - (r1 * f2 - r2 * f1))
    kk[j, 1] = (S[j, 1, 0] * t0 + S[j, 1, 1] * t1 + S[j, 1, 2] * t2) - (p[i, 1] - (r2 * f0 - r0 * f2))
    kk[j, 2] = (S[j, 2, 0] * t0 + S[j, 2, 1] * t1 + S[j, 2, 2] * t2) - (p[i, 2] - (r0 * f1 - r1 * f0))


@kernel(inline="always")
def _tail(T, W, i):
    """After a head (U, D, u of 3 slots): k = D^-1 u, Wm = (U D^-1)^T; the parent of body i
    gets IA - U D^-1 U^T and p + U k."""
    j = i - 1
    par = T.parent[i]
    A = W.IA[i]
    P = W.IA[par]
    p, U, Wm, kk, Dinv = W.p, W.U, W.Wm, W.k, W.Dinv
    _inv3_sym(W.D, Dinv)
    u0, u1, u2 = kk[j, 0], kk[j, 1], kk[j, 2]
    for a in range(3):
        kk[j, a] = (Dinv[a, 0] * u0 + Dinv[a, 1] * u1) + Dinv[a, 2] * u2
        d0, d1, d2 = Dinv[0, a], Dinv[1, a], Dinv[2, a]
        for r in range(6):
            Wm[j, a, r] = (U[j, 0, r] * d0 + U[j, 1, r] * d1) + U[j, 2, r] * d2
    k0, k1, k2 = kk[j, 0], kk[j, 1], kk[j, 2]
    for r in range(6):
        w0, w1, w2 = Wm[j, 0, r], Wm[j, 1, r], Wm[j, 2, r]
        for c in range(6):
            P[r, c] += A[r, c] - ((w0 * U[j, 0, c] + w1 * U[j, 1, c]) + w2 * U[j, 2, c])
        p[par, r] += p[i, r] + ((U[j, 0, r] * k0 + U[j, 1, r] * k1) + U[j, 2, r] * k2)


@kernel
def aba_arrays(T, R, pos, anchor, S, s, V, vel, qd_pad, tau, f_ext, W, qdd):
    """`aba` on the Kin fields it reads: R (nb,3,3), pos (nb,3), anchor (nj,3), S (nj,6,3),
    s (nb,6), V (nb,6), vel (nb,3), qd_pad (nj,3)."""
    nb = T.nb
    IA, p, c_hat, acc = W.IA, W.p, W.c_hat, W.acc
    Wm, kk = W.Wm, W.k

    # root to leaves: c_hat, body inertias at the origin, bias forces
    for i in range(nb):
        w0, w1, w2 = V[i, 0], V[i, 1], V[i, 2]
        v0, v1, v2 = V[i, 3], V[i, 4], V[i, 5]
        if i == 0:
            # free root: c = [0; vel x omega]
            e0, e1, e2 = vel[0, 0], vel[0, 1], vel[0, 2]
            c_hat[0, 0] = 0.0
            c_hat[0, 1] = 0.0
            c_hat[0, 2] = 0.0
            c_hat[0, 3] = e1 * w2 - e2 * w1
            c_hat[0, 4] = e2 * w0 - e0 * w2
            c_hat[0, 5] = e0 * w1 - e1 * w0
        else:
            j = i - 1
            par = T.parent[i]
            # c = (V_parent + s_pf) x_m s
            l0, l1, l2 = V[par, 0], V[par, 1], V[par, 2]
            l3, l4, l5 = V[par, 3], V[par, 4], V[par, 5]
            if T.parent_fixed[j]:
                qb = qd_pad[j, 0]
                l0 += S[j, 0, 0] * qb
                l1 += S[j, 1, 0] * qb
                l2 += S[j, 2, 0] * qb
                l3 += S[j, 3, 0] * qb
                l4 += S[j, 4, 0] * qb
                l5 += S[j, 5, 0] * qb
            m0, m1, m2, m3, m4, m5 = s[i, 0], s[i, 1], s[i, 2], s[i, 3], s[i, 4], s[i, 5]
            c_hat[i, 0] = c_hat[par, 0] + (l1 * m2 - l2 * m1)
            c_hat[i, 1] = c_hat[par, 1] + (l2 * m0 - l0 * m2)
            c_hat[i, 2] = c_hat[par, 2] + (l0 * m1 - l1 * m0)
            c_hat[i, 3] = c_hat[par, 3] + ((l1 * m5 - l2 * m4) + (l4 * m2 - l5 * m1))
            c_hat[i, 4] = c_hat[par, 4] + ((l2 * m3 - l0 * m5) + (l5 * m0 - l3 * m2))
            c_hat[i, 5] = c_hat[par, 5] + ((l0 * m4 - l1 * m3) + (l3 * m1 - l4 * m0))

        # Ic = R diag(I) R^T
        m = T.mass[i]
        I0, I1, I2 = T.inertia[i, 0], T.inertia[i, 1], T.inertia[i, 2]
        r00, r01, r02 = R[i, 0, 0], R[i, 0, 1], R[i, 0, 2]
        r10, r11, r12 = R[i, 1, 0], R[i, 1, 1], R[i, 1, 2]
        r20, r21, r22 = R[i, 2, 0], R[i, 2, 1], R[i, 2, 2]
        k00 = r00 * I0 * r00 + r01 * I1 * r01 + r02 * I2 * r02
        k11 = r10 * I0 * r10 + r11 * I1 * r11 + r12 * I2 * r12
        k22 = r20 * I0 * r20 + r21 * I1 * r21 + r22 * I2 * r22
        k01 = r00 * I0 * r10 + r01 * I1 * r11 + r02 * I2 * r12
        k02 = r00 * I0 * r20 + r01 * I1 * r21 + r02 * I2 * r22
        k12 = r10 * I0 * r20 + r11 * I1 * r21 + r12 * I2 * r22
        c0, c1, c2 = pos[i, 0], pos[i, 1], pos[i, 2]
        # I = [[Ic + m (|c|^2 1 - c c^T), m [c]x], [-m [c]x, m 1]]
        A = IA[i]
        mc0, mc1, mc2 = m * c0, m * c1, m * c2
        A[0, 0] = k00 + (mc1 * c1 + mc2 * c2)
        A[1, 1] = k11 + (mc0 * c0 + mc2 * c2)
        A[2, 2] = k22 + (mc0 * c0 + mc1 * c1)
        A[0, 1] = A[1, 0] = k01 - mc0 * c1
        A[0, 2] = A[2, 0] = k02 - mc0 * c2
        A[1, 2] = A[2, 1] = k12 - mc1 * c2
        # m [c]x = [[0, -m c2, m c1], [m c2, 0, -m c0], [-m c1, m c0, 0]]
        A[0, 3] = A[3, 0] = 0.0
        A[1, 4] = A[4, 1] = 0.0
        A[2, 5] = A[5, 2] = 0.0
        A[0, 4] = A[4, 0] = -mc2
        A[0, 5] = A[5, 0] = mc1
        A[1, 3] = A[3, 1] = mc2
        A[1, 5] = A[5, 1] = -mc0
        A[2, 3] = A[3, 2] = -mc1
        A[2, 4] = A[4, 2] = mc0
        for a in range(3, 6):
            for b in range(3, 6):
                A[a, b] = 0.0
        A[3, 3] = m
        A[4, 4] = m
        A[5, 5] = m

        # h = I v: f = m (v + w x c), n = Ic w + c x f
        f0 = m * (v0 + (w1 * c2 - w2 * c1))
        f1 = m * (v1 + (w2 * c0 - w0 * c2))
        f2 = m * (v2 + (w0 * c1 - w1 * c0))
        n0 = (k00 * w0 + k01 * w1 + k02 * w2) + (c1 * f2 - c2 * f1)
        n1 = (k01 * w0 + k11 * w1 + k12 * w2) + (c2 * f0 - c0 * f2)
        n2 = (k02 * w0 + k12 * w1 + k22 * w2) + (c0 * f1 - c1 * f0)
        # g = I c_hat
        x0, x1, x2 = c_hat[i, 0], c_hat[i, 1], c_hat[i, 2]
        g3 = m * (c_hat[i, 3] + (x1 * c2 - x2 * c1))
        g4 = m * (c_hat[i, 4] + (x2 * c0 - x0 * c2))
        g5 = m * (c_hat[i, 5] + (x0 * c1 - x1 * c0))
        g0 = (k00 * x0 + k01 * x1 + k02 * x2) + (c1 * g5 - c2 * g4)
        g1 = (k01 * x0 + k11 * x1 + k12 * x2) + (c2 * g3 - c0 * g5)
        g2 = (k02 * x0 + k12 * x1 + k22 * x2) + (c0 * g4 - c1 * g3)
        # p = v x* h + g - f_ext, v x* [n; f] = [w x n + v x f; w x f]
        p[i, 0] = ((w1 * n2 - w2 * n1) + (v1 * f2 - v2 * f1)) + g0 - f_ext[i, 0]
        p[i, 1] = ((w2 * n0 - w0 * n2) + (v2 * f0 - v0 * f2)) + g1 - f_ext[i, 1]
        p[i, 2] = ((w0 * n1 - w1 * n0) + (v0 * f1 - v1 * f0)) + g2 - f_ext[i, 2]
        p[i, 3] = (w1 * f2 - w2 * f1) + g3 - f_ext[i, 3]
        p[i, 4] = (w2 * f0 - w0 * f2) + g4 - f_ext[i, 4]
        p[i, 5] = (w0 * f1 - w1 * f0) + g5 - f_ext[i, 5]

    # leaves to root: eliminate each joint into its parent
    for i in range(nb - 1, 0, -1):
        kind = T.kind[i - 1]
        if kind == SINGLE:
            _single(T, S, tau, W, i)
        elif kind == SHIFTED_BALL:
            _head_ball(T, S, anchor, tau, W, i)
            _tail(T, W, i)
        else:
            _head_padded(T, S, tau, W, i)
            _tail(T, W, i)

    # root: IA0 a0 = f0 - p0, f0 = [R0 tau_ang + c0 x tau_lin; tau_lin]
    LU, rhs = W.LU, W.r
    for r in range(6):
        for c in range(6):
            LU[r, c] = IA[0, r, c]
    t0, t1, t2 = tau[0], tau[1], tau[2]
    c0, c1, c2 = pos[0, 0], pos[0, 1], pos[0, 2]
    for r in range(3):
        rhs[r] = -p[0, r] + ((R[0, r, 0] * tau[3] + R[0, r, 1] * tau[4] + R[0, r, 2] * tau[5]))
    rhs[0] += c1 * t2 - c2 * t1
    rhs[1] += c2 * t0 - c0 * t2
    rhs[2] += c0 * t1 - c1 * t0
    rhs[3] = -p[0, 3] + t0
    rhs[4] = -p[0, 4] + t1
    rhs[5] = -p[0, 5] + t2
    solve6(LU, rhs)
    for r in range(6):
        acc[0, r] = rhs[r]
    # S0 qdd0 = a0 - a_base, a_base = [0; 0, g, 0]
    d0, d1, d2 = rhs[0], rhs[1], rhs[2]
    e0, e1, e2 = rhs[3], rhs[4] - T.gravity, rhs[5]
    for r in range(3):
        qdd[3 + r] = R[0, 0, r] * d0 + R[0, 1, r] * d1 + R[0, 2, r] * d2
    qdd[0] = e0 - (c1 * d2 - c2 * d1)
    qdd[1] = e1 - (c2 * d0 - c0 * d2)
    qdd[2] = e2 - (c0 * d1 - c1 * d0)

    # root to leaves: qdd = k - K a_parent, a = a_parent + S qdd (SHIFTED_BALL: qdd' =
    # k' - K' a_parent, qdd = Q^T qdd', a = a_parent + [qdd'; r x qdd'])
    for i in range(1, nb):
        j = i - 1
        par = T.parent[i]
        kind = T.kind[j]
        a0, a1, a2 = acc[par, 0], acc[par, 1], acc[par, 2]
        a3, a4, a5 = acc[par, 3], acc[par, 4], acc[par, 5]
        if kind == SINGLE:
            sl = T.slot[j]
            q0 = kk[j, 0] - (((Wm[j, 0, 0] * a0 + Wm[j, 0, 1] * a1) + (Wm[j, 0, 2] * a2 + Wm[j, 0, 3] * a3))
                             + (Wm[j, 0, 4] * a4 + Wm[j, 0, 5] * a5))
            qdd[T.dof[j, sl]] = q0
            if T.has_child[i]:
                for r in range(6):
                    acc[i, r] = acc[par, r] + S[j, r, sl] * q0
            continue
        q0 = kk[j, 0] - (((Wm[j, 0, 0] * a0 + Wm[j, 0, 1] * a1) + (Wm[j, 0, 2] * a2 + Wm[j, 0, 3] * a3))
                         + (Wm[j, 0, 4] * a4 + Wm[j, 0, 5] * a5))
        q1 = kk[j, 1] - (((Wm[j, 1, 0] * a0 + Wm[j, 1, 1] * a1) + (Wm[j, 1, 2] * a2 + Wm[j, 1, 3] * a3))
                         + (Wm[j, 1, 4] * a4 + Wm[j, 1, 5] * a5))
        q2 = kk[j, 2] - (((Wm[j, 2, 0] * a0 + Wm[j, 2, 1] * a1) + (Wm[j, 2, 2] * a2 + Wm[j, 2, 3] * a3))
                         + (Wm[j, 2, 4] * a4 + Wm[j, 2, 5] * a5))
        if kind == SHIFTED_BALL:
            for a in range(3):
                qdd[T.dof[j, a]] = S[j, 0, a] * q0 + S[j, 1, a] * q1 + S[j, 2, a] * q2
            if T.has_child[i]:
                r0, r1, r2 = anchor[j, 0], anchor[j, 1], anchor[j, 2]
                acc[i, 0] = a0 + q0
                acc[i, 1] = a1 + q1
                acc[i, 2] = a2 + q2
                acc[i, 3] = a3 + (r1 * q2 - r2 * q1)
                acc[i, 4] = a4 + (r2 * q0 - r0 * q2)
                acc[i, 5] = a5 + (r0 * q1 - r1 * q0)
            continue
        for a in range(3):
            dof = T.dof[j, a]
            if dof >= 0:
                qdd[dof] = q0 if a == 0 else (q1 if a == 1 else q2)
        if T.has_child[i]:
            for r in range(6):
                acc[i, r] = acc[par, r] + ((S[j, r, 0] * q0 + S[j, r, 1] * q1) + S[j, r, 2] * q2)


@kernel
def aba(T, K, tau, f_ext, W, qdd):
    """qdd (nv,) = simkit.dynamics.aba for one biped: tables T (aba_tables), its Kin K,
    generalized forces tau (nv,), external spatial forces at the origin f_ext (nb, 6),
    scratch W (make_aba_work)."""
    aba_arrays(T, K.R, K.pos, K.anchor, K.S, K.s, K.V, K.vel, K.qd_pad, tau, f_ext, W, qdd)


@kernel
def aba_batch(T, K, tau, f_ext, W, qdd):
    """`aba` for each biped b of a batch: K a Kin of B-leading arrays (kin_batch_from_numpy),
    tau (B, nv), f_ext (B, nb, 6), qdd (B, nv) out; one scratch W serves every biped."""
    for b in range(tau.shape[0]):
        aba_arrays(T, K.R[b], K.pos[b], K.anchor[b], K.S[b], K.s[b], K.V[b], K.vel[b], K.qd_pad[b],
                   tau[b], f_ext[b], W, qdd[b])


def kin_batch_from_numpy(kin, com=None, com_vel=None):
    """A Kin (simkit.kinematics_kernel) whose fields are the B-leading arrays of a NumPy Kinematics
    (copies, C-contiguous), for `aba_batch`; com, com_vel (B, 3) default to zeros."""
    B = kin.R.shape[0]
    c = lambda a: np.ascontiguousarray(a, dtype=float)
    com = np.zeros((B, 3)) if com is None else com
    com_vel = np.zeros((B, 3)) if com_vel is None else com_vel
    return Kin(R=c(kin.R), quat=c(kin.quat), pos=c(kin.pos), anchor=c(kin.anchor), S=c(kin.S),
               S_root=c(kin.S_root), s=c(kin.s), V=c(kin.V), vel=c(kin.vel), qd_pad=c(kin.qd_pad),
               joint_quat=c(kin.joint_quat), com=c(com), com_vel=c(com_vel))
