"""SimBiCon's controller for one biped, compiled (= simkit.control: compute_torques,
advance_control, init_control; SimBiCon notes §4.1–4.7, §8.5, §8.6).

`control_tables(spec)` turns a ControlSpec into a ControlTables (the static structure, shared
by a batch), `control_params(spec, params)` a ControlParams into a ControlBatch (per-biped
values, leading B), `make_control_work(CT)` the scratch of one biped. Then per biped b and step:

    compute_torques(CT, CB, b, state, phase, stance, strength, K, foot_force, torque, targets,
                    want_targets, W)                      # before the physics step
    state, phase, stance, time, swapped = advance_control(CT, CB, b, state, phase, stance, time,
                                                          foot_force, dt)   # after it

The FSM state of a biped is four scalars (state, phase, stance, time) and its persistent
strengths (nj,): `advance_control` returns the new scalars as a tuple (no array written),
`compute_torques` updates `strength` in place. Same formulas, in the same order, as the NumPy
controller (see simkit.control's docstring and torques.py); the spline values are bit for bit
the NumPy ones (the same segment table, `SplineTable.segments`), the sums run in NumPy's order,
and the rest agrees to rounding: the target quaternion is the ordered product of the component
rotations, not the monomial sum of `_trajectories` (the bipV2 gaits come out bit for bit, the
bigBird ones within ~1e-13 N m).

`advance_control` and `state_stance` are inlined into their callers (Numba IR,
inline="always"): a call that passes the whole ControlTables and ControlBatch otherwise costs
~0.25 µs of reference counting, 50 times the FSM's own work. `compute_torques` is an ordinary
call (the same overhead, ~15 % of its time; compiling it inline into a step kernel would save
that at the price of the caller's compile time).

Value columns (`W.val`, W = ControlSpec.n_values, as NumPy's per-step `val`): the S splines in
table order, the constants 0 (column S) and 1 (S + 1), the F feedback-adjusted components
(S + 2 + f), the nj persisted strengths (E + j, E = W - nj). Only the current state's spline
columns are evaluated. Rows: 0..nj-1 the joints, nj the root (pelvis world orientation).
Frames of targets: 0..nb-1 the bodies, nb the heading q_h, nb + 1 the root frame
(rot(desiredHeading, y) with heading control, else q_h). Code of a (state, stance): 2 state +
stance.

As a controller family of the compiled step (`simkit.compiled.stages`), SimBiCon's record is a
`SimbiconRecord` (tables, per-biped values, per-biped state, scratch), made by `COMPILED.record`,
and its kernels `start`, `forward`, `advance`, `phase`, `turn` at the end of this file.
"""
from __future__ import annotations

import math
from collections import namedtuple
from types import SimpleNamespace

import numpy as np

from simkit.batch import take_rows
from simkit.compiled.cache import kernel
from simkit.compiled.stages import register_controller
from simkit.control.params import ControlState
from simkit.kinematics_kernel import Kin
from simkit.control.spec import (FADE_H_MAX, FADE_H_MIN, GRAVITY, LEFT, MIN_PHASE_FOOT_DOWN,
                                 MIN_SWING_FOOT_FORCE, ZERO_TOL)

_STANCE_REVERSE, _STANCE_SAME = 2, 3
_FADE_SPAN = FADE_H_MAX - FADE_H_MIN
_INF = math.inf

