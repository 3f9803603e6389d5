"""Rollouts: B controlled bipeds simulated as one batch, with failure monitors, objective
accumulators and trajectory recording. A failed biped is dropped from the batch at the end of
its window, so the rest run faster; rows never interact, so a biped's result does not depend on
its batch.

The engine runs a window of K observations in one call (`Sim.run_window`) and the monitors and
objective terms get the K instants at once (`Observation.window_shape`), so Python runs once a
window, not once an observation. A biped that fails inside a window is simulated to the
window's end, and what comes after its failure is dropped: the results are the same bits as
one observation at a time (`window=1`), which a rollout falls back to for a monitor, an
accumulator or a recorded channel group that takes one instant at a time (see docs/CONTRACTS.md)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from gaits.errors import MusclegaitError
from simkit import channels, contact, engine
from simkit.conditions import realize
from simkit.controllers import family_of
from simkit.data import Window, stack_window
from simkit.forces import Push
from simkit.metabolics import muscle_power
from simkit.muscle.stage import tendon_state
from simkit.params import make_params
from simkit.spatial import heading_angle, wrap_angle
from simkit.state import from_gait_state, reference_state
from simkit.types import Model, State

# Bipeds per batch a worker runs at once: larger populations go as consecutive batches of this
# size, whose per-step temporaries stay in cache (a 56-muscle batch of 1024 is ~15 % slower
# per biped than four of 256). Rows are independent, so the results are the same.
BATCH_LIMIT = 256

# A window's observations, rows x instants (128 at B = 1, 16 at B = 8, 1 from B = 128): a row that
# fails inside a window runs on to its end, so short windows waste few steps where many rows fail
# (an optimization of fWalk's gains: 69-74 k steps per core per second with 128, 48-50 k with
# 512), while Python is still a few per cent of a window's time.
WINDOW_ENTRIES = 128


@dataclass(frozen=True)
class Record:
    """Which trajectory channel groups to keep, and at what rate (Hz)."""
    groups: tuple[str, ...] = ("body_poses", "com", "feedback_torques", "controller", "contact")
    rate_hz: float = 100.0


@dataclass
class Observation:
    """What monitors, accumulators and recorders see, for the n alive bipeds (leading axis n);
    `rows` (n,) are their indices in the batch. See docs/CONTRACTS.md.

    Several instants at once (`window_shape` (K, n): monitors get a window of K instants of
    its n rows; accumulators get the entries up to each row's failure): the leading axis holds
    the entries instant by instant (all of one instant's rows, then the next's), `t` and
    `rows` give each entry's time and row. One instant: `t` a float, window_shape None."""
    t: float | np.ndarray
    rows: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    body_vel: np.ndarray
    body_omega: np.ndarray
    heading: np.ndarray
    com_height: np.ndarray
    ground_heading: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    torque: np.ndarray
    targets: np.ndarray
    joint_quat: np.ndarray
    foot_force: np.ndarray
    foot_cop: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    alive: np.ndarray
    desired_heading: np.ndarray
    muscle: object = None            # simkit.muscle.MuscleOutputs of this step, or None
    touch: object = None             # () -> (n, nb) bool: which bodies touch the ground
    window_shape: tuple | None = None

    def take(self, index: np.ndarray) -> "Observation":
        """The entries `index` (indices into the leading axis, in order) of a window's
        observation, as an observation of those entries (window_shape None)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name, v in out.items():
            if isinstance(v, np.ndarray) and v.ndim:
                out[name] = v[index]
        if self.muscle is not None:
            out["muscle"] = self.muscle.take(index)
        out["touch"] = lambda: self.body_contact[index]
        out["window_shape"] = None
        return Observation(**out)

    @property
    def body_contact(self) -> np.ndarray:
        """(n, nb) bool: the body touches the ground (computed on first use: few monitors
        need it, and it costs as much as the rest of an observation at small batches)."""
        got = self.__dict__.get("_body_contact")
        if got is None:
            got = self.__dict__["_body_contact"] = self.touch()
        return got


@dataclass(kw_only=True)
class RolloutBase:
    """What every rollout result carries, from the simulator to the run file (the base of
    RolloutResult, storage.schema.ScoredRollout and RolloutRecord): failure is "" and
    failure_time nan when it did not fail; duration is simulated seconds; terms {name: float}
    the accumulated objective terms; trajectory {channel: (T, ...)} with "time", or None."""
    failure: str = ""
    failure_time: float = math.nan
    duration: float = 0.0
    terms: dict = field(default_factory=dict)
    trajectory: dict | None = None


@dataclass(kw_only=True)
class RolloutResult(RolloutBase):
    """A simulated rollout: the common fields, its walking steps (stance swaps) and outcome
    statistics (distance, mean_speed, min_com_ratio, max_heading_deviation)."""
    steps: int = 0
    stats: dict = field(default_factory=dict)


def _initial_states(model: Model, controllers, initial: State | None) -> State:
    if initial is not None:
        return State(q=initial.q.copy(), qd=initial.qd.copy(), t=initial.t)
    cache, qs, qds = {}, [], []
    family = family_of(controllers)
    for c in controllers:
        start = family.start(c)
        key = id(start)
        if key not in cache:
            cache[key] = reference_state(model) if start is None else from_gait_state(model, start)
        qs.append(cache[key].q[0]), qds.append(cache[key].qd[0])
    return State(q=np.array(qs), qd=np.array(qds))


def rollout(model: Model, controllers: list, duration: float, *, monitors=(),
            accumulators=(), record: Record | None = None, pushes: tuple[Push, ...] = (),
            initial: State | None = None, observe_every: int = 10,
            desired_heading: np.ndarray | float = 0.0, muscles=None,
            conditions=None, window: int | None = None) -> list[RolloutResult]:
    """Simulate len(controllers) bipeds for `duration` seconds from their start states.
    controllers: one per biped, of one family (`simkit.controllers`: SimBiCon's
    gaits.schema.Controller, or a registered family's).

    monitors: callables monitor(model, obs) -> (n,) bool (True = failed), with a `.name`;
    accumulators: objects with update(model, obs) (rows say which bipeds) and
    result() -> dict[str, (B,) array]; both run every `observe_every` steps (5 ms by default),
    on windows of instants when they say they take them (`windowed = True`).
    A biped whose state turns NaN fails as "diverged". muscles: per biped a MuscleSet holding the
    model's muscles (its Fmax, l_opt, l_slack are the biped's), or None for the model's own.
    conditions: per biped a `simkit.conditions.Conditions` (pushes, heading and turn, ground,
    start-state noise), in place of `pushes` and `desired_heading`. window: the observations a
    call of the engine runs to (None: WINDOW_ENTRIES over the rows running; 1: one at a time)."""
    B = len(controllers)
    if conditions is not None and (pushes or np.any(desired_heading)):
        raise MusclegaitError("rollout: give conditions, or pushes and desired_heading, not both")
    if record is not None:
        _check_groups(model, family_of(controllers).name, record.groups)
    params = make_params(model, controllers, pushes=pushes, desired_heading=desired_heading,
                         muscles=muscles)
    start = _initial_states(model, controllers, initial)
    if conditions is not None:
        start, fields, params.control.desired_heading[:] = realize(model, conditions, start)
        params = dataclasses.replace(params, **fields)
    sim = engine.start(model, params, start.q, start.qd, start.t, targets=True)
    results = [RolloutResult() for _ in range(B)]
    n_steps = int(round(duration / model.dt))
    every_rec = max(1, int(round(1.0 / (record.rate_hz * model.dt)))) if record else 0
    steps, observed, recorded = _schedule(n_steps, observe_every, every_rec)
    one_at_a_time = window == 1 or not all(getattr(x, "windowed", False) for x in (*monitors, *accumulators)) \
        or (record is not None and any(g in channels.FAMILY_GROUPS for g in record.groups))
    run = _Run(model, sim, B, monitors, accumulators, record, results)

    # the start instant, then windows of the instants due after it
    run.window(stack_window([sim.data], sim.desired_heading[None].copy(), np.zeros((1, B), int)),
               observed[:1], recorded[:1])
    pos = 1
    while pos < len(steps) and len(run.rows):
        K = 1 if one_at_a_time else window or max(1, WINDOW_ENTRIES // len(run.rows))
        seg = np.diff(steps[pos - 1:pos + K])
        run.window(sim.run_window(seg, targets=True), observed[pos:pos + K], recorded[pos:pos + K])
        pos += len(seg)
    for b in run.rows:
        results[b].duration = sim.data.t
    return run.results()


def _schedule(n_steps: int, observe_every: int, every_rec: int):
    """(steps, observed, recorded) of the instants a rollout stops at: their step indices from
    0 (every observe_every-th, every every_rec-th, and the last) and which it observes and
    records."""
    observed = set(range(0, n_steps, observe_every)) | {n_steps}
    recorded = set(range(0, n_steps + 1, every_rec)) if every_rec else set()
    steps = np.array(sorted(observed | recorded), np.int64)
    return steps, np.isin(steps, list(observed)), np.isin(steps, list(recorded))


class _Run:
    """A rollout's bookkeeping over its windows: the rows still running, their failures, the
    statistics, accumulators and recorded frames."""

    def __init__(self, model, sim, B, monitors, accumulators, record, results):
        self.model, self.sim, self.monitors, self.accumulators = model, sim, monitors, accumulators
        self.record, self.out = record, results
        self.rows = np.arange(B)
        self.stats = _Stats(B, _com_height(sim.ground, sim.data), sim.desired_heading, sim.data.com)
        self.steps_taken = np.zeros(B, int)
        self.frames: list = []

    def window(self, win: Window, observed: np.ndarray, recorded: np.ndarray) -> None:
        """Monitor, accumulate and record the window's instants; drop the rows that failed."""
        model, rows, n = self.model, self.rows, len(self.rows)
        K = len(win.t)
        at = np.flatnonzero(observed)                     # the window's observed instants
        last = np.full(n, K - 1)                          # each row's last instant kept
        failed = np.zeros(n, bool)
        if len(at):
            obs = _observe(model, win, rows, self.sim.ground, at)
            first, names = _first_failures(model, obs, self.monitors, len(at))
            failed = first < len(at)
            last[failed] = at[first[failed]]
        for k in np.flatnonzero(failed):
            res = self.out[rows[k]]
            res.failure, res.failure_time = names[k], float(win.t[last[k]])
            res.duration = float(win.t[last[k]])
        kept = np.arange(K)[:, None] <= last[None]        # (K, n)
        if len(at):
            entries = kept[at].ravel()
            mine = obs if entries.all() else obs.take(np.flatnonzero(entries))
            self.stats.update(mine)
            for acc in self.accumulators:
                acc.update(model, mine)
        rec = np.flatnonzero(recorded)
        if len(rec):                                      # the recorded instants' kept entries
            obs = _observe(model, win, rows, self.sim.ground, rec)
            entries = kept[rec].ravel()
            if not entries.all():
                obs = obs.take(np.flatnonzero(entries))
            local = np.tile(np.arange(n), len(rec))[entries]
            self.frames.append(_frame(model, obs, self.record.groups, self.sim, local))
        self.steps_taken[rows] += np.where(kept, win.swaps, 0).sum(0)
        if failed.any():
            self.rows = rows[~failed]
            if len(self.rows):
                self.sim.keep(~failed)

    def results(self) -> list[RolloutResult]:
        acc_terms = [acc.result() for acc in self.accumulators]
        traj = _assemble(self.frames, len(self.out)) if self.record else None
        for b, res in enumerate(self.out):
            res.steps = int(self.steps_taken[b])
            res.stats = self.stats.result(b, res.duration)
            res.terms = {k: float(v[b]) for terms in acc_terms for k, v in terms.items()}
            if traj is not None:
                res.trajectory = traj[b]
        return self.out


def _com_height(ground, data) -> np.ndarray:
    """(B,) COM height above the ground plane (ground None: y = 0)."""
    return data.com[:, 1] if ground is None else ground.height(data.com[:, None])[:, 0]


def _observe(model: Model, win, rows, ground, at) -> Observation:
    """The Observation of the window's instants `at` (one: a single instant) of its rows."""
    n = len(rows)
    if len(at) == 1:
        k = at[0]
        flat = lambda a: None if a is None else a[k]
        t, shape, g = float(win.t[k]), None, ground
    else:                                             # instant-major entries, K x n
        index = np.asarray(at)
        flat = lambda a: None if a is None else a[index].reshape((len(index) * n,) + a.shape[2:])
        t, shape = np.repeat(win.t[index], n), (len(index), n)
        rows = np.tile(rows, len(index))
        g = None if ground is None else ground.take(np.tile(np.arange(n), len(index)))
    kin, m = win.kin, win.muscle_out
    quat, pos, R, com = flat(kin.quat), flat(kin.pos), flat(kin.R), flat(win.com)
    heading = heading_angle(quat[:, 0])
    touch_kin = SimpleNamespace(R=R, pos=pos)
    muscle = None if m is None else type(m)(**{f.name: flat(getattr(m, f.name))
                                               for f in dataclasses.fields(m)})
    return Observation(
        t=t, rows=rows, com=com, com_vel=flat(win.com_vel), body_pos=pos, body_quat=quat,
        body_vel=flat(kin.vel), body_omega=flat(kin.omega), heading=heading,
        com_height=com[:, 1] if g is None else g.height(com[:, None])[:, 0],
        ground_heading=heading if g is None else g.heading(quat[:, 0]),
        q=flat(win.q), qd=flat(win.qd), torque=flat(win.torque), targets=flat(win.targets),
        joint_quat=flat(kin.joint_quat), foot_force=flat(win.foot_force), foot_cop=flat(win.foot_cop),
        touch=lambda: contact.ground_touch(model, touch_kin, g),
        stance=flat(win.stance), phase=flat(win.phase), alive=np.ones(len(rows), bool),
        desired_heading=flat(win.desired_heading), muscle=muscle, window_shape=shape)


DIVERGED = "diverged"


def diverged(obs: Observation, max_speed: float = math.inf, max_spin: float = math.inf) -> np.ndarray:
    """(n,) bool: the state is not finite (q, qd, com), or a body moves faster than `max_speed`
    m/s or spins faster than `max_spin` rad/s. A rollout stops non-finite rows by itself; the
    `diverged` failure criterion (optimize.failures) adds the speed limits."""
    # a row's sum is finite only if each of its values is (a NaN or an infinity carries through;
    # finite values so large that their sum overflows are a diverged state too): one reduction
    # per array instead of a mask of every value
    bad = ~np.isfinite(obs.q.sum(1) + obs.qd.sum(1) + obs.com.sum(1))
    if max_speed < math.inf or max_spin < math.inf:      # |v| > s as v.v > s² (no sqrt, no norm)
        with np.errstate(invalid="ignore", over="ignore"):
            v, w = obs.body_vel, obs.body_omega
            bad |= ((v * v).sum(-1).max(1) > max_speed * max_speed) | \
                   ((w * w).sum(-1).max(1) > max_spin * max_spin)
    return bad


def _first_failures(model, obs: Observation, monitors, K: int):
    """(first (n,), names (n,)): each row's first failing instant of the observation's K (K:
    none) and the criterion it failed by. At one instant the monitors run in order, the first
    to hit a row names its failure.

    `diverged` first: the rollout's own check, or in its place a monitor that says it checks
    the same and more (`checks_divergence = True`, optimize.failures' `diverged` criterion):
    computed once. Rows that did not fail cost no Python loop."""
    n = len(obs.rows) // K
    own = next((mon for mon in monitors if getattr(mon, "checks_divergence", False)), None)
    first = np.full(n, K)
    names = np.empty(n, object)
    with np.errstate(invalid="ignore", over="ignore"):     # rows past their failure in a window
        for mon in (own if own is not None else _OwnCheck(),) + tuple(m for m in monitors if m is not own):
            hit = np.asarray(mon(model, obs), bool).reshape(K, n)
            if not hit.any():
                continue
            at = np.where(hit.any(0), hit.argmax(0), K)
            sooner = at < first
            first[sooner], names[sooner] = at[sooner], mon.name
    return first, names


class _OwnCheck:
    """The rollout's own divergence check (non-finite state), when no monitor stands in."""
    name = DIVERGED
    windowed = True

    def __call__(self, model, obs):
        return diverged(obs)


def _check(model, obs: Observation, monitors, results) -> np.ndarray:
    """One instant's monitors; records the first failure of each biped. Returns (n,) failed."""
    first, names = _first_failures(model, obs, monitors, 1)
    failed = first < 1
    for k in np.flatnonzero(failed):
        results[obs.rows[k]].failure, results[obs.rows[k]].failure_time = names[k], obs.t
    return failed


def _check_groups(model: Model, family: str, groups) -> None:
    """One line for a group this rollout cannot record (a muscle group without muscles, a
    controller family's group for another family's controllers, an unknown name)."""
    recordable = channels.recordable_groups(model, family)
    for g in groups:
        if g in channels.FAMILY_GROUPS and channels.FAMILY_GROUPS[g].family != family:
            raise MusclegaitError(f"channel group {g!r} records a {channels.FAMILY_GROUPS[g].family} "
                                  f"controller (this rollout's controller is {family})")
        if g not in recordable:
            raise MusclegaitError(f"cannot record channel group {g!r} (recordable: {', '.join(recordable)})")


def _frame(model: Model, obs: Observation, groups, sim, local) -> tuple:
    """(rows, {channel: (entries, ...)}) of recorded entries (one instant's rows, or a window's
    entries): TIME and the channels of `groups`; local: each entry's row among the sim's."""
    values = {"time": np.broadcast_to(np.asarray(obs.t, float), (len(obs.rows),)),
              "body_pos": obs.body_pos, "body_quat": obs.body_quat,
              "q": obs.q, "qd": obs.qd, "com": obs.com, "com_vel": obs.com_vel, "torque": obs.torque,
              "phase": obs.phase, "stance": obs.stance.astype(np.int8), "joint_quat": obs.joint_quat,
              "target_quat": obs.targets, "foot_force": obs.foot_force, "foot_cop": obs.foot_cop}
    m = obs.muscle
    if m is not None:
        values.update(excitation=m.excitation, activation=m.activation, desired_activation=m.desired,
                      muscle_force=m.force, muscle_length=m.length)
        if "fibres" in groups:
            pennation, strain, tendon = tendon_state(model.muscles, m, sim.params.muscle.take(local))
            values.update(fibre_length=m.fibre_length, fibre_length_norm=m.fibre_length_norm,
                          fibre_velocity=m.fibre_velocity, pennation=pennation,
                          tendon_strain=strain, tendon_force=tendon)
        if "metabolics" in groups:
            values["metabolic_power"] = muscle_power(model.muscles, m).total
    for g in groups:
        if g in channels.FAMILY_GROUPS:      # a controller family's own channels (one instant)
            values.update(channels.FAMILY_GROUPS[g].read(sim.params, sim.data))
    names = (channels.TIME,) + tuple(c.name for g in groups for c in channels.GROUPS[g])
    return np.array(obs.rows), {k: np.array(values[k]) for k in names}


def _assemble(frames, B) -> list[dict]:
    """Per-biped trajectories {channel: (T, ...)} from the recorded entries, in time order."""
    if not frames:
        return [dict() for _ in range(B)]
    rows = np.concatenate([r for r, _ in frames])
    values = {name: np.concatenate([v[name] for _, v in frames]) for name in frames[0][1]}
    order = np.argsort(rows, kind="stable")              # by row, in time order within a row
    ends = np.searchsorted(rows[order], np.arange(B + 1))
    return [{name: v[order[ends[b]:ends[b + 1]]] for name, v in values.items()} for b in range(B)]


class _Stats:
    """Outcome statistics of `simulate`: distance along the desired start heading, speed,
    lowest COM relative to the start (heights above the ground plane), largest deviation from
    the desired heading (about the ground's normal)."""

    def __init__(self, B, height0, desired, com0):
        self.com0 = com0.copy()
        self.height0 = height0.copy()
        self.min_height = height0.copy()
        self.last_com = com0.copy()
        self.max_dev = np.zeros(B)
        self.desired = np.broadcast_to(desired, (B,)).copy()

    def update(self, obs: Observation):
        """The observation's entries (one instant, or a window's in time order)."""
        r = obs.rows
        np.minimum.at(self.min_height, r, obs.com_height)
        last = np.full(len(self.last_com), -1)
        np.maximum.at(last, r, np.arange(len(r)))
        seen = np.flatnonzero(last >= 0)
        self.last_com[seen] = obs.com[last[seen]]
        dev = np.abs(wrap_angle(obs.ground_heading - obs.desired_heading))
        np.maximum.at(self.max_dev, r, dev)

    def result(self, b, duration) -> dict:
        d = self.desired[b]
        forward = np.array([np.sin(d), 0.0, np.cos(d)])       # heading 0 faces +z
        dist = float((self.last_com[b] - self.com0[b]) @ forward)
        return {"distance": dist, "mean_speed": dist / duration if duration > 0 else 0.0,
                "min_com_ratio": float(self.min_height[b] / self.height0[b]),
                "max_heading_deviation": float(self.max_dev[b])}
