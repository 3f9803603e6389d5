"""Failure criteria of a rollout as monitors the simulator calls every control step.

Monitor protocol (what `simkit.rollout(..., monitors=[...])` calls):

    monitor = FAILURES[name](model, **settings)      # fresh for every rollout batch (may keep state)
    monitor.name                                     # the failure reason recorded
    monitor(model, obs) -> (n,) bool                 # True where a row fails at this observation
    monitor.windowed = True                          # optional: it takes a window of instants

`obs` holds the n rows still running (`obs.rows` (n,): their indices in the batch; the first
observation holds every row). The simulator records (name, obs.t) and drops a failed row. A
`windowed` monitor gets K instants at once (`obs.window_shape` = (K, n): K x n entries, instant
by instant, `obs.t` and `obs.rows` per entry) and answers (K x n,); a row's answers after its
first failure are ignored. The others get one instant at a time, and make the whole rollout
observe one instant a call (slower: docs/CONTRACTS.md).

FAILURES holds each criterion with its `settings` (defaults, the experiment's keys) and whether it
is on by default; `diverged` is always on.
"""
from __future__ import annotations

import numpy as np

from gaits.errors import MusclegaitError
from simkit.rollout import DIVERGED, diverged
from simkit.spatial import quat_rotate, wrap_angle


class ComDrop:
    """The COM height above the ground plane falls below `ratio` x its height at the first
    observation."""
    name = "com_drop"
    settings = {"ratio": 0.9}
    default_enabled = True
    windowed = True

    def __init__(self, model, ratio: float):
        self.ratio, self.start_height = ratio, None

    def __call__(self, model, obs):
        height = obs.com_height
        if self.start_height is None:                    # (B,): the first observation has every row
            self.start_height = height.copy()
        return height < self.ratio * self.start_height[obs.rows]


class Heading:
    """The pelvis heading (about the ground plane's normal) deviates more than
    `max_deviation_deg` from the controller's desired heading (`obs.desired_heading`, 0 =
    facing +z)."""
    name = "heading"
    settings = {"max_deviation_deg": 45.0}
    default_enabled = True
    windowed = True

    def __init__(self, model, max_deviation_deg: float):
        self.limit = np.radians(max_deviation_deg)

    def __call__(self, model, obs):
        return np.abs(wrap_angle(obs.ground_heading - obs.desired_heading)) > self.limit


class LegCrossing:
    """A foot passes to the other leg's side: in the frame of the COM's travel over the last
    `window` s (the desired heading until the COM has moved `least_travel` metres in it), the
    left foot's body lies more than `margin` metres right of the right foot's, for `duration` s
    on end, or at once when a capsule of one leg sinks more than `depth` metres into one of the
    other's (`SelfCollision`) while it does.

    Not the pelvis's own heading: the pelvis yaws through every stride, and with a long step the
    fore-aft offset of the feet turned by that yaw alone put a foot "past" the other while the
    feet were a step width apart (issue 34: docs/leg-crossing-cases.png). The travel frame turns
    with a commanded turn as the walker does, a stride late."""
    name = "leg_crossing"
    settings = {"margin": 0.0, "duration": 0.05, "window": 1.0, "least_travel": 0.1, "depth": 0.02}
    default_enabled = True
    windowed = True
    SAMPLE = 0.01           # s between the kept COM samples of the travel window

    def __init__(self, model, margin: float, duration: float, window: float,
                 least_travel: float, depth: float):
        (self.left, _), (self.right, _) = model.foot_bodies      # [left, right] x [foot, toes]
        self.margin, self.duration, self.window, self.least = margin, duration, window, least_travel
        self.collision = SelfCollision(model, depth)
        self.history: list[tuple[float, np.ndarray]] = []        # (t, (B, 3) COM; nan: stopped)
        self.since = None                                        # (B,) crossed since (s) or nan

    def travel_heading(self, obs) -> np.ndarray:
        """(entries,) the heading of the COM's travel over the last `window` s before each
        entry's instant (0 = +z)."""
        K, n = _instants(obs)
        rows, times = obs.rows[:n], np.reshape(obs.t, -1)[::n]
        if self.since is None:
            self.since = np.full(n, np.nan)                      # the first observation: every row
        starts = []                                              # each instant's oldest sample
        for k, t in enumerate(times):
            if not self.history or t >= self.history[-1][0] + self.SAMPLE - 1e-9:
                com = np.full((len(self.since), 3), np.nan)
                com[rows] = obs.com[k * n:(k + 1) * n]
                self.history.append((t, com))
                while self.history[0][0] < t - self.window - 1e-9:
                    self.history.pop(0)
            starts.append(self.history[0][1])
        step = obs.com - np.stack(starts)[:, rows].reshape(K * n, 3)
        moved = np.hypot(step[:, 0], step[:, 2])
        return np.where(moved > self.least, np.arctan2(step[:, 0], step[:, 2]), obs.desired_heading)

    def lateral(self, obs) -> np.ndarray:
        """(entries,) the left foot's offset from the right foot along the travel frame's left axis."""
        heading = self.travel_heading(obs)
        offset = obs.body_pos[:, self.left] - obs.body_pos[:, self.right]      # (entries, 3)
        # the frame's left axis: +x turned by the heading about +y
        return offset[:, 0] * np.cos(heading) - offset[:, 2] * np.sin(heading)

    def __call__(self, model, obs):
        K, n = _instants(obs)
        crossed = (self.lateral(obs) < -self.margin).reshape(K, n)
        rows, times = obs.rows[:n], np.reshape(obs.t, -1)[::n]
        # since: when the crossing that lasts through each instant began (nan: not crossed)
        began = np.maximum.accumulate(np.where(crossed, -1, np.arange(K)[:, None]), axis=0) + 1
        carried = self.since[rows]
        since = np.where(began == 0, np.where(np.isnan(carried), times[0], carried)[None],
                         times[np.minimum(began, K - 1)])
        since = np.where(crossed, since, np.nan)
        self.since[rows] = since[-1]
        lasted = (crossed & (times[:, None] - since >= self.duration - 1e-9)).ravel()
        if not crossed.any():
            return lasted
        if getattr(obs, "window_shape", None) is None:
            return lasted | (crossed.ravel() & self.collision(model, obs))
        at = np.flatnonzero(crossed.ravel())             # the capsules only where crossed
        lasted[at] |= self.collision(model, obs.take(at))
        return lasted


