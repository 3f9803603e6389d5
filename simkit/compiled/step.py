"""The compiled step loop: k steps of every biped per call (= simkit.engine.NumpySim.run).

One biped is one loop body (`_biped`), the shape a GPU kernel with one thread per biped
would take. In order, as `simkit.pipeline` (its docstring gives SimBiCon's reasons):

    advance:  contact -> pushes -> limits + damping -> ABA -> integration -> FSM phase advance
    then the turns due at the new time, and
    forward:  kinematics -> controller torques -> torque / spring actuation -> the reflexes'
              excitations (a reflex controller) -> muscle actuation

The forward stage's outputs that the next advance reads (qfrc_control, qfrc_spring, f_muscle)
are state (`SimState`), so a call may end after any forward and the next one go on; the
kinematics are recomputed at the start of a call from q, qd (the same bits)."""
from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba.core import types
from numba.experimental import structref

from simkit.compiled.aba import aba
from simkit.compiled.cache import kernel
from simkit.compiled.kin import forward_kinematics
from simkit.compiled.muscles import muscle_step
from simkit.compiled.physics import (contact_forces, init_push_state, integrate, passive_forces,
                                     push_forces, spring_forces, torque_forces)
from simkit.compiled.reflex import reflex_step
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
    "excitation",                                   # (nm,) the reflexes' excitations
])

Flags = namedtuple("Flags", ["control", "muscles", "springs", "pushes", "ground", "reflex"])


@kernel(inline="always")
def _biped(M, CT, CB, MT, MB, MS, RT, RB, RS, PU, G, S, O, W, b, t, k, targets, fl, first):
    """Biped b: k steps from time t (first: its start instead, k = 0)."""
    K = W.K
    q, qd = S.q[b], S.qd[b]
    foot_force, foot_cop, strength = S.foot_force[b], S.foot_cop[b], S.strength[b]
    qc, qs, fm = S.qfrc_control[b], S.qfrc_spring[b], S.f_muscle[b]
    torque, target, mout = O.torque[b], O.targets[b], O.muscle[b]
    g_rot, g_origin, mu_s, mu_d = G.rot[b], G.origin[b], G.mu_s[b], G.mu_d[b]
    p_force, p_start, p_duration, p_phase = PU.force[b], PU.start[b], PU.duration[b], PU.phase[b]
    push_start, cycle = S.push_start[b], S.cycle[b]
    f_contact, f_app, f_ext, tau = W.f_contact, W.f_applied, W.f_ext, W.tau
    st, ph, sn, tm = S.fsm_state[b], S.phase[b], S.stance[b], S.time[b]
    dt = M.dt
    forward_kinematics(M.kin, q, qd, K)
    if first:                                 # = pipeline.init: the start state's ground forces
        contact_forces(M.contact, K, fl.ground, g_rot, g_origin, mu_s, mu_d, f_contact, foot_force, foot_cop)
        if fl.control:
            st, ph, sn, tm = init_control(CT, strength)
        if fl.pushes:
            init_push_state(p_start, p_phase, push_start, cycle)
    swaps = 0
    tb = t
    for i in range(-1 if first else 0, k):
        if i >= 0:                            # advance: the physics of one step
            contact_forces(M.contact, K, fl.ground, g_rot, g_origin, mu_s, mu_d, f_contact, foot_force, foot_cop)
            f_app[:] = 0.0
            if fl.pushes:
                push_forces(PU.body, p_force, p_start, p_duration, p_phase, push_start, cycle,
                            fl.control, ph, sn, tb, K, f_app)
            passive_forces(M.passive, q, qd, K, W.qfrc_passive)
            for j in range(tau.shape[0]):     # the order of simkit.dynamics.stage's sums
                x = W.qfrc_passive[j]
                if fl.control:
                    x = x + qc[j]
                if fl.springs:
                    x = x + qs[j]
                tau[j] = x
            for j in range(f_ext.shape[0]):
                for c in range(6):
                    x = f_contact[j, c] + f_app[j, c]
                    if fl.muscles:
                        x = x + fm[j, c]
                    f_ext[j, c] = x
            aba(M.aba, K, tau, f_ext, W.aba, W.qdd)
            integrate(M.integrate, q, qd, W.qdd, dt)
            tb = tb + dt
            if fl.control:
                st, ph, sn, tm, swapped = advance_control(CT, CB, b, st, ph, sn, tm, foot_force, dt)
                if swapped:
                    swaps += 1
            forward_kinematics(M.kin, q, qd, K)
        if fl.control and S.turn_time[b] <= tb:          # = simkit.params.turned
            CB.desired_heading[b] = S.turn_heading[b]
            S.turn_time[b] = np.inf
        # forward: the controller and the actuators of the current state
        if fl.control:
            compute_torques(CT, CB, b, st, ph, sn, strength, K, foot_force, torque, target,
                            targets and i == k - 1, W.control)
            torque_forces(M.torque, K, torque, qc)
        if fl.springs:
            spring_forces(M.springs, q, qd, K, qs)
        if fl.reflex:                         # the muscle outputs still are the last step's
            reflex_step(RT, RB, RS, b, K, q, qd, foot_force, mout, MB.fmax[b], tb, W.excitation)
        if fl.muscles:
            muscle_step(MT, MB, b, MS, K, torque, dt, fm, mout, W.muscle, fl.reflex, W.excitation)
    S.fsm_state[b], S.phase[b], S.stance[b], S.time[b] = st, ph, sn, tm
    S.swaps[b] = swaps
    _frame(W, O, b)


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


@structref.register
class BatchType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Batch(structref.StructRefProxy):
    """Everything a call reads, as one object: Python hands the kernels one pointer per call
    instead of unpacking every table's arrays (~0.25 µs an array)."""


BATCH_FIELDS = ("M", "CT", "CB", "MT", "MB", "MS", "RT", "RB", "RS", "PU", "G", "S", "O", "W", "fl")
structref.define_proxy(Batch, BatchType, list(BATCH_FIELDS))


@kernel
def make_batch(M, CT, CB, MT, MB, MS, RT, RB, RS, PU, G, S, O, W, fl):
    """The Batch of these records (they stay shared with the caller's namedtuples)."""
    return Batch(M, CT, CB, MT, MB, MS, RT, RB, RS, PU, G, S, O, W, fl)


@kernel
def run(bt, t, k, targets, first=False):
    """k steps of every biped from time t (each forwarded at t); S.swaps (B,) counts the
    stance swaps; targets: the controller's targets at the last instant. first: instead, every
    biped's start (= pipeline.init, then the turns due at t and pipeline.forward: the
    controller's start state, the start state's ground forces, the push triggers)."""
    M, CT, CB, MT, MB, MS, RT, RB, RS = bt.M, bt.CT, bt.CB, bt.MT, bt.MB, bt.MS, bt.RT, bt.RB, bt.RS
    PU, G, S, O, W, fl = bt.PU, bt.G, bt.S, bt.O, bt.W, bt.fl          # loaded once
    for b in range(S.q.shape[0]):
        _biped(M, CT, CB, MT, MB, MS, RT, RB, RS, PU, G, S, O, W, b, t, k, targets, fl, first)
