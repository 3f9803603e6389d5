"""The compiled step loop: k steps of every biped per call (= simkit.engine.NumpySim.run).

This file only orders the stages, as `simkit.pipeline` does for the NumPy engine; each stage's
kernel lives beside its NumPy twin (`simkit.kinematics_kernel`, `simkit.contact_kernel`,
`simkit.forces_kernel`, `simkit.passive_kernel`, `simkit.dynamics_kernel`,
`simkit.integrator_kernel`, `simkit.actuation_kernel`, `simkit.muscle.kernel`, and the
controller families' `simkit.control.kernel`, `simkit.reflex_kernel`). One biped is one loop
body (`_biped`), the shape a GPU kernel with one thread per biped would take. In order:

    advance:  contact -> pushes -> limits + damping -> ABA -> integration -> controller phase
    then the turns due at the new time, and
    forward:  kinematics -> controller (torques, and excitations if it drives the muscles)
              -> torque and spring actuation -> muscles

The optional stages (controller, muscles, springs) come as records or None and are dispatched
by type (`simkit.compiled.stages`), so a step compiles per combination of the stages a model
uses. The forward stage's outputs that the next advance reads (qfrc_control, qfrc_spring,
f_muscle) are state (`SimState`), so a call may end after any forward and the next one go on;
the kinematics are recomputed at the start of a call from q, qd (the same bits).

A call runs K segments of steps (`seg`) and leaves the instant each one reaches in slot k of a
`Window` (arrays leading (K, B)): a rollout hands its monitors and objective terms K
observations at once (`simkit.rollout`), and Python runs once per window, not per observation."""
from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba.core import types
from numba.experimental import structref

from simkit.actuation_kernel import torque_forces
from simkit.compiled.cache import kernel
from simkit.compiled.optional import present
from simkit.compiled.stages import (control_advance, control_forward, control_phase, control_start,
                                    control_turn, muscle_forward, spring_forward)
from simkit.contact_kernel import contact_forces
from simkit.dynamics_kernel import aba
from simkit.forces_kernel import init_push_state, push_forces
from simkit.integrator_kernel import integrate
from simkit.kinematics_kernel import forward_kinematics
from simkit.passive_kernel import passive_forces

ModelTables = namedtuple("ModelTables", [
    "kin", "contact", "passive", "torque", "integrate", "aba",   # each stage's tables
    "dt",              # float, the step (s)
])

Pushes = namedtuple("Pushes", [
    "body",            # (P,) int64 body of each push slot (P = 0: no pushes)
    "force",           # (B, P, 3)
    "start",           # (B, P)
    "duration",        # (B, P)
    "phase",           # (B, P) nan: a push at its start time
])

Ground = namedtuple("Ground", [
    "has",             # bool: a ground frame (else the plane y = 0 with the model's friction)
    "rot",             # (B, 3, 3) ground frame -> world
    "origin",          # (B, 3)
    "mu_s", "mu_d",    # (B,)
])

SimState = namedtuple("SimState", [
    "q", "qd",                       # (B, nq), (B, nv)
    "foot_force", "foot_cop",        # (B, 2, 3) of the last contact stage
    "turn_time", "turn_heading",     # (B,) a change of desired heading due at turn_time (inf: none)
    "push_start",                    # (B, P) when each push starts (inf: not triggered)
    "cycle",                         # (B, 2) [last gait-cycle phase, 1 if set]
    "qfrc_control", "qfrc_spring",   # (B, nv) of the last forward stage
    "f_muscle",                      # (B, nb, 6)
])

Frame = namedtuple("Frame", [        # the forward stage's outputs of each biped's last step
    "torque",                        # (B, nj, 3) controller torques (0 without a controller)
    "targets",                       # (B, nj, 4) target orientations (when asked)
    "muscle",                        # (B, N_OUTPUTS, nm) simkit.muscle.kernel OUTPUT_FIELDS
])

Window = namedtuple("Window", [      # the instant each of a call's K segments reaches
    "q", "qd",                       # (K, B, nq), (K, B, nv)
    "R", "quat", "pos", "V", "vel", "joint_quat",   # as Kin, leading (K, B)
    "com", "com_vel",                # (K, B, 3)
    "torque", "targets", "muscle",   # Frame's, leading K
    "foot_force", "foot_cop",        # (K, B, 2, 3)
    "phase", "stance",               # (K, B) the controller's gait phase and stance
    "swaps",                         # (K, B) int64 stance swaps made in the segment
])

Work = namedtuple("Work", [
    "K", "aba",                                     # the kinematics and the ABA's scratch
    "f_contact", "f_applied", "f_ext",              # (nb, 6)
    "qfrc_passive", "tau", "qdd",                   # (nv,)
    "excitation",                                   # (nm,) a controller's excitations
])


