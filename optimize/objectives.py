"""Objective terms of a rollout (SPEC §5), accumulated per control step, and the fitness.

Accumulator protocol (what `simkit.rollout(..., accumulator=acc)` calls):
    acc.update(model, obs) -> None            every control step, with the Observation the
                                              monitors see; rows with obs.alive False are ignored
    acc.result() -> dict[str, (B,) float64]   once at the end: each term's value per row
The simulator stores row i's `{name: float(values[i])}` as `RolloutResult.terms`.

A term averages a per-step quantity over the row's alive steps (`value`), then may transform the
mean (`finish`). Fitness = sum of weight x term (lower is better); a failed rollout instead gets
`penalty - survived time`, so longer survival ranks better and every fitness is finite.
"""
from __future__ import annotations

import numpy as np


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


class Term:
    """One objective term: `value(model, obs) -> (B,)` per step, averaged over alive steps, then
    `finish(mean (B,)) -> (B,)`. `settings` are its experiment keys with their defaults."""
    name = ""
    settings: dict = {}

    def __init__(self, model):
        pass

    def finish(self, mean):
        return mean


class FeedbackTorque(Term):
    """The report's objective: sum over joints of |tau~_j| (PD feedback torques), N m."""
    name = "feedback_torque"

    def value(self, model, obs):
        return np.linalg.norm(obs.torque, axis=-1).sum(-1)          # (B, nj, 3) -> (B,)


class Effort(Term):
    """Sum over joints of |tau_j|^2, (N m)^2."""
    name = "effort"

    def value(self, model, obs):
        return np.square(obs.torque).sum((-2, -1))


class PoseTracking(Term):
    """Sum over joints of the angle between the actual and target joint orientations, rad
    (needs obs.joint_quat, obs.target_quat (B, nj, 4), as the `controller` channel group)."""
    name = "pose_tracking"

    def value(self, model, obs):
        cos_half = np.abs((obs.joint_quat * obs.target_quat).sum(-1))
        return (2.0 * np.arccos(np.clip(cos_half, 0.0, 1.0))).sum(-1)


class TargetSpeed(Term):
    """(mean COM speed along `heading_deg` - `speed`)^2, (m/s)^2."""
    name = "target_speed"
    settings = {"speed": 1.0, "heading_deg": 0.0}

    def __init__(self, model, speed: float, heading_deg: float):
        h = np.radians(heading_deg)
        self.speed, self.forward = speed, np.array([np.sin(h), 0.0, np.cos(h)])

    def value(self, model, obs):
        return obs.com_vel @ self.forward

    def finish(self, mean):
        return np.square(mean - self.speed)


class HeadingError(Term):
    """Mean squared deviation of the pelvis heading from `target_deg`, rad^2."""
    name = "heading"
    settings = {"target_deg": 0.0}

    def __init__(self, model, target_deg: float):
        self.target = np.radians(target_deg)

    def value(self, model, obs):
        return np.square(_wrap(obs.heading - self.target))


OBJECTIVES = {cls.name: cls for cls in (FeedbackTorque, Effort, PoseTracking, TargetSpeed, HeadingError)}


class Accumulator:
    """Per-row running means of the experiment's objective terms over a rollout batch.

    terms: {name: settings incl. "weight"} (the experiment's `objective`); one per batch.
    """

    def __init__(self, terms: dict, model):
        self.terms = {name: OBJECTIVES[name](model, **{k: v for k, v in s.items() if k != "weight"})
                      for name, s in terms.items()}
        self.sums: dict[str, np.ndarray] = {}
        self.count = None

    def update(self, model, obs) -> None:
        alive = np.asarray(obs.alive, bool)
        if self.count is None:
            self.count = np.zeros(alive.shape)
            self.sums = {name: np.zeros(alive.shape) for name in self.terms}
        self.count += alive
        for name, term in self.terms.items():
            with np.errstate(invalid="ignore", over="ignore"):
                self.sums[name] += np.where(alive, term.value(model, obs), 0.0)

    def result(self) -> dict[str, np.ndarray]:
        with np.errstate(invalid="ignore", divide="ignore"):
            return {name: term.finish(self.sums[name] / self.count)
                    for name, term in self.terms.items()}


def fitness(terms: dict, objective: dict, failure: str, failure_time: float, penalty: float) -> float:
    """The scalar to minimize: sum of weight x term, or `penalty - failure_time` if it failed."""
    if failure:
        return penalty - (failure_time if np.isfinite(failure_time) else 0.0)
    return float(sum(s["weight"] * terms[name] for name, s in objective.items()))
