"""Tables `compute_torques` and `advance_control` build once and reuse every step: per batch of
values (`values_of`: kept by the ControlParams, whose source arrays are read-only) and per
batch size (`batch_of`: index arrays of the gathers, kept by the ControlSpec)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from simkit.control.params import ControlParams
from simkit.control.spec import LEFT, RIGHT, ControlSpec


def values_of(spec: ControlSpec, params: ControlParams) -> SimpleNamespace:
    """segments (splines.Segments), scale (3, B, R), lim / neg_lim (3, B, R) ±scale·maxTorque
    and those of the hips lim_h / neg_lim_h (2, 3, B), kp2 / neg_kp2 (B, R) ±2 kp, per state the feedback clamps and gains
    (lo, hi, gain), each (B, 2, Nf) [d; v], damping (B,) max(stanceHipDamping, 0) or None
    when no biped damps, predictive: whether some biped has a rootPredictiveTorqueScale,
    rate: dt -> dt / duration (n_states, B), neg_max_velocity (B,) -stanceHipMaxVelocity."""
    return params.derived(lambda p: _build(spec, p))


def _build(spec: ControlSpec, p: ControlParams) -> SimpleNamespace:
    scale = np.ascontiguousarray(p.scale.transpose(2, 0, 1))
    lim = scale * p.max_torque
    fb = []
    for st in spec.states:
        f = st.fb_slice
        fb.append((np.stack([p.fb_d_min[:, f], p.fb_v_min[:, f]], 1),
                   np.stack([p.fb_d_max[:, f], p.fb_v_max[:, f]], 1),
                   np.stack([p.fb_cd[:, f], p.fb_cv[:, f]], 1)))
    lim_h = np.ascontiguousarray(lim[:, :, spec.hips].transpose(2, 0, 1))
    damping = p.stance_hip_damping
    return SimpleNamespace(
        segments=spec.splines.segments(p.knot_t, p.knot_v), scale=scale, lim=lim, neg_lim=-lim,
        lim_h=lim_h, neg_lim_h=-lim_h, fb=fb, kp2=2.0 * p.kp, neg_kp2=-2.0 * p.kp,
        damping=np.maximum(damping, 0.0) if (damping > 0).any() else None,
        predictive=bool((p.root_predictive_torque_scale != 0.0).any()), rate={},
        neg_max_velocity=-p.stance_hip_max_velocity)


def batch_of(spec: ControlSpec, B: int) -> SimpleNamespace:
    """Flat gather indices for B bipeds: rows (B,); q_child (4, B, R) into the (B, nb + 2, 4)
    quaternions [bodies, heading, root frame]; q_base (4, B, 1) the start of each biped's
    there; q_parent (4, B, nj); omega (2, 3, B, R) the child's and the parent's into
    (B, nb, 3); r_child (2, 3, 3, B, R) R and R^T of the children and r_hips (2, 2, 3, 3, B)
    those of the thighs, into (B, nb, 3, 3); make_up (6, 3, B) into the (3, B, R) torques: the
    root row, the root's children, the hips; left_right (2, 1); val_base (B, 1) of the (B, W) values; per state fb_off
    (3, B, 2) its d0, v0 values and theta (Cmax, T+1, B) its components' angles."""
    t = spec.batch_tables.get(B)
    if t is None:
        rows = np.arange(B)
        n4 = (spec.nb + 2) * 4
        q_base = np.arange(4)[:, None, None] + rows[None, :, None] * n4
        parent = np.append(spec.joint_parent, 0)                  # the root row: masked out
        w = np.arange(3)[None, :, None, None] + rows[None, None, :, None] * (spec.nb * 3)
        ij = np.arange(3)[:, None] * 3 + np.arange(3)             # R_ij, then R^T_ij = R_ji
        r = np.stack([ij, ij.T])[..., None, None] + (rows[:, None] * spec.nb + spec.row_child) * 9
        hips = np.stack([ij, ij.T])[:, None, :, :, None] + (rows * spec.nb + spec.hip_child[:, None])[None, :, None, None] * 9
        mk = np.concatenate([[spec.nj], spec.root_children, spec.hips])
        t = spec.batch_tables[B] = SimpleNamespace(
            rows=rows, q_base=q_base, q_child=q_base + spec.row_child * 4,
            q_parent=q_base + spec.joint_parent * 4,
            omega=w + np.stack([spec.row_child, parent])[:, None, None, :] * 3,
            r_child=r, r_hips=hips,
            make_up=mk[:, None, None] + np.arange(3)[:, None] * (B * spec.R) + rows * spec.R,
            left_right=np.array([[LEFT], [RIGHT]]),
            val_base=rows[:, None] * spec.n_values,
            fb_off=[s.fb_off[:, None, :] + rows[:, None] * spec.n_values for s in spec.states],
            theta=[s.theta_cols[:, :, None] + rows * spec.n_values for s in spec.states])
    return t
