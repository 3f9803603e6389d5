"""The muscle stage, vectorized over B bipeds x nm muscles (report §5, steps 1–8).

Per step, from the controller's feedback torques tau~ (B, nj, 3; on each joint's child):
  arms r at every crossing -> desired force F~ = combine_k (r_k . tau~_k)/|r_k|^2 -> desired
  activation a~ = clamp(F~/Fmax, 0, 1) -> excitation u = a~(t - delay) (ring buffer) ->
  activation a += c_a h (u - a) -> fibre length/velocity from the tendon model -> Hill force
  F = Fmax (a f_al f_v + f_pl) >= 0 -> equal and opposite point forces along the path.

A controller that gives excitations itself (data.excitation, `simkit.controllers`) replaces the
first four steps: u is its excitation, as given (its delays are the controller's).

Start: the first step fills the delay buffer with its a~ and sets a = a~ (the muscles start
in equilibrium with the controller's first demand, not slack); elastic tendons start at their
fibre-tendon equilibrium at that activation.

Tendon models per muscle (MuscleModel.tendons): the report's switching and rigid tendons with
`curves` (Lee et al. 2014), and Millard et al. 2013's elastic and inextensible ones with their
curves and pennation (`simkit.muscle.elastic`); a set of only the report's runs the code it
always ran."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit import batch
from simkit.muscle import curves, elastic
from simkit.muscle.model import CLIP, MEAN, POSITIVE, RIGID, SWITCHING, TENDON  # noqa: F401 (the compiled stage reads them here)
from simkit.muscle.paths import component_dot, crossing_arms, muscle_paths, path_wrenches



@dataclass
class MuscleParams:
    """Per-biped muscle properties, (B, nm) each: Fmax (N), l_opt and l_slack (m), and the
    pennation angle at l_opt (rad; None = 0: only Millard muscles have it)."""
    fmax: np.ndarray
    l_opt: np.ndarray
    l_slack: np.ndarray
    pennation: np.ndarray | None = None

    @classmethod
    def defaults(cls, mm, B: int) -> MuscleParams:
        return cls(*(np.tile(v, (B, 1)) for v in (mm.fmax, mm.l_opt, mm.l_slack, mm.pennation)))

    @classmethod
    def of(cls, mm, muscle_sets) -> MuscleParams:
        """Per-biped values from one MuscleSet per biped, each holding the model's muscles with
        the model's tendon models."""
        rows = []
        for mset in muscle_sets:
            by_name = {m.name: m for m in mset.muscles}
            missing = [n for n in mm.names if n not in by_name]
            if missing:
                raise ValueError(f"muscle set {mset.name!r} lacks the model's muscles {missing[:3]}")
            other = [n for n, code in zip(mm.names, mm.tendons)
                     if TENDON.get(mset.tendon_of(by_name[n])) != code]
            if other:
                raise ValueError(f"muscle set {mset.name!r}: muscle {other[0]!r} has another "
                                 f"tendon model than the model's")
            rows.append([[by_name[n].fmax for n in mm.names], [by_name[n].l_opt for n in mm.names],
                         [by_name[n].l_slack for n in mm.names],
                         [np.radians(by_name[n].pennation_deg) for n in mm.names]])
        values = np.array(rows, float)                                     # (B, 4, nm)
        return cls(values[:, 0], values[:, 1], values[:, 2], values[:, 3])

    def take(self, rows) -> MuscleParams:
        return MuscleParams(self.fmax[rows], self.l_opt[rows], self.l_slack[rows],
                            None if self.pennation is None else self.pennation[rows])


@dataclass
class MuscleState:
    """history (H, nm, B) desired activations of the last H steps, written at `head` (shared by
    the batch: every row steps together; batch last, so a delayed read copies whole rows);
    activation (B, nm); started: the buffer is filled; fibre_length (B, nm): l_CE (m) of the
    elastic-tendon muscles (NaN in the others' columns), None until their first step."""
    history: np.ndarray
    head: int
    activation: np.ndarray
    started: bool = False
    fibre_length: np.ndarray | None = None

    @classmethod
    def initial(cls, mm, B: int) -> MuscleState:
        return cls(np.zeros((mm.history, mm.nm, B)), 0, np.zeros((B, mm.nm)))

    def take(self, rows) -> MuscleState:
        return MuscleState(self.history[..., rows], self.head, self.activation[rows], self.started,
                           None if self.fibre_length is None else self.fibre_length[rows])


