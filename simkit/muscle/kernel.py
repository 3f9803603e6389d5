"""The muscle stage of one biped (= simkit.muscle.stage.muscle_step), compiled.

Per step, from the controller's feedback torques tau~ (nj, 3; on each joint's child), report §5
steps 1–8, report §4–5: via-point paths (l_MTU, its rate, the unit-tension wrenches:
simkit.muscle.paths), crossing arms r = sigma (p_s - j_c) x e_s (report eq. 7), desired forces (report
§5.1 steps 1–2 with the set's biarticular rule, or the "static" distribution), a~ = clamp(F~ /
Fmax, 0, 1), the excitation u = a~(t - delay) from a per-biped ring buffer, the activation
(report eq. 10, or Thelen's asymmetric rates), the fibre from the tendon model (report §4.1.1; or
Millard et al. 2013's elastic and inextensible tendons, `simkit.muscle.elastic_kernel`), the Hill
force (report eq. 1–6) and the path wrenches summed into the bodies (report §5 step 8).

Records:
* `MuscleTables` (`muscle_tables(mm)`): the static MuscleModel as flat index arrays.
* `MuscleBatch` (`muscle_batch(params)`): per-biped Fmax, l_opt, l_slack, (B, nm) each.
* `MuscleBuffers` (`muscle_buffers(mt, B)`, `buffers_from_state`, `buffers_to_state`): the
  per-biped state, B-leading: history (B, H, nm) of desired activations written at head[b],
  activation (B, nm), started (B,). The NumPy MuscleState shares one head for the batch; one
  head per biped is the same since every row steps together.
* `MuscleWork` (`make_muscle_work(mt)`): scratch of one biped.
* `MuscleRecord` (`muscle_record(mm, params, B)`): the four, as the compiled step takes them.
* `ElasticRecord` (`simkit.muscle.elastic_kernel`): the Millard muscles' per-biped fibre
  widths and state, or None for a set of only the report's tendons.
* outputs: (N_OUTPUTS, nm), the rows in simkit.muscle.MuscleOutputs' field order (`OUTPUT_FIELDS`).

The stage's helpers are inlined into `muscle_step` (inline="always"): a call that passes the
tables would reference-count every array in them. NaNs propagate as in NumPy (max(x, 0.0) with
x first). The one deviation in formula: e = d (1/L) instead of d / L (<= 1 ulp).
"""
from __future__ import annotations

import dataclasses
import math
from collections import namedtuple

import numpy as np

from gaits.errors import MusclegaitError
from simkit.batch import take_rows
from simkit.compiled.cache import kernel
from simkit.kinematics_kernel import Kin
from simkit.muscle import curves
from simkit.muscle.elastic_kernel import elastic_record, is_millard, millard_columns, tendon_rows
from simkit.muscle.model import ELASTIC, INEXTENSIBLE, TENDON
from simkit.muscle.stage import (CLIP, MEAN, POSITIVE, STATIC_EPS, STATIC_PASSES, SWITCHING, MuscleOutputs,
                                 MuscleState)

# the rows of `out`: simkit.muscle.MuscleOutputs' fields, in its order
OUTPUT_FIELDS = tuple(f.name for f in dataclasses.fields(MuscleOutputs))
(O_DESIRED, O_EXCITATION, O_ACTIVATION, O_FORCE, O_LENGTH, O_VELOCITY, O_FIBRE_LENGTH,
 O_FIBRE_VELOCITY, O_FORCE_LENGTH, O_ACTIVE, O_PASSIVE, O_LNORM) = range(12)
N_OUTPUTS = len(OUTPUT_FIELDS)
N_REPORT_OUTPUTS = OUTPUT_FIELDS.index("tendon_strain")   # the rows after (tendon strain and
                                                          # force): sets with Millard muscles

# the curves' constants (curves.py), frozen into the kernels
_GAMMA, _K_PE, _EPS0 = curves.GAMMA, curves.K_PE, curves.EPS0
_A_F, _F_LEN, _V_MAX = curves.A_F, curves.F_LEN, curves.V_MAX
_FV_C = 2.0 + 2.0 / curves.A_F
_FV_OFF = curves.V_MAX * (curves.F_LEN - 1.0)
_EXPM1_KPE = float(np.expm1(curves.K_PE))

