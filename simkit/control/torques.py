"""SimBiCon's joint torques for B bipeds at once (README §4.2–4.7): targets from the splines
and balance feedback, PD on quaternions, the root's make-up torque through the hips.
Internally component-first (`simkit.control.rotations`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit.control.params import ControlParams, ControlState
from simkit.control.rotations import (aos, heading_quat, mat_t_vec, mat_vec, qconj_mul, qmul,
                                      quat_to_mat, soa)
from simkit.control.spec import (FADE_H_MAX, FADE_H_MIN, GRAVITY, LEFT, RIGHT, ZERO_TOL, ControlSpec,
                                 StateSpec)
from simkit.control.splines import eval_splines


@dataclass
class ControlInputs:
    """What `compute_torques` reads of the simulator (world frame, leading B): body_quat
    (B, nb, 4), body_omega (B, nb, 3), body_pos (B, nb, 3) CoMs, com and com_vel (B, 3),
    foot_force (B, 2, 3) on [left, right] foot + toes."""
    body_quat: np.ndarray
    body_omega: np.ndarray
    body_pos: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    foot_force: np.ndarray


def _state_targets(st: StateSpec, params: ControlParams, spl: np.ndarray, stance: np.ndarray,
                   dv: np.ndarray, rows: np.ndarray, nj: int):
    """Targets of one FSM state for every biped (as if all were in it). spl (B, S) spline
    values, dv (3, B, 2) [d, v] in the character frame.

    Returns target (4, B, R) per row (relative for parent-relative rows, in the character or
    root frame otherwise), char_frame (B, R), has_traj (B, nj), joint strength (B, nj), root
    strength (B,)."""
    B = spl.shape[0]
    theta = spl.take(st.comp_cols, axis=1) * st.comp_sign[stance]         # (B, Nc+1), last = 0
    if len(st.fb_comp):
        dx, dz, vx, vz = st.dv_cols
        rel = dv.copy()                                # (3, B, 2): d - d0, v - v0 (x, y, z)
        rel[0] -= spl[:, [dx, vx]] * np.where(stance == RIGHT, -1.0, 1.0)[:, None]   # x of d0, v0
        rel[2] -= spl[:, [dz, vz]]                     # is negated in right stance (README §4.2)
        p = rel[..., None] * st.fb_axis[:, None, None, :]
        proj = p[0] + p[1] + p[2]                                             # (B, 2, Nf)
        fs = st.fb_slice
        # clamp as SimBiCon does: to the min first, then to the max
        pd = np.minimum(np.maximum(proj[:, 0], params.fb_d_min[:, fs]), params.fb_d_max[:, fs])
        pv = np.minimum(np.maximum(proj[:, 1], params.fb_v_min[:, fs]), params.fb_v_max[:, fs])
        theta[:, st.fb_comp] += pd * params.fb_cd[:, fs] + pv * params.fb_cv[:, fs]
    half = 0.5 * theta                       # rot(θ, axis) = (cos θ/2, sin θ/2 · axis)
    qc = np.empty((4, B) + st.comp_pad.shape)                              # (4, B, T+1, Cmax)
    qc[0] = np.cos(half)[:, st.comp_pad]
    np.multiply(np.sin(half)[:, st.comp_pad], st.comp_axes[:, None], out=qc[1:])
    q = qc[..., 0]
    for c in range(1, qc.shape[-1]):
        q = qmul(qc[..., c], q)                                             # q_N ⋯ q_1
    T1 = st.n_traj + 1                       # trajectory T is the identity (all padding)
    idx = st.row_map[stance]                                                # (B, R)
    flat = idx + rows[:, None] * T1
    target = q.reshape(4, B * T1).take(flat, axis=1)                        # (4, B, R)
    strength = spl.take(st.strength_cols, axis=1).reshape(-1)               # (B*(T+1),)
    return (target, st.char_frame[stance], st.has_traj[stance], strength.take(flat[:, :nj]),
            strength.take(flat[:, nj]))


def compute_torques(spec: ControlSpec, params: ControlParams, cstate: ControlState, kin,
                    targets: bool = True):
    """SimBiCon torques for B bipeds.

    kin (world frame, batched): body_quat (B, nb, 4), body_omega (B, nb, 3), body_pos (B, nb, 3)
    body CoM positions, com (B, 3), com_vel (B, 3), foot_force (B, 2, 3) [left, right].
    Returns torque (B, nj, 3): world-frame torque on each joint's child body (−torque on its
    parent); targets (B, nj, 4): target relative orientations q_parent*·q_child_desired (None
    when targets=False: they are only for recording and cost ~10% of the step at B = 1).
    Updates cstate.strength (persistent strengths). Internally component-first (control_math)."""
    nj, nb = spec.nj, spec.nb
    bq = soa(kin.body_quat)                                                 # (4, B, nb)
    bw = soa(kin.body_omega)                                                # (3, B, nb)
    stance = cstate.stance
    B = stance.shape[0]
    rows = np.arange(B)
    phi = np.minimum(cstate.phase, 1.0)

    # 1. character frame, d and v (README §4.2)
    qh = heading_quat(bq[:, :, spec.root_body])                            # (4, B)
    cos_h = (qh[0] * qh[0] - qh[2] * qh[2])[:, None]      # a pure yaw: R = [[c 0 s] [0 1 0] [-s 0 c]]
    sin_h = (2.0 * qh[0] * qh[2])[:, None]
    foot = kin.body_pos[rows, spec.feet[stance]]
    world = np.empty((3, B, 2))                                            # d, v in world
    world[:, :, 0], world[:, :, 1] = (kin.com - foot).T, kin.com_vel.T
    dv = np.empty((3, B, 2))
    dv[0] = cos_h * world[0] - sin_h * world[2]
    dv[1] = world[1]
    dv[2] = sin_h * world[0] + cos_h * world[2]

    # 2-4. trajectories -> targets
    spl = eval_splines(spec.splines, params.knot_t, params.knot_v, phi)
    if spec.n_states == 1:
        target, cf, has, jstr, sroot = _state_targets(spec.states[0], params, spl, stance, dv, rows, nj)
    else:
        target = cf = has = jstr = sroot = None
        for s in spec.states:
            out = _state_targets(s, params, spl, stance, dv, rows, nj)
            if target is None:
                target, cf, has, jstr, sroot = out
                continue
            m = cstate.state == s.index
            target = np.where(m[:, None], out[0], target)
            cf = np.where(m[:, None], out[1], cf)
            has = np.where(m[:, None], out[2], has)
            jstr = np.where(m[:, None], out[3], jstr)
            sroot = np.where(m, out[4], sroot)
    cstate.strength = np.where(has, jstr, cstate.strength)

    # the frame of each row's target: parent body, heading (character frame) or root frame
    half = 0.5 * params.desired_heading
    q_des = np.zeros((4, B))
    q_des[0], q_des[2] = np.cos(half), np.sin(half)
    root_frame = np.where(params.heading_control, q_des, qh)
    qe = np.concatenate((bq, qh[:, :, None], root_frame[:, :, None]), 2).reshape(4, B * (nb + 2))
    frame = qe.take(np.where(cf, nb, spec.row_frame) + rows[:, None] * (nb + 2), axis=1)
    we = np.concatenate((bw, np.zeros((3, B, 1))), 2).reshape(3, B * (nb + 1))
    w_frame = we.take(np.where(cf, nb, spec.row_frame_w) + rows[:, None] * (nb + 1), axis=1)

    # 5. PD on quaternions, all R rows at once (README §4.4), in child coordinates
    q_child = bq.take(spec.row_child, axis=2)                          # (4, B, R)
    q_des_w = qmul(frame, target)               # desired world orientation of each child
    q_err = qconj_mul(q_child, q_des_w)
    r_child = quat_to_mat(q_child)                                          # (3, 3, B, R)
    w_rel = mat_t_vec(r_child, bw.take(spec.row_child, axis=2) - w_frame)
    v = q_err[1:]
    sin_t = np.minimum(np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), 1.0)
    nz = sin_t >= ZERO_TOL                      # IS_ZERO(sinθ): no proportional term
    ang = 2.0 * np.arcsin(sin_t)
    fac = np.where(nz, (1.0 / np.where(nz, sin_t, 1.0)) * ang * params.kp
                   * np.where(q_err[0] < 0, -1.0, 1.0), 0.0)
    strength = np.concatenate((cstate.strength, np.ones((B, 1))), 1)
    scale = soa(params.scale)                                               # (3, B, R)
    tau = (v * fac - params.kd * w_rel) * (strength * scale)
    lim = scale * params.max_torque
    tau = np.minimum(np.maximum(tau, -lim), lim)
    tau_w = mat_vec(r_child, tau)                                           # (3, B, R) world

    # 6. root make-up torque through the hips (README §4.7)
    make_up = -tau_w[:, :, nj]
    for j in spec.root_children:
        make_up = make_up - tau_w[:, :, j]
    if (params.root_predictive_torque_scale != 0.0).any():
        pred = np.zeros((3, B))
        pred[2] = params.root_predictive_torque_scale * GRAVITY * dv[0, :, 0]
        make_up = make_up - mat_vec(quat_to_mat(qh), pred)
    fy = kin.foot_force[:, :, 1]                   # vertical force on [left, right] foot + toes
    left = stance == LEFT
    f_st = np.where(left, fy[:, 0], fy[:, 1])
    total = fy[:, 0] + fy[:, 1]
    none = np.abs(total) < ZERO_TOL
    ratio = np.where(none, -1.0, f_st / np.where(none, 1.0, total))   # -1: no contact
    s_root = np.where(ratio < 0, 0.0, np.minimum(np.maximum(sroot, 0.0), 1.0))
    share = np.empty((B, 2))                                          # [lHip, rHip]
    other = 1.0 - ratio
    share[:, 0] = np.where(left, ratio, other)
    share[:, 1] = np.where(left, other, ratio)
    tau_h = tau_w[:, :, spec.hips] + make_up[:, :, None] * share * s_root[:, None]   # (3, B, 2)
    damping = params.stance_hip_damping
    if (damping > 0).any():
        wy = bw[1, :, spec.root_body] - bw[1, rows, spec.hip_child[stance]]
        wmax = params.stance_hip_max_velocity
        wy = np.minimum(np.maximum(wy, -wmax), wmax)                  # |w| <= maxVelocity
        tau_h[1, rows, stance] += np.where(damping > 0, damping * wy * np.abs(wy), 0.0)
    r_hip = r_child[:, :, :, spec.hips]
    lim_h = lim[:, :, spec.hips]
    tau_h = mat_vec(r_hip, np.minimum(np.maximum(mat_t_vec(r_hip, tau_h), -lim_h), lim_h))
    torque = tau_w[:, :, :nj]
    torque[:, :, spec.hips] = tau_h
    h = (np.minimum(np.maximum(kin.body_pos[:, spec.root_body, 1], FADE_H_MIN), FADE_H_MAX)
         - FADE_H_MIN) / (FADE_H_MAX - FADE_H_MIN)
    torque = torque * h[:, None]

    if not targets:
        return aos(torque), None
    # targets relative to the (current) parent, for recording
    rel = qconj_mul(bq.take(spec.joint_parent, axis=2), q_des_w[:, :, :nj])
    return aos(torque), aos(np.where(cf[:, :nj], rel, target[:, :, :nj]))


def stage(model, params, data, targets: bool = False):
    """Pipeline stage: data.torque (B, nj, 3) and data.targets (B, nj, 4) (None unless
    `targets`) from the current kinematics and the previous step's foot forces; updates the
    persistent strengths in data.control. No controller (params.control None): no torque."""
    if params.control is None:
        data.torque = data.targets = None
        return data
    kin = data.kin
    inputs = ControlInputs(kin.quat, kin.omega, kin.pos, data.com, data.com_vel, data.foot_force)
    data.torque, data.targets = compute_torques(params.control_spec, params.control, data.control,
                                                inputs, targets=targets)
    return data
