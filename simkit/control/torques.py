"""SimBiCon's joint torques for B bipeds at once (README §4.2–4.7): targets from the splines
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
from simkit.control.spec import (FADE_H_MAX, FADE_H_MIN, GRAVITY, LEFT, ZERO_TOL, ControlSpec,
                                 StateSpec)
from simkit.control.splines import eval_segments

_LR = np.array([LEFT, 1 - LEFT])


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


def _trajectories(st: StateSpec, fb, val: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """Every trajectory's target of one FSM state, for every biped (as if all were in it).
    val (B, S + 2) signed spline values, dv (B, 2, 3) [d; v] in the character frame, fb the
    state's (lo, hi, gain) -> (4, B, T+1) (trajectory T: the identity)."""
    B = val.shape[0]
    theta = val.take(st.theta_cols, axis=1)                         # (B, Cmax, T+1)
    if len(st.fb_pos):
        lo, hi, gain = fb
        p = (dv - val.take(st.fb_off, axis=1))[..., None] * st.fb_axis   # (B, 2, 3, Nf)
        proj = p[:, :, 0] + p[:, :, 1] + p[:, :, 2]                 # (d - d0, v - v0)·axis
        g = np.minimum(np.maximum(proj, lo), hi) * gain             # clamp to the min, then the max
        theta.reshape(B, -1)[:, st.fb_pos] += g[:, 0] + g[:, 1]
    half = 0.5 * theta                      # rot(θ, a) = (cos θ/2, sin θ/2 a), then q_C ⋯ q_1
    x = np.empty((2,) + theta.shape)        # as sum_m mono[m] · (one cos or sin per component)
    np.cos(half, out=x[0])
    np.sin(half, out=x[1])
    m = x[:, :, 0]
    for c in range(1, x.shape[2]):
        m = (m[:, None] * x[None, :, :, c]).reshape((-1,) + m.shape[1:])
    p = m[:, None] * st.mono[:, :, None, :]                         # (2^C, 4, B, T+1)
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
    nj, nb, R = spec.nj, spec.nb, spec.R
    stance = cstate.stance
    B = stance.shape[0]
    val_t, bat = values_of(spec, params), batch_of(spec, B)
    code = spec.code_of(cstate.state, stance)

    # 1. character frame (README §4.2): the frames of the targets are the bodies, the heading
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
    sq = qh * qh
    cos_h = (sq[:, 0] - sq[:, 1])[:, None]   # a pure yaw: R = [[c 0 s] [0 1 0] [-s 0 c]]
    sin_h = (2.0 * qh[:, 0] * qh[:, 1])[:, None]
    world = np.empty((B, 2, 3))                                      # [d; v] in world
    np.subtract(kin.com, kin.body_pos[bat.rows, spec.feet[stance]], out=world[:, 0])
    world[:, 1] = kin.com_vel
    dv = np.empty((B, 2, 3))                                         # in the character frame
    np.subtract(cos_h * world[..., 0], sin_h * world[..., 2], out=dv[..., 0])
    dv[..., 1] = world[..., 1]
    np.add(sin_h * world[..., 0], cos_h * world[..., 2], out=dv[..., 2])

    # 2-4. every spline at min(φ, 1), signed per stance; trajectories -> targets per row
    val = eval_segments(spec.splines, val_t.segments, np.minimum(cstate.phase, 1.0))
    val *= spec.spline_sign.take(stance, axis=0)
    if spec.n_states == 1:
        traj = _trajectories(spec.states[0], val_t.fb[0], val, dv)
    else:
        traj = np.concatenate([_trajectories(s, fb, val, dv) for s, fb in zip(spec.states, val_t.fb)], 2)
    rows_t = spec.row_traj.take(code, axis=0) + bat.traj_base          # (B, R) flat
    target = traj.reshape(4, -1).take(rows_t, axis=1)                 # (4, B, R)
    row_str = val.take(spec.traj_strength, axis=1).reshape(-1).take(rows_t)   # (B, R)
    strength = np.empty((B, R))              # persistent strengths (README §8.6); the root row 1
    strength[:, :nj] = cstate.strength
    strength[:, nj] = 1.0
    strength = np.where(spec.row_has.take(code, axis=0), row_str, strength)
    cstate.strength = strength[:, :nj]

    # 5. PD on quaternions, all R rows at once (README §4.4), in child coordinates
    flat_q = quat.reshape(-1)
    q_child = flat_q.take(bat.q_child)                                # (4, B, R)
    frame = flat_q.take(bat.q_base + spec.row_frame.take(code, axis=0) * 4)
    q_des_w = qmul(frame, target)               # desired world orientation of each child
    q_err = qconj_mul(q_child, q_des_w)
    rot = getattr(kin, "body_rot", None)
    r_child = quat_to_mat(q_child) if rot is None else rot.reshape(-1).take(bat.r_child)   # (3, 3, B, R)
    w = kin.body_omega.reshape(-1).take(bat.omega)                   # (2, 3, B, R) child, parent
    w_rel = mat_t_vec(r_child, w[0] - w[1] * spec.row_parent_w.take(code, axis=0))
    v = q_err[1:]
    vv = v * v
    sin_t = np.minimum(np.sqrt(vv[0] + vv[1] + vv[2]), 1.0)
    # IS_ZERO(sinθ): no proportional term (θ/sinθ -> 0)
    fac = 2.0 * np.arcsin(sin_t) / np.where(sin_t >= ZERO_TOL, sin_t, np.inf)
    fac *= np.where(q_err[0] < 0, -params.kp, params.kp)
    tau = (v * fac - params.kd * w_rel) * (strength * val_t.scale)
    tau = mat_vec(r_child, np.minimum(np.maximum(tau, val_t.neg_lim), val_t.lim))   # (3, B, R) world

    # 6. root make-up torque through the hips (README §4.7)
    make_up = -tau[:, :, nj]
    for j in spec.root_children:
        make_up = make_up - tau[:, :, j]
    if val_t.predictive:
        pred = np.zeros((3, B))
        pred[2] = params.root_predictive_torque_scale * GRAVITY * dv[:, 0, 0]
        make_up = make_up - mat_vec(quat_to_mat(quat[:, nb].T), pred)
    fy = kin.foot_force[:, :, 1]                   # vertical force on [left, right] foot + toes
    st_mask = stance[:, None] == _LR                                  # (B, 2): [lHip, rHip] is the stance hip
    left = st_mask[:, 0]
    total = fy[:, 0] + fy[:, 1]
    none = np.abs(total) < ZERO_TOL
    ratio = np.where(none, -1.0, np.where(left, fy[:, 0], fy[:, 1]) / np.where(none, 1.0, total))
    s_root = np.where(ratio < 0, 0.0, np.minimum(np.maximum(row_str[:, nj], 0.0), 1.0))
    share = np.where(st_mask, ratio[:, None], (1.0 - ratio)[:, None])
    tau_h = tau.take(spec.hips, axis=2) + make_up[:, :, None] * share * s_root[:, None]   # (3, B, 2)
    if val_t.damping is not None:           # stance-hip yaw damping, |w| <= maxVelocity
        wy = w[0, 1, :, nj] - np.where(left, w[0, 1, :, spec.hips[0]], w[0, 1, :, spec.hips[1]])
        wmax = params.stance_hip_max_velocity
        wy = np.minimum(np.maximum(wy, -wmax), wmax)
        tau_h[1] += (val_t.damping * wy * np.abs(wy))[:, None] * st_mask
    r_hip = r_child.take(spec.hips, axis=3)
    tau_h = mat_vec(r_hip, np.minimum(np.maximum(mat_t_vec(r_hip, tau_h), val_t.neg_lim_h), val_t.lim_h))
    torque = tau[:, :, :nj]
    torque[:, :, spec.hips] = tau_h
    h = (np.minimum(np.maximum(kin.body_pos[:, spec.root_body, 1], FADE_H_MIN), FADE_H_MAX)
         - FADE_H_MIN) / (FADE_H_MAX - FADE_H_MIN)
    out = np.multiply(torque.transpose(1, 2, 0), h[:, None, None], out=np.empty((B, nj, 3)))

    if not targets:
        return out, None
    # targets relative to the (current) parent, for recording
    rel = qconj_mul(flat_q.take(bat.q_parent), q_des_w[:, :, :nj])
    cf = spec.row_parent_w.take(code, axis=0)[:, :nj] == 0.0
    return out, np.where(cf, rel, target[:, :, :nj]).transpose(1, 2, 0).copy()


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