def _instants(obs) -> tuple[int, int]:
    """(K, n): the observation's instants and rows (one instant: (1, its rows))."""
    shape = getattr(obs, "window_shape", None)
    return shape if shape is not None else (1, len(obs.rows))


class NonFootContact:
    """A body other than the feet and toes touches the ground."""
    name = "non_foot_contact"
    settings = {}
    default_enabled = False
    windowed = True

    def __init__(self, model):
        self.others = np.setdiff1d(np.arange(len(model.body_names)), model.foot_bodies.ravel())

    def __call__(self, model, obs):
        return obs.body_contact[:, self.others].any(axis=1)


def _segment_distance(p1, q1, p2, q2):
    """Distance between segments [p1, q1] and [p2, q2], all (..., 3) (Ericson, RTCD §5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    denom = a * e - b * b
    safe = np.where(denom > 1e-12 * a * e, denom, 1.0)
    s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / safe, 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.sqrt((gap * gap).sum(-1))


class SelfCollision:
    """A capsule of one leg sinks more than `depth` metres into a capsule of the other (legs =
    bodies from each foot up to, not including, the root; the shanks of bipV2 brush past each
    other by a few millimetres in fWalk's swing)."""
    name = "self_collision"
    settings = {"depth": 0.02}
    default_enabled = False
    windowed = True

    def __init__(self, model, depth: float):
        biped = model.biped
        parent_of = {j.child: j.parent for j in biped.joints}
        legs = []
        for foot, _ in model.foot_bodies:
            chain, body = [], model.body_names[foot]
            while body != biped.root:
                chain.append(body)
                body = parent_of[body]
            legs.append([(model.body_names.index(b), s) for b in chain
                         for s in biped.body(b).shapes if s.kind == "capsule"])
        pairs = [(i, si, j, sj) for i, si in legs[0] for j, sj in legs[1]]
        if not pairs:
            raise MusclegaitError(f"biped {biped.name!r}: self_collision needs capsules on both legs")
        self.body_a = np.array([p[0] for p in pairs])
        self.body_b = np.array([p[2] for p in pairs])
        self.ends_a = np.array([(p[1].a, p[1].b) for p in pairs])          # (P, 2, 3) body frame
        self.ends_b = np.array([(p[3].a, p[3].b) for p in pairs])
        self.reach = np.array([p[1].radius + p[3].radius for p in pairs]) - depth   # (P,)

    def _world(self, obs, bodies, ends):
        pos, quat = obs.body_pos[:, bodies, None], obs.body_quat[:, bodies, None]   # (n, P, 1, .)
        return pos + quat_rotate(quat, ends)                                      # (n, P, 2, 3)

    def __call__(self, model, obs):
        a, b = self._world(obs, self.body_a, self.ends_a), self._world(obs, self.body_b, self.ends_b)
        dist = _segment_distance(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1])   # (n, P)
        return (dist < self.reach).any(axis=1)


class Diverged:
    """The state is not finite, or a body moves faster than `max_speed` m/s or spins faster than
    `max_spin` rad/s (`simkit.rollout.diverged`)."""
    name = DIVERGED
    settings = {"max_speed": 50.0, "max_spin": 500.0}
    default_enabled = True
    windowed = True
    checks_divergence = True      # the rollout runs it in place of its own finiteness check

    def __init__(self, model, max_speed: float, max_spin: float):
        self.max_speed, self.max_spin = max_speed, max_spin

    def __call__(self, model, obs):
        return diverged(obs, self.max_speed, self.max_spin)


FAILURES = {cls.name: cls for cls in (ComDrop, Heading, LegCrossing, NonFootContact,
                                      SelfCollision, Diverged)}
REQUIRED_FAILURES = (DIVERGED,)


def make_monitors(failures: dict, model) -> list:
    """Fresh monitors for one rollout batch: failures is {name: settings} of the enabled ones."""
    return [FAILURES[name](model, **settings) for name, settings in failures.items()]
