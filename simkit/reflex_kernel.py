"""The reflex controller's excitations for one biped, compiled (= simkit.reflex: `sense` then
`excitations`; the laws in gaits.reflex). Same signals, buffer and laws; the buffer is
B-leading, (B, H, N_SIGNALS), with one head per biped (every row steps together, so the heads
agree with NumPy's one).

    reflex_tables(spec) -> ReflexTables       the batch's static indices
    reflex_batch(values) -> ReflexBatch       per-biped constants and delays in steps
    reflex_buffers(spec, B) -> ReflexBuffers  per-biped sensor history and leg state
    reflex_step(RT, RB, RS, b, K, q, qd, foot_force, mout, fmax, t, u)   u (nm,) written

As a controller family of the compiled step (`simkit.compiled.stages`), its record is a
`ReflexRecord`: SimBiCon's record (its torques drive the joints the muscles do not) and the
reflexes' tables, constants and buffers, made by `COMPILED.record`.
"""
from __future__ import annotations

import math
from collections import namedtuple
from types import SimpleNamespace

import numpy as np

from simkit.batch import take_rows
from simkit.compiled.cache import kernel
from simkit.compiled.stages import register_controller
from simkit.control import kernel as simbicon
from simkit.control.spec import MIN_SWING_FOOT_FORCE
from simkit.muscle.kernel import O_FORCE, O_LNORM
from simkit.reflex import (C, LEAN, LEAN_RATE, N_SIGNALS, PER_SIDE, SPEED, _AHEAD, _AHEAD_F, _KNEE, _KNEE_RATE,
                           _LOAD, _NM, _SPEED_F, _THIGH, _THIGH_F, _THIGH_F_RATE, _THIGH_RATE, _TRUNK_F,
                           _TRUNK_F_RATE, ReflexState)

ReflexTables = namedtuple("ReflexTables", [
    "muscles",         # (2, 10) int64 the named muscles per side (LAW_MUSCLES order; -1: absent)
    "knee_q", "knee_v",  # (2,) int64 the knees' q / qd index
    "trunk",           # int the trunk body
    "thighs", "feet",  # (2,) int64 the thigh and foot bodies per side
    "weight",          # float body weight (N)
    "H",               # int buffer rows
])
ReflexBatch = namedtuple("ReflexBatch", ["gains", "steps"])    # (B, n_constants) float / int64
ReflexBuffers = namedtuple("ReflexBuffers", [
    "history",         # (B, H, N_SIGNALS)
    "head",            # (B,) int64 newest row
    "contact",         # (B, 2) float64 1 = stance
    "since",           # (B, 2) stance start time (s)
    "takeoff",         # (B, 2) trunk lean at the last take-off
    "started",         # (B,) bool
])

# constant columns (numba reads module globals as compile-time constants)
P_BASE, P_VAS, P_TRUNK = C["prestim.base"], C["prestim.VAS"], C["prestim.trunk"]
SOL_G, SOL_D, SOLTA_G, SOLTA_D = C["SOL.gain"], C["SOL.delay"], C["SOL_TA.gain"], C["SOL_TA.delay"]
TA_G, TA_O, TA_D = C["TA.gain"], C["TA.offset"], C["TA.delay"]
GAS_G, GAS_D, VAS_G, VAS_D = C["GAS.gain"], C["GAS.delay"], C["VAS.gain"], C["VAS.delay"]
KN_G, KN_O, KN_D = C["knee.gain"], C["knee.offset"], C["knee.delay"]
TR_G, TR_R, TR_O, TR_D = C["trunk.gain"], C["trunk.rate"], C["trunk.offset"], C["trunk.delay"]
SI_G = C["swing_init.gain"]
HFL_G, HFL_O, HFL_D = C["HFL.gain"], C["HFL.offset"], C["HFL.delay"]
HH_G, HH_O, HH_D = C["HAM_HFL.gain"], C["HAM_HFL.offset"], C["HAM_HFL.delay"]
LEAN_G = C["lean.gain"]
GLU_G, GLU_D, HAM_G, HAM_D = C["GLU.gain"], C["GLU.delay"], C["HAM.gain"], C["HAM.delay"]
PL_G, PL_R, PL_O, PL_CD, PL_CV, PL_D = (C[f"place.{n}"] for n in ("gain", "rate", "offset", "cd", "cv", "delay"))
TF_G, TF_R, TF_D = C["trunk_f.gain"], C["trunk_f.rate"], C["trunk_f.delay"]
PF_G, PF_R, PF_O, PF_CD, PF_CV, PF_D = (C[f"place_f.{n}"] for n in ("gain", "rate", "offset", "cd", "cv", "delay"))
BFSH_G, FLEX_G, FLEX_O = C["BFSH.gain"], C["flexion.gain"], C["flexion.offset"]
# muscles in LAW_MUSCLES order
GLU, HFL, HAM, VAS, GAS, SOL, TA, HAB, HAD, BFSH = range(10)


