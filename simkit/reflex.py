"""The reflex controller family (gaits.reflex has its laws and constants): SimBiCon's torques for
the torque-driven joints and DOFs, and muscle excitations from delayed reflexes for the leg
muscles the laws name (Geyer & Herr 2010).

Sensors, sampled at every controller call into a ring buffer per biped (exact to the step):
per side, each named muscle's F / Fmax and l_CE / l_opt (from the muscle stage of the previous
step: with an elastic tendon its tendon's force and its fibre's state; the first call, before
any, and a muscle the set lacks read F = 0 and l_CE = l_opt), the knee's inner angle and
rate, the leg's vertical ground force / body weight, the thigh's forward angle and its rate, the
COM ahead of the other foot; in the frontal plane, toward the leg's own side (the heading's
left for the left leg, its right for the right one), the trunk's lean and its rate, the thigh's
angle out from the vertical and its rate, the COM's offset from the other foot and its speed;
then the trunk's forward lean and its rate, the COM's forward speed. A
law reads its signals `delay` s old (round(delay / dt) steps, at least one; muscle signals one
step fewer, as they are a step old when sampled). Stance / swing per leg: the foot's vertical
ground force (of the last contact stage) above 20 N, switching at once; the trunk lean at the
take-off (stance -> swing) is kept for the swing's `lean` law."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from gaits.reflex import CONSTANTS, MUSCLE_TERMS, OPTIONAL_MUSCLES, REFLEX_MUSCLES, TERMS, ReflexController
from simkit import batch
from simkit.control import ControlInputs, advance_control, compile_controllers, compute_torques, init_control
from simkit.control.spec import MIN_SWING_FOOT_FORCE
from simkit.spatial import heading_angle

NAMES = list(CONSTANTS)
C = {n: i for i, n in enumerate(NAMES)}               # constant -> column of `gains`
TERM = {n: i for i, n in enumerate(TERMS)}            # law term -> column of law_terms' last axis
SIDES = "lr"
LAW_MUSCLES = REFLEX_MUSCLES + OPTIONAL_MUSCLES       # every muscle a law names
# signals per side: F~ and l~ of each named muscle, knee angle, knee rate, load, thigh angle,
# thigh rate, COM ahead of the other foot; toward the side: trunk lean, its rate, thigh angle,
# its rate, COM offset from the other foot, COM speed; then lean, lean rate, COM speed
_NM = len(LAW_MUSCLES)
(_KNEE, _KNEE_RATE, _LOAD, _THIGH, _THIGH_RATE, _AHEAD,
 _TRUNK_F, _TRUNK_F_RATE, _THIGH_F, _THIGH_F_RATE, _AHEAD_F, _SPEED_F) = (2 * _NM + i for i in range(12))
PER_SIDE = 2 * _NM + 12
LEAN, LEAN_RATE, SPEED = 2 * PER_SIDE, 2 * PER_SIDE + 1, 2 * PER_SIDE + 2
N_SIGNALS = 2 * PER_SIDE + 3


def force(m: str) -> int:
    return LAW_MUSCLES.index(m)


def length(m: str) -> int:
    return _NM + LAW_MUSCLES.index(m)


@dataclass(frozen=True)
class ReflexSpec:
    """What the batch shares: SimBiCon's spec, each side's named muscles' indices (2, 10:
    LAW_MUSCLES, -1 for an optional one the set lacks), the
    knees' q / qd indices, the trunk body, the thigh and foot bodies per side, body weight (N),
    the buffer length H (steps)."""
    simbicon: object
    muscles: np.ndarray
    knee_q: np.ndarray
    knee_v: np.ndarray
    trunk: int
    thighs: np.ndarray
    feet: np.ndarray
    weight: float
    history: int
    dt: float


@dataclass(frozen=True, eq=False)
class ReflexValues:
    """Per biped: SimBiCon's ControlParams and the reflex constants (B, len(CONSTANTS)), with
    the delays as steps (B, len(CONSTANTS)) (0 where the constant is no delay)."""
    simbicon: object
    gains: np.ndarray
    steps: np.ndarray

    @property
    def desired_heading(self) -> np.ndarray:
        return self.simbicon.desired_heading

    def take(self, rows) -> "ReflexValues":
        return batch.take(self, rows)


@dataclass(eq=False)
class ReflexState:
    """SimBiCon's ControlState and the reflexes' own: the sensor ring buffer (H, B, N_SIGNALS)
    with the index of its newest row, the legs' stance (B, 2) bool and stance start time (B, 2),
    the trunk lean at each leg's last take-off (B, 2), the time (s)."""
    simbicon: object
    history: np.ndarray
    head: int
    contact: np.ndarray
    since: np.ndarray
    takeoff_lean: np.ndarray
    t: float
    started: bool = False

    @property
    def stance(self) -> np.ndarray:
        return self.simbicon.stance

    @property
    def phase(self) -> np.ndarray:
        return self.simbicon.phase

    def take(self, rows) -> "ReflexState":
        return ReflexState(self.simbicon.take(rows), self.history[:, rows], self.head, self.contact[rows],
                           self.since[rows], self.takeoff_lean[rows], self.t, self.started)


