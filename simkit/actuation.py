"""Actuation: what drives each joint, by its mode (`model.joint_mode`, from the muscle set):

* TORQUE joints take the controller's torque (data.torque) projected on their DOFs;
* PASSIVE joints take a spring–damper torque instead (`model.springs`);
* MUSCLE joints take no controller torque: the muscles crossing them act through point forces
  (data.f_muscle, filled by the muscle stage `simkit.muscle.stage` when the model has muscles).

Outputs: data.qfrc_control (B, nv) or None without a controller, data.qfrc_spring (B, nv) or
None without passive joints, and what the muscle stage sets: data.f_muscle (B, nb, 6) and
data.muscle (its state, with `take(rows)`; None after `pipeline.init`, so the muscle stage
creates it on its first call). The muscle stage reads data.torque (the feedback torques),
data.kin and params.muscle (per-biped values with `take(rows)`)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from simkit import muscle, spatial
from simkit.cache import per_model
from simkit.forces import control_forces, dof_sources
from simkit.kinematics import Kinematics
from simkit.types import Model


def torque_forces(model: Model, kin: Kinematics, torque: np.ndarray) -> np.ndarray:
    """Generalized forces (B, nv) of the controller's joint torques (B, nj, 3, world) on the
    TORQUE-mode joints; zero on the DOFs of the others."""
    return control_forces(model, kin, torque, _torque_sources)


@per_model
def _torque_sources(model: Model) -> np.ndarray:
    """forces.dof_sources with the DOFs that take no controller torque pointing at the zero."""
    src = dof_sources(model).copy()
    src[model.torque_free_v] = model.nj * 3
    return src


@per_model
def _spring_tables(model: Model) -> SimpleNamespace:
    """Constants of `spring_forces`: DOF indices, and per ball q_rest* ⊗ . as a matrix acting
    on row quaternions (x @ M = q_rest* ⊗ x), so the rest offsets are one product."""
    s = model.springs
    rest_conj = spatial.quat_conj(s.ball_rest)
    left = np.array([[spatial.quat_mul(r, e) for e in np.eye(4)] for r in rest_conj]).reshape(-1, 4, 4)
    return SimpleNamespace(v=model.scalar_v[s.scalar], iq=model.scalar_q[s.scalar],
                           bv=model.ball_v3[s.ball], joints=model.ball_joint[s.ball], rest_left=left)


def spring_forces(model: Model, q: np.ndarray, qd: np.ndarray, kin: Kinematics) -> np.ndarray:
    """Generalized forces (B, nv) of the passive-mode joints' spring–dampers (types.JointSprings);
    zero elsewhere. q (B, nq), qd (B, nv)."""
    s, t = model.springs, _spring_tables(model)
    out = np.zeros_like(qd)
    out[:, t.v] = -s.scalar_k * (q.take(t.iq, axis=1) - s.scalar_rest) - s.scalar_b * qd.take(t.v, axis=1)
    q_rel = kin.joint_quat.take(t.joints, axis=1)
    rv = spatial.quat_to_rotvec((q_rel[:, :, None, :] @ t.rest_left)[:, :, 0])
    out[:, t.bv] = -s.ball_k[:, None] * rv - s.ball_b[:, None] * qd.take(t.bv, axis=1)
    return out


def stage(model: Model, params, data):
    """Pipeline stage: controller torques on TORQUE joints, springs on PASSIVE joints, then the
    muscle stage when the model has muscles."""
    data.qfrc_control = None if data.torque is None else torque_forces(model, data.kin, data.torque)
    data.qfrc_spring = None if model.springs is None else spring_forces(model, data.q, data.qd, data.kin)
    if model.muscles is not None:
        data = muscle.stage(model, params, data)
    return data