ControlTables = namedtuple("ControlTables", [
    # scalars
    "nj", "nb", "R", "root_body",
    "n_states",        # FSM states
    "S", "Sm", "Km",   # splines, those with several knots (table columns 0..Sm-1), their knots
    "W", "E", "F",     # value columns, first persisted-strength column, feedback terms
    "t_max", "c_max",  # most trajectories of a state, most components of a trajectory
    "start_state", "starting_stance",   # ControlSpec's (starting_stance -1: keep the state's)
    # bodies and joints
    "hips",            # (2,) joint index of [lHip, rHip]
    "hip_child",       # (2,) thigh body of [lHip, rHip]
    "feet",            # (2,) body of [lFoot, rFoot]
    "root_children",   # (nrc,) joints whose parent is the root
    "row_child",       # (R,) body driven by each row
    "row_parent",      # (R,) parent body of each row (the root row: 0, masked by row_parent_w)
    # per FSM state
    "next_state",      # (n_states,) resolved
    "foot_down",       # (n_states,) bool: transitionOn footDown (else timeUp)
    "stance_rule",     # (n_states,) STANCE_CODES (0 left, 1 right, 2 reverse, 3 same)
    "n_traj",          # (n_states,) T: trajectories of the state
    "comp_col",        # (n_states, t_max, c_max) value column of each component's angle (the
                       # feedback-adjusted one where it has feedback), -1: no component
    "comp_axis",       # (n_states, t_max, c_max, 3) unit axis of each component
    "n_cols",          # (n_states,) spline columns of the state
    "cols",            # (n_states, max n_cols) those table columns (padding -1)
    "fb_start",        # (n_states + 1,) the state's feedback terms fb_start[s]..fb_start[s+1]-1
    "fb_src",          # (F,) value column of each feedback term's component (its spline)
    "fb_axis",         # (F, 3) unit feedbackProjectionAxis
    "fb_off",          # (n_states, 4) value columns of the state's d0x, d0z, v0x, v0z
    "spline_sign",     # (2, S + 2) per stance ±1 on every spline value (ControlSpec's)
    # per code = 2 state + stance
    "row_traj",        # (2 n_states, R) the state's trajectory driving each row, -1: none
    "row_frame",       # (2 n_states, R) frame of the row's target (see the module docstring)
    "row_parent_w",    # (2 n_states, R) 1.0: ω relative to the parent, 0.0: to the world
    "row_strength",    # (2 n_states, R + 1) value column of each row's strength, then the root
                       # trajectory's (ControlSpec.row_strength)
])

ControlBatch = namedtuple("ControlBatch", [
    "kp2",             # (B, R) 2 kp
    "kd",              # (B, R)
    "scale",           # (B, R, 3) per axis, child frame
    "lim",             # (B, R, 3) scale · maxTorque
    "tc",              # (B, Sm, Km) knot phases of the multi-knot splines, t_0 the next float up
    "seg",             # (B, Sm, Km + 1, 6) per knot count the cubic (a, b, m1, p1, t1, t2 - t1)
    "const",           # (B, S - Sm) values of the one-knot splines
    "fb_cd", "fb_cv", "fb_d_min", "fb_d_max", "fb_v_min", "fb_v_max",   # (B, F)
    "duration",        # (B, n_states) T
    "stance_hip_damping",           # (B,) <= 0: off
    "stance_hip_max_velocity",      # (B,)
    "root_predictive_torque_scale",  # (B,)
    "desired_heading",  # (B,) rad about +y, writable (turns change it during a run)
    "heading_control",  # (B,) bool
])

ControlWork = namedtuple("ControlWork", [
    "val",             # (W,) value columns
    "tq",              # (t_max, 4) the state's trajectory targets
    "frames",          # (2, 4) heading q_h, root frame
    "tau_root",        # (3,) world torque of the root row
])


# copies, so every array is C-contiguous and writable: Numba types read-only arrays (the
# ControlParams' tabulated ones are) apart, which would compile the kernels once more
def _i64(a) -> np.ndarray:
    return np.array(a, dtype=np.int64, order="C")


def _f64(a) -> np.ndarray:
    return np.array(a, dtype=np.float64, order="C")


