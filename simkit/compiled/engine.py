"""CompiledSim: the `simkit.engine.Sim` of the compiled engine.

It turns a Model and Params into the kernels' tables (`tables_of`, once per model; the
controller's and muscles' per batch), keeps the batch's state in B-leading arrays
(`step.SimState`) and calls `step.run` for k steps at a time. What an observation reads comes
back as a fresh `simkit.data.Data` each call."""
from __future__ import annotations

import functools
import time
import weakref
from types import SimpleNamespace

import numpy as np

from gaits.errors import MusclegaitError
from simkit.control.params import ControlState
from simkit.data import Data
from simkit.kinematics import Kinematics
from simkit.params import Params

_TABLES = weakref.WeakKeyDictionary()          # Model -> (step.ModelTables, muscle tables)


@functools.cache
def kernels() -> SimpleNamespace:
    """The compiled modules kin, physics, aba, simbicon, muscles, step (imported here: Numba
    loads or compiles on first use). A machine where Numba cannot run gets one line naming the
    NumPy engine."""
    try:
        from simkit.compiled import aba, kin, muscles, physics, reflex, simbicon, step
    except Exception as exc:       # no numba, no LLVM for this CPU, an unwritable cache...
        raise MusclegaitError(f"the compiled engine cannot be built here ({type(exc).__name__}: "
                              f"{exc}); use --engine numpy (engine = \"numpy\")") from None
    return SimpleNamespace(kin=kin, physics=physics, aba=aba, simbicon=simbicon, muscles=muscles,
                           reflex=reflex, step=step)


def warm() -> dict:
    """Make the kernels ready in this process: load them from the cache, or compile and cache
    them (once per machine and version of the kernels). Run by the driver before it starts
    worker processes, so that they load instead of each compiling. Returns {seconds, cached
    (whether they were on disk before), cache (the directory)}."""
    from simkit.compiled.cache import cache_dir
    folder = cache_dir()
    cached = any(folder.glob("step/*.nbi"))
    from simkit import make_params
    from simkit.state import reference_state
    t0 = time.perf_counter()
    si = _stand_ins()
    s = reference_state(si.model, 1)
    CompiledSim(si.model, make_params(si.model, [si.controller]), s.q, s.qd).run(1)
    return {"seconds": time.perf_counter() - t0, "cached": cached, "cache": str(folder)}


def tables_of(model):
    """(step.ModelTables, MuscleTables or a stand-in) of a model, built once per model."""
    got = _TABLES.get(model)
    if got is None:
        k = kernels()
        kin, physics = k.kin, k.physics
        M = k.step.ModelTables(
            kin=kin.kin_tables(model), contact=physics.contact_tables(model),
            passive=physics.passive_tables(model), springs=physics.spring_tables(model),
            torque=physics.torque_tables(model), integrate=physics.integrate_tables(model),
            aba=k.aba.aba_tables(model), dt=float(model.dt))
        MT = k.muscles.muscle_tables(model.muscles) if model.muscles is not None else _stand_ins().MT
        got = _TABLES[model] = (M, MT)
    return got


@functools.cache
def _stand_ins() -> SimpleNamespace:
    """Tables of the kinds a batch may lack (a controller, muscles, reflexes), from fWalk and
    the elbow pair: passed (never read, the flags say so) so that one compiled kernel serves every model.
    Also that model and controller (`warm` runs them)."""
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    from simkit import build
    from simkit.control import compile_controllers
    from simkit.muscle import MuscleParams
    k = kernels()
    gait = load_gait("fWalk")
    model = build(gait, muscles=load_muscles("elbow-pair", gait.biped), engine="compiled")
    spec, cparams = compile_controllers(model, [gait.controller])
    CT = k.simbicon.control_tables(spec)
    MT = k.muscles.muscle_tables(model.muscles)
    from gaits.reflex import CONSTANTS
    z = np.zeros
    RT = k.reflex.ReflexTables(z((2, 7), np.int64), z(2, np.int64), z(2, np.int64), 0, z(2, np.int64),
                               z(2, np.int64), 1.0, 1)
    RB = k.reflex.ReflexBatch(z((1, len(CONSTANTS))), z((1, len(CONSTANTS)), np.int64))
    return SimpleNamespace(
        RT=RT, RB=RB,
        model=model, controller=gait.controller, CT=CT, CB=k.simbicon.control_params(spec, cparams),
        CW=k.simbicon.make_control_work(CT), MT=MT, MW=k.muscles.make_muscle_work(MT),
        MB=k.muscles.muscle_batch(MuscleParams.defaults(model.muscles, 1)))


