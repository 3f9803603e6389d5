"""The small physics stages of one biped, compiled: ground contact, pushes, soft joint limits
and damping, the passive-mode joints' springs, the controller torques' projection on the DOFs,
and the semi-implicit Euler step. Each equals its NumPy reference (named in its docstring) to
rounding; each writes its outputs into arrays it is handed (`push_forces` adds) and allocates
nothing. Tables: the `*_tables(model)` builders, made once per model. Batched wrappers
(`*_batch`, a loop over the leading axis) are for tests and benchmarks."""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from simkit import actuation
from simkit.compiled.cache import kernel
from simkit.compiled.kin import kin_row

_f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)

# ---------------------------------------------------------------------------------------------
# Ground contact (simkit.contact)

ContactTables = namedtuple("ContactTables", [
    "sphere_body",     # (ns,) int64 body of each contact sphere
    "sphere_pos",      # (ns, 3) its centre in the body frame
    "sphere_radius",   # (ns,)
    "sphere_foot",     # (ns,) int64 0 left, 1 right, -1 not a foot
    "hertz",           # (ns,) (4/3) k sqrt(r k), k = E^(2/3) / 2: f_hertz = hertz depth^1.5
    "diss15",          # float 1.5 * dissipation
    "mu_static",       # float the model's friction (the default ground)
    "mu_dynamic",      # float
    "mu_viscous",      # float
    "v_transition",    # float
    "max_friction_damping",   # float
])


def contact_tables(model) -> ContactTables:
    """The compiled model of `contact_forces` (model.sphere_*, model.contact)."""
    p = model.contact
    k = 0.5 * p["stiffness"] ** (2.0 / 3.0)
    r = _f(model.sphere_radius)
    return ContactTables(
        sphere_body=_i(model.sphere_body), sphere_pos=_f(model.sphere_pos), sphere_radius=r,
        sphere_foot=_i(model.sphere_foot), hertz=_f((4.0 / 3.0) * k * np.sqrt(r * k)),
        diss15=float(1.5 * p["dissipation"]), mu_static=float(p["mu_static"]),
        mu_dynamic=float(p["mu_dynamic"]), mu_viscous=float(p["mu_viscous"]),
        v_transition=float(p["v_transition"]), max_friction_damping=float(p["max_friction_damping"]))


@kernel
def _law(T, n, depth, v0, v1, v2, mu_s, mu_d):
    """(F0, F1, F2): force of the plane y = 0 on sphere n, `depth` deep, moving at v (local
    frame). = simkit.contact._law."""
    fh = T.hertz[n] * depth ** 1.5
    fn = fh * (1.0 + T.diss15 * (-v1))
    if fn < 0.0:                                 # max(., 0), nan kept
        fn = 0.0
    vs = math.sqrt(((v0 * v0 + 0.0) + v2 * v2) + 1e-12)
    vtr = mu_s * fn / T.max_friction_damping
    if vtr < T.v_transition:
        vtr = T.v_transition
    vr = vs / vtr
    m = 1.0 if vr > 1.0 else vr
    mu = m * (mu_d + 2.0 * (mu_s - mu_d) / (1.0 + vr * vr)) + T.mu_viscous * vs
    g = -(fn * mu / vs)
    return g * v0, fn, g * v2


