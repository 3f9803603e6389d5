"""SimBiCon's joint torques for B bipeds at once (SimBiCon notes §4.2–4.7): targets from the splines
and balance feedback, PD on quaternions, the root's make-up torque through the hips.
Internally component-first (`simkit.control.rotations`). At small B the cost is the number of
NumPy calls, so every stage is a few gathers from static index tables (`derived`) and whole-
array formulas, the same for every batch size."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit.control.derived import batch_of, values_of
from simkit.control.params import ControlParams, ControlState
from simkit.control.rotations import mat_t_vec, mat_vec, qconj_mul, qmul, quat_to_mat
from simkit.control.spec import FADE_H_MAX, FADE_H_MIN, GRAVITY, ZERO_TOL, ControlSpec, StateSpec
from simkit.control.splines import eval_segments



@dataclass
class ControlInputs:
    """What `compute_torques` reads of the simulator (world frame, leading B): body_quat
    (B, nb, 4), body_omega (B, nb, 3), body_pos (B, nb, 3) CoMs, com and com_vel (B, 3),
    foot_force (B, 2, 3) on [left, right] foot + toes; body_rot (B, nb, 3, 3) the
    orientations as matrices, or None to compute them from body_quat."""
    body_quat: np.ndarray
    body_omega: np.ndarray
    body_pos: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    foot_force: np.ndarray
    body_rot: np.ndarray | None = None


def _trajectories(st: StateSpec, fb, fb_off: np.ndarray, theta: np.ndarray, val: np.ndarray,
                  dv: np.ndarray) -> np.ndarray:
    """Every trajectory's target of one FSM state, for every biped (as if all were in it).
    val (B, W) signed values (`ControlSpec.n_values`: this fills the state's feedback-adjusted
    columns), dv (3, B, 2) [d, v] in the character frame, fb the state's (lo, hi, gain),
    fb_off its (3, B, 2) flat indices of d0, v0, theta its (Cmax, T+1, B) of the components'
    angles -> (4, T+1, B) (trajectory T: the identity)."""
    if len(st.fb_cols):                    # θ += cd·clamp((d - d0)·a) + cv·clamp((v - v0)·a)
        lo, hi, gain = fb
        p = (dv - val.reshape(-1).take(fb_off))[..., None] * st.fb_axis   # (3, B, 2, Nf)
        g = np.minimum(np.maximum(p[0] + p[1] + p[2], lo), hi) * gain   # clamp to the min, then the max
        np.add(val.take(st.fb_cols, axis=1), g[:, 0] + g[:, 1], out=val[:, st.fb_out])
    half = 0.5 * val.reshape(-1).take(theta)          # (Cmax, T+1, B): the batch innermost
    x = np.empty((2,) + half.shape)         # rot(θ, a) = (cos θ/2, sin θ/2 a); q_C ⋯ q_1 as
    np.cos(half, out=x[0])                  # sum_m mono[m] · (one cos or sin per component)
    np.sin(half, out=x[1])
    f = x.reshape((-1,) + half.shape[1:]).take(st.mono_pick, axis=0)  # (Cmax, 2^Cmax, T+1, B)
    m = f[0]
    for c in range(1, len(f)):
        m = m * f[c]
    p = m[:, None] * st.mono                                          # (2^C, 4, T+1, B)
    while p.shape[0] > 1:
        p = p[:p.shape[0] // 2] + p[p.shape[0] // 2:]
    return p[0]


def compute_torques(spec: ControlSpec, params: ControlParams, cstate: ControlState, kin,
                    targets: bool = True):
    """SimBiCon torques for B bipeds.

    kin (world frame, batched, a ControlInputs): body_quat (B, nb, 4), body_omega (B, nb, 3),
    body_pos (B, nb, 3) body CoM positions, com (B, 3), com_vel (B, 3), foot_force (B, 2, 3)
    [left, right], optionally body_rot (B, nb, 3, 3).
    Returns torque (B, nj, 3): world-frame torque on each joint's child body (−torque on its
    parent); targets (B, nj, 4): target relative orientations q_parent*·q_child_desired (None
    when targets=False: they are only for recording).
    Updates cstate.strength (persistent strengths). Internally component-first."""
    nj = spec.nj
    stance = cstate.stance
    B = stance.shape[0]
    val_t, bat = values_of(spec, params), batch_of(spec, B)
    code = spec.code_of(cstate.state, stance)
    quat, dv = _character_frame(spec, params, kin, bat, stance, B)
    target, strength, s_root = _targets(spec, val_t, bat, cstate, stance, code, dv, B)
    tau, w, rot, flat_q, q_des_w = _pd(spec, params, val_t, bat, code, quat, target, strength, kin)
    _make_up(spec, params, val_t, bat, tau, w, rot, quat, dv, kin, stance, s_root, B)
    h = (np.minimum(np.maximum(kin.body_pos[:, spec.root_body, 1], FADE_H_MIN), FADE_H_MAX)
         - FADE_H_MIN) / (FADE_H_MAX - FADE_H_MIN)                   # the height fade
    out = np.multiply(tau[:, :, :nj].transpose(1, 2, 0), h[:, None, None], out=np.empty((B, nj, 3)))

    if not targets:
        return out, None
    # targets relative to the (current) parent, for recording
    rel = qconj_mul(flat_q.take(bat.q_parent), q_des_w[:, :, :nj])
    cf = spec.row_parent_w.take(code, axis=0)[:, :nj] == 0.0
    return out, np.where(cf, rel, target[:, :, :nj]).transpose(1, 2, 0).copy()


def _character_frame(spec, params, kin, bat, stance, B):
    """(quat (B, nb + 2, 4): the bodies, the heading q_h and the root frame; dv (3, B, 2):
    [d, v] in the character frame)."""
    nb = spec.nb
    # 1. character frame (SimBiCon notes §4.2): the frames of the targets are the bodies, the heading
    # q_h (swing–twist of the pelvis about +y: normalised (w, 0, y, 0)) and the root frame
    quat = np.empty((B, nb + 2, 4))
    quat[:, :nb] = kin.body_quat
    quat[:, nb:] = 0.0
    wy = kin.body_quat[:, spec.root_body, ::2]                       # (B, 2) w, y of the pelvis
    sq = wy * wy
    n = np.sqrt(sq[:, 0] + sq[:, 1])
    ok = n > 1e-12
    if ok.all():
        qh = np.divide(wy, n[:, None], out=quat[:, nb, ::2])
    else:                                    # upside down (w = y = 0): the identity
        qh = quat[:, nb, ::2]
        qh[...] = np.where(ok[:, None], wy / np.where(ok, n, 1.0)[:, None], [1.0, 0.0])
    half = 0.5 * params.desired_heading      # heading control: rot(desiredHeading, y)
    np.cos(half, out=quat[:, nb + 1, 0])
    np.sin(half, out=quat[:, nb + 1, 2])
    if not params.heading_control.all():
        quat[:, nb + 1] = np.where(params.heading_control[:, None], quat[:, nb + 1], quat[:, nb])
    # d = x_com - x_stanceFoot, v = v_com in the character frame: the yaw R = [[c 0 s] [0 1 0]
    # [-s 0 c]] with c = w² - y², s = 2 w y, transposed
    sq = qh * qh
    c = sq[:, :1] - sq[:, 1:]
    s = 2.0 * qh[:, :1] * qh[:, 1:]
    world = np.empty((3, B, 2))
    np.subtract(kin.com.T, kin.body_pos[bat.rows, spec.feet[stance]].T, out=world[:, :, 0])
    world[:, :, 1] = kin.com_vel.T
    dv = np.empty((3, B, 2))                                         # [d, v]
    np.subtract(c * world[0], s * world[2], out=dv[0])
    dv[1] = world[1]
    np.add(s * world[0], c * world[2], out=dv[2])
    return quat, dv


def _targets(spec, val_t, bat, cstate, stance, code, dv, B):
    """(target (4, B, R) per row, strength (B, R), s_root (B,)); updates cstate.strength."""
    nj, R = spec.nj, spec.R
    # 2-4. every spline at min(φ, 1), signed per stance; trajectories -> targets per row
    val = eval_segments(spec.splines, val_t.segments, np.minimum(cstate.phase, 1.0), spec.n_values)
    S2 = spec.splines.S + 2
    val[:, :S2] *= spec.spline_sign.take(stance, axis=0)
    if spec.n_states == 1:
        traj = _trajectories(spec.states[0], val_t.fb[0], bat.fb_off[0], bat.theta[0], val, dv)
    else:
        traj = np.concatenate([_trajectories(*a, val, dv) for a in zip(
            spec.states, val_t.fb, bat.fb_off, bat.theta)], 1)
    target = traj.reshape(4, -1).take(spec.row_traj.take(code, axis=0) * B + bat.rows[:, None], axis=1)
    # strengths: the trajectory's where the row has one, else the persisted one (README
    # §8.6), the root row 1; then the root trajectory's (for the make-up torque)
    val[:, spec.n_values - nj:] = cstate.strength
    strength = val.reshape(-1).take(spec.row_strength.take(code, axis=0) + bat.val_base)   # (B, R+1)
    cstate.strength = strength[:, :nj]
    s_root = strength[:, R]
    strength = strength[:, :R]
    return target, strength, s_root


def _pd(spec, params, val_t, bat, code, quat, target, strength, kin):
    """(tau (3, B, R) world, w, rot, flat_q, q_des_w): the PD torque of every row."""
    # 5. PD on quaternions, all R rows at once (SimBiCon notes §4.4), in child coordinates
    flat_q = quat.reshape(-1)
    q_child = flat_q.take(bat.q_child)                                # (4, B, R)
    frame = flat_q.take(spec.row_frame.take(code, axis=0) + bat.q_base)
    q_des_w = qmul(frame, target)               # desired world orientation of each child
    q_err = qconj_mul(q_child, q_des_w)
    rot = getattr(kin, "body_rot", None)
    if rot is None:
        rot = quat_to_mat(kin.body_quat.transpose(2, 0, 1)).transpose(2, 3, 0, 1)
    rot = rot.reshape(-1)
    r = rot.take(bat.r_child)                                         # (2, 3, 3, B, R): R, R^T
    w = kin.body_omega.reshape(-1).take(bat.omega)                   # (2, 3, B, R) child, parent
    w_rel = mat_t_vec(r[0], w[0] - w[1] * spec.row_parent_w.take(code, axis=0))
    v = q_err[1:]
    vv = v * v
    sin_t = np.minimum(np.sqrt(vv[0] + vv[1] + vv[2]), 1.0)
    # θ/sinθ with θ = 2 asin(sinθ); IS_ZERO(sinθ): no proportional term
    fac = np.arcsin(sin_t) / np.where(sin_t >= ZERO_TOL, sin_t, np.inf)
    fac *= np.where(q_err[0] < 0, val_t.neg_kp2, val_t.kp2)
    tau = (v * fac - params.kd * w_rel) * (strength * val_t.scale)
    tau = mat_t_vec(r[1], np.minimum(np.maximum(tau, val_t.neg_lim), val_t.lim))   # (3, B, R) world
    return tau, w, rot, flat_q, q_des_w


def _make_up(spec, params, val_t, bat, tau, w, rot, quat, dv, kin, stance, s_root, B):
    """Writes the hips' rows of tau: their own torque minus their share of the root's make-up."""
    nj, nb = spec.nj, spec.nb
    # 6. root make-up torque M = -τ_root - Σ τ_(children of the root) through the hips
    # (SimBiCon notes §4.7), for any number of root children; the hips are the last two rows
    g = tau.reshape(-1).take(bat.make_up)                            # (1 + nrc + 2, 3, B)
    n = len(g) - 2                                                    # the root row + its children
    if n == 4:                            # bipV2's three children: the compiled engine's order
        m = g[0:2] + g[2:4]
        m = m[0] + m[1]                                               # -M
    else:                                 # the root row, then each child in turn (as compiled)
        m = g[0]
        for i in range(1, n):
            m = m + g[i]
    if val_t.predictive:
        pred = np.zeros((3, B))
        pred[2] = params.root_predictive_torque_scale * GRAVITY * dv[0, :, 0]
        m = m + mat_vec(quat_to_mat(quat[:, nb].T), pred)
    fy = kin.foot_force[:, :, 1]                   # vertical force on [left, right] foot + toes
    st = bat.left_right == stance                                     # (2, B) the stance hip
    total = fy[:, 0] + fy[:, 1]
    has = np.abs(total) >= ZERO_TOL              # else no contact: no make-up torque
    ratio = np.where(st[0], fy[:, 0], fy[:, 1]) / np.where(has, total, 1.0)
    s_root = np.where(has & (ratio >= 0.0), np.minimum(np.maximum(s_root, 0.0), 1.0), 0.0)
    tau_h = g[n:] - m * (np.where(st, ratio, 1.0 - ratio) * s_root)[:, None]
    if val_t.damping is not None:           # stance-hip yaw damping, |w| <= maxVelocity
        wy = w[0, 1, :, nj] - np.where(st[0], w[0, 1, :, spec.hips[0]], w[0, 1, :, spec.hips[1]])
        wy = np.minimum(np.maximum(wy, val_t.neg_max_velocity), params.stance_hip_max_velocity)
        tau_h[:, 1] += (val_t.damping * wy * np.abs(wy)) * st
    r = rot.take(bat.r_hips)                                          # (2, 2, 3, 3, B): R, R^T
    p = r[0] * tau_h[:, :, None]                                      # clamped in the thigh frame
    p = r[1] * np.minimum(np.maximum(p[:, 0] + p[:, 1] + p[:, 2], val_t.neg_lim_h), val_t.lim_h)[:, :, None]
    tau[:, :, spec.hips] = (p[:, 0] + p[:, 1] + p[:, 2]).transpose(1, 2, 0)


def stage(model, params, data, targets: bool = False):
    """Pipeline stage: data.torque (B, nj, 3) and data.targets (B, nj, 4) (None unless
    `targets`) from the current kinematics and the previous step's foot forces; updates the
    persistent strengths in data.control. No controller (params.control None): no torque."""
    if params.control is None:
        data.torque = data.targets = None
        return data
    kin = data.kin
    inputs = ControlInputs(kin.quat, kin.omega, kin.pos, data.com, data.com_vel, data.foot_force, kin.R)
    data.torque, data.targets = compute_torques(params.control_spec, params.control, data.control,
                                                inputs, targets=targets)
    return data