MuscleTables = namedtuple("MuscleTables", [
    "nm", "nS", "nx", "nd", "H",  # muscles, segments, crossings, muscle-driven DOFs, history
    "point_body",      # (nP,) body of each via point
    "point_pos",       # (nP, 3) via point in its body's CoM frame
    "seg_a",           # (nS,) first point of each segment
    "seg_b",           # (nS,) second point
    "seg_body_a",      # (nS,) body of the first point
    "seg_body_b",      # (nS,) body of the second point
    "seg_muscle",      # (nS,) muscle of each segment
    "seg_start",       # (nm + 1,) a muscle's segments are seg_start[m]:seg_start[m + 1]
    "cross_seg",       # (nx,) segment of each crossing
    "cross_joint",     # (nx,) joint crossed
    "cross_sign",      # (nx,) sigma
    "cross_start",     # (nm + 1,) a muscle's crossings are cross_start[m]:cross_start[m + 1]
    "cross_active",    # (nx,) bool: at a muscle-driven joint
    "cross_dof",       # (nx, 3) per slot the muscle-driven DOF (static rows) it drives, or -1
    "n_average",       # (nm,) float: active crossings per muscle
    "one_to_one",      # bool: muscles, segments and crossings coincide (MuscleModel.one_to_one)
    "delay_steps",     # (nm,) neural delay in steps
    "biarticular",     # BIARTICULAR code (MEAN, POSITIVE, CLIP)
    "static",          # bool: distribution "static"
    "dof_joint",       # (nd,) joint of each muscle-driven DOF
    "dof_slot",        # (nd,) its padded slot
    "tendons",         # (nm,) TENDON code of each muscle
    "activation_rate",  # float c_a (1/s)
    "thelen",          # bool: tau_act/tau_deact set (asymmetric activation)
    "tau_act",         # float (s), nan unless thelen
    "tau_deact",       # float (s), nan unless thelen
    "direct",          # bool: report §7.1, F = max(F~, 0) applied directly
])

MuscleBatch = namedtuple("MuscleBatch", ["fmax", "l_opt", "l_slack"])   # (B, nm) each

MuscleBuffers = namedtuple("MuscleBuffers", [
    "history",         # (B, H, nm) desired activations of the last H steps
    "head",            # (B,) int64: the row of history written last
    "activation",      # (B, nm)
    "started",         # (B,) bool: the buffer is filled
])

MuscleWork = namedtuple("MuscleWork", [
    "start",           # (nS, 3) each segment's first point, world
    "wrench",          # (nS, 6) unit-tension wrench on its first body [x x e; e]
    "seg_len",         # (nS,) segment lengths
    "seg_vel",         # (nS,) their rates
    "arm",             # (nx, 3) crossing moment arms
    "f_cross",         # (nx,) per-crossing desired force
    "f_desired",       # (nm,) F~
    "R",               # (nd, nm) static: moment arms about the muscle-driven DOFs
    "tau_d",           # (nd,) static: the controller's torques about them
    "A",               # (nd, nd) static: Ra Ra^T + eps I, then its LU factors
    "y",               # (nd,) static: the solution
    "piv",             # (nd,) int64 static: row interchanges
    "F",               # (nm,) static: forces of a pass
    "active",          # (nm,) bool static: the active set
])


# tables, batch, buffers, work, and the Millard muscles' ElasticRecord (None: the set has none)
MuscleRecord = namedtuple("MuscleRecord", ["T", "P", "S", "W", "E"])


def muscle_record(mt: MuscleTables, params, B: int) -> MuscleRecord:
    """The record of B bipeds with these per-biped values (a MuscleParams)."""
    millard = np.isin(mt.tendons, (ELASTIC, INEXTENSIBLE)).any()
    E = elastic_record(params, B) if millard else None
    return MuscleRecord(mt, muscle_batch(params), muscle_buffers(mt, B), make_muscle_work(mt), E)