def reflex_tables(spec) -> ReflexTables:
    i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)
    return ReflexTables(i64(spec.muscles), i64(spec.knee_q), i64(spec.knee_v), int(spec.trunk),
                        i64(spec.thighs), i64(spec.feet), float(spec.weight), int(spec.history))


def reflex_batch(values) -> ReflexBatch:
    return ReflexBatch(np.ascontiguousarray(values.gains, dtype=np.float64),
                       np.ascontiguousarray(values.steps, dtype=np.int64))


def reflex_buffers(H: int, B: int) -> ReflexBuffers:
    return ReflexBuffers(np.zeros((B, H, N_SIGNALS)), np.zeros(B, np.int64), np.zeros((B, 2)),
                         np.zeros((B, 2)), np.zeros((B, 2)), np.zeros(B, np.bool_))


@kernel(inline="always")
def _read(RS, b, H, head, steps, column, muscle):
    """The signal `column` of biped b `steps` steps old (muscle signals one fewer)."""
    age = steps - 1 if muscle else steps
    row = head - age
    while row < 0:
        row += H
    return RS.history[b, row, column]


@kernel(inline="always")
def _sample(RT, RS, b, row, K, q, qd, foot_force, mout, fmax, started):
    """Write the current signals into biped b's buffer row `row` (= simkit.reflex.signals)."""
    h = RS.history
    for s in range(2):
        o = s * PER_SIDE
        for j in range(_NM):
            m = RT.muscles[s, j]
            if started and m >= 0:
                h[b, row, o + j] = mout[O_FORCE, m] / fmax[m]
                h[b, row, o + _NM + j] = mout[O_LNORM, m]
            else:
                h[b, row, o + j] = 0.0
                h[b, row, o + _NM + j] = 1.0
        h[b, row, o + _KNEE] = math.pi - q[RT.knee_q[s]]
        h[b, row, o + _KNEE_RATE] = -qd[RT.knee_v[s]]
        h[b, row, o + _LOAD] = foot_force[s, 1] / RT.weight
    t = RT.trunk
    hd = 2.0 * math.atan2(K.quat[t, 2], K.quat[t, 0])         # its heading
    fx, fz = math.sin(hd), math.cos(hd)
    for s in range(2):
        o = s * PER_SIDE
        lean, rate = _lean(K, RT.thighs[s], fx, fz)           # its y axis points up
        h[b, row, o + _THIGH] = -lean
        h[b, row, o + _THIGH_RATE] = -rate
        f = RT.feet[1 - s]
        dx, dz = K.com[0] - K.pos[f, 0], K.com[2] - K.pos[f, 2]
        h[b, row, o + _AHEAD] = dx * fx + dz * fz
        sx, sz = (fz, -fx) if s == 0 else (-fz, fx)          # out to this leg's side (y x forward: left)
        lean, rate = _lean(K, t, sx, sz)
        h[b, row, o + _TRUNK_F] = lean
        h[b, row, o + _TRUNK_F_RATE] = rate
        lean, rate = _lean(K, RT.thighs[s], sx, sz)
        h[b, row, o + _THIGH_F] = -lean
        h[b, row, o + _THIGH_F_RATE] = -rate
        h[b, row, o + _AHEAD_F] = dx * sx + dz * sz
        h[b, row, o + _SPEED_F] = K.com_vel[0] * sx + K.com_vel[2] * sz
    lean, rate = _lean(K, t, fx, fz)
    h[b, row, LEAN] = lean
    h[b, row, LEAN_RATE] = rate
    h[b, row, SPEED] = K.com_vel[0] * fx + K.com_vel[2] * fz


@kernel(inline="always")
def _lean(K, body, fx, fz):
    """(= simkit.reflex.lean_of) the lean of `body`'s y axis toward the heading (fx, 0, fz),
    and its rate about y x forward (K.V is [omega; v])."""
    ux, uy, uz = K.R[body, 0, 1], K.R[body, 1, 1], K.R[body, 2, 1]
    w = K.V[body]
    return math.atan2(ux * fx + uz * fz, uy), w[0] * fz + w[2] * -fx


