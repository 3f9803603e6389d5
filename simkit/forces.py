"""Force builders: scripted pushes, point forces on bodies, joint torques -> generalized forces.

Spatial forces are (B, nb, 6) arrays [moment about the world origin, force], world frame, as
the dynamics takes them (`f_ext`); generalized forces are (B, nv)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from simkit import batch, spatial
from simkit.cache import per_model
from simkit.kinematics import Kinematics
from simkit.types import Model


@dataclass(frozen=True)
class Push:
    """A scripted push: `force` (N, world) on `body`'s CoM for `duration` s from `start`; with a
    `phase` in [0, 1), from the first moment at or after `start` when the gait cycle reaches
    that phase (see `cycle_phase`)."""
    body: str
    force: tuple[float, float, float]
    start: float
    duration: float
    phase: float | None = None


@dataclass(frozen=True, eq=False)
class Pushes:
    """P push slots per biped (part of `simkit.params.Params`): slot p acts on body `body[p]`
    with force[b, p] (N, world) for duration[b, p] s from start[b, p] or, where phase[b, p] is
    not nan, from the first moment at or after start[b, p] when biped b's gait cycle passes
    phase[b, p]. A biped without a push in a slot has start inf there."""
    body: tuple[int, ...]         # (P,) body index of each slot, shared by the batch
    force: np.ndarray             # (B, P, 3)
    start: np.ndarray             # (B, P) s
    duration: np.ndarray          # (B, P) s
    phase: np.ndarray             # (B, P) gait-cycle phase, nan for a push at `start`

    def take(self, rows) -> "Pushes":
        return batch.take(self, rows)

    @staticmethod
    def of(model: Model, pushes, B: int) -> "Pushes | None":
        """The same pushes (a sequence of Push) for B bipeds; None when there is none."""
        return Pushes.per_biped(model, [tuple(pushes)] * B)

    @staticmethod
    def per_biped(model: Model, pushes) -> "Pushes | None":
        """The pushes of each biped (a sequence of B sequences of Push); None when there is
        none. Slots are (body, k-th push of a biped on that body) in body order, so a biped's
        forces add up in the same order whatever the rest of its batch."""
        rows = [tuple(p) for p in pushes]
        for p in (p for row in rows for p in row):
            if p.body not in model.body_names:
                raise MusclegaitError(f"push: no body {p.body!r}; bodies: {', '.join(model.body_names)}")
        slot_of = [[(model.body_index(p.body), sum(q.body == p.body for q in row[:k]))
                    for k, p in enumerate(row)] for row in rows]
        slots = sorted({s for row in slot_of for s in row})
        if not slots:
            return None
        index = {s: i for i, s in enumerate(slots)}
        B, P = len(rows), len(slots)
        force, start = np.zeros((B, P, 3)), np.full((B, P), np.inf)
        duration, phase = np.zeros((B, P)), np.full((B, P), np.nan)
        for b, row in enumerate(rows):
            for p, s in zip(row, slot_of[b]):
                i = index[s]
                force[b, i] = np.asarray(p.force, float)
                start[b, i], duration[b, i] = float(p.start), float(p.duration)
                phase[b, i] = np.nan if p.phase is None else float(p.phase)
        return Pushes(tuple(s[0] for s in slots), force, start, duration, phase)


def cycle_phase(control) -> np.ndarray:
    """(B,) phase of the gait cycle in [0, 1): a cycle is a left stance then a right stance
    (SimBiCon phase φ of each), so 0 is the start of a left stance and 0.5 of a right one."""
    return (np.minimum(control.phase, 1.0) + control.stance) / 2.0 % 1.0


def push_forces(model: Model, kin: Kinematics, pushes: Pushes, t: float,
                start: np.ndarray | None = None) -> np.ndarray | None:
    """Spatial forces (B, nb, 6) of the pushes active at time t, or None when none is.
    start: (B, P) when each push starts (phase pushes once triggered), default pushes.start."""
    start = pushes.start if start is None else start
    active = (start <= t) & (t < start + pushes.duration)             # (B, P)
    if not active.any():
        return None
    f = np.zeros((kin.pos.shape[0], model.nb, 6))
    for p in np.flatnonzero(active.any(0)):
        b = pushes.body[p]
        F = np.where(active[:, p, None], pushes.force[:, p], 0.0)      # (B, 3)
        f[:, b, 3:] += F
        f[:, b, :3] += spatial.cross(kin.pos[:, b], F)
    return f


def _triggered(pushes: Pushes, data) -> tuple[np.ndarray, np.ndarray]:
    """(push_start (B, P), cycle (B,)): when each push starts (inf for a phase push not yet
    triggered), and the gait-cycle phase now. A phase push starts at the first step, at or
    after its earliest start, whose gait-cycle phase passed its phase since the last step."""
    started = data.push_start
    if started is None:
        started = np.where(np.isnan(pushes.phase), pushes.start, np.inf)
    if data.control is None:
        return started, data.cycle_phase
    now = cycle_phase(data.control)
    before = (now if data.cycle_phase is None else data.cycle_phase)[:, None]
    after, phase = now[:, None], pushes.phase
    with np.errstate(invalid="ignore"):                                 # nan: time pushes
        passed = np.where(before <= after, (before < phase) & (phase <= after),
                          (before < phase) | (phase <= after))          # the cycle wrapped
    due = passed & (pushes.start <= data.t) & np.isinf(started)
    return (np.where(due, data.t, started) if due.any() else started), now


def point_forces(model: Model, kin: Kinematics, body: np.ndarray, local: np.ndarray,
                 force: np.ndarray) -> np.ndarray:
    """Spatial forces (B, nb, 6) of world-frame point forces `force` (B, n, 3) applied at points
    `local` (n, 3) fixed in bodies `body` (n,) (muscle via points, for instance)."""
    point = kin.pos[:, body] + (kin.R[:, body] @ local[..., None])[..., 0]
    wrench = np.concatenate((spatial.cross(point, force), force), axis=-1)
    onehot = (body[None, :] == np.arange(model.nb)[:, None]).astype(float)
    return onehot @ wrench


def control_forces(model: Model, kin: Kinematics, torque: np.ndarray, sources=None) -> np.ndarray:
    """Joint torques (B, nj, 3) acting on each child (reaction on its parent), world frame ->
    generalized forces (B, nv): the projection on each DOF's world axis. sources: a per_model
    function giving which of the nj·3 padded joint DOFs each DOF takes (nv,) (nj·3: none),
    default `dof_sources`."""
    B, nj = torque.shape[:2]
    pad = np.empty((B, nj * 3 + 1))                                   # the padded DOFs, then a 0
    pad[:, -1] = 0.0
    np.matmul(np.swapaxes(kin.S[..., :3, :], -1, -2), torque[..., None],
              out=pad[:, :-1].reshape(B, nj, 3, 1))
    return pad.take((sources or dof_sources)(model), axis=1)


@per_model
def dof_sources(model: Model) -> np.ndarray:
    """(nv,) index of each DOF among the padded joint DOFs (joint·3 + slot); the root's six
    DOFs take none (nj·3)."""
    src = np.full(model.nv, model.nj * 3)
    j, k = np.nonzero(model.dof_index >= 0)
    src[model.dof_index[j, k]] = j * 3 + k
    return src


def stage(model: Model, params, data):
    """Pipeline stage: data.f_applied (B, nb, 6), the pushes active at data.t, or None; with
    phase pushes also data.push_start (B, P) and data.cycle_phase (B,) (the triggers' state)."""
    pushes = params.pushes
    if pushes is None:
        data.f_applied = None
        return data
    start = None
    if not np.isnan(pushes.phase).all():
        start, data.cycle_phase = _triggered(pushes, data)
        data.push_start = start
    data.f_applied = push_forces(model, data.kin, pushes, data.t, start)
    return data