def take_record(MU: MuscleRecord, rows) -> MuscleRecord:
    E = None if MU.E is None else take_rows(MU.E, rows)
    return MU._replace(P=take_rows(MU.P, rows), S=take_rows(MU.S, rows), E=E)


def _c(a, dtype):
    return np.ascontiguousarray(a, dtype=dtype)


def muscle_tables(mm) -> MuscleTables:
    """The MuscleTables of a simkit.muscle.MuscleModel (built once per model)."""
    unknown = sorted(set(np.asarray(mm.tendons).tolist()) - set(TENDON.values()))
    if unknown:
        raise MusclegaitError(f"unknown tendon code {unknown[0]!r} (known: {dict(TENDON)})")
    nm, nS, nx, nd = mm.nm, len(mm.seg_a), len(mm.cross_seg), len(mm.dof_joint)
    index = {(int(c), int(s)): d for d, (c, s) in enumerate(zip(mm.dof_joint, mm.dof_slot))}
    cross_dof = np.full((nx, 3), -1, np.int64)
    for x in range(nx):
        for s in range(3):
            if mm.cross_active[x] and (int(mm.cross_joint[x]), s) in index:
                cross_dof[x, s] = index[(int(mm.cross_joint[x]), s)]
    thelen = mm.tau_act is not None
    return MuscleTables(
        nm=int(nm), nS=int(nS), nx=int(nx), nd=int(nd), H=int(mm.history),
        point_body=_c(mm.point_body, np.int64), point_pos=_c(mm.point_pos, np.float64),
        seg_a=_c(mm.seg_a, np.int64), seg_b=_c(mm.seg_b, np.int64),
        seg_body_a=_c(mm.point_body[mm.seg_a], np.int64),
        seg_body_b=_c(mm.point_body[mm.seg_b], np.int64),
        seg_muscle=_c(mm.seg_muscle, np.int64),
        seg_start=_c(np.append(mm.seg_start, nS), np.int64),
        cross_seg=_c(mm.cross_seg, np.int64), cross_joint=_c(mm.cross_joint, np.int64),
        cross_sign=_c(mm.cross_sign, np.float64),
        cross_start=_c(np.append(mm.cross_start, nx), np.int64),
        cross_active=_c(mm.cross_active, np.bool_), cross_dof=cross_dof,
        n_average=_c(mm.n_average, np.float64), one_to_one=bool(mm.one_to_one),
        delay_steps=_c(mm.delay_steps, np.int64), biarticular=int(mm.biarticular),
        static=bool(mm.static), dof_joint=_c(mm.dof_joint, np.int64),
        dof_slot=_c(mm.dof_slot, np.int64), tendons=_c(mm.tendons, np.int64),
        activation_rate=float(mm.activation_rate), thelen=bool(thelen),
        tau_act=float(mm.tau_act) if thelen else math.nan,
        tau_deact=float(mm.tau_deact) if thelen else math.nan, direct=bool(mm.direct))


def muscle_batch(params) -> MuscleBatch:
    """MuscleBatch of a simkit.muscle.MuscleParams (copies, C-contiguous)."""
    return MuscleBatch(_c(params.fmax, np.float64).copy(), _c(params.l_opt, np.float64).copy(),
                       _c(params.l_slack, np.float64).copy())


def muscle_buffers(mt: MuscleTables, B: int) -> MuscleBuffers:
    """The initial state of B bipeds (= MuscleState.initial): empty, not started."""
    return MuscleBuffers(np.zeros((B, mt.H, mt.nm)), np.zeros(B, np.int64), np.zeros((B, mt.nm)),
                         np.zeros(B, np.bool_))


def buffers_from_state(state) -> MuscleBuffers:
    """A simkit.muscle.MuscleState (history (H, nm, B), one head) as MuscleBuffers (copies)."""
    B = state.activation.shape[0]
    return MuscleBuffers(np.ascontiguousarray(state.history.transpose(2, 0, 1), dtype=np.float64),
                         np.full(B, state.head, np.int64), _c(state.activation, np.float64).copy(),
                         np.full(B, bool(state.started), np.bool_))