@dataclass
class MuscleOutputs:
    """What one step computed, (B, nm) each: for recording, objectives and energetics."""
    desired: np.ndarray          # a~, desired activation
    excitation: np.ndarray       # u
    activation: np.ndarray       # a (after this step's update)
    force: np.ndarray            # F, MTU tension (N)
    length: np.ndarray           # l_MTU (m)
    velocity: np.ndarray         # dl_MTU/dt (m/s)
    fibre_length: np.ndarray     # l_CE (m)
    fibre_velocity: np.ndarray   # v_CE (m/s), negative = shortening
    force_length: np.ndarray     # f_al(l_CE/l_opt)
    active_force: np.ndarray     # Fmax a f_al f_v (N), the contractile element
    passive_force: np.ndarray    # Fmax f_pl (N)
    fibre_length_norm: np.ndarray  # l_CE/l_opt
    tendon_strain: np.ndarray | None = None  # l_T / l_slack - 1, l_T = l_MTU - l_CE cos(alpha);
    #                                          None: every muscle the report's
    tendon_force: np.ndarray | None = None   # the tendon's tension (N) (= force)

    def take(self, rows) -> MuscleOutputs:
        return batch.take(self, rows)


def desired_force(mm, arms: np.ndarray, torque: np.ndarray, kin=None) -> np.ndarray:
    """F~ (B, nm) from the crossing arms (3, B, nx) and the controller's torques (B, nj, 3).

    Report §5.1 steps 1–2 (distribution "report"): per crossing T~ = (r/|r|) . tau~,
    F~_k = T~/|r|, combined over a muscle's crossings of muscle-driven joints by the set's
    biarticular rule (signed mean; mean of the positive terms only; negatives counted as zero).
    Distribution "static" (needs `kin`): `static_forces`."""
    if mm.static:
        return static_forces(mm, arms, torque, kin)
    tau = np.ascontiguousarray(torque.take(mm.cross_joint, axis=1).transpose(2, 0, 1))   # (3, B, nx)
    f = component_dot(arms, tau) / np.maximum(component_dot(arms, arms), 1e-12)   # (B, nx)
    if mm.one_to_one:                          # one crossing per muscle: nothing to combine
        return np.maximum(f, 0.0) if mm.biarticular == CLIP else f
    by_muscle = lambda x: np.add.reduceat(x, mm.cross_start, axis=1)    # sequential: batch-exact
    if mm.biarticular == MEAN:
        return by_muscle(np.where(mm.cross_active, f, 0.0)) / mm.n_average
    if mm.biarticular == CLIP:
        return by_muscle(np.where(mm.cross_active, np.maximum(f, 0.0), 0.0)) / mm.n_average
    pos = (f > 0) & mm.cross_active
    return by_muscle(np.where(pos, f, 0.0)) / np.maximum(by_muscle(pos.astype(float)), 1.0)


STATIC_PASSES = 4           # active-set passes: drop the muscles asked to push, solve again
STATIC_EPS = 1e-8           # m^2: regularizes R R^T where a DOF has lost its muscles


def static_forces(mm, arms: np.ndarray, torque: np.ndarray, kin) -> np.ndarray:
    """Static optimization: F >= 0 minimizing sum F^2 such that R F = tau_d, R (B, nd, nm) the
    muscles' moment arms about the muscle-driven DOFs and tau_d the controller's torques about
    them, by least squares on an active set (muscles that would push are dropped, `STATIC_PASSES`
    times). Biarticular muscles then serve both joints at once, and parallel muscles share."""
    B, nd = arms.shape[1], len(mm.dof_joint)
    S = kin.S.reshape(B, -1)
    axes = S.take(mm.cross_axes, axis=1)                               # (B, 3 slots, 3, nx)
    per_slot = np.einsum("bskx,kbx->bsx", axes, arms)                  # (B, 3, nx) r . slot axis
    R = (per_slot.reshape(B, -1) @ mm.arm_to_dof).reshape(B, nd, mm.nm)   # one term each: exact
    tau_d = np.einsum("bkd,bkd->bd", S.take(mm.dof_axes, axis=1),
                      torque.reshape(B, -1).take(mm.dof_torque, axis=1))   # (B, nd)
    Ra, active = R, np.ones((B, 1, mm.nm))
    eye = STATIC_EPS * np.eye(nd)
    for _ in range(STATIC_PASSES):
        y = np.linalg.solve(Ra @ Ra.transpose(0, 2, 1) + eye, tau_d[..., None])
        F = (Ra.transpose(0, 2, 1) @ y)[..., 0]                        # (B, nm)
        kept = active * (F > 0)[:, None, :]
        if np.array_equal(kept, active):     # no row changed: further passes repeat this one
            break
        Ra, active = R * kept, kept
    return np.maximum(F, 0.0) * active[:, 0]


