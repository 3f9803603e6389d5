"""Pushes on one biped, compiled (= simkit.forces.stage: the phase triggers, then the pushes'
spatial forces, to rounding). `push_forces_batch` is for tests and benchmarks."""
from __future__ import annotations

import numpy as np

from simkit.compiled.cache import kernel
from simkit.contact_kernel import add_wrench
from simkit.kinematics_kernel import kin_row


@kernel
def init_push_state(start, phase, push_start, cycle):
    """The trigger state of one biped before its first push stage: push_start (P,) = start
    where phase (P,) is nan (time pushes), else inf (phase pushes not yet triggered);
    cycle (2,) = [nan, 0.0] (no previous gait-cycle phase: data.cycle_phase is None)."""
    for p in range(start.shape[0]):
        push_start[p] = start[p] if np.isnan(phase[p]) else np.inf
    cycle[0] = np.nan
    cycle[1] = 0.0


@kernel
def push_forces(body, force, start, duration, phase, push_start, cycle, has_control,
                ctrl_phase, stance, t, K, f):
    """One biped's pushes at time t (the step's time before integration). body (P,) int64 the
    slots' bodies (Pushes.body); force (P, 3), start, duration, phase (P,) this biped's rows of
    Pushes; trigger state (in/out, see init_push_state): push_start (P,) when each push starts
    (inf: a phase push not yet triggered), cycle (2,) [previous push stage's gait-cycle phase,
    1.0 if it holds one else 0.0]; has_control: the biped has a controller (else nothing
    triggers and the state is kept), ctrl_phase (float) and stance (int) its FSM phase and
    stance. ADDS the active pushes' spatial forces [pos x F, F] into f (nb, 6) and returns
    whether any push is active.
    = simkit.forces.stage: _triggered (cycle_phase) then push_forces. (Per biped the trigger
    logic always runs: on time pushes (phase nan) it never fires, as NumPy's batch-wide
    shortcut when every phase is nan.)"""
    P = body.shape[0]
    if has_control:
        ph = 1.0 if ctrl_phase > 1.0 else ctrl_phase          # min(phase, 1), nan kept
        now = (ph + stance) / 2.0 % 1.0
        before = cycle[0] if cycle[1] != 0.0 else now
        for p in range(P):
            ps = phase[p]
            if before <= now:
                passed = before < ps and ps <= now
            else:                                # the cycle wrapped
                passed = before < ps or ps <= now
            if passed and start[p] <= t and np.isinf(push_start[p]):
                push_start[p] = t
        cycle[0] = now
        cycle[1] = 1.0
    any_active = False
    pos = K.pos
    for p in range(P):
        s = push_start[p]
        if s <= t and t < s + duration[p]:
            any_active = True
            b = body[p]
            add_wrench(f, b, pos[b, 0], pos[b, 1], pos[b, 2], force[p, 0], force[p, 1], force[p, 2])
    return any_active


@kernel
def push_forces_batch(body, force, start, duration, phase, push_start, cycle, has_control,
                      ctrl_phase, stance, t, KB, f, active):
    """push_forces of every biped: force (B, P, 3), start, duration, phase, push_start (B, P),
    cycle (B, 2), ctrl_phase (B,) float, stance (B,) int64, f (B, nb, 6) (added into),
    active (B,) bool (written)."""
    for b in range(f.shape[0]):
        active[b] = push_forces(body, force[b], start[b], duration[b], phase[b], push_start[b],
                                cycle[b], has_control, ctrl_phase[b], stance[b], t,
                                kin_row(KB, b), f[b])