def buffers_to_state(buf: MuscleBuffers):
    """MuscleBuffers as a simkit.muscle.MuscleState; every biped must share head and started."""
    if len(set(buf.head.tolist())) > 1 or len(set(buf.started.tolist())) > 1:
        raise ValueError("the bipeds' heads or started flags differ: no shared MuscleState")
    return MuscleState(np.ascontiguousarray(buf.history.transpose(1, 2, 0)), int(buf.head[0]),
                       buf.activation.copy(), bool(buf.started[0]))


def make_muscle_work(mt: MuscleTables) -> MuscleWork:
    """Scratch of one biped (made once per engine)."""
    nS, nx, nm, nd = mt.nS, mt.nx, mt.nm, mt.nd
    return MuscleWork(start=np.zeros((nS, 3)), wrench=np.zeros((nS, 6)), seg_len=np.zeros(nS),
                      seg_vel=np.zeros(nS), arm=np.zeros((nx, 3)), f_cross=np.zeros(nx),
                      f_desired=np.zeros(nm), R=np.zeros((nd, nm)), tau_d=np.zeros(nd),
                      A=np.zeros((nd, nd)), y=np.zeros(nd), piv=np.zeros(nd, np.int64),
                      F=np.zeros(nm), active=np.zeros(nm, np.bool_))


# ------------------------------------------------------------------ paths and arms

@kernel(inline="always")
def muscle_paths(mt, K, out, W):
    """Via-point paths of one biped (= simkit.muscle.paths.muscle_paths).
    K: Kin (R, pos, V read); writes W.start (nS, 3) first points x = p + R r, W.wrench (nS, 6)
    [x x e; e], W.seg_len / W.seg_vel (nS,), and out[O_LENGTH] (l_MTU, the segments' lengths
    summed) and out[O_VELOCITY] (its rate, sum of w . (V_second - V_first)) (nm,)."""
    R, pos, V = K.R, K.pos, K.V
    pp = mt.point_pos
    for s in range(mt.nS):
        ba, bb = mt.seg_body_a[s], mt.seg_body_b[s]
        ia, ib = mt.seg_a[s], mt.seg_b[s]
        ra0, ra1, ra2 = pp[ia, 0], pp[ia, 1], pp[ia, 2]
        rb0, rb1, rb2 = pp[ib, 0], pp[ib, 1], pp[ib, 2]
        x0 = R[ba, 0, 0] * ra0 + R[ba, 0, 1] * ra1 + R[ba, 0, 2] * ra2 + pos[ba, 0]
        x1 = R[ba, 1, 0] * ra0 + R[ba, 1, 1] * ra1 + R[ba, 1, 2] * ra2 + pos[ba, 1]
        x2 = R[ba, 2, 0] * ra0 + R[ba, 2, 1] * ra1 + R[ba, 2, 2] * ra2 + pos[ba, 2]
        if ba == bb:                                   # one body: d = R (r_b - r_a)
            q0, q1, q2 = rb0 - ra0, rb1 - ra1, rb2 - ra2
            d0 = R[ba, 0, 0] * q0 + R[ba, 0, 1] * q1 + R[ba, 0, 2] * q2
            d1 = R[ba, 1, 0] * q0 + R[ba, 1, 1] * q1 + R[ba, 1, 2] * q2
            d2 = R[ba, 2, 0] * q0 + R[ba, 2, 1] * q1 + R[ba, 2, 2] * q2
        else:
            d0 = R[bb, 0, 0] * rb0 + R[bb, 0, 1] * rb1 + R[bb, 0, 2] * rb2 + pos[bb, 0] - x0
            d1 = R[bb, 1, 0] * rb0 + R[bb, 1, 1] * rb1 + R[bb, 1, 2] * rb2 + pos[bb, 1] - x1
            d2 = R[bb, 2, 0] * rb0 + R[bb, 2, 1] * rb1 + R[bb, 2, 2] * rb2 + pos[bb, 2] - x2
        L = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        inv = 1.0 / L                                  # (NumPy: d / L; <= 1 ulp apart)
        e0, e1, e2 = d0 * inv, d1 * inv, d2 * inv
        m0 = x1 * e2 - x2 * e1
        m1 = x2 * e0 - x0 * e2
        m2 = x0 * e1 - x1 * e0
        W.start[s, 0], W.start[s, 1], W.start[s, 2] = x0, x1, x2
        w = W.wrench
        w[s, 0], w[s, 1], w[s, 2], w[s, 3], w[s, 4], w[s, 5] = m0, m1, m2, e0, e1, e2
        W.seg_len[s] = L
        if ba == bb:
            W.seg_vel[s] = 0.0
        else:
            W.seg_vel[s] = (m0 * (V[bb, 0] - V[ba, 0]) + m1 * (V[bb, 1] - V[ba, 1])
                            + m2 * (V[bb, 2] - V[ba, 2]) + e0 * (V[bb, 3] - V[ba, 3])
                            + e1 * (V[bb, 4] - V[ba, 4]) + e2 * (V[bb, 5] - V[ba, 5]))
    for m in range(mt.nm):                             # sequential sums (np.add.reduceat)
        i0, i1 = mt.seg_start[m], mt.seg_start[m + 1]
        length, velocity = W.seg_len[i0], W.seg_vel[i0]
        for s in range(i0 + 1, i1):
            length += W.seg_len[s]
            velocity += W.seg_vel[s]
        out[O_LENGTH, m] = length
        out[O_VELOCITY, m] = velocity