def delayed(mm, state: MuscleState, desired: np.ndarray) -> tuple[np.ndarray, MuscleState]:
    """Excitation u_m(t) = a~_m(t - delay_m), exact to the step (report §5.1 step 4)."""
    H = mm.history
    hist = state.history
    if not state.started:
        hist = np.repeat(desired.T[None], H, axis=0)
    head = (state.head + 1) % H
    hist[head] = desired.T
    u = hist.reshape(H * mm.nm, -1).take(mm.delay_rows[head], axis=0).T
    return u, MuscleState(hist, head, state.activation if state.started else desired.copy(), True,
                          state.fibre_length)


def activate(mm, a: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """a_{t+1} = a_t + c_a h (u_t - a_t) (report eq. 10); with tau_act/tau_deact set, Thelen's
    rate 1/(tau_act (0.5 + 1.5 a)) when rising, (0.5 + 1.5 a)/tau_deact when falling."""
    if mm.tau_act is None:
        rate = mm.activation_rate
    else:
        s = 0.5 + 1.5 * a
        rate = np.where(u > a, 1.0 / (mm.tau_act * s), s / mm.tau_deact)
    return a + np.minimum(rate * dt, 1.0) * (u - a)


def fibre(mm, params: MuscleParams, length: np.ndarray, velocity: np.ndarray):
    """(l_CE, v_CE) from the MTU's length and rate (report §4.1.1). Switching tendon: while
    l_MTU - l_opt < l_slack the tendon is stiff (l_CE = l_MTU - l_slack, v_CE = v_MTU), otherwise
    it is compliant and the fibre stays at l_opt (v_CE = 0). Rigid tendon: always stiff. (Columns
    of other tendon models get the rigid values.)"""
    if mm.tendon not in TENDON.values():
        raise ValueError(f"unknown tendon code {mm.tendon!r} (known: {dict(TENDON)})")
    stiff = length - params.l_slack
    mixed = getattr(mm, "mixed", False)            # (a record of `tendon` alone: one model)
    if mm.tendon == RIGID and not mixed:
        return stiff, velocity
    compliant = length - params.l_opt >= params.l_slack
    if mixed:
        compliant &= mm.switching
    return np.where(compliant, params.l_opt, stiff), np.where(compliant, 0.0, velocity)


def hill_force(params: MuscleParams, a, l_ce, v_ce) -> np.ndarray:
    """F = Fmax (a f_al(l~) f_v(v~) + f_pl(l~)), l~ = l_CE/l_opt, v~ = v_CE/l_opt; >= 0 (report
    eq. 1–6, pennation 0)."""
    return hill_terms(params, a, l_ce, v_ce)[0]


def hill_terms(params: MuscleParams, a, l_ce, v_ce):
    """(F, f_al, active force Fmax a f_al f_v, passive force Fmax f_pl, l~) of `hill_force`."""
    ln = l_ce / params.l_opt
    f_al = curves.active_force_length(ln)
    active = params.fmax * a
    active *= f_al
    active *= curves.force_velocity(v_ce / params.l_opt)
    passive = curves.passive_force_length(ln)
    passive *= params.fmax
    F = active + passive
    return np.maximum(F, 0.0, out=F), f_al, active, passive, ln


def muscle_step(mm, params: MuscleParams, state: MuscleState, kin, torque: np.ndarray, dt: float,
                excitation: np.ndarray | None = None):
    """One step of every muscle. Returns (new MuscleState, f_muscle (B, nb, 6) spatial forces at
    the world origin, MuscleOutputs). excitation (B, nm): the controller's own neural
    excitations u, used as they are (clipped to [0, 1]; the controller owns their delays) in
    place of the torque conversion and delay; a~ then reports u."""
    paths = muscle_paths(mm, kin)
    if excitation is not None:
        return _excited(mm, params, state, paths, np.clip(excitation, 0.0, 1.0), dt)
    arms = crossing_arms(mm, kin, paths)
    F_desired = desired_force(mm, arms, torque, kin)
    if mm.direct:                                  # report §7.1: F = F~, muscles only pull
        F = np.maximum(F_desired, 0.0)
        zero = np.zeros_like(F)
        out = MuscleOutputs(zero, zero, zero, F, paths.length, paths.velocity, *(zero,) * 6)
        return state, path_wrenches(mm, paths, F), out
    desired = np.clip(F_desired / params.fmax, 0.0, 1.0)          # report §5.1 step 3
    u, state = delayed(mm, state, desired)
    return _contract(mm, params, state, paths, desired, u, dt)


def _excited(mm, params, state: MuscleState, paths, u: np.ndarray, dt: float):
    """muscle_step from given excitations: no delay buffer; the first step starts a = u."""
    if not state.started:
        state = MuscleState(state.history, state.head, u.copy(), True, state.fibre_length)
    return _contract(mm, params, state, paths, u, u, dt)


def _contract(mm, params, state: MuscleState, paths, desired, u, dt: float):
    """Activation dynamics, fibre state and Hill force from the excitations u (steps 5-8)."""
    a_now = state.activation
    a = activate(mm, a_now, u, dt)
    state.activation = a
    l_ce, v_ce = fibre(mm, params, paths.length, paths.velocity)
    F, f_al, active, passive, ln = hill_terms(params, a, l_ce, v_ce)
    out = MuscleOutputs(desired, u, a, F, paths.length, paths.velocity, l_ce, v_ce, f_al, active,
                        passive, ln)
    if mm.millard:
        out = _millard(mm, params, state, a_now, out, dt)
    return state, path_wrenches(mm, paths, out.force), out


def _millard(mm, params, state: MuscleState, a_now, out: MuscleOutputs, dt: float):
    """out with the Millard muscles' columns replaced by `elastic`'s: the elastic tendons' from
    their fibre lengths (advanced in state), the inextensible ones' from the path; every column
    gets its tendon strain and tendon force. Both read a_now, the activation before
    this step's update: explicit Euler on (a, l_CE) from the step's start, which measured against
    OpenSim has half the error of reading the updated one (the report's tendons read that)."""
    B = a_now.shape[0]
    pen = np.zeros((B, mm.nm)) if params.pennation is None else params.pennation
    cols = {name: getattr(out, name).copy() for name in _FIBRE_FIELDS}
    cols["tendon_strain"] = (out.length - out.fibre_length) / params.l_slack - 1.0
    for idx, compliant_tendon in ((mm.compliant, True), (mm.inextensible, False)):
        if not len(idx):
            continue
        take = lambda x: x[:, idx]
        p = (take(params.fmax), take(params.l_opt), take(params.l_slack), take(pen))
        if compliant_tendon:
            if state.fibre_length is None:
                state.fibre_length = np.full((B, mm.nm), np.nan)
                l_ce = None
            else:
                l_ce = take(state.fibre_length)
            fib, state.fibre_length[:, idx] = elastic.step(take(a_now), l_ce, take(out.length),
                                                           *p, dt)
        else:
            fib = elastic.rigid_step(take(a_now), take(out.length), take(out.velocity), *p)
        for name in fib._fields:
            cols[name][:, idx] = getattr(fib, name)
        cols["fibre_length_norm"][:, idx] = fib.fibre_length / p[1]
    return MuscleOutputs(out.desired, out.excitation, out.activation, length=out.length,
                         velocity=out.velocity, tendon_force=cols["force"], **cols)


_FIBRE_FIELDS = ("force", "fibre_length", "fibre_velocity", "force_length", "active_force",
                 "passive_force", "fibre_length_norm")


def tendon_state(mm, out: MuscleOutputs, params: MuscleParams):
    """(pennation, tendon strain, tendon force), (B, nm) each, of one step's outputs of either
    engine: the Millard stage's own strain and force, else those of the report's tendons (l_T =
    l_MTU - l_CE); the pennation angle of the Millard muscles from their fibre length (the step
    itself needs only its cosine), 0 for the report's."""
    pennation = np.zeros_like(out.force)
    if out.tendon_strain is None:
        return pennation, (out.length - out.fibre_length) / params.l_slack - 1.0, out.force
    millard = mm.millard_muscles
    if len(millard) and params.pennation is not None:
        width = elastic.fibre_width(params.l_opt[:, millard], params.pennation[:, millard])
        pennation[:, millard] = elastic.pennation_angle(out.fibre_length[:, millard], width)
    return pennation, out.tendon_strain, out.tendon_force


def stage(model, params, data):
    """Pipeline stage (inside `simkit.actuation.stage`): the muscles' forces from the controller's
    torques (data.torque) or its excitations (data.excitation, when a controller gives them) ->
    data.f_muscle, data.muscle (state), data.muscle_out."""
    mm = model.muscles
    state = MuscleState.initial(mm, data.B) if data.muscle is None else data.muscle
    mparams = MuscleParams.defaults(mm, data.B) if params.muscle is None else params.muscle
    torque = np.zeros((data.B, model.nj, 3)) if data.torque is None else data.torque   # no controller
    data.muscle, data.f_muscle, data.muscle_out = muscle_step(mm, mparams, state, data.kin, torque,
                                                              model.dt, data.excitation)
    return data