@kernel(inline="always")
def _biped(M, C, MU, SP, PU, G, S, O, W, b, t, k, targets, first):
    """Biped b: k steps from time t (first: its start instead, k = 0); returns its stance
    swaps. W.K holds the kinematics of the instant reached. One body, not helpers
    per stage: an inlined helper that takes the records copies them, taking and releasing the
    reference count of each of their ~200 arrays at every step (measured: 10.4 against 8.5 µs
    a step of fWalk)."""
    q, qd, K = S.q[b], S.qd[b], W.K
    qc, qs, fm = S.qfrc_control[b], S.qfrc_spring[b], S.f_muscle[b]
    torque, mout = O.torque[b], O.muscle[b]
    foot_force, foot_cop = S.foot_force[b], S.foot_cop[b]
    g_rot, g_origin, mu_s, mu_d = G.rot[b], G.origin[b], G.mu_s[b], G.mu_d[b]
    f_contact, f_app, f_ext, tau = W.f_contact, W.f_applied, W.f_ext, W.tau
    pushes = PU.body.shape[0] > 0
    dt = M.dt
    forward_kinematics(M.kin, q, qd, K)
    if first:                                 # = pipeline.init: the start state's ground forces
        contact_forces(M.contact, K, G.has, g_rot, g_origin, mu_s, mu_d, f_contact, foot_force, foot_cop)
        control_start(C, b)
        if pushes:
            init_push_state(PU.start[b], PU.phase[b], S.push_start[b], S.cycle[b])
    swaps = 0
    tb = t
    for i in range(-1 if first else 0, k):
        if i >= 0:                            # advance: the physics of one step
            contact_forces(M.contact, K, G.has, g_rot, g_origin, mu_s, mu_d, f_contact, foot_force, foot_cop)
            f_app[:] = 0.0
            if pushes:
                ctrl_phase, ctrl_stance = control_phase(C, b)
                push_forces(PU.body, PU.force[b], PU.start[b], PU.duration[b], PU.phase[b], S.push_start[b],
                            S.cycle[b], present(C), ctrl_phase, ctrl_stance, tb, K, f_app)
            passive_forces(M.passive, q, qd, K, W.qfrc_passive)
            for j in range(tau.shape[0]):     # the order of simkit.dynamics.stage's sums
                x = W.qfrc_passive[j]
                if present(C):
                    x = x + qc[j]
                if present(SP):
                    x = x + qs[j]
                tau[j] = x
            for j in range(f_ext.shape[0]):
                for c in range(6):
                    x = f_contact[j, c] + f_app[j, c]
                    if present(MU):
                        x = x + fm[j, c]
                    f_ext[j, c] = x
            aba(M.aba, K, tau, f_ext, W.aba, W.qdd)
            integrate(M.integrate, q, qd, W.qdd, dt)
            tb = tb + dt
            if control_advance(C, b, foot_force, dt):
                swaps += 1
            forward_kinematics(M.kin, q, qd, K)
        if present(C) and S.turn_time[b] <= tb:          # = simkit.params.turned
            control_turn(C, b, S.turn_heading[b])
            S.turn_time[b] = np.inf
        # forward: the controller and the actuators of the current state
        excited = control_forward(C, b, tb, K, q, qd, foot_force, MU, mout, torque, O.targets[b],
                                  targets and i == k - 1, W.excitation)
        if present(C):
            torque_forces(M.torque, K, torque, qc)
        spring_forward(SP, q, qd, K, qs)
        muscle_forward(MU, b, K, torque, dt, fm, mout, excited, W.excitation)
    return swaps


@kernel(inline="always")
def _capture(C, S, O, K, WB, w, b, swaps):
    """Slot w of the window: biped b at the instant its segment w reached."""
    WB.q[w, b] = S.q[b]
    WB.qd[w, b] = S.qd[b]
    WB.R[w, b] = K.R
    WB.quat[w, b] = K.quat
    WB.pos[w, b] = K.pos
    WB.V[w, b] = K.V
    WB.vel[w, b] = K.vel
    WB.joint_quat[w, b] = K.joint_quat
    WB.com[w, b] = K.com
    WB.com_vel[w, b] = K.com_vel
    WB.torque[w, b] = O.torque[b]
    WB.targets[w, b] = O.targets[b]
    WB.muscle[w, b] = O.muscle[b]
    WB.foot_force[w, b] = S.foot_force[b]
    WB.foot_cop[w, b] = S.foot_cop[b]
    WB.phase[w, b], WB.stance[w, b] = control_phase(C, b)
    WB.swaps[w, b] = swaps


@structref.register
class BatchType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Batch(structref.StructRefProxy):
    """Everything a call reads, as one object: Python hands the kernels one pointer per call
    instead of unpacking every table's arrays (~0.25 µs an array)."""


BATCH_FIELDS = ("M", "C", "MU", "SP", "PU", "G", "S", "O", "W")
structref.define_proxy(Batch, BatchType, list(BATCH_FIELDS))


@kernel
def make_batch(M, C, MU, SP, PU, G, S, O, W):
    """The Batch of these records (they stay shared with the caller's namedtuples)."""
    return Batch(M, C, MU, SP, PU, G, S, O, W)


@kernel
def run(bt, ts, seg, targets, first, WB):
    """Every biped from time ts[0] (forwarded there) through K = len(seg) segments: segment w
    is seg[w] steps from time ts[w] (the time segment w - 1 reached), and leaves its instant in
    WB's slot w; targets: the controller's targets at each instant. first: instead, every
    biped's start (K = 1, seg = [0]: pipeline.init, then the turns due at t and
    pipeline.forward: the controller's start state, the start state's ground forces, the push
    triggers)."""
    # one field a statement: a tuple unpacking whose values include None loses the writes
    # into the other records' arrays (seen with Numba 0.61-0.68)
    M = bt.M
    C = bt.C
    MU = bt.MU
    SP = bt.SP
    PU = bt.PU
    G = bt.G
    S = bt.S
    O = bt.O
    W = bt.W
    for b in range(S.q.shape[0]):
        for w in range(seg.shape[0]):
            swaps = _biped(M, C, MU, SP, PU, G, S, O, W, b, ts[w], seg[w], targets, first)
            _capture(C, S, O, W.K, WB, w, b, swaps)


# the same, not cached: for batches whose records come from outside the project (see
# simkit.compiled.cache: their kernels are not in the cache key)
make_batch_uncached = kernel(make_batch.py_func, cache=False)
run_uncached = kernel(run.py_func, cache=False)
