"""CompiledSim: the `simkit.engine.Sim` of the compiled engine.

It turns a Model and Params into the step's records (`simkit.compiled.step`): the model's tables
once per model (`tables_of`), and per batch the controller family's record (the `COMPILED`
of its `kernel_module`: `record`, `take`, `state`, `desired_heading`), the muscles' record, the
pushes and the ground; the batch's state lives in B-leading arrays (`step.SimState`), and `step.run` takes
K segments of steps at a time. What the instants reached look like comes back as a fresh
`simkit.data.Window` (and the last one as `data`) each call."""
from __future__ import annotations

import functools
import importlib
import sys
import time
import weakref
from dataclasses import fields
from types import SimpleNamespace

import numpy as np

from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import load_muscles
from simkit.build import build
from simkit.batch import take_rows
from simkit.compiled import cache
from simkit.data import Data, Window
from simkit.kinematics import Kinematics
from simkit.muscle import MuscleOutputs, MuscleParams
from simkit.params import Params, make_params
from simkit.state import reference_state

_TABLES = weakref.WeakKeyDictionary()          # Model -> (ModelTables, MuscleTables, SpringTables)
_READY: set = set()                            # the stage combinations run in this process


@functools.cache
def kernels() -> SimpleNamespace:
    """The kernel modules the step orders (imported here: Numba loads or compiles on first
    use). A machine where Numba cannot run gets one line naming the NumPy engine."""
    try:
        # import cost: Numba and the kernels (~0.5 s), paid on the engine's first use only
        from simkit import (actuation_kernel, contact_kernel, dynamics_kernel, integrator_kernel,
                            kinematics_kernel, passive_kernel)
        from simkit.compiled import step
        from simkit.muscle import kernel as muscles
    except Exception as exc:       # no numba, no LLVM for this CPU, an unwritable cache...
        raise MusclegaitError(f"the compiled engine cannot be built here ({type(exc).__name__}: "
                              f"{exc}); use --engine numpy (engine = \"numpy\")") from None
    return SimpleNamespace(kin=kinematics_kernel, contact=contact_kernel, passive=passive_kernel,
                           actuation=actuation_kernel, integrator=integrator_kernel,
                           aba=dynamics_kernel, muscles=muscles, step=step)


def compiled_family(family):
    """The compiled side of a controller family (its `kernel_module`'s COMPILED, the module
    imported here: it imports Numba, and it registers the family's kernels), or one line
    saying it has none."""
    name = getattr(family, "kernel_module", None)
    if name is None:
        raise MusclegaitError(f"the compiled engine has no kernels for the {family.name!r} controller "
                              f"family: use engine = \"numpy\" (--engine numpy)")
    return importlib.import_module(name).COMPILED


def warm(model=None, controllers=None) -> dict:
    """Make the kernels ready in this process for the stage combination of `model` driven by
    `controllers` (default: the torque-driven and the muscle-driven fWalk): load them from
    the cache, or compile and cache them (once per machine and version of the kernels). Run
    by the driver before it starts worker processes, so that they load instead of each
    compiling. Returns {seconds, cached (whether nothing had to be built), cache (the
    directory)}."""
    t0 = time.perf_counter()
    cases = [(model, controllers)] if model is not None else _default_cases()
    built = False
    for m, cons in cases:
        s = reference_state(m, 1)
        sim = CompiledSim(m, make_params(m, list(cons)[:1]), s.q, s.qd)
        sim.run(1)
        built = built or sim.built
    return {"seconds": time.perf_counter() - t0, "cached": not built, "cache": str(cache.cache_dir())}


def _default_cases():
    gait = load_gait("fWalk")
    torque = build(gait, engine="compiled")
    muscles = build(gait, muscles=load_muscles("elbow-pair", gait.biped), engine="compiled")
    return [(torque, [gait.controller]), (muscles, [gait.controller])]


def tables_of(model):
    """(step.ModelTables, MuscleTables or None, SpringTables or None) of a model, once per model."""
    got = _TABLES.get(model)
    if got is None:
        k = kernels()
        M = k.step.ModelTables(
            kin=k.kin.kin_tables(model), contact=k.contact.contact_tables(model),
            passive=k.passive.passive_tables(model), torque=k.actuation.torque_tables(model),
            integrate=k.integrator.integrate_tables(model), aba=k.aba.aba_tables(model),
            dt=float(model.dt))
        MT = k.muscles.muscle_tables(model.muscles) if model.muscles is not None else None
        SP = k.actuation.spring_tables(model) if model.springs is not None else None
        got = _TABLES[model] = (M, MT, SP)
    return got