@kernel(inline="always")
def crossing_arms(mt, K, W):
    """W.arm (nx, 3): r = sigma (p_s - j_c) x e_s at every crossing (report eq. 7; =
    simkit.muscle.paths.crossing_arms), from W.start and W.wrench (`muscle_paths`) and K.anchor."""
    for x in range(mt.nx):
        s, c, sg = mt.cross_seg[x], mt.cross_joint[x], mt.cross_sign[x]
        p0 = W.start[s, 0] - K.anchor[c, 0]
        p1 = W.start[s, 1] - K.anchor[c, 1]
        p2 = W.start[s, 2] - K.anchor[c, 2]
        e0, e1, e2 = W.wrench[s, 3], W.wrench[s, 4], W.wrench[s, 5]
        W.arm[x, 0] = (p1 * e2 - p2 * e1) * sg
        W.arm[x, 1] = (p2 * e0 - p0 * e2) * sg
        W.arm[x, 2] = (p0 * e1 - p1 * e0) * sg


# ------------------------------------------------------------------ desired forces

@kernel(inline="always")
def desired_force(mt, K, torque, W):
    """W.f_desired (nm,) F~ and W.arm (nx, 3) (`crossing_arms`) from the paths in W
    (`muscle_paths`), K.anchor and the torques (nj, 3) (= simkit.muscle.stage.
    desired_force). Report §5.1 steps 1–2: F~_k = (r_k . tau~_k)/|r_k|^2 per crossing, combined
    over a muscle's crossings of muscle-driven joints by the biarticular rule (signed mean; mean of
    the positive terms; negatives as zero); one-to-one sets skip the combination (as NumPy: the
    "positive" rule then keeps a negative F~). Distribution "static": `static_forces`."""
    if mt.static:
        crossing_arms(mt, K, W)
        static_forces(mt, K, torque, W)
        return
    for x in range(mt.nx):                             # crossing_arms, fused
        s, c, sg = mt.cross_seg[x], mt.cross_joint[x], mt.cross_sign[x]
        p0 = W.start[s, 0] - K.anchor[c, 0]
        p1 = W.start[s, 1] - K.anchor[c, 1]
        p2 = W.start[s, 2] - K.anchor[c, 2]
        e0, e1, e2 = W.wrench[s, 3], W.wrench[s, 4], W.wrench[s, 5]
        r0 = (p1 * e2 - p2 * e1) * sg
        r1 = (p2 * e0 - p0 * e2) * sg
        r2 = (p0 * e1 - p1 * e0) * sg
        W.arm[x, 0], W.arm[x, 1], W.arm[x, 2] = r0, r1, r2
        num = r0 * torque[c, 0] + r1 * torque[c, 1] + r2 * torque[c, 2]
        W.f_cross[x] = num / max(r0 * r0 + r1 * r1 + r2 * r2, 1e-12)
    f, F = W.f_cross, W.f_desired
    if mt.one_to_one:
        for m in range(mt.nm):
            F[m] = max(f[m], 0.0) if mt.biarticular == CLIP else f[m]
        return
    for m in range(mt.nm):
        i0, i1 = mt.cross_start[m], mt.cross_start[m + 1]
        total, count = 0.0, 0.0                        # sequential sums (np.add.reduceat)
        for x in range(i0, i1):
            if mt.cross_active[x]:
                if mt.biarticular == MEAN:
                    total += f[x]
                elif mt.biarticular == CLIP:
                    total += max(f[x], 0.0)
                elif f[x] > 0.0:
                    total += f[x]
                    count += 1.0
        if mt.biarticular == POSITIVE:
            F[m] = total / max(count, 1.0)
        else:
            F[m] = total / mt.n_average[m]