@kernel(inline="always")
def _pos(x):
    return x if x > 0.0 else 0.0


@kernel
def reflex_step(RT, RB, RS, b, K, q, qd, foot_force, mout, fmax, t, u):
    """Sense at time t, then biped b's excitations u (nm,) (= simkit.reflex.sense, excitations);
    mout (N_OUTPUTS, nm) the previous muscle step's outputs, fmax (nm,) biped b's Fmax."""
    H = RT.H
    started = RS.started[b]
    if started:
        head = RS.head[b] + 1
        if head >= H:
            head = 0
    else:
        head = 0
    _sample(RT, RS, b, head, K, q, qd, foot_force, mout, fmax, started)
    if not started:
        for r in range(1, H):
            for c in range(N_SIGNALS):
                RS.history[b, r, c] = RS.history[b, 0, c]
    RS.head[b] = head
    g, st = RB.gains[b], RB.steps[b]
    lean_now = _read(RS, b, H, head, st[TR_D], LEAN, False)
    for s in range(2):
        c = 1.0 if foot_force[s, 1] > MIN_SWING_FOOT_FORCE else 0.0
        was = RS.contact[b, s] if started else c
        if c == 1.0 and was == 0.0:
            RS.since[b, s] = t
        if started:
            if was == 1.0 and c == 0.0:
                RS.takeoff[b, s] = lean_now
        else:
            RS.takeoff[b, s] = lean_now
        RS.contact[b, s] = c
    RS.started[b] = True
    s0 = g[P_BASE]
    for m in range(u.shape[0]):
        u[m] = s0
    pd = g[TR_G] * (lean_now - g[TR_O]) + g[TR_R] * _read(RS, b, H, head, st[TR_D], LEAN_RATE, False)
    both = RS.contact[b, 0] == 1.0 and RS.contact[b, 1] == 1.0
    for s in range(2):
        o = s * PER_SIDE
        mu = RT.muscles[s]
        ta = s0 + g[TA_G] * _pos(_read(RS, b, H, head, st[TA_D], o + _NM + TA, True) - g[TA_O])
        if RS.contact[b, s] == 1.0:
            trailing = 1.0 if (both and RS.since[b, s] < RS.since[b, 1 - s]) else 0.0
            load = _read(RS, b, H, head, st[TR_D], o + _LOAD, False)
            phi = _read(RS, b, H, head, st[KN_D], o + _KNEE, False)
            rising = 1.0 if _read(RS, b, H, head, st[KN_D], o + _KNEE_RATE, False) > 0 else 0.0
            sol = _read(RS, b, H, head, st[SOL_D], o + SOL, True)
            u[mu[SOL]] = s0 + g[SOL_G] * sol
            u[mu[TA]] = ta - g[SOLTA_G] * _read(RS, b, H, head, st[SOLTA_D], o + SOL, True)
            u[mu[GAS]] = s0 + g[GAS_G] * _read(RS, b, H, head, st[GAS_D], o + GAS, True)
            u[mu[VAS]] = (g[P_VAS] + g[VAS_G] * _read(RS, b, H, head, st[VAS_D], o + VAS, True)
                          - g[KN_G] * _pos(phi - g[KN_O]) * rising)
            u[mu[GLU]] = g[P_TRUNK] + _pos(pd) * load - g[SI_G] * trailing
            u[mu[HAM]] = g[P_TRUNK] + _pos(pd) * load
            u[mu[HFL]] = g[P_TRUNK] + _pos(-pd) * load + g[SI_G] * trailing
            pd_f = (g[TF_G] * _read(RS, b, H, head, st[TF_D], o + _TRUNK_F, False)
                    + g[TF_R] * _read(RS, b, H, head, st[TF_D], o + _TRUNK_F_RATE, False))
            trunk_f = pd_f * _read(RS, b, H, head, st[TF_D], o + _LOAD, False)
            if mu[HAB] >= 0:
                u[mu[HAB]] = s0 + _pos(-trunk_f)
            if mu[HAD] >= 0:
                u[mu[HAD]] = s0 + _pos(trunk_f)
            if mu[BFSH] >= 0:
                u[mu[BFSH]] = s0 + g[BFSH_G] * _pos(phi - g[KN_O])
        else:
            target = (g[PL_O] + g[PL_CD] * _read(RS, b, H, head, st[PL_D], o + _AHEAD, False)
                      + g[PL_CV] * _read(RS, b, H, head, st[PL_D], SPEED, False))
            place = (g[PL_G] * (target - _read(RS, b, H, head, st[PL_D], o + _THIGH, False))
                     - g[PL_R] * _read(RS, b, H, head, st[PL_D], o + _THIGH_RATE, False))
            u[mu[HFL]] = (s0 + g[HFL_G] * _pos(_read(RS, b, H, head, st[HFL_D], o + _NM + HFL, True) - g[HFL_O])
                          - g[HH_G] * _pos(_read(RS, b, H, head, st[HH_D], o + _NM + HAM, True) - g[HH_O])
                          + g[LEAN_G] * (RS.takeoff[b, s] - g[TR_O]) + _pos(place))
            u[mu[GLU]] = s0 + g[GLU_G] * _read(RS, b, H, head, st[GLU_D], o + GLU, True) + _pos(-place)
            u[mu[HAM]] = s0 + g[HAM_G] * _read(RS, b, H, head, st[HAM_D], o + HAM, True)
            u[mu[TA]] = ta
            u[mu[SOL]] = s0
            u[mu[GAS]] = s0
            u[mu[VAS]] = s0
            target_f = (g[PF_O] + g[PF_CD] * _read(RS, b, H, head, st[PF_D], o + _AHEAD_F, False)
                        + g[PF_CV] * _read(RS, b, H, head, st[PF_D], o + _SPEED_F, False))
            place_f = (g[PF_G] * (target_f - _read(RS, b, H, head, st[PF_D], o + _THIGH_F, False))
                       - g[PF_R] * _read(RS, b, H, head, st[PF_D], o + _THIGH_F_RATE, False))
            if mu[HAB] >= 0:
                u[mu[HAB]] = s0 + _pos(place_f)
            if mu[HAD] >= 0:
                u[mu[HAD]] = s0 + _pos(-place_f)
            if mu[BFSH] >= 0:
                phi = _read(RS, b, H, head, st[KN_D], o + _KNEE, False)
                flexing = 1.0 if _read(RS, b, H, head, st[KN_D], o + _KNEE_RATE, False) < 0 else 0.0
                u[mu[BFSH]] = s0 + g[FLEX_G] * _pos(phi - g[FLEX_O]) * flexing
    for m in range(u.shape[0]):
        u[m] = min(max(u[m], 0.0), 1.0)