def control_tables(spec) -> ControlTables:
    """The ControlTables of a ControlSpec (`simkit.control.structure.compile_spec`)."""
    nj, nb, R = spec.nj, spec.nb, spec.R
    table = spec.splines
    S, Sm, Km = table.S, table.Sm, table.Km
    ns = spec.n_states
    W = spec.n_values
    F = len(spec.fb_labels)
    t_max = max([st.n_traj for st in spec.states] + [1])
    c_max = max([st.theta_cols.shape[0] for st in spec.states] + [1])
    comp_col = np.full((ns, t_max, c_max), -1, dtype=np.int64)
    comp_axis = np.zeros((ns, t_max, c_max, 3))
    comp_axis[..., 0] = 1.0
    fb_start = np.zeros(ns + 1, dtype=np.int64)
    fb_src = np.zeros(F, dtype=np.int64)
    fb_axis = np.zeros((F, 3))
    fb_off = np.zeros((ns, 4), dtype=np.int64)
    first = 0
    row_traj = np.empty((2 * ns, R), dtype=np.int64)
    for si, st in enumerate(spec.states):
        C = st.theta_cols.shape[0]
        for t in range(st.n_traj):
            for c in range(C):
                col = int(st.theta_cols[c, t])
                if col == S:                      # padding: the constant 0
                    continue
                comp_col[si, t, c] = col
                # mono[m] with only component c's bit (b_0 the highest) is (0, a_c)
                comp_axis[si, t, c] = st.mono[1 << (C - 1 - c), 1:, t, 0]
        f = st.fb_slice
        fb_start[si], fb_start[si + 1] = f.start, f.stop
        fb_src[f] = st.fb_cols
        fb_axis[f] = st.fb_axis[:, 0, 0, :].T
        fb_off[si] = (st.fb_off[0, 0], st.fb_off[2, 0], st.fb_off[0, 1], st.fb_off[2, 1])
        for stance in (0, 1):
            local = spec.row_traj[2 * si + stance] - first
            row_traj[2 * si + stance] = np.where(local == st.n_traj, -1, local)
        first += st.n_traj + 1
    state_of = np.array([int(lab.split("/", 1)[0][len("state"):]) for lab in spec.spline_labels],
                        dtype=np.int64)
    n_cols = np.array([int(np.sum(state_of == si)) for si in range(ns)], dtype=np.int64)
    cols = np.full((ns, max(int(n_cols.max()) if ns else 0, 1)), -1, dtype=np.int64)
    for si in range(ns):
        c = np.flatnonzero(state_of == si)
        cols[si, :len(c)] = c
    codes = np.array([spec.code_of(np.array([si]), np.array([stance]))[0]
                      for si in range(ns) for stance in (0, 1)])
    assert np.array_equal(codes, np.arange(2 * ns))
    return ControlTables(
        nj=int(nj), nb=int(nb), R=int(R), root_body=int(spec.root_body), n_states=int(ns),
        S=int(S), Sm=int(Sm), Km=int(Km), W=int(W), E=int(W - nj), F=int(F),
        t_max=int(t_max), c_max=int(c_max), start_state=int(spec.start_state),
        starting_stance=int(spec.starting_stance),
        hips=_i64(spec.hips), hip_child=_i64(spec.hip_child), feet=_i64(spec.feet),
        root_children=_i64(spec.root_children), row_child=_i64(spec.row_child),
        row_parent=_i64(np.append(spec.joint_parent, 0)),
        next_state=_i64(spec.next_state), foot_down=np.array(spec.foot_down, dtype=bool, order="C"),
        stance_rule=_i64(spec.stance_rule), n_traj=_i64([st.n_traj for st in spec.states]),
        comp_col=comp_col, comp_axis=comp_axis, n_cols=n_cols, cols=cols,
        fb_start=fb_start, fb_src=fb_src, fb_axis=fb_axis, fb_off=fb_off,
        spline_sign=_f64(spec.spline_sign), row_traj=row_traj,
        row_frame=_i64(spec.row_frame // 4), row_parent_w=_f64(spec.row_parent_w),
        row_strength=_i64(spec.row_strength))


def control_params(spec, params) -> ControlBatch:
    """The ControlBatch of a ControlParams (leading B; copies, so changing `desired_heading`
    here leaves `params` alone)."""
    B = params.B
    table = spec.splines
    segs = table.segments(params.knot_t, params.knot_v)
    kp = _f64(params.kp)
    scale = _f64(params.scale)
    return ControlBatch(
        kp2=_f64(2.0 * kp), kd=_f64(params.kd), scale=scale,
        lim=_f64(scale * params.max_torque[:, :, None]),
        tc=_f64(segs.tc), seg=_f64(segs.seg.reshape(B, table.Sm, table.Km + 1, 6)),
        const=_f64(segs.const[:, :table.S - table.Sm]),
        fb_cd=_f64(params.fb_cd), fb_cv=_f64(params.fb_cv), fb_d_min=_f64(params.fb_d_min),
        fb_d_max=_f64(params.fb_d_max), fb_v_min=_f64(params.fb_v_min),
        fb_v_max=_f64(params.fb_v_max), duration=_f64(params.duration),
        stance_hip_damping=_f64(params.stance_hip_damping),
        stance_hip_max_velocity=_f64(params.stance_hip_max_velocity),
        root_predictive_torque_scale=_f64(params.root_predictive_torque_scale),
        desired_heading=np.array(params.desired_heading, dtype=np.float64),
        heading_control=np.array(params.heading_control, dtype=bool))


def make_control_work(CT: ControlTables) -> ControlWork:
    """The scratch of one biped's compute_torques."""
    return ControlWork(val=np.zeros(CT.W), tq=np.zeros((CT.t_max, 4)), frames=np.zeros((2, 4)),
                       tau_root=np.zeros(3))


# ---------------------------------------------------------------- helpers

@kernel
def _clamp(x, lo, hi):
    """np.minimum(np.maximum(x, lo), hi) (NaN x stays NaN)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


@kernel
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Hamilton product a ⊗ b, summed as simkit.control.rotations.qmul: (t0 + t2) + (t1 + t3)."""
    return ((a0 * b0 - a2 * b2) + (-(a1 * b1) - a3 * b3),
            (a0 * b1 + a2 * b3) + (a1 * b0 - a3 * b2),
            (a0 * b2 + a2 * b0) + (-(a1 * b3) + a3 * b1),
            (a0 * b3 - a2 * b1) + (a1 * b2 + a3 * b0))


@kernel(inline="always")
def state_stance(rule, old):
    """SimBiConState::getStateStance: the stance of a state of stance rule `rule` entered
    from stance `old` (= simkit.control.fsm._state_stance)."""
    if rule == _STANCE_REVERSE:
        return 1 - old
    if rule == _STANCE_SAME:
        return old
    return rule


# ---------------------------------------------------------------- the controller

@kernel
def compute_torques(CT, CB, b, fsm_state, phase, stance, strength, K, foot_force, torque,
                    targets, want_targets, W):
    """SimBiCon torques of biped b (= simkit.control.compute_torques; SimBiCon notes §4.2–4.7).

    fsm_state (int), phase (float), stance (int 0 left, 1 right): its FSM state; strength
    (nj,) its persistent joint strengths, updated in place (SimBiCon notes §8.6: a joint with a
    trajectory in the current state takes that trajectory's strength, the others keep
    theirs); K (Kin) its kinematics (reads quat, R, pos, V[:, :3], com, com_vel); foot_force
    (2, 3) ground force on [left, right] foot + toes of the previous step. Writes torque
    (nj, 3): world-frame torque on each joint's child body (its parent gets −torque); when
    want_targets, targets (nj, 4): each joint's target orientation relative to its current
    parent (for recording; else untouched). W: make_control_work(CT)."""
    nj = CT.nj
    nb = CT.nb
    S = CT.S
    Sm = CT.Sm
    Km = CT.Km
    st = fsm_state
    code = 2 * fsm_state + stance
    val = W.val
    quat = K.quat
    Rb = K.R
    V = K.V
    root = CT.root_body

    # 1. character frame (SimBiCon notes §4.2): heading q_h = swing–twist of the pelvis about +y
    qw = quat[root, 0]
    qy = quat[root, 2]
    n = math.sqrt(qw * qw + qy * qy)
    if n > 1e-12:
        hw = qw / n
        hy = qy / n
    else:                                     # upside down (w = y = 0): the identity
        hw = 1.0
        hy = 0.0
    fr = W.frames
    fr[0, 0] = hw
    fr[0, 1] = 0.0
    fr[0, 2] = hy
    fr[0, 3] = 0.0
    if CB.heading_control[b]:                 # heading control: rot(desiredHeading, y)
        half = 0.5 * CB.desired_heading[b]
        fr[1, 0] = math.cos(half)
        fr[1, 1] = 0.0
        fr[1, 2] = math.sin(half)
        fr[1, 3] = 0.0
    else:
        for i in range(4):
            fr[1, i] = fr[0, i]
    # d = x_com - x_stanceFoot, v = v_com in the character frame (q_h* applied)
    c = hw * hw - hy * hy
    s = 2.0 * hw * hy
    foot = CT.feet[stance]
    wx = K.com[0] - K.pos[foot, 0]
    dy = K.com[1] - K.pos[foot, 1]
    wz = K.com[2] - K.pos[foot, 2]
    dx = c * wx - s * wz
    dz = s * wx + c * wz
    ux = K.com_vel[0]
    vy = K.com_vel[1]
    uz = K.com_vel[2]
    vx = c * ux - s * uz
    vz = s * ux + c * uz

    # 2. the state's splines at min(φ, 1) (SimBiCon notes §4.3), signed per stance
    phi = 1.0 if phase > 1.0 else phase
    for i in range(CT.n_cols[st]):
        col = CT.cols[st, i]
        if col < Sm:
            cnt = 0
            for k in range(Km):
                if CB.tc[b, col, k] <= phi:
                    cnt += 1
            u = (phi - CB.seg[b, col, cnt, 4]) / CB.seg[b, col, cnt, 5]
            v = ((CB.seg[b, col, cnt, 0] * u + CB.seg[b, col, cnt, 1]) * u
                 + CB.seg[b, col, cnt, 2]) * u + CB.seg[b, col, cnt, 3]
        else:
            v = CB.const[b, col - Sm]
        val[col] = v * CT.spline_sign[stance, col]
    val[S] = 0.0
    val[S + 1] = 1.0
    E = CT.E
    for j in range(nj):
        val[E + j] = strength[j]

    # 3. balance feedback: θ += cd·clamp((d − d0)·a) + cv·clamp((v − v0)·a) (SimBiCon notes §4.2)
    d0x = val[CT.fb_off[st, 0]]
    d0z = val[CT.fb_off[st, 1]]
    v0x = val[CT.fb_off[st, 2]]
    v0z = val[CT.fb_off[st, 3]]
    for f in range(CT.fb_start[st], CT.fb_start[st + 1]):
        ax = CT.fb_axis[f, 0]
        ay = CT.fb_axis[f, 1]
        az = CT.fb_axis[f, 2]
        pd = ((dx - d0x) * ax + dy * ay) + (dz - d0z) * az
        pv = ((vx - v0x) * ax + vy * ay) + (vz - v0z) * az
        gd = _clamp(pd, CB.fb_d_min[b, f], CB.fb_d_max[b, f]) * CB.fb_cd[b, f]
        gv = _clamp(pv, CB.fb_v_min[b, f], CB.fb_v_max[b, f]) * CB.fb_cv[b, f]
        val[S + 2 + f] = val[CT.fb_src[f]] + (gd + gv)

    # 4. every trajectory's target: q = q_C ⋯ q_1, q_c = rot(θ_c, a_c)
    tq = W.tq
    for t in range(CT.n_traj[st]):
        q0 = 1.0
        q1 = 0.0
        q2 = 0.0
        q3 = 0.0
        for ci in range(CT.c_max):
            col = CT.comp_col[st, t, ci]
            if col < 0:
                continue
            h = 0.5 * val[col]
            ch = math.cos(h)
            sh = math.sin(h)
            q0, q1, q2, q3 = _qmul(ch, sh * CT.comp_axis[st, t, ci, 0], sh * CT.comp_axis[st, t, ci, 1],
                                   sh * CT.comp_axis[st, t, ci, 2], q0, q1, q2, q3)
        tq[t, 0] = q0
        tq[t, 1] = q1
        tq[t, 2] = q2
        tq[t, 3] = q3

    # 5. PD on quaternions for the nj joints and the root row (SimBiCon notes §4.4), in the child
    # frame: τ = (2 kp asin|v|/|v| v sgn(w) − kd ω_rel) · strength · scale, clamped
    for r in range(CT.R):
        child = CT.row_child[r]
        tr = CT.row_traj[code, r]
        if tr >= 0:
            t0 = tq[tr, 0]
            t1 = tq[tr, 1]
            t2 = tq[tr, 2]
            t3 = tq[tr, 3]
        else:
            t0 = 1.0
            t1 = 0.0
            t2 = 0.0
            t3 = 0.0
        fi = CT.row_frame[code, r]
        if fi < nb:
            f0 = quat[fi, 0]
            f1 = quat[fi, 1]
            f2 = quat[fi, 2]
            f3 = quat[fi, 3]
        else:
            f0 = fr[fi - nb, 0]
            f1 = fr[fi - nb, 1]
            f2 = fr[fi - nb, 2]
            f3 = fr[fi - nb, 3]
        # desired world orientation of the child, and the error q_child* ⊗ q_desired
        d0, d1, d2, d3 = _qmul(f0, f1, f2, f3, t0, t1, t2, t3)
        e0, e1, e2, e3 = _qmul(quat[child, 0], -quat[child, 1], -quat[child, 2], -quat[child, 3],
                               d0, d1, d2, d3)
        pw = CT.row_parent_w[code, r]
        par = CT.row_parent[r]
        w0 = V[child, 0] - V[par, 0] * pw
        w1 = V[child, 1] - V[par, 1] * pw
        w2 = V[child, 2] - V[par, 2] * pw
        r0 = (Rb[child, 0, 0] * w0 + Rb[child, 1, 0] * w1) + Rb[child, 2, 0] * w2
        r1 = (Rb[child, 0, 1] * w0 + Rb[child, 1, 1] * w1) + Rb[child, 2, 1] * w2
        r2 = (Rb[child, 0, 2] * w0 + Rb[child, 1, 2] * w1) + Rb[child, 2, 2] * w2
        sin_t = math.sqrt((e1 * e1 + e2 * e2) + e3 * e3)
        if sin_t > 1.0:
            sin_t = 1.0
        fac = math.asin(sin_t) / (sin_t if sin_t >= ZERO_TOL else _INF)   # IS_ZERO: no P term
        kp2 = CB.kp2[b, r]
        fac *= -kp2 if e0 < 0 else kp2
        kd = CB.kd[b, r]
        sr = val[CT.row_strength[code, r]]
        a0 = _clamp((e1 * fac - kd * r0) * (sr * CB.scale[b, r, 0]), -CB.lim[b, r, 0], CB.lim[b, r, 0])
        a1 = _clamp((e2 * fac - kd * r1) * (sr * CB.scale[b, r, 1]), -CB.lim[b, r, 1], CB.lim[b, r, 1])
        a2 = _clamp((e3 * fac - kd * r2) * (sr * CB.scale[b, r, 2]), -CB.lim[b, r, 2], CB.lim[b, r, 2])
        o0 = (Rb[child, 0, 0] * a0 + Rb[child, 0, 1] * a1) + Rb[child, 0, 2] * a2   # world
        o1 = (Rb[child, 1, 0] * a0 + Rb[child, 1, 1] * a1) + Rb[child, 1, 2] * a2
        o2 = (Rb[child, 2, 0] * a0 + Rb[child, 2, 1] * a1) + Rb[child, 2, 2] * a2
        if r < nj:
            torque[r, 0] = o0
            torque[r, 1] = o1
            torque[r, 2] = o2
            if want_targets:                  # relative to the current parent
                if pw == 0.0:
                    p = CT.row_parent[r]
                    g0, g1, g2, g3 = _qmul(quat[p, 0], -quat[p, 1], -quat[p, 2], -quat[p, 3],
                                           d0, d1, d2, d3)
                    targets[r, 0] = g0
                    targets[r, 1] = g1
                    targets[r, 2] = g2
                    targets[r, 3] = g3
                else:
                    targets[r, 0] = t0
                    targets[r, 1] = t1
                    targets[r, 2] = t2
                    targets[r, 3] = t3
        else:
            W.tau_root[0] = o0
            W.tau_root[1] = o1
            W.tau_root[2] = o2
    # strengths (SimBiCon notes §8.6): the trajectory's, else the persisted one; the root trajectory's
    for j in range(nj):
        strength[j] = val[CT.row_strength[code, j]]
    s_root = val[CT.row_strength[code, CT.R]]

    # 6. root make-up torque M = −τ_root − Σ τ_(children of the root) through the hips
    # (SimBiCon notes §4.7): −M = m
    rc = CT.root_children
    tr_ = W.tau_root
    if rc.shape[0] == 3:                      # NumPy's order of the sum
        m0 = (tr_[0] + torque[rc[1], 0]) + (torque[rc[0], 0] + torque[rc[2], 0])
        m1 = (tr_[1] + torque[rc[1], 1]) + (torque[rc[0], 1] + torque[rc[2], 1])
        m2 = (tr_[2] + torque[rc[1], 2]) + (torque[rc[0], 2] + torque[rc[2], 2])
    else:
        m0 = tr_[0]
        m1 = tr_[1]
        m2 = tr_[2]
        for i in range(rc.shape[0]):
            m0 += torque[rc[i], 0]
            m1 += torque[rc[i], 1]
            m2 += torque[rc[i], 2]
    rpts = CB.root_predictive_torque_scale[b]
    if rpts != 0.0:                           # rootPredictiveTorque: q_h (0, 0, s g d_x)
        pz = rpts * GRAVITY * dx
        m0 += (hw * (2.0 * hy)) * pz
        m2 += (1.0 - hy * (2.0 * hy)) * pz
    fy0 = foot_force[0, 1]
    fy1 = foot_force[1, 1]
    total = fy0 + fy1
    has = abs(total) >= ZERO_TOL              # else no contact: no make-up torque
    ratio = (fy0 if stance == LEFT else fy1) / (total if has else 1.0)
    if has and ratio >= 0.0:
        s_root = _clamp(s_root, 0.0, 1.0)
    else:
        s_root = 0.0
    damping = CB.stance_hip_damping[b]
    wyd = 0.0
    if damping > 0.0:                         # stance-hip yaw damping, |ω| <= maxVelocity
        mv = CB.stance_hip_max_velocity[b]
        wyd = _clamp(V[root, 1] - V[CT.hip_child[stance], 1], -mv, mv)
        wyd = damping * wyd * abs(wyd)
    for hh in range(2):
        j = CT.hips[hh]
        share = (ratio if hh == stance else 1.0 - ratio) * s_root
        h0 = torque[j, 0] - m0 * share
        h1 = torque[j, 1] - m1 * share
        h2 = torque[j, 2] - m2 * share
        if hh == stance:
            h1 += wyd
        # clamped in the thigh frame
        th = CT.hip_child[hh]
        p0 = _clamp((Rb[th, 0, 0] * h0 + Rb[th, 1, 0] * h1) + Rb[th, 2, 0] * h2, -CB.lim[b, j, 0], CB.lim[b, j, 0])
        p1 = _clamp((Rb[th, 0, 1] * h0 + Rb[th, 1, 1] * h1) + Rb[th, 2, 1] * h2, -CB.lim[b, j, 1], CB.lim[b, j, 1])
        p2 = _clamp((Rb[th, 0, 2] * h0 + Rb[th, 1, 2] * h1) + Rb[th, 2, 2] * h2, -CB.lim[b, j, 2], CB.lim[b, j, 2])
        torque[j, 0] = (Rb[th, 0, 0] * p0 + Rb[th, 0, 1] * p1) + Rb[th, 0, 2] * p2
        torque[j, 1] = (Rb[th, 1, 0] * p0 + Rb[th, 1, 1] * p1) + Rb[th, 1, 2] * p2
        torque[j, 2] = (Rb[th, 2, 0] * p0 + Rb[th, 2, 1] * p1) + Rb[th, 2, 2] * p2
    # the height fade on the pelvis CoM height
    hf = (_clamp(K.pos[root, 1], FADE_H_MIN, FADE_H_MAX) - FADE_H_MIN) / _FADE_SPAN
    for j in range(nj):
        torque[j, 0] *= hf
        torque[j, 1] *= hf
        torque[j, 2] *= hf


@kernel(inline="always")
def advance_control(CT, CB, b, fsm_state, phase, stance, time, foot_force, dt):
    """After a physics step of biped b (= simkit.control.advance_control; SimBiCon notes §4.1, §8.5):
    φ += dt/T (T = 0: an infinite rate, a transition at once), then the transition test:
    footDown: (φ > 0.5 and |F_swing·y| > 20 N) or φ >= 1; timeUp: φ >= 1. On a transition
    FSM ← nextState, stance from the new state's stateStance, φ = 0, time = 0.
    foot_force (2, 3) the new ground force on [left, right] foot + toes.
    Returns (state, phase, stance, time, swapped): swapped = the stance changed (one step)."""
    phase = phase + dt / CB.duration[b, fsm_state]
    time = time + dt
    at_end = phase >= 1.0
    if CT.foot_down[fsm_state]:
        f_swing = foot_force[1, 1] if stance == LEFT else foot_force[0, 1]
        trans = (phase > MIN_PHASE_FOOT_DOWN and abs(f_swing) > MIN_SWING_FOOT_FORCE) or at_end
    else:
        trans = at_end
    if not trans:
        return fsm_state, phase, stance, time, False
    new_state = CT.next_state[fsm_state]
    new_stance = state_stance(CT.stance_rule[new_state], stance)
    return new_state, 0.0, new_stance, 0.0, new_stance != stance


@kernel
def init_control(CT, strength):
    """The start state (= simkit.control.init_control; SimBiCon notes §8.5): stance left, then
    startAtState (FSM ← start state, its stateStance applied to the stance, φ = 0), then
    startingStance if given; strength (nj,) set to 1. Returns (state, phase, stance, time)."""
    state = CT.start_state
    stance = state_stance(CT.stance_rule[state], LEFT)
    if CT.starting_stance >= 0:
        stance = CT.starting_stance
    for j in range(strength.shape[0]):
        strength[j] = 1.0
    return state, 0.0, stance, 0.0


# ---------------------------------------------------------------- batch wrappers (tests)

@kernel
def compute_torques_batch(CT, CB, state, phase, stance, strength, KB, foot_force, torque,
                          targets, want_targets, W):
    """compute_torques for every biped of a batch: state, phase, stance (B,), strength (B, nj)
    in/out, KB a Kin whose arrays have a leading B, foot_force (B, 2, 3); writes torque
    (B, nj, 3) and (when want_targets) targets (B, nj, 4). W: one make_control_work(CT)."""
    for b in range(state.shape[0]):
        K = Kin(KB.R[b], KB.quat[b], KB.pos[b], KB.anchor[b], KB.S[b], KB.S_root[b], KB.s[b],
                KB.V[b], KB.vel[b], KB.qd_pad[b], KB.joint_quat[b], KB.com[b], KB.com_vel[b])
        compute_torques(CT, CB, b, state[b], phase[b], stance[b], strength[b], K, foot_force[b],
                        torque[b], targets[b], want_targets, W)


@kernel
def advance_control_batch(CT, CB, state, phase, stance, time, foot_force, dt, swapped):
    """advance_control for every biped of a batch, in place: state, phase, stance, time (B,),
    foot_force (B, 2, 3); writes swapped (B,) bool."""
    for b in range(state.shape[0]):
        state[b], phase[b], stance[b], time[b], swapped[b] = advance_control(
            CT, CB, b, state[b], phase[b], stance[b], time[b], foot_force[b], dt)


# ---------------------------------------------------------------- the family's compiled record

SimbiconRecord = namedtuple("SimbiconRecord", [
    "T",               # ControlTables
    "P",               # ControlBatch (B rows)
    "S",               # SimbiconState (B rows)
    "W",               # ControlWork (one biped's scratch)
])

SimbiconState = namedtuple("SimbiconState", [
    "fsm_state", "stance",           # (B,) int64
    "phase", "time",                 # (B,) FSM phase and seconds in the state
    "strength",                      # (B, nj) persistent joint strengths
])


class SimbiconCompiled:
    """The Python side of SimBiCon on the compiled engine: its record, rows and state."""
    gives_torque = True

    def record(self, model, spec, values, B: int) -> SimbiconRecord:
        T = control_tables(spec)
        state = SimbiconState(np.zeros(B, np.int64), np.zeros(B, np.int64), np.zeros(B), np.zeros(B),
                              np.ones((B, model.nj)))
        return SimbiconRecord(T, control_params(spec, values), state, make_control_work(T))

    def take(self, C: SimbiconRecord, rows) -> SimbiconRecord:
        return C._replace(P=take_rows(C.P, rows), S=take_rows(C.S, rows))

    def state(self, C: SimbiconRecord, t: float) -> ControlState:
        S = C.S
        return ControlState(S.fsm_state.copy(), S.phase.copy(), S.stance.copy(), S.time.copy(),
                            S.strength.copy())

    def desired_heading(self, C: SimbiconRecord):
        return C.P.desired_heading


COMPILED = SimbiconCompiled()


@kernel(inline="always")
def start(C, b):
    cs = C.S
    cs.fsm_state[b], cs.phase[b], cs.stance[b], cs.time[b] = init_control(C.T, cs.strength[b])


@kernel(inline="always")
def forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u):
    cs = C.S
    compute_torques(C.T, C.P, b, cs.fsm_state[b], cs.phase[b], cs.stance[b], cs.strength[b], K, foot_force,
                    torque, target, want_targets, C.W)
    return False


@kernel(inline="always")
def advance(C, b, foot_force, dt):
    cs = C.S
    cs.fsm_state[b], cs.phase[b], cs.stance[b], cs.time[b], swapped = advance_control(
        C.T, C.P, b, cs.fsm_state[b], cs.phase[b], cs.stance[b], cs.time[b], foot_force, dt)
    return swapped


@kernel(inline="always")
def phase(C, b):
    return C.S.phase[b], C.S.stance[b]


@kernel(inline="always")
def turn(C, b, heading):
    C.P.desired_heading[b] = heading


register_controller(SimbiconRecord, SimpleNamespace(start=start, forward=forward, advance=advance,
                                                    phase=phase, turn=turn))
