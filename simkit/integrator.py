"""Semi-implicit Euler: velocities first, then positions with the new velocities; the free
root and ball quaternions are integrated on SO(3) (q ⊗ exp(h ω/2)), positions and hinges
additively."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from simkit import spatial
from simkit.cache import per_model
from simkit.types import Model


@per_model
def _tables(model: Model) -> SimpleNamespace:
    """q and qd indices of the quaternions (root first, then the balls) with their local
    angular velocities, and of the additive coordinates (root position, hinge angles)."""
    return SimpleNamespace(
        quat_q=np.vstack((np.arange(3, 7), model.ball_q4)), quat_v=np.vstack((np.arange(3, 6), model.ball_v3)),
        add_q=np.r_[0, 1, 2, model.scalar_q], add_v=np.r_[0, 1, 2, model.scalar_v])


def integrate(model: Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, h: float):
    """Returns (q, qd) after one step of length h. q (B,nq), qd (B,nv), qdd (B,nv)."""
    t = _tables(model)
    qd = qd + h * qdd
    out = q.copy()
    out[:, t.add_q] += h * qd.take(t.add_v, axis=1)
    out[:, t.quat_q] = spatial.quat_integrate(q.take(t.quat_q, axis=1), qd.take(t.quat_v, axis=1), h)
    return out, qd


def stage(model: Model, data):
    """Pipeline stage: data.q, data.qd, data.t advanced by model.dt under data.qdd."""
    data.q, data.qd = integrate(model, data.q, data.qd, data.qdd, model.dt)
    data.t = data.t + model.dt
    return data