@kernel(inline="always")
def lu_solve(A, piv, y, n):
    """Solve A y = b in place (y holds b on entry, the solution on exit), A (n, n) overwritten by
    its LU factors with partial pivoting (LAPACK dgetf2's order: the first largest |pivot|, the
    column scaled by the pivot's reciprocal, rank-1 updates; then dgetrs' substitutions)."""
    for k in range(n):
        p, big = k, abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                p, big = i, abs(A[i, k])
        piv[k] = p
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        if A[k, k] != 0.0:
            inv = 1.0 / A[k, k]
            for i in range(k + 1, n):
                A[i, k] *= inv
        for i in range(k + 1, n):
            lik = A[i, k]
            for j in range(k + 1, n):
                A[i, j] -= lik * A[k, j]
    for k in range(n):                                 # P b
        p = piv[k]
        if p != k:
            y[k], y[p] = y[p], y[k]
    for i in range(n):                                 # L (unit) forward
        acc = y[i]
        for j in range(i):
            acc -= A[i, j] * y[j]
        y[i] = acc
    for i in range(n - 1, -1, -1):                     # U backward
        acc = y[i]
        for j in range(i + 1, n):
            acc -= A[i, j] * y[j]
        y[i] = acc / A[i, i]


@kernel(inline="always")
def static_forces(mt, K, torque, W):
    """W.f_desired (nm,) by static optimization (= simkit.muscle.stage.static_forces): F >= 0
    minimizing sum F^2 with R F = tau_d, R (nd, nm) the arms about the muscle-driven DOFs (r .
    the DOF's axis, K.S[c, :3, slot]) and tau_d the torques about them, by least squares
    (Ra Ra^T + STATIC_EPS I) y = tau_d, F = Ra^T y on an active set: muscles asked to push are
    dropped, up to STATIC_PASSES passes. The NumPy batch stops when no biped's set changed; here a
    biped stops when its own set did not change, which is the same: a further pass on an unchanged
    set repeats this pass's F."""
    nd, nm = mt.nd, mt.nm
    S, R = K.S, W.R
    for d in range(nd):
        for m in range(nm):
            R[d, m] = 0.0
    for m in range(nm):
        for x in range(mt.cross_start[m], mt.cross_start[m + 1]):
            c = mt.cross_joint[x]
            for s in range(3):
                d = mt.cross_dof[x, s]
                if d >= 0:
                    R[d, m] += S[c, 0, s] * W.arm[x, 0] + S[c, 1, s] * W.arm[x, 1] + S[c, 2, s] * W.arm[x, 2]
    for d in range(nd):
        c, s = mt.dof_joint[d], mt.dof_slot[d]
        W.tau_d[d] = S[c, 0, s] * torque[c, 0] + S[c, 1, s] * torque[c, 1] + S[c, 2, s] * torque[c, 2]
    active, F, A, y = W.active, W.F, W.A, W.y
    for m in range(nm):
        active[m] = True
    for _ in range(STATIC_PASSES):
        for i in range(nd):
            for j in range(i + 1):
                acc = 0.0
                for m in range(nm):
                    if active[m]:
                        acc += R[i, m] * R[j, m]
                A[i, j] = acc
                A[j, i] = acc
            A[i, i] += STATIC_EPS
            y[i] = W.tau_d[i]
        lu_solve(A, W.piv, y, nd)
        changed = False
        for m in range(nm):
            if active[m]:
                acc = 0.0
                for d in range(nd):
                    acc += R[d, m] * y[d]
                F[m] = acc
                if not acc > 0.0:
                    changed = True
            else:
                F[m] = 0.0
        if not changed:
            break
        for m in range(nm):
            active[m] = active[m] and F[m] > 0.0
    for m in range(nm):                                # dropped muscles: F = 0 (or F <= 0)
        W.f_desired[m] = max(F[m], 0.0)


