"""An imported biped's q from the OpenSim model's coordinates (a pose of its .mot), and the
muscles' moment arms about those coordinates: what compares the import with OpenSim."""
from __future__ import annotations

import numpy as np

from simkit import spatial
from simkit.kinematics import forward_kinematics
from simkit.muscle import crossing_arms, generalized_arms, muscle_paths
from storage.interop.opensim_coords import euler_angles
from storage.interop.osim_import.skeleton import JointMap


def q_of(model, maps: tuple[JointMap, ...], names, values) -> np.ndarray:
    """Our q (T, nq) of the simkit Model of an imported biped at OpenSim coordinate values
    (T, len(names)), rad and m; coordinates not given are 0."""
    values = np.atleast_2d(np.asarray(values, float))
    col = {n: values[:, i] for i, n in enumerate(names)}
    zero = np.zeros(len(values))
    q = np.tile(model.q_ref, (len(values), 1))
    for k, jm in enumerate(maps):
        c = np.stack([col.get(n, zero) for n in jm.coordinates], axis=1)
        if jm.type == "free":
            quat = _chain(jm.axes[:3], c[:, :3])
            origin = c[:, 3:] @ np.array(jm.axes[3:])            # the OpenSim body's origin
            q[:, 3:7] = quat
            q[:, :3] = origin + spatial.quat_rotate(quat, np.broadcast_to(jm.com, origin.shape))
        elif jm.type == "ball":
            q[:, model.q_index[k - 1]] = _chain(jm.axes, c)
        else:                                # hinge: its angle; universal: (beta, alpha) = (c1, c2)
            q[:, model.q_index[k - 1]] = c
    return q


def _chain(axes, angles) -> np.ndarray:
    """(T, 4) the quaternion of R(u1, c1) R(u2, c2) ... (axes fixed in the parent frame, each
    applied after the ones before)."""
    quat = np.zeros((len(angles), 4))
    quat[:, 0] = 1.0
    for axis, a in zip(np.asarray(axes, float), np.asarray(angles).T):
        quat = spatial.quat_mul(quat, spatial.axis_angle_quat(axis, a))
    return quat


def lengths_and_arms(model, maps: tuple[JointMap, ...], q: np.ndarray, coordinates) -> tuple:
    """(l_MTU (T, nm), moment arms (T, nm, len(coordinates)) = -dl/dc) of the model's muscles at
    poses q (T, nq), about the named OpenSim coordinates of its joints (not the root's)."""
    kin = forward_kinematics(model, q, np.zeros((len(q), model.nv)))
    mm = model.muscles
    paths = muscle_paths(mm, kin)
    arms = generalized_arms(model, mm, kin, crossing_arms(mm, kin, paths))      # (T, nm, nv)
    out = np.zeros(arms.shape[:2] + (len(coordinates),))
    where = {n: (k, i) for k, jm in enumerate(maps) for i, n in enumerate(jm.coordinates)}
    for col, name in enumerate(coordinates):
        k, i = where[name]
        jm, dofs = maps[k], model.dof_index[k - 1]
        if jm.type != "ball":
            out[:, :, col] = arms[:, :, dofs[i]]
            continue
        # d(rotation)/dc_i is a rotation about R(u1, c1)...R(u_i-1, c_i-1) u_i (parent frame);
        # the ball's DOFs are the child frame's angular velocity: project on its axes there
        c = _ball_angles(jm, q[:, model.q_index[k - 1]])
        before = _chain(jm.axes[:i], c[:, :i]) if i else np.tile([1.0, 0, 0, 0], (len(q), 1))
        axis_parent = spatial.quat_rotate(before, np.broadcast_to(jm.axes[i], (len(q), 3)))
        rel = q[:, model.q_index[k - 1]]
        axis_child = spatial.quat_rotate(spatial.quat_conj(rel), axis_parent)
        out[:, :, col] = np.einsum("tmd,td->tm", arms[:, :, dofs], axis_child)
    return paths.length, out


def _ball_angles(jm: JointMap, quat: np.ndarray) -> np.ndarray:
    """(T, 3) c with R(u1, c1) R(u2, c2) R(u3, c3) = the ball's rotation."""
    return euler_angles(spatial.quat_to_mat(quat), np.array(jm.axes))