class ReflexFamily:
    name = "reflex"

    def compile(self, model, controllers):
        if model.muscles is None:
            raise MusclegaitError("the reflex controller drives muscles: give the model a muscle set")
        names = list(model.muscles.names)
        missing = [f"{s}{m}" for s in SIDES for m in REFLEX_MUSCLES if f"{s}{m}" not in names]
        if missing:
            raise MusclegaitError(f"the reflex controller needs the muscles {', '.join(missing)} "
                                  f"(the set has {', '.join(names)}; wang2012 has them all)")
        spec, simbicon = compile_controllers(model, [c.base for c in controllers])
        gains = np.array([c.values for c in controllers], float)
        is_delay = np.array([n.endswith(".delay") for n in NAMES])
        steps = np.where(is_delay, np.maximum(1, np.rint(gains / model.dt)), 0).astype(np.int64)
        knees = [model.joint_index(f"{s}Knee") for s in SIDES]
        slot = [int(np.flatnonzero(model.scalar_joint == j)[0]) for j in knees]
        rspec = ReflexSpec(
            simbicon=spec, muscles=np.array([[names.index(f"{s}{m}") if f"{s}{m}" in names else -1
                                              for m in LAW_MUSCLES] for s in SIDES]),
            knee_q=model.scalar_q[slot], knee_v=model.scalar_v[slot], trunk=model.body_index("pelvis"),
            thighs=np.array([model.body_index(f"{s}Upperleg") for s in SIDES]),
            feet=np.array([model.body_index(f"{s}Foot") for s in SIDES]),
            weight=float(model.total_mass * 9.81), history=int(steps.max()) + 1, dt=float(model.dt))
        return rspec, ReflexValues(simbicon, gains, steps)

    def init(self, spec: ReflexSpec, values: ReflexValues, B: int):
        return ReflexState(init_control(spec.simbicon, values.simbicon, B),
                           np.zeros((spec.history, B, N_SIGNALS)), 0, np.zeros((B, 2), bool),
                           np.zeros((B, 2)), np.zeros((B, 2)), 0.0)

    def start(self, controller: ReflexController):
        return controller.start

    def with_heading(self, values: ReflexValues, heading: np.ndarray) -> ReflexValues:
        return dataclasses.replace(values, simbicon=dataclasses.replace(values.simbicon, desired_heading=heading))

    kernel_module = "simkit.reflex_kernel"   # its compiled side (simkit.compiled.engine imports it)

    def stage(self, model, params, data, targets: bool = False):
        spec, values, state = params.control_spec, params.control, data.control
        kin = data.kin
        inputs = ControlInputs(kin.quat, kin.omega, kin.pos, data.com, data.com_vel, data.foot_force, kin.R)
        data.torque, data.targets = compute_torques(spec.simbicon, values.simbicon, state.simbicon,
                                                    inputs, targets=targets)
        data.control = state = sense(spec, params, state, data)
        data.excitation = excitations(spec, values, state, model.muscles.nm)
        return data

    def phase_stage(self, model, params, data):
        state = data.control
        cs, data.swapped = advance_control(params.control_spec.simbicon, params.control.simbicon,
                                           state.simbicon, data.foot_force, model.dt)
        data.control = dataclasses.replace(state, simbicon=cs, t=data.t)
        return data