# ------------------------------------------------------------------ the step

@kernel
def force_velocity(v):
    """f_v(v~) (report eq. 5; = simkit.muscle.curves.force_velocity, its operation order). NumPy
    evaluates the product of both branches, the inactive one exactly 1: here only the active one
    (the same bits)."""
    if v < 0.0:
        return max(v + _V_MAX, 0.0) / (_V_MAX - v / _A_F)
    if v > 0.0:
        return ((_F_LEN * v) * _FV_C + _FV_OFF) / (v * _FV_C + _FV_OFF)
    if v == 0.0:
        return 1.0
    return v                                           # NaN in, NaN out (as NumPy)


@kernel(inline="always")
def _contract(mt, mb, b, ms, E, dt, out, delayed):
    """Steps 5-7 of biped b: u (delayed: a~(t - delay) from the buffer; else out's a~ row),
    activation, fibre state, force -> out: Millard muscles from the activation at the step's
    start (`elastic_kernel.millard_columns`, before the update), the report's from the updated one."""
    H = mt.H
    hist, act = ms.history, ms.activation
    fmax, l_opt, l_slack = mb.fmax, mb.l_opt, mb.l_slack
    head = ms.head[b]
    gain = min(mt.activation_rate * dt, 1.0)
    tendons, delay_steps = mt.tendons, mt.delay_steps
    millard_columns(E, tendons, b, act, fmax, l_opt, l_slack, dt, out)   # from a at the step's start
    for m in range(mt.nm):
        if delayed:
            row = head - delay_steps[m]            # report §5.1 step 4: u = a~(t - delay)
            if row < 0:
                row += H
            u = hist[b, row, m]
        else:
            u = out[O_DESIRED, m]
        a_now = act[b, m]
        if mt.thelen:                          # Thelen's rates
            sa = 0.5 + 1.5 * a_now
            rate = 1.0 / (mt.tau_act * sa) if u > a_now else sa / mt.tau_deact
            a = a_now + min(rate * dt, 1.0) * (u - a_now)
        else:
            a = a_now + gain * (u - a_now)     # report eq. 10
        act[b, m] = a
        out[O_EXCITATION, m] = u
        out[O_ACTIVATION, m] = a
        lo, ls, fm = l_opt[b, m], l_slack[b, m], fmax[b, m]
        code = tendons[m]
        if is_millard(code):
            continue
        length, velocity = out[O_LENGTH, m], out[O_VELOCITY, m]
        l_ce, v_ce = length - ls, velocity     # report §4.1.1: stiff tendon
        if code == SWITCHING and length - lo >= ls:
            l_ce, v_ce = lo, 0.0               # compliant: the fibre stays at l_opt
        ln = l_ce / lo                         # report eq. 1-6 (pennation 0)
        dl = ln - 1.0
        g = (dl * dl) / -_GAMMA
        f_al = 1.0 if g == 0.0 else math.exp(g)
        active = fm * a * f_al * force_velocity(v_ce / lo)
        p = (max(dl, 0.0) * _K_PE) / _EPS0
        passive = 0.0 if p == 0.0 else math.expm1(p) / _EXPM1_KPE * fm
        out[O_FORCE, m] = max(active + passive, 0.0)
        out[O_FIBRE_LENGTH, m] = l_ce
        out[O_FIBRE_VELOCITY, m] = v_ce
        out[O_FORCE_LENGTH, m] = f_al
        out[O_ACTIVE, m] = active
        out[O_PASSIVE, m] = passive
        out[O_LNORM, m] = ln
    tendon_rows(E, tendons, b, l_slack, out)


