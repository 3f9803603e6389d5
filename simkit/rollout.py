"""Rollouts: B controlled bipeds simulated as one batch, with failure monitors, objective
accumulators and trajectory recording. A failed biped is dropped from the batch at once, so
the rest run faster; rows never interact, so a biped's result does not depend on its batch."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from gaits.errors import MusclegaitError
from simkit import channels, contact, engine
from simkit.conditions import realize
from simkit.controllers import family_of
from simkit.data import Data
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


@dataclass(frozen=True)
class Record:
    """Which trajectory channel groups to keep, and at what rate (Hz)."""
    groups: tuple[str, ...] = ("body_poses", "com", "feedback_torques", "controller", "contact")
    rate_hz: float = 100.0


@dataclass
class Observation:
    """What monitors, accumulators and recorders see, for the n alive bipeds (leading axis n);
    `rows` (n,) are their indices in the batch. See docs/CONTRACTS.md."""
    t: float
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
            conditions=None) -> list[RolloutResult]:
    """Simulate len(controllers) bipeds for `duration` seconds from their start states.
    controllers: one per biped, of one family (`simkit.controllers`: SimBiCon's
    gaits.schema.Controller, or a registered family's).

    monitors: callables monitor(model, obs) -> (n,) bool (True = failed), with a `.name`;
    accumulators: objects with update(model, obs) (rows say which bipeds) and
    result() -> dict[str, (B,) array]; both run every `observe_every` steps (5 ms by default).
    A biped whose state turns NaN fails as "diverged". muscles: per biped a MuscleSet holding the
    model's muscles (its Fmax, l_opt, l_slack are the biped's), or None for the model's own.
    conditions: per biped a `simkit.conditions.Conditions` (pushes, heading and turn, ground,
    start-state noise), in place of `pushes` and `desired_heading`."""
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
    rows = np.arange(B)
    n_steps = int(round(duration / model.dt))
    every_rec = max(1, int(round(1.0 / (record.rate_hz * model.dt)))) if record else 0
    frames: list = []
    stats = _Stats(B, _com_height(params.ground, sim.data), params.control.desired_heading, sim.data.com)
    steps_taken = np.zeros(B, int)

    i = 0
    while True:
        due_obs = i % observe_every == 0 or i == n_steps
        due_rec = every_rec and i % every_rec == 0
        if due_obs or due_rec:
            obs = _observe(model, sim, rows)
            if due_rec:
                frames.append(_frame(model, obs, record.groups, sim))
            if due_obs:
                stats.update(obs)
                for acc in accumulators:
                    acc.update(model, obs)
                failed = _check(model, obs, monitors, results)
                if failed.any() or i == n_steps:
                    for k in np.flatnonzero(failed):
                        results[rows[k]].duration = sim.data.t
                    keep = ~failed
                    if i == n_steps or not keep.any():
                        for k in np.flatnonzero(keep):
                            results[rows[k]].duration = sim.data.t
                        break
                    rows = rows[keep]
                    sim.keep(keep)
        k = _next_due(i, n_steps, observe_every, every_rec) - i
        steps_taken[rows] += sim.run(k, targets=True)
        i += k

    acc_terms = [acc.result() for acc in accumulators]
    traj = _assemble(frames, B) if record else None
    for b, res in enumerate(results):
        res.steps = int(steps_taken[b])
        res.stats = stats.result(b, res.duration)
        res.terms = {k: float(v[b]) for terms in acc_terms for k, v in terms.items()}
        if traj is not None:
            res.trajectory = traj[b]
    return results


def _next_due(i: int, n_steps: int, observe_every: int, every_rec: int) -> int:
    """The first step index after i that is observed (every observe_every-th, the last) or
    recorded (every every_rec-th)."""
    due = min(n_steps, (i // observe_every + 1) * observe_every)
    if every_rec:
        due = min(due, (i // every_rec + 1) * every_rec)
    return due


def _com_height(ground, data: Data) -> np.ndarray:
    """(B,) COM height above the ground plane (ground None: y = 0)."""
    return data.com[:, 1] if ground is None else ground.height(data.com[:, None])[:, 0]


def _observe(model: Model, sim, rows) -> Observation:
    data, ground = sim.data, sim.ground
    kin, cs, n = data.kin, data.control, len(rows)
    heading = heading_angle(kin.quat[:, 0])
    return Observation(
        t=data.t, rows=rows, com=data.com, com_vel=data.com_vel, body_pos=kin.pos, body_quat=kin.quat,
        body_vel=kin.vel, body_omega=kin.omega, heading=heading, com_height=_com_height(ground, data),
        ground_heading=heading if ground is None else ground.heading(kin.quat[:, 0]),
        q=data.q, qd=data.qd, torque=data.torque, targets=data.targets, joint_quat=kin.joint_quat,
        foot_force=data.foot_force, foot_cop=data.foot_cop,
        touch=lambda: contact.ground_touch(model, kin, ground),
        stance=cs.stance, phase=cs.phase, alive=np.ones(n, bool),
        desired_heading=sim.desired_heading, muscle=data.muscle_out)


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


def _check(model, obs: Observation, monitors, results) -> np.ndarray:
    """Run the monitors; record the first failure of each biped. Returns (n,) failed.

    `diverged` first: the rollout's own check, or in its place a monitor that says it checks
    the same and more (`checks_divergence = True`, optimize.failures' `diverged` criterion):
    computed once. Rows that did not fail cost no Python loop."""
    own = next((mon for mon in monitors if getattr(mon, "checks_divergence", False)), None)
    failed = diverged(obs) if own is None else np.array(own(model, obs), bool)
    name = DIVERGED if own is None else own.name
    if failed.any():
        for k in np.flatnonzero(failed):
            results[obs.rows[k]].failure, results[obs.rows[k]].failure_time = name, obs.t
    for mon in monitors:
        if mon is own:
            continue
        hit = np.asarray(mon(model, obs), bool)
        if not hit.any():
            continue
        hit = hit & ~failed
        for k in np.flatnonzero(hit):
            results[obs.rows[k]].failure, results[obs.rows[k]].failure_time = mon.name, obs.t
        failed |= hit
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


def _frame(model: Model, obs: Observation, groups, sim) -> tuple:
    """(rows, {channel: (n, ...)}) of one recorded step: TIME and the channels of `groups`."""
    values = {"time": np.full(len(obs.rows), obs.t), "body_pos": obs.body_pos, "body_quat": obs.body_quat,
              "q": obs.q, "qd": obs.qd, "com": obs.com, "com_vel": obs.com_vel, "torque": obs.torque,
              "phase": obs.phase, "stance": obs.stance.astype(np.int8), "joint_quat": obs.joint_quat,
              "target_quat": obs.targets, "foot_force": obs.foot_force, "foot_cop": obs.foot_cop}
    m = obs.muscle
    if m is not None:
        values.update(excitation=m.excitation, activation=m.activation, desired_activation=m.desired,
                      muscle_force=m.force, muscle_length=m.length)
        if "fibres" in groups:
            pennation, strain, tendon = tendon_state(model.muscles, m, sim.params.muscle)
            values.update(fibre_length=m.fibre_length, fibre_length_norm=m.fibre_length_norm,
                          fibre_velocity=m.fibre_velocity, pennation=pennation,
                          tendon_strain=strain, tendon_force=tendon)
        if "metabolics" in groups:
            values["metabolic_power"] = muscle_power(model.muscles, m).total
    for g in groups:
        if g in channels.FAMILY_GROUPS:                  # a controller family's own channels
            values.update(channels.FAMILY_GROUPS[g].read(sim.params, sim.data))
    names = (channels.TIME,) + tuple(c.name for g in groups for c in channels.GROUPS[g])
    return obs.rows, {k: np.array(values[k]) for k in names}


def _assemble(frames, B) -> list[dict]:
    """Per-biped trajectories {channel: (T, ...)} from per-step frames of the alive rows."""
    out = [dict() for _ in range(B)]
    if not frames:
        return out
    names = frames[0][1].keys()
    per_row: list[dict[str, list]] = [{k: [] for k in names} for _ in range(B)]
    for rows, values in frames:
        for k, r in enumerate(rows):
            for name in names:
                per_row[r][name].append(values[name][k])
    for b in range(B):
        out[b] = {name: np.array(v) for name, v in per_row[b].items()}
    return out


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
        r = obs.rows
        self.min_height[r] = np.minimum(self.min_height[r], obs.com_height)
        self.last_com[r] = obs.com
        dev = np.abs(wrap_angle(obs.ground_heading - obs.desired_heading))
        self.max_dev[r] = np.maximum(self.max_dev[r], dev)

    def result(self, b, duration) -> dict:
        d = self.desired[b]
        forward = np.array([np.sin(d), 0.0, np.cos(d)])       # heading 0 faces +z
        dist = float((self.last_com[b] - self.com0[b]) @ forward)
        return {"distance": dist, "mean_speed": dist / duration if duration > 0 else 0.0,
                "min_com_ratio": float(self.min_height[b] / self.height0[b]),
                "max_heading_deviation": float(self.max_dev[b])}