def signals(spec: ReflexSpec, params, data) -> np.ndarray:
    """(B, N_SIGNALS) of the current instant (see the module docstring)."""
    out = np.zeros((data.B, N_SIGNALS))
    mo = data.muscle_out
    forward = heading_forward(data.kin, spec.trunk)                      # one heading per step
    left = np.stack([forward[:, 2], np.zeros(data.B), -forward[:, 0]], -1)   # y x forward
    for s in range(2):
        o, idx = s * PER_SIDE, spec.muscles[s]
        have = np.flatnonzero(idx >= 0)
        out[:, o + _NM:o + 2 * _NM] = 1.0
        if mo is not None:
            out[:, o + have] = mo.force[:, idx[have]] / params.muscle.fmax[:, idx[have]]
            out[:, o + _NM + have] = mo.fibre_length_norm[:, idx[have]]
        out[:, o + _KNEE] = np.pi - data.q[:, spec.knee_q[s]]          # inner angle: pi straight
        out[:, o + _KNEE_RATE] = -data.qd[:, spec.knee_v[s]]
        out[:, o + _LOAD] = data.foot_force[:, s, 1] / spec.weight
        lean, rate = lean_of(data.kin, spec.thighs[s], forward)          # its y axis points up
        out[:, o + _THIGH], out[:, o + _THIGH_RATE] = -lean, -rate
        ahead = data.com - data.kin.pos[:, spec.feet[1 - s]]
        out[:, o + _AHEAD] = (ahead * forward).sum(-1)
        side = left if s == 0 else -left                                 # out to this leg's side
        out[:, o + _TRUNK_F], out[:, o + _TRUNK_F_RATE] = lean_of(data.kin, spec.trunk, side)
        lean, rate = lean_of(data.kin, spec.thighs[s], side)
        out[:, o + _THIGH_F], out[:, o + _THIGH_F_RATE] = -lean, -rate
        out[:, o + _AHEAD_F] = (ahead * side).sum(-1)
        out[:, o + _SPEED_F] = (data.com_vel * side).sum(-1)
    out[:, LEAN], out[:, LEAN_RATE] = lean_of(data.kin, spec.trunk, forward)
    out[:, SPEED] = (data.com_vel * forward).sum(-1)
    return out


def heading_forward(kin, trunk: int) -> np.ndarray:
    """(B, 3) the horizontal unit vector of body `trunk`'s heading (heading 0 faces +z)."""
    h = heading_angle(kin.quat[:, trunk])
    return np.stack([np.sin(h), np.zeros_like(h), np.cos(h)], -1)


def lean_of(kin, body: int, forward: np.ndarray):
    """(B,) forward lean (rad) of `body` toward the horizontal heading `forward` (B, 3), and its
    rate (rad/s): the angle of its y axis from the vertical toward that direction."""
    up = kin.R[:, body, :, 1]                                            # its y axis, world
    lean = np.arctan2((up * forward).sum(-1), up[:, 1])
    lateral = np.stack([forward[:, 2], np.zeros(len(forward)), -forward[:, 0]], -1)   # y x forward
    return lean, (kin.omega[:, body] * lateral).sum(-1)


def sense(spec: ReflexSpec, params, state: ReflexState, data) -> ReflexState:
    """The state after sampling the sensors at data.t: the buffer's new row, stance per leg
    (with its start time), the lean at a take-off."""
    now = signals(spec, params, data)
    H = spec.history
    if state.started:                       # the ring buffer is the state's own, written in
        history, head = state.history, (state.head + 1) % H     # place (as the muscles' delays)
        history[head] = now
    else:
        history, head = np.repeat(now[None], H, axis=0), 0
    contact = data.foot_force[:, :, 1] > MIN_SWING_FOOT_FORCE
    was = state.contact if state.started else contact
    since = np.where(contact & ~was, data.t, state.since)
    lean_now = read(history, head, params.control.steps[:, C["trunk.delay"]], LEAN)
    takeoff = np.where(was & ~contact, lean_now[:, None], state.takeoff_lean)
    if not state.started:
        takeoff = np.repeat(lean_now[:, None], 2, axis=1)
    return ReflexState(state.simbicon, history, head, contact, since, takeoff, data.t, True)


def read(history: np.ndarray, head: int, steps: np.ndarray, column: int, muscle: bool = False) -> np.ndarray:
    """(B,) signal `column` `steps` (B,) steps old (muscle signals: one fewer, they are a step
    old when sampled)."""
    age = steps - 1 if muscle else steps
    rows = (head - age) % history.shape[0]
    return history[rows, np.arange(history.shape[1]), column]