# ---------------------------------------------------------------- the family's compiled record

ReflexRecord = namedtuple("ReflexRecord", [
    "simbicon",        # simkit.control.kernel.SimbiconRecord
    "T",               # ReflexTables
    "P",               # ReflexBatch (B rows)
    "S",               # ReflexBuffers (B rows)
])


class ReflexCompiled:
    """The Python side of the reflexes on the compiled engine: record, rows, state."""
    gives_torque = True

    def record(self, model, spec, values, B: int) -> ReflexRecord:
        T = reflex_tables(spec)
        return ReflexRecord(simbicon.COMPILED.record(model, spec.simbicon, values.simbicon, B),
                            T, reflex_batch(values), reflex_buffers(T.H, B))

    def take(self, C: ReflexRecord, rows) -> ReflexRecord:
        return C._replace(simbicon=simbicon.COMPILED.take(C.simbicon, rows), P=take_rows(C.P, rows),
                          S=take_rows(C.S, rows))

    def state(self, C: ReflexRecord, t: float):
        S = C.S
        return ReflexState(simbicon.COMPILED.state(C.simbicon, t), S.history.transpose(1, 0, 2).copy(),
                           int(S.head[0]) if len(S.head) else 0, S.contact == 1.0, S.since.copy(),
                           S.takeoff.copy(), t, True)

    def desired_heading(self, C: ReflexRecord):
        return C.simbicon.P.desired_heading


COMPILED = ReflexCompiled()


@kernel(inline="always")
def start(C, b):
    simbicon.start(C.simbicon, b)


@kernel(inline="always")
def forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u):
    """SimBiCon's torques, then the reflexes' excitations from the last muscle step's outputs."""
    simbicon.forward(C.simbicon, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u)
    reflex_step(C.T, C.P, C.S, b, K, q, qd, foot_force, mout, MU.P.fmax[b], t, u)
    return True


@kernel(inline="always")
def advance(C, b, foot_force, dt):
    return simbicon.advance(C.simbicon, b, foot_force, dt)


@kernel(inline="always")
def phase(C, b):
    return simbicon.phase(C.simbicon, b)


@kernel(inline="always")
def turn(C, b, heading):
    simbicon.turn(C.simbicon, b, heading)


register_controller(ReflexRecord, SimpleNamespace(start=start, forward=forward, advance=advance,
                                                  phase=phase, turn=turn))
