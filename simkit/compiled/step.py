"""The compiled step loop: k steps of every biped per call (= simkit.engine.NumpySim.run).

One biped is one loop body (`_biped`), the shape a GPU kernel with one thread per biped
would take. In order, as `simkit.pipeline` (its docstring gives SimBiCon's reasons):

    advance:  contact -> pushes -> limits + damping -> ABA -> integration -> FSM phase advance
    then the turns due at the new time, and
    forward:  kinematics -> controller torques -> torque / spring / muscle actuation

The forward stage's outputs that the next advance reads (qfrc_control, qfrc_spring, f_muscle)
are state (`SimState`), so a call may end after any forward and the next one go on; the
kinematics are recomputed at the start of a call from q, qd (the same bits)."""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from simkit.compiled.aba import aba
from simkit.compiled.cache import kernel
from simkit.compiled.kin import forward_kinematics
from simkit.compiled.muscles import muscle_step
from simkit.compiled.physics import (contact_forces, init_push_state, integrate, passive_forces,
                                     push_forces, spring_forces, torque_forces)
from simkit.compiled.simbicon import advance_control, compute_torques, init_control

ModelTables = namedtuple("ModelTables", [
    "kin", "contact", "passive", "springs", "torque", "integrate", "aba",   # each module's tables
    "dt",              # float, the step (s)
])

Pushes = namedtuple("Pushes", [
    "body",            # (P,) int64 body of each push slot
    "force",           # (B, P, 3)
    "start",           # (B, P)
    "duration",        # (B, P)
    "phase",           # (B, P) nan: a push at its start time
])

Ground = namedtuple("Ground", [
    "rot",             # (B, 3, 3) ground frame -> world
    "origin",          # (B, 3)
    "mu_s", "mu_d",    # (B,)
])

SimState = namedtuple("SimState", [
    "q", "qd",                       # (B, nq), (B, nv)
    "foot_force", "foot_cop",        # (B, 2, 3) of the last contact stage
    "fsm_state", "stance",           # (B,) int64
    "phase", "time",                 # (B,) FSM phase and seconds in the state
    "strength",                      # (B, nj) persistent joint strengths
    "turn_time", "turn_heading",     # (B,) a change of desired heading due at turn_time (inf: none)
    "push_start",                    # (B, P) when each push starts (inf: not triggered)
    "cycle",                         # (B, 2) [last gait-cycle phase, 1 if set]
    "qfrc_control", "qfrc_spring",   # (B, nv) of the last forward stage
    "f_muscle",                      # (B, nb, 6)
    "swaps",                         # (B,) int64 stance swaps made by the last call
])

Frame = namedtuple("Frame", [        # what a call leaves for the observation, fresh each call
    "R", "quat", "pos", "V", "vel", "joint_quat",   # as Kin, leading B
    "com", "com_vel",                # (B, 3)
    "torque",                        # (B, nj, 3) controller torques (0 without a controller)
    "targets",                       # (B, nj, 4) target orientations (when asked)
    "muscle",                        # (B, 12, nm) simkit.compiled.muscles OUTPUT_FIELDS
])

Work = namedtuple("Work", [
    "K", "aba", "control", "muscle",                # the modules' scratch
    "f_contact", "f_applied", "f_ext",              # (nb, 6)
    "qfrc_passive", "tau", "qdd",                   # (nv,)
])

Flags = namedtuple("Flags", ["control", "muscles", "springs", "pushes", "ground"])


