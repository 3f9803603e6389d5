"""Passive generalized forces: soft joint limits and joint damping -> qfrc_passive (B, nv).
(The spring–dampers of passive-mode joints are actuators: `simkit.actuation`.)"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from simkit import spatial
from simkit.cache import per_model
from simkit.kinematics import Kinematics
from simkit.types import Model


@per_model
def _tables(model: Model) -> SimpleNamespace:
    """Constants of `joint_limit_forces`: the stops of the scalar DOFs and of the ball joints'
    axes, the axes (columns, child frame) and their transposes."""
    balls = model.ball_joint
    axes = model.limit_axes[balls]                                   # (n_ball, 3, 3) columns
    return SimpleNamespace(
        lo=model.limit_lo[model.scalar_joint, model.scalar_slot],
        hi=model.limit_hi[model.scalar_joint, model.scalar_slot],
        ball_lo=model.limit_lo[balls], ball_hi=model.limit_hi[balls],
        axes=axes, axes_t=np.ascontiguousarray(np.swapaxes(axes, -1, -2)))


def joint_limit_forces(model: Model, q: np.ndarray, qd: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Soft limits: beyond a stop, tau = -k (theta - stop) - b theta_dot, per limited DOF.

    Hinge and universal angles are their coordinates; a ball joint's angles are the components
    of its rotation vector on its (swing1, swing2, twist) axes, and the torque acts along them."""
    t = _tables(model)
    k, b = model.limit_stiffness, model.limit_damping
    B = q.shape[0]
    out = np.zeros_like(qd)
    out[:, model.scalar_v] = _push_back(q.take(model.scalar_q, axis=1),
                                        qd.take(model.scalar_v, axis=1), t.lo, t.hi, k, b)
    # rotation vector and child-frame rate of each ball, both on its axes: [rv; w] @ axes
    rw = np.empty((B, len(model.ball_joint), 2, 3))
    rw[:, :, 0] = spatial.quat_to_rotvec(kin.joint_quat.take(model.ball_joint, axis=1))
    rw[:, :, 1] = qd.take(model.ball_v3, axis=1)
    ang = rw @ t.axes
    tau_axes = _push_back(ang[:, :, 0], ang[:, :, 1], t.ball_lo, t.ball_hi, k, b)
    out[:, model.ball_v3] = (tau_axes[:, :, None, :] @ t.axes_t)[:, :, 0]
    return out


def _push_back(x, x_dot, lo, hi, k, b):
    beyond = x - np.minimum(np.maximum(x, lo), hi)          # distance past the stop, else 0
    return -k * beyond - b * x_dot * (beyond != 0.0)


def damping_forces(model: Model, qd: np.ndarray) -> np.ndarray:
    """-b qd per DOF; the step makes it implicit by adding h b to the armature."""
    return -model.damping * qd


def stage(model: Model, data):
    """Pipeline stage: data.qfrc_passive (B, nv), soft limits plus joint damping."""
    data.qfrc_passive = joint_limit_forces(model, data.q, data.qd, data.kin) + damping_forces(model, data.qd)
    return data