class CompiledSim:
    """A batch of B bipeds run by the compiled kernels (see simkit.engine.Sim)."""

    def __init__(self, model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0,
                 targets: bool = False):
        k = self._k = kernels()
        step = k.step
        self.model, self.params = model, params
        B = q.shape[0]
        self.M, MT, self.SP = tables_of(model)
        family = params.controller
        self.family = None if family is None else compiled_family(family)
        self.C = None if family is None else self.family.record(model, params.control_spec,
                                                                params.control, B)
        self.MU = None
        if model.muscles is not None:
            mp = params.muscle if params.muscle is not None else MuscleParams.defaults(model.muscles, B)
            self.MU = k.muscles.muscle_record(MT, mp, B)
        self.PU = self._pushes(step, params.pushes, B)
        self.G = self._ground(step, params.ground, B)
        nv, nb, nj = model.nv, model.nb, model.nj
        nm = MT.nm if MT is not None else 0
        turns = params.turns
        self.S = step.SimState(
            q=np.array(q, float, order="C"), qd=np.array(qd, float, order="C"),
            foot_force=np.zeros((B, 2, 3)), foot_cop=np.zeros((B, 2, 3)),
            turn_time=np.full(B, np.inf) if turns is None else np.array(turns.time, float),
            turn_heading=np.zeros(B) if turns is None else np.array(turns.heading, float),
            push_start=np.full((B, len(self.PU.body)), np.inf), cycle=np.zeros((B, 2)),
            qfrc_control=np.zeros((B, nv)), qfrc_spring=np.zeros((B, nv)),
            f_muscle=np.zeros((B, nb, 6)))
        self.W = step.Work(K=k.kin.make_kin(model), aba=k.aba.make_aba_work(model),
                           f_contact=np.zeros((nb, 6)), f_applied=np.zeros((nb, 6)),
                           f_ext=np.zeros((nb, 6)), qfrc_passive=np.zeros(nv), tau=np.zeros(nv),
                           qdd=np.zeros(nv), excitation=np.zeros(nm))
        self.O = step.Frame(torque=np.zeros((B, nj, 3)), targets=np.zeros((B, nj, 4)),
                            muscle=np.zeros((B, k.muscles.N_OUTPUTS, nm)))
        self.t = t
        self.cached = self.C is None or cache.in_project(type(self.C))
        self._run = step.run if self.cached else step.run_uncached
        self.built = self._first_call(lambda: self._window([0], targets, first=True))

    def _batch(self):
        """The kernels' one-object view of the records (made again when rows are dropped)."""
        make = self._k.step.make_batch if self.cached else self._k.step.make_batch_uncached
        self.bt = make(self.M, self.C, self.MU, self.SP, self.PU, self.G, self.S, self.O, self.W)

    def _combination(self) -> str:
        """A name of the batch's stage combination (what the step is specialised on)."""
        muscles = "no_muscles" if self.MU is None else \
            "muscles" if self.MU.E is None else "elastic_muscles"
        parts = (type(self.C).__name__ if self.C is not None else "no_controller", muscles,
                 "springs" if self.SP is not None else "no_springs")
        return "-".join(parts)

    def _first_call(self, call) -> bool:
        """Run the first call of this process for the batch's stage combination; when it was
        never built under this cache key, say so in one line first (it compiles, once).
        Returns whether it was built now."""
        combo = self._combination()
        if combo in _READY:
            self._batch()
            call()
            return False
        label = f"building the compiled engine for {combo.replace('-', ', ').replace('_', ' ')}"
        folder = cache.cache_dir()
        marker = folder / f"built-{combo}"
        built = not self.cached or not marker.exists()
        step = self._k.step
        cache.enable(None if built else [step.make_batch, step.run])   # (the step carries its callees)
        self._batch()
        if not self.cached:
            print(f"{label}: its controller family is outside the project, so its step is not cached",
                  file=sys.stderr, flush=True)
        elif built:
            print(f"{label}, once: about {cache.build_estimate()} s (cached in {folder})",
                  file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        call()
        _READY.add(combo)
        if built and self.cached:
            cache.record_build(marker, time.perf_counter() - t0)
        return built

    # --- the batch's records -------------------------------------------------------------

    @staticmethod
    def _pushes(step, pushes, B: int):
        Pushes = step.Pushes
        if pushes is None:
            return Pushes(np.zeros(0, np.int64), np.zeros((B, 0, 3)), np.zeros((B, 0)),
                          np.zeros((B, 0)), np.zeros((B, 0)))
        f = lambda a: np.array(a, float, order="C")
        return Pushes(np.array(pushes.body, np.int64), f(pushes.force), f(pushes.start),
                      f(pushes.duration), f(pushes.phase))

    @staticmethod
    def _ground(step, ground, B: int):
        Ground = step.Ground
        if ground is None:
            return Ground(False, np.zeros((B, 3, 3)), np.zeros((B, 3)), np.zeros(B), np.zeros(B))
        f = lambda a: np.array(a, float, order="C")
        return Ground(True, f(ground.rotation), f(ground.origin), f(ground.mu_static), f(ground.mu_dynamic))

    def _window(self, seg, targets: bool, first: bool = False) -> Window:
        """Run the K = len(seg) segments; the Window of the instants they reach (fresh arrays),
        and self.data, self.t of the last."""
        model, B = self.model, self.S.q.shape[0]
        seg = np.asarray(seg, np.int64)
        K, dt = len(seg), model.dt
        ts = np.empty(K + 1)                    # the same sums as the kernel's (and NumPy's) clock
        t = ts[0] = self.t
        for w in range(K):
            for _ in range(seg[w]):
                t = t + dt
            ts[w + 1] = t
        before = self._heading_schedule()
        nb, nj, nm = model.nb, model.nj, self.O.muscle.shape[2]
        e = lambda *shape: np.empty((K, B) + shape)
        WB = self._k.step.Window(
            q=e(model.nq), qd=e(model.nv), R=e(nb, 3, 3), quat=e(nb, 4), pos=e(nb, 3), V=e(nb, 6),
            vel=e(nb, 3), joint_quat=e(nj, 4), com=e(3), com_vel=e(3), torque=e(nj, 3),
            targets=e(nj, 4), muscle=e(self.O.muscle.shape[1], nm), foot_force=e(2, 3),
            foot_cop=e(2, 3), phase=e(), stance=np.empty((K, B), np.int64),
            swaps=np.empty((K, B), np.int64))
        self._run(self.bt, ts[:-1], seg, bool(targets), bool(first), WB)
        self.t = float(ts[-1])
        kin = Kinematics(R=WB.R, quat=WB.quat, pos=WB.pos, anchor=None, S=None, S_root=None, s=None,
                         V=WB.V, omega=WB.V[..., :3], vel=WB.vel, qd_pad=None,
                         joint_quat=WB.joint_quat, skew=None)
        torques = self.C is not None and self.family.gives_torque
        muscle_out = None
        if self.MU is not None:
            rows = WB.muscle.shape[2] if self.MU.E is not None else self._k.muscles.N_REPORT_OUTPUTS
            muscle_out = MuscleOutputs(*(WB.muscle[:, :, k] for k in range(rows)))
        window = Window(t=ts[1:], q=WB.q, qd=WB.qd, kin=kin, com=WB.com, com_vel=WB.com_vel,
                        foot_force=WB.foot_force, foot_cop=WB.foot_cop, stance=WB.stance,
                        phase=WB.phase, desired_heading=self._headings(before, ts[1:]),
                        swaps=WB.swaps, torque=WB.torque if torques else None,
                        targets=WB.targets if (targets and torques) else None, muscle_out=muscle_out)
        control = None if self.C is None else self.family.state(self.C, self.t)
        self.data = _last(window, control)
        return window

    def _heading_schedule(self):
        """(desired heading (B,), turn time (B,), turn heading (B,)) before a call (turns are
        the controller's: none without one)."""
        turn_time = self.S.turn_time.copy() if self.C is not None else np.full(self.S.q.shape[0], np.inf)
        return self.desired_heading, turn_time, self.S.turn_heading.copy()

    @staticmethod
    def _headings(before, ts):
        """(K, B) the desired heading at each instant ts (K,): a turn is made at the first step
        that reaches its time (= the kernel's S.turn_time <= t)."""
        heading, turn_time, turn_heading = before
        return np.where(turn_time[None] <= ts[:, None], turn_heading[None], heading[None])

    @property
    def desired_heading(self) -> np.ndarray:
        if self.C is None:
            return np.zeros(self.S.q.shape[0])
        return self.family.desired_heading(self.C).copy()

    @property
    def ground(self):
        return self.params.ground

    # --- the Sim protocol ----------------------------------------------------------------

    def run(self, k: int, targets: bool = False) -> np.ndarray:
        return self._window([k], targets).swaps[0].copy()

    def run_window(self, seg, targets: bool = False) -> Window:
        return self._window(seg, targets)

    def keep(self, mask: np.ndarray) -> None:
        rows = np.asarray(mask)
        self.params = self.params.take(rows)
        self.S, self.G, self.O = take_rows(self.S, rows), take_rows(self.G, rows), take_rows(self.O, rows)
        self.PU = self.PU._replace(**{f: getattr(self.PU, f)[rows] for f in ("force", "start", "duration", "phase")})
        if self.C is not None:
            self.C = self.family.take(self.C, rows)
        if self.MU is not None:
            self.MU = self._k.muscles.take_record(self.MU, rows)
        self._batch()
        self.data = self.data.take(rows)


def _last(window: Window, control) -> Data:
    """Data of a window's last instant (copies: the Window's arrays stay the caller's)."""
    kin, c = window.kin, lambda a: None if a is None else a[-1].copy()
    V = kin.V[-1].copy()
    last = Kinematics(R=c(kin.R), quat=c(kin.quat), pos=c(kin.pos), anchor=None, S=None, S_root=None,
                      s=None, V=V, omega=V[..., :3], vel=c(kin.vel), qd_pad=None,
                      joint_quat=c(kin.joint_quat), skew=None)
    m = window.muscle_out
    muscle_out = None if m is None else MuscleOutputs(*(c(getattr(m, f.name)) for f in fields(m)))
    return Data(t=float(window.t[-1]), q=c(window.q), qd=c(window.qd), control=control, kin=last,
                com=c(window.com), com_vel=c(window.com_vel), torque=c(window.torque),
                targets=c(window.targets), foot_force=c(window.foot_force),
                foot_cop=c(window.foot_cop), muscle_out=muscle_out)