@kernel(inline="always")
def _advance(M, CT, CB, PU, G, S, W, b, t, fl):
    """The physics of one step of biped b at time t from its forwarded state (W.K)."""
    K = W.K
    contact_forces(M.contact, K, fl.ground, G.rot[b], G.origin[b], G.mu_s[b], G.mu_d[b],
                   W.f_contact, S.foot_force[b], S.foot_cop[b])
    f_app = W.f_applied
    f_app[:] = 0.0
    if fl.pushes:
        push_forces(PU.body, PU.force[b], PU.start[b], PU.duration[b], PU.phase[b],
                    S.push_start[b], S.cycle[b], fl.control, S.phase[b], S.stance[b], t, K, f_app)
    passive_forces(M.passive, S.q[b], S.qd[b], K, W.qfrc_passive)
    qc, qs, tau = S.qfrc_control[b], S.qfrc_spring[b], W.tau
    for i in range(tau.shape[0]):             # the order of simkit.dynamics.stage's sums
        x = W.qfrc_passive[i]
        if fl.control:
            x = x + qc[i]
        if fl.springs:
            x = x + qs[i]
        tau[i] = x
    fm, f_ext = S.f_muscle[b], W.f_ext
    for i in range(f_ext.shape[0]):
        for c in range(6):
            x = W.f_contact[i, c] + f_app[i, c]
            if fl.muscles:
                x = x + fm[i, c]
            f_ext[i, c] = x
    aba(M.aba, K, tau, f_ext, W.aba, W.qdd)
    integrate(M.integrate, S.q[b], S.qd[b], W.qdd, M.dt)
    if fl.control:
        st, ph, sn, tm, swapped = advance_control(CT, CB, b, S.fsm_state[b], S.phase[b], S.stance[b],
                                                  S.time[b], S.foot_force[b], M.dt)
        S.fsm_state[b], S.phase[b], S.stance[b], S.time[b] = st, ph, sn, tm
        if swapped:
            S.swaps[b] += 1


@kernel(inline="always")
def _forward(M, CT, CB, MT, MB, MS, S, O, W, b, targets, fl):
    """The stages of biped b's current state: kinematics, torques, actuation."""
    q, qd, K = S.q[b], S.qd[b], W.K
    forward_kinematics(M.kin, q, qd, K)
    torque = O.torque[b]
    if fl.control:
        compute_torques(CT, CB, b, S.fsm_state[b], S.phase[b], S.stance[b], S.strength[b], K,
                        S.foot_force[b], torque, O.targets[b], targets, W.control)
        torque_forces(M.torque, K, torque, S.qfrc_control[b])
    if fl.springs:
        spring_forces(M.springs, q, qd, K, S.qfrc_spring[b])
    if fl.muscles:
        muscle_step(MT, MB, b, MS, K, torque, M.dt, S.f_muscle[b], O.muscle[b], W.muscle)


@kernel(inline="always")
def _turn(CB, S, b, t):
    if S.turn_time[b] <= t:                   # = simkit.params.turned
        CB.desired_heading[b] = S.turn_heading[b]
        S.turn_time[b] = np.inf


@kernel(inline="always")
def _frame(W, O, b):
    K = W.K
    O.R[b] = K.R
    O.quat[b] = K.quat
    O.pos[b] = K.pos
    O.V[b] = K.V
    O.vel[b] = K.vel
    O.joint_quat[b] = K.joint_quat
    O.com[b] = K.com
    O.com_vel[b] = K.com_vel


@kernel
def start(M, CT, CB, MT, MB, MS, PU, G, S, O, W, t, targets, fl):
    """Every biped's start (= pipeline.init, then the turns due at t and pipeline.forward):
    the controller's start state, the ground forces of the start state, the push triggers."""
    for b in range(S.q.shape[0]):
        forward_kinematics(M.kin, S.q[b], S.qd[b], W.K)
        contact_forces(M.contact, W.K, fl.ground, G.rot[b], G.origin[b], G.mu_s[b], G.mu_d[b],
                       W.f_contact, S.foot_force[b], S.foot_cop[b])
        if fl.control:
            st, ph, sn, tm = init_control(CT, S.strength[b])
            S.fsm_state[b], S.phase[b], S.stance[b], S.time[b] = st, ph, sn, tm
        if fl.pushes:
            init_push_state(PU.start[b], PU.phase[b], S.push_start[b], S.cycle[b])
        if fl.control:
            _turn(CB, S, b, t)
        _forward(M, CT, CB, MT, MB, MS, S, O, W, b, targets, fl)
        _frame(W, O, b)


@kernel
def run(M, CT, CB, MT, MB, MS, PU, G, S, O, W, t, k, targets, fl):
    """k steps of every biped from time t (each forwarded at t); S.swaps (B,) counts the
    stance swaps; targets: the controller's targets at the last instant."""
    for b in range(S.q.shape[0]):
        S.swaps[b] = 0
        forward_kinematics(M.kin, S.q[b], S.qd[b], W.K)
        tb = t
        for i in range(k):
            _advance(M, CT, CB, PU, G, S, W, b, tb, fl)
            tb = tb + M.dt
            if fl.control:
                _turn(CB, S, b, tb)
            _forward(M, CT, CB, MT, MB, MS, S, O, W, b, targets and i == k - 1, fl)
        _frame(W, O, b)
