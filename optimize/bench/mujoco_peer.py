"""MuJoCo, the speed peer of `musclegait bench`, on the same biped exported to MJCF
(`simkit.mjcf`): bare `mj_step` from our standing start, and MuJoCo stepping one biped under
our SimBiCon controller computed per step in Python (what a MyoAssist-style user would build).

Rates are biped-steps per second of process CPU time (one BLAS thread), medians of repeats;
contacts are the mean number of active contacts per step (MuJoCo's `ncon`)."""
from __future__ import annotations

import statistics
import time

import numpy as np

from simkit import build, control, kinematics
from simkit.actuation import torque_forces
from simkit.mjcf import to_mjcf
from simkit.params import make_params
from simkit.state import from_gait_state


def coordinate_maps(model, mj) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays: our q[i] = MuJoCo qpos[qmap[i]], our qd[i] = MuJoCo qvel[vmap[i]].
    Same conventions (free joint: world linear, local angular velocity; w-first quaternions;
    a universal joint = hinge b then hinge a), but MuJoCo orders joints depth-first."""
    import mujoco
    qmap, vmap = np.zeros(model.nq, int), np.zeros(model.nv, int)
    root = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, "root")
    qmap[:7] = mj.jnt_qposadr[root] + np.arange(7)
    vmap[:6] = mj.jnt_dofadr[root] + np.arange(6)
    for k, name in enumerate(model.joint_names):
        parts = [name] if mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0 else [name + "_b", name + "_a"]
        ids = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, p) for p in parts]
        qs, vs = [mj.jnt_qposadr[i] for i in ids], [mj.jnt_dofadr[i] for i in ids]
        sl = model.q_index[k]
        if len(parts) == 1 and sl.stop - sl.start == 4:
            qmap[sl], vmap[model.dof_index[k]] = qs[0] + np.arange(4), vs[0] + np.arange(3)
        else:
            qmap[sl], vmap[model.dof_index[k][:len(parts)]] = qs, vs
    return qmap, vmap


def _peer(model, **mjcf):
    import mujoco
    mj = mujoco.MjModel.from_xml_string(to_mjcf(model, **mjcf))
    return mj, coordinate_maps(model, mj)


def bare(model, q0: np.ndarray, steps: int, repeat: int, *, stiffness: float, damping: float) -> dict:
    """mj_step of the biped with joint springs toward the reference pose, from our start
    state q0 (nq,) at rest: {steps_per_s, contacts}."""
    import mujoco
    mj, (qmap, vmap) = _peer(model, stiffness=stiffness, damping=damping)
    rates, contacts = [], []
    for _ in range(repeat):
        data = mujoco.MjData(mj)
        data.qpos[qmap] = q0
        t0 = time.process_time()
        for _ in range(steps):
            mujoco.mj_step(mj, data)
        rates.append(steps / (time.process_time() - t0))
    data = mujoco.MjData(mj)                            # the same steps, untimed, counted
    data.qpos[qmap] = q0
    for _ in range(steps):
        mujoco.mj_step(mj, data)
        contacts.append(data.ncon)
    return {"steps_per_s": statistics.median(rates), "contacts": float(np.mean(contacts))}


def with_controller(gait, steps: int, repeat: int) -> dict:
    """One torque-actuated biped stepped by MuJoCo, our SimBiCon controller computed every
    step by our code at B = 1 (its inputs from our kinematics of MuJoCo's state, the foot
    forces from MuJoCo's contacts of the step before, as SimBiCon reads them):
    {steps_per_s, contacts, distance (m, the pelvis's forward travel)}."""
    import mujoco
    model = build(gait)
    mj, (qmap, vmap) = _peer(model)
    foot_of_body = np.full(model.nb, -1)
    for side, bodies in enumerate(model.foot_bodies):
        foot_of_body[bodies] = side
    mj_body = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, n) for n in model.body_names]
    side_of_geom = np.full(mj.ngeom, -1)
    for b, mb in enumerate(mj_body):
        side_of_geom[mj.geom_bodyid == mb] = foot_of_body[b]
    start = from_gait_state(model, gait.controller.start)
    force6 = np.zeros(6)

    def run(timed: bool):
        params = make_params(model, [gait.controller])
        spec, cparams = params.control_spec, params.control
        cstate = control.init_control(spec, cparams, 1)
        data = mujoco.MjData(mj)
        data.qpos[qmap], data.qvel[vmap] = start.q[0], start.qd[0]
        foot_force = np.zeros((1, 2, 3))
        contacts = []
        t0 = time.process_time()
        for _ in range(steps):
            q, qd = data.qpos[qmap][None], data.qvel[vmap][None]
            kin = kinematics.forward_kinematics(model, q, qd)
            com, com_vel = kinematics.center_of_mass(model, kin)
            inputs = control.ControlInputs(kin.quat, kin.omega, kin.pos, com, com_vel, foot_force, kin.R)
            torque, _ = control.compute_torques(spec, cparams, cstate, inputs, targets=False)
            data.qfrc_applied[vmap] = torque_forces(model, kin, torque)[0]
            mujoco.mj_step(mj, data)
            foot_force = np.zeros((1, 2, 3))
            for i in range(data.ncon):                   # ground on foot: +F on geom2's body
                con = data.contact[i]
                for geom, sign in ((con.geom2, 1.0), (con.geom1, -1.0)):
                    side = side_of_geom[geom]
                    if side >= 0:
                        mujoco.mj_contactForce(mj, data, i, force6)
                        foot_force[0, side] += sign * (con.frame.reshape(3, 3).T @ force6[:3])
            cstate, _ = control.advance_control(spec, cparams, cstate, foot_force, model.dt)
            if not timed:
                contacts.append(data.ncon)
        rate = steps / (time.process_time() - t0)
        return rate, contacts, float(data.qpos[qmap[2]] - start.q[0, 2])

    rates = [run(True)[0] for _ in range(repeat)]
    _, contacts, distance = run(False)
    return {"steps_per_s": statistics.median(rates), "contacts": float(np.mean(contacts)), "distance": distance}