@kernel
def contact_forces(T, K, has_ground, g_rot, g_origin, mu_s, mu_d, f_ext, foot_force, foot_cop):
    """Ground forces on one biped's contact spheres. K: its Kin; has_ground False: the plane
    y = 0 with the model's friction (g_rot, g_origin, mu_s, mu_d unused); True: the plane of
    the ground frame g_rot (3, 3) (columns: world x, normal, z), g_origin (3,), friction mu_s,
    mu_d (floats). Writes f_ext (nb, 6) spatial forces at the world origin [moment, force],
    foot_force (2, 3) total force on [left, right] foot + toes, foot_cop (2, 3) centres of
    pressure (world). = simkit.contact.contact_forces (Ground | None). Spheres not touching
    (depth exactly 0) are skipped: they add exact zeros there (on a diverged state with finite
    positions but non-finite velocities NumPy gets nan on every body instead: its one-hot
    matmul spreads a sphere's nan)."""
    nb = f_ext.shape[0]
    for i in range(nb):
        for c in range(6):
            f_ext[i, c] = 0.0
    for k in range(2):
        for c in range(3):
            foot_force[k, c] = 0.0
            foot_cop[k, c] = 0.0
    fy0 = 0.0
    fy1 = 0.0
    if has_ground:
        n0, n1, n2 = g_rot[0, 1], g_rot[1, 1], g_rot[2, 1]
        h0 = (g_origin[0] * n0 + g_origin[1] * n1) + g_origin[2] * n2
    else:
        n0 = n1 = n2 = h0 = 0.0
        mu_s, mu_d = T.mu_static, T.mu_dynamic
    R, pos, V = K.R, K.pos, K.V
    for n in range(T.sphere_body.shape[0]):
        b = T.sphere_body[n]
        r = T.sphere_radius[n]
        l0, l1, l2 = T.sphere_pos[n, 0], T.sphere_pos[n, 1], T.sphere_pos[n, 2]
        x0 = pos[b, 0] + (R[b, 0, 0] * l0 + R[b, 0, 1] * l1 + R[b, 0, 2] * l2)
        x1 = pos[b, 1] + (R[b, 1, 0] * l0 + R[b, 1, 1] * l1 + R[b, 1, 2] * l2)
        x2 = pos[b, 2] + (R[b, 2, 0] * l0 + R[b, 2, 1] * l1 + R[b, 2, 2] * l2)
        if has_ground:
            depth = r - (((x0 * n0 + x1 * n1) + x2 * n2) - h0)
        else:
            depth = r - x1
        if depth < 0.0:                          # max(., 0), nan kept
            depth = 0.0
        if depth == 0.0:
            continue
        w0, w1, w2 = V[b, 0], V[b, 1], V[b, 2]
        if has_ground:
            e = r - 0.5 * depth
            x0, x1, x2 = x0 - e * n0, x1 - e * n1, x2 - e * n2
        else:
            x1 = x1 - (r - 0.5 * depth)
        u0 = V[b, 3] + (w1 * x2 - w2 * x1)
        u1 = V[b, 4] + (w2 * x0 - w0 * x2)
        u2 = V[b, 5] + (w0 * x1 - w1 * x0)
        if has_ground:                           # into the ground frame: R^T u
            a0 = g_rot[0, 0] * u0 + g_rot[1, 0] * u1 + g_rot[2, 0] * u2
            a1 = g_rot[0, 1] * u0 + g_rot[1, 1] * u1 + g_rot[2, 1] * u2
            a2 = g_rot[0, 2] * u0 + g_rot[1, 2] * u1 + g_rot[2, 2] * u2
            L0, L1, L2 = _law(T, n, depth, a0, a1, a2, mu_s, mu_d)
            F0 = g_rot[0, 0] * L0 + g_rot[0, 1] * L1 + g_rot[0, 2] * L2
            F1 = g_rot[1, 0] * L0 + g_rot[1, 1] * L1 + g_rot[1, 2] * L2
            F2 = g_rot[2, 0] * L0 + g_rot[2, 1] * L1 + g_rot[2, 2] * L2
            fn = L1
        else:
            F0, F1, F2 = _law(T, n, depth, u0, u1, u2, mu_s, mu_d)
            fn = F1
        f_ext[b, 0] += x1 * F2 - x2 * F1
        f_ext[b, 1] += x2 * F0 - x0 * F2
        f_ext[b, 2] += x0 * F1 - x1 * F0
        f_ext[b, 3] += F0
        f_ext[b, 4] += F1
        f_ext[b, 5] += F2
        ft = T.sphere_foot[n]
        if ft >= 0:
            foot_force[ft, 0] += F0
            foot_force[ft, 1] += F1
            foot_force[ft, 2] += F2
            foot_cop[ft, 0] += fn * x0
            foot_cop[ft, 1] += fn * x1
            foot_cop[ft, 2] += fn * x2
            if ft == 0:
                fy0 += fn
            else:
                fy1 += fn
    for k in range(2):
        fy = fy0 if k == 0 else fy1
        d = fy if fy > 1e-9 else 1.0
        c0, c1, c2 = foot_cop[k, 0] / d, foot_cop[k, 1] / d, foot_cop[k, 2] / d
        if has_ground:                           # onto the plane
            h = ((c0 * n0 + c1 * n1) + c2 * n2) - h0
            foot_cop[k, 0], foot_cop[k, 1], foot_cop[k, 2] = c0 - h * n0, c1 - h * n1, c2 - h * n2
        else:
            foot_cop[k, 0], foot_cop[k, 1], foot_cop[k, 2] = c0, 0.0, c2