def _rows(nt, B: int):
    """A namedtuple of batch arrays with B rows of zeros, of the same types as nt's (its
    arrays' row 0 shape)."""
    return type(nt)(*(np.zeros((B,) + a.shape[1:], a.dtype) if isinstance(a, np.ndarray) else a for a in nt))


class CompiledSim:
    """A batch of B bipeds run by the compiled kernels (see simkit.engine.Sim)."""

    def __init__(self, model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0,
                 targets: bool = False):
        k = self._k = kernels()
        simbicon, muscles, step = k.simbicon, k.muscles, k.step
        self.model, self.params = model, params
        B = q.shape[0]
        self.M, MT = tables_of(model)
        si = _stand_ins()
        from simkit.controllers import REFLEX
        reflex = params.controller is REFLEX
        cp, cspec = params.control, params.control_spec
        if reflex:                             # SimBiCon drives the torques under the reflexes
            cp, cspec = cp.simbicon, cspec.simbicon
        if cp is not None:
            self.CT = simbicon.control_tables(cspec)
            self.CB = simbicon.control_params(cspec, cp)
            cwork = simbicon.make_control_work(self.CT)
        else:
            self.CT, self.CB, cwork = si.CT, _rows(si.CB, B), si.CW
        if model.muscles is not None:
            from simkit.muscle import MuscleParams
            mp = params.muscle if params.muscle is not None else MuscleParams.defaults(model.muscles, B)
            self.MT, self.MB = MT, muscles.muscle_batch(mp)
            self.MS = muscles.muscle_buffers(MT, B)
            mwork = muscles.make_muscle_work(MT)
        else:
            self.MT, self.MB, mwork = si.MT, _rows(si.MB, B), si.MW
            self.MS = muscles.muscle_buffers(si.MT, B)
        kr = k.reflex
        if reflex:
            self.RT = kr.reflex_tables(params.control_spec)
            self.RB = kr.reflex_batch(params.control)
            self.RS = kr.reflex_buffers(self.RT.H, B)
        else:
            self.RT, self.RB, self.RS = si.RT, _rows(si.RB, B), kr.reflex_buffers(1, B)
        self.PU = self._pushes(params.pushes, B)
        self.G = self._ground(params.ground, B)
        nv, nb, nj = model.nv, model.nb, model.nj
        P = len(self.PU.body)
        turns = params.turns
        self.S = step.SimState(
            q=np.array(q, float, order="C"), qd=np.array(qd, float, order="C"),
            foot_force=np.zeros((B, 2, 3)), foot_cop=np.zeros((B, 2, 3)),
            fsm_state=np.zeros(B, np.int64), stance=np.zeros(B, np.int64), phase=np.zeros(B),
            time=np.zeros(B), strength=np.ones((B, nj)),
            turn_time=np.full(B, np.inf) if turns is None else np.array(turns.time, float),
            turn_heading=np.zeros(B) if turns is None else np.array(turns.heading, float),
            push_start=np.full((B, P), np.inf), cycle=np.zeros((B, 2)),
            qfrc_control=np.zeros((B, nv)), qfrc_spring=np.zeros((B, nv)),
            f_muscle=np.zeros((B, nb, 6)), swaps=np.zeros(B, np.int64))
        self.W = step.Work(K=k.kin.make_kin(model), aba=k.aba.make_aba_work(model), control=cwork,
                           muscle=mwork, f_contact=np.zeros((nb, 6)), f_applied=np.zeros((nb, 6)),
                           f_ext=np.zeros((nb, 6)), qfrc_passive=np.zeros(nv), tau=np.zeros(nv),
                           qdd=np.zeros(nv), excitation=np.zeros(self.MT.nm))
        self.flags = step.Flags(control=cp is not None, muscles=model.muscles is not None,
                                springs=model.springs is not None, pushes=params.pushes is not None,
                                ground=params.ground is not None, reflex=reflex)
        self.t = t
        self.O = self._outputs()
        self._batch()
        step.run(self.bt, float(t), 0, bool(targets), True)
        self._set(targets)

    def _batch(self):
        """The kernels' one-object view of the records (made again when rows are dropped)."""
        self.bt = self._k.step.make_batch(self.M, self.CT, self.CB, self.MT, self.MB, self.MS, self.RT,
                                          self.RB, self.RS, self.PU, self.G, self.S, self.O, self.W,
                                          self.flags)

    # --- the batch's records -------------------------------------------------------------

    @staticmethod
    def _pushes(pushes, B: int):
        from simkit.compiled.step import Pushes
        if pushes is None:
            return Pushes(np.zeros(0, np.int64), np.zeros((B, 0, 3)), np.zeros((B, 0)),
                          np.zeros((B, 0)), np.zeros((B, 0)))
        f = lambda a: np.array(a, float, order="C")
        return Pushes(np.array(pushes.body, np.int64), f(pushes.force), f(pushes.start),
                      f(pushes.duration), f(pushes.phase))

    @staticmethod
    def _ground(ground, B: int):
        from simkit.compiled.step import Ground
        if ground is None:
            return Ground(np.zeros((B, 3, 3)), np.zeros((B, 3)), np.zeros(B), np.zeros(B))
        f = lambda a: np.array(a, float, order="C")
        return Ground(f(ground.rotation), f(ground.origin), f(ground.mu_static), f(ground.mu_dynamic))

    def _outputs(self):
        from simkit.compiled.step import Frame
        B, m = self.S.q.shape[0], self.model
        nm = self.MT.nm if self.flags.muscles else 0
        return Frame(R=np.empty((B, m.nb, 3, 3)), quat=np.empty((B, m.nb, 4)), pos=np.empty((B, m.nb, 3)),
                     V=np.empty((B, m.nb, 6)), vel=np.empty((B, m.nb, 3)), joint_quat=np.empty((B, m.nj, 4)),
                     com=np.empty((B, 3)), com_vel=np.empty((B, 3)), torque=np.zeros((B, m.nj, 3)),
                     targets=np.zeros((B, m.nj, 4)), muscle=np.zeros((B, 12, nm)))

    def _set(self, targets: bool):
        """self.data of the instant the last call reached (copies: the kernels reuse O, S)."""
        S, O = self.S, self.O
        V = O.V.copy()
        kin = Kinematics(R=O.R.copy(), quat=O.quat.copy(), pos=O.pos.copy(), anchor=None, S=None,
                         S_root=None, s=None, V=V, omega=V[..., :3], vel=O.vel.copy(), qd_pad=None,
                         joint_quat=O.joint_quat.copy(), skew=None)
        control = None
        if self.flags.control:
            control = ControlState(S.fsm_state.copy(), S.phase.copy(), S.stance.copy(), S.time.copy(),
                                   S.strength.copy())
        if self.flags.reflex:
            from simkit.reflex import ReflexState
            RS = self.RS
            control = ReflexState(control, RS.history.transpose(1, 0, 2).copy(),
                                  int(RS.head[0]) if len(RS.head) else 0, RS.contact == 1.0,
                                  RS.since.copy(), RS.takeoff.copy(), self.t, True)
        muscle_out = None
        if self.flags.muscles:
            from simkit.muscle import MuscleOutputs
            m = O.muscle.copy()
            muscle_out = MuscleOutputs(*(m[:, k] for k in range(12)))
        self.data = Data(t=self.t, q=S.q.copy(), qd=S.qd.copy(), control=control, kin=kin, com=O.com.copy(),
                         com_vel=O.com_vel.copy(), torque=O.torque.copy() if self.flags.control else None,
                         targets=O.targets.copy() if (targets and self.flags.control) else None,
                         foot_force=S.foot_force.copy(), foot_cop=S.foot_cop.copy(), muscle_out=muscle_out)

    @property
    def desired_heading(self) -> np.ndarray:
        return self.CB.desired_heading.copy()

    @property
    def ground(self):
        return self.params.ground

    # --- the Sim protocol ----------------------------------------------------------------

    def run(self, k: int, targets: bool = False) -> np.ndarray:
        self._k.step.run(self.bt, float(self.t), int(k), bool(targets), False)
        t = self.t
        for _ in range(k):                    # the same sums as the kernel's (and NumPy's) clock
            t = t + self.model.dt
        self.t = t
        self._set(targets)
        return self.S.swaps.copy()

    def keep(self, mask: np.ndarray) -> None:
        take = lambda nt: type(nt)(*(a[mask] if isinstance(a, np.ndarray) and a.ndim and
                                     a.shape[0] == len(mask) else a for a in nt))
        self.params = self.params.take(mask)
        self.S, self.MS, self.PU, self.G = take(self.S), take(self.MS), self.PU._replace(
            **{f: getattr(self.PU, f)[mask] for f in ("force", "start", "duration", "phase")}), take(self.G)
        self.CB, self.MB, self.O = take(self.CB), take(self.MB), take(self.O)
        self.RB, self.RS = take(self.RB), take(self.RS)
        self._batch()
        self.data = self.data.take(mask)