def law_terms(spec: ReflexSpec, values: ReflexValues, state: ReflexState) -> np.ndarray:
    """(B, 2, len(TERMS)) each law's term per side (gaits.reflex.TERMS), from the delayed signals."""
    g, steps, hist, head = values.gains, values.steps, state.history, state.head
    k = lambda name: g[:, C[name]]
    pos = lambda x: np.maximum(x, 0.0)

    def sig(column, law, muscle=False):
        return read(hist, head, steps[:, C[f"{law}.delay"]], column, muscle)

    lean, lean_rate = sig(LEAN, "trunk"), sig(LEAN_RATE, "trunk")
    pd = k("trunk.gain") * (lean - k("trunk.offset")) + k("trunk.rate") * lean_rate
    both = state.contact.all(axis=1)
    out = np.zeros((len(g), 2, len(TERMS)))
    for s in range(2):
        o = s * PER_SIDE
        F = lambda m, law: sig(o + force(m), law, True)
        L = lambda m, law: sig(o + length(m), law, True)
        stance = state.contact[:, s]
        trailing = both & (state.since[:, s] < state.since[:, 1 - s])
        load = read(hist, head, steps[:, C["trunk.delay"]], o + _LOAD)
        phi = sig(o + _KNEE, "knee")
        knee_rate = sig(o + _KNEE_RATE, "knee")
        straightening, flexing = knee_rate > 0, knee_rate < 0
        target = (k("place.offset") + k("place.cd") * sig(o + _AHEAD, "place")
                  + k("place.cv") * sig(SPEED, "place"))
        place = k("place.gain") * (target - sig(o + _THIGH, "place")) - k("place.rate") * sig(o + _THIGH_RATE, "place")
        pd_f = (k("trunk_f.gain") * sig(o + _TRUNK_F, "trunk_f")
                + k("trunk_f.rate") * sig(o + _TRUNK_F_RATE, "trunk_f"))
        target_f = (k("place_f.offset") + k("place_f.cd") * sig(o + _AHEAD_F, "place_f")
                    + k("place_f.cv") * sig(o + _SPEED_F, "place_f"))
        place_f = (k("place_f.gain") * (target_f - sig(o + _THIGH_F, "place_f"))
                   - k("place_f.rate") * sig(o + _THIGH_F_RATE, "place_f"))
        in_stance = {
            "SOL.F": k("SOL.gain") * F("SOL", "SOL"),
            "SOL_TA": k("SOL_TA.gain") * F("SOL", "SOL_TA"),
            "GAS.F": k("GAS.gain") * F("GAS", "GAS"),
            "VAS.F": k("VAS.gain") * F("VAS", "VAS"),
            "knee": k("knee.gain") * pos(phi - k("knee.offset")) * straightening,
            "trunk": pd * load,                       # load >= 0: [pd]+ load = [pd load]+
            "swing_init": k("swing_init.gain") * trailing,
            "trunk_f": pd_f * sig(o + _LOAD, "trunk_f"),
            "BFSH.knee": k("BFSH.gain") * pos(phi - k("knee.offset")),
        }
        in_swing = {
            "HFL.L": k("HFL.gain") * pos(L("HFL", "HFL") - k("HFL.offset")),
            "HAM_HFL": k("HAM_HFL.gain") * pos(L("HAM", "HAM_HFL") - k("HAM_HFL.offset")),
            "lean": k("lean.gain") * (state.takeoff_lean[:, s] - k("trunk.offset")),
            "GLU.F": k("GLU.gain") * F("GLU", "GLU"),
            "HAM.F": k("HAM.gain") * F("HAM", "HAM"),
            "place": place,
            "place_f": place_f,
            "BFSH.swing": k("flexion.gain") * pos(phi - k("flexion.offset")) * flexing,
        }
        out[:, s, TERM["TA.L"]] = k("TA.gain") * pos(L("TA", "TA") - k("TA.offset"))
        for name, v in in_stance.items():
            out[:, s, TERM[name]] = np.where(stance, v, 0.0)
        for name, v in in_swing.items():
            out[:, s, TERM[name]] = np.where(stance, 0.0, v)
    return out


def excitations(spec: ReflexSpec, values: ReflexValues, state: ReflexState, nm: int) -> np.ndarray:
    """(B, nm) excitations of the laws (gaits.reflex): each named muscle's pre-stimulation plus
    its law's terms as MUSCLE_TERMS combines them (a term is 0 in the phase where it does not
    act); pre-stimulation for the muscles no law names."""
    g = values.gains
    s0 = g[:, C["prestim.base"]]
    stance_s0 = {"VAS": g[:, C["prestim.VAS"]], **dict.fromkeys(("GLU", "HAM", "HFL"), g[:, C["prestim.trunk"]])}
    terms = law_terms(spec, values, state)
    u = np.repeat(s0[:, None], nm, axis=1)
    for s in range(2):
        stance = state.contact[:, s]
        for j, m in enumerate(LAW_MUSCLES):
            if spec.muscles[s][j] < 0:
                continue
            x = np.where(stance, stance_s0[m], s0) if m in stance_s0 else s0
            for term, how in MUSCLE_TERMS[m]:
                t = terms[:, s, TERM[term]]
                x = x + (np.maximum(t, 0.0) if how == "+" else np.maximum(-t, 0.0) if how == "-"
                         else t if how == 1 else -t)
            u[:, spec.muscles[s][j]] = x
    return np.clip(u, 0.0, 1.0)


def recorded_terms(params, data) -> np.ndarray:
    """(B, 2, len(TERMS)) the law terms at data.t of a reflex rollout (channel reflex_terms),
    on either engine (both keep the ReflexState)."""
    if not isinstance(params.control_spec, ReflexSpec):
        raise MusclegaitError("channel group 'reflex_terms' records a reflex controller's law terms "
                              "(this rollout's controller is SimBiCon's)")
    return law_terms(params.control_spec, params.control, data.control)