@kernel
def contact_forces_batch(T, KB, has_ground, g_rot, g_origin, mu_s, mu_d, f_ext, foot_force, foot_cop):
    """contact_forces of every biped: KB a batched Kin; g_rot (B, 3, 3), g_origin (B, 3),
    mu_s, mu_d (B,) (unused without ground); f_ext (B, nb, 6), foot_force, foot_cop (B, 2, 3)."""
    for b in range(f_ext.shape[0]):
        contact_forces(T, kin_row(KB, b), has_ground, g_rot[b], g_origin[b], mu_s[b], mu_d[b],
                       f_ext[b], foot_force[b], foot_cop[b])


# ---------------------------------------------------------------------------------------------
# Pushes (simkit.forces.stage)

@kernel
def init_push_state(start, phase, push_start, cycle):
    """The trigger state of one biped before its first push stage: push_start (P,) = start
    where phase (P,) is nan (time pushes), else inf (phase pushes not yet triggered);
    cycle (2,) = [nan, 0.0] (no previous gait-cycle phase: data.cycle_phase is None)."""
    for p in range(start.shape[0]):
        push_start[p] = start[p] if np.isnan(phase[p]) else np.inf
    cycle[0] = np.nan
    cycle[1] = 0.0


@kernel
def push_forces(body, force, start, duration, phase, push_start, cycle, has_control,
                ctrl_phase, stance, t, K, f):
    """One biped's pushes at time t (the step's time before integration). body (P,) int64 the
    slots' bodies (Pushes.body); force (P, 3), start, duration, phase (P,) this biped's rows of
    Pushes; trigger state (in/out, see init_push_state): push_start (P,) when each push starts
    (inf: a phase push not yet triggered), cycle (2,) [previous push stage's gait-cycle phase,
    1.0 if it holds one else 0.0]; has_control: the biped has a controller (else nothing
    triggers and the state is kept), ctrl_phase (float) and stance (int) its FSM phase and
    stance. ADDS the active pushes' spatial forces [pos x F, F] into f (nb, 6) and returns
    whether any push is active.
    = simkit.forces.stage: _triggered (cycle_phase) then push_forces. (Per biped the trigger
    logic always runs: on time pushes (phase nan) it never fires, as NumPy's batch-wide
    shortcut when every phase is nan.)"""
    P = body.shape[0]
    if has_control:
        ph = 1.0 if ctrl_phase > 1.0 else ctrl_phase          # min(phase, 1), nan kept
        now = (ph + stance) / 2.0 % 1.0
        before = cycle[0] if cycle[1] != 0.0 else now
        for p in range(P):
            ps = phase[p]
            if before <= now:
                passed = before < ps and ps <= now
            else:                                # the cycle wrapped
                passed = before < ps or ps <= now
            if passed and start[p] <= t and np.isinf(push_start[p]):
                push_start[p] = t
        cycle[0] = now
        cycle[1] = 1.0
    any_active = False
    pos = K.pos
    for p in range(P):
        s = push_start[p]
        if s <= t and t < s + duration[p]:
            any_active = True
            b = body[p]
            F0, F1, F2 = force[p, 0], force[p, 1], force[p, 2]
            x0, x1, x2 = pos[b, 0], pos[b, 1], pos[b, 2]
            f[b, 0] += x1 * F2 - x2 * F1
            f[b, 1] += x2 * F0 - x0 * F2
            f[b, 2] += x0 * F1 - x1 * F0
            f[b, 3] += F0
            f[b, 4] += F1
            f[b, 5] += F2
    return any_active


@kernel
def push_forces_batch(body, force, start, duration, phase, push_start, cycle, has_control,
                      ctrl_phase, stance, t, KB, f, active):
    """push_forces of every biped: force (B, P, 3), start, duration, phase, push_start (B, P),
    cycle (B, 2), ctrl_phase (B,) float, stance (B,) int64, f (B, nb, 6) (added into),
    active (B,) bool (written)."""
    for b in range(f.shape[0]):
        active[b] = push_forces(body, force[b], start[b], duration[b], phase[b], push_start[b],
                                cycle[b], has_control, ctrl_phase[b], stance[b], t,
                                kin_row(KB, b), f[b])


# ---------------------------------------------------------------------------------------------
# Soft joint limits and damping (simkit.passive)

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


# ---------------------------------------------------------------------------------------------
# Springs of the passive-mode joints (simkit.actuation.spring_forces)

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


# ---------------------------------------------------------------------------------------------
# Controller torques on the DOFs (simkit.actuation.torque_forces)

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


# ---------------------------------------------------------------------------------------------
# Semi-implicit Euler (simkit.integrator)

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