@kernel
def muscle_step(mt, mb, b, ms, E, K, torque, dt, f_muscle, out, W, excited, u_in):
    """One step of biped b's muscles (= simkit.muscle.stage.muscle_step; report §5 steps 1–8).

    mt MuscleTables; mb MuscleBatch (B, nm) and the row b; ms MuscleBuffers (B-leading: row b read
    and updated); E the ElasticRecord of the Millard muscles (or None); K Kin of biped b; torque (nj, 3) the controller's torques (world, on the
    child); dt the step. Writes f_muscle (nb, 6) the spatial forces at the world origin (+T w on a
    segment's first body, -T w on its second), out (N_OUTPUTS, nm) the MuscleOutputs quantities in
    OUTPUT_FIELDS order; W MuscleWork scratch. direct (report §7.1): F = max(F~, 0), zero outputs
    but force/length/velocity, the state untouched. excited: u_in (nm,) are the controller's own
    excitations, used as given (clipped to [0, 1]) in place of steps 2-4; the first step starts
    a = u."""
    nm = mt.nm
    muscle_paths(mt, K, out, W)
    if not excited:
        desired_force(mt, K, torque, W)
    if excited:
        act = ms.activation
        for m in range(nm):
            out[O_DESIRED, m] = min(max(u_in[m], 0.0), 1.0)
        if not ms.started[b]:
            for m in range(nm):
                act[b, m] = out[O_DESIRED, m]
            ms.started[b] = True
        _contract(mt, mb, b, ms, E, dt, out, False)
    elif mt.direct:
        for m in range(nm):
            for k in range(N_OUTPUTS):
                if k != O_LENGTH and k != O_VELOCITY:
                    out[k, m] = 0.0
            out[O_FORCE, m] = max(W.f_desired[m], 0.0)
    else:
        H = mt.H                                   # (2-D indexing, no row views: a view is
        hist, act = ms.history, ms.activation      # a reference count)
        fmax = mb.fmax
        for m in range(nm):                        # report §5.1 step 3: a~ = clamp(F~/Fmax, 0, 1)
            out[O_DESIRED, m] = min(max(W.f_desired[m] / fmax[b, m], 0.0), 1.0)
        if not ms.started[b]:                      # start: buffer full of a~, a = a~
            for h in range(H):
                for m in range(nm):
                    hist[b, h, m] = out[O_DESIRED, m]
            for m in range(nm):
                act[b, m] = out[O_DESIRED, m]
            ms.started[b] = True
        head = ms.head[b] + 1                      # (no integer modulo: idiv is slow)
        if head >= H:
            head = 0
        ms.head[b] = head
        for m in range(nm):
            hist[b, head, m] = out[O_DESIRED, m]
        _contract(mt, mb, b, ms, E, dt, out, True)
    for i in range(f_muscle.shape[0]):             # report §5 step 8 (= paths.path_wrenches)
        for k in range(6):
            f_muscle[i, k] = 0.0
    for s in range(mt.nS):
        ba, bb = mt.seg_body_a[s], mt.seg_body_b[s]
        if ba == bb:
            continue
        T = out[O_FORCE, mt.seg_muscle[s]]
        for k in range(6):
            v = W.wrench[s, k] * T
            f_muscle[ba, k] += v
            f_muscle[bb, k] -= v


@kernel
def muscle_step_batch(mt, mb, ms, E, KB, torque, dt, f_muscle, out, W):
    """muscle_step for every biped b of a batch: KB a Kin of (B, ...) arrays, torque (B, nj, 3),
    f_muscle (B, nb, 6), out (B, N_OUTPUTS, nm); one W reused biped after biped (for tests)."""
    for b in range(torque.shape[0]):
        K = Kin(KB.R[b], KB.quat[b], KB.pos[b], KB.anchor[b], KB.S[b], KB.S_root[b], KB.s[b],
                KB.V[b], KB.vel[b], KB.qd_pad[b], KB.joint_quat[b], KB.com[b], KB.com_vel[b])
        muscle_step(mt, mb, b, ms, E, K, torque[b], dt, f_muscle[b], out[b], W, False, out[b, 0])
