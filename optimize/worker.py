"""The production worker function: simulate one chunk of a population with simkit.

`simulate_chunk(spec, X)` is what every evaluator calls in its workers. It builds the gait's model
once per process (module-level cache), turns each row of X into a Controller, runs them as one
`simkit.rollout` batch with the experiment's monitors and objective accumulator, and scores each
row into a `storage.schema.ScoredRollout`. A batch the simulator raises on is re-run row by row; a row that still
raises fails with reason "error" (a broken rollout is a failed rollout, not a crashed run).
With scenarios (spec.scenarios), a row of X is a job: a parameter vector followed by the index
of the scenario to run it under (`optimize.scenarios.scenario_jobs`), so one batch holds
candidates x scenarios.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

import simkit
from gaits.library import load_gait
from optimize.actuation import build_model, muscle_set
from optimize.failures import make_monitors
from optimize.objectives import Accumulator, fitness
from optimize.params import ParamSpace
from optimize.progress import Sender
from optimize.scenarios import split_jobs
from simkit.rollout import BATCH_LIMIT, DIVERGED
from storage.schema import ScoredRollout

_MODELS: dict = {}       # (gait, actuation, dt, engine, joint damping) -> (Gait, simkit Model), per process


@dataclass(frozen=True)
class RolloutSpec:
    """Everything a worker needs, small and picklable. record: (groups, rate_hz) or None."""
    gait: str
    actuation: str
    dt: float
    duration: float
    space: ParamSpace
    objective: dict
    failures: dict
    penalty: float
    record: tuple | None
    scenarios: tuple = ()            # optimize.scenarios.Scenario; none: rows are plain vectors
    engine: str | None = None        # simkit.engine.ENGINES; None: the default
    joint_damping: float | None = None   # N m s/rad replacing the muscle set's; None: the set's
    survival: tuple = ("time", None)     # (optimize.experiment.SURVIVAL, pace m/s or None)


def spec_for(experiment, space: ParamSpace) -> RolloutSpec:
    log = experiment.logging
    record = None if log.subset == "none" else (tuple(log.groups), log.rate_hz)
    return RolloutSpec(experiment.gait, experiment.actuation, experiment.dt, experiment.duration,
                       space, experiment.objective, experiment.failures, experiment.penalty, record,
                       experiment.scenarios, experiment.engine, experiment.joint_damping,
                       experiment.survival)


def model_for(spec: RolloutSpec):
    """(Gait, Model, MuscleSet or None) of the spec, built once per process."""
    key = (spec.gait, spec.actuation, spec.dt, spec.engine, spec.joint_damping)
    if key not in _MODELS:
        gait = load_gait(spec.gait)
        mset = muscle_set(gait, spec.actuation, spec.joint_damping)
        _MODELS[key] = gait, build_model(gait, mset, spec.dt, spec.engine), mset
    return _MODELS[key]


def score(result, spec: RolloutSpec, wall_time: float) -> ScoredRollout:
    """A ScoredRollout from a simkit RolloutResult; non-finite terms make it a "diverged" failure."""
    terms = {name: float(v) for name, v in result.terms.items()}
    failure, failure_time = result.failure, result.failure_time
    if not failure and not all(math.isfinite(v) for v in terms.values()):
        failure, failure_time = DIVERGED, result.duration
    survived = failure_time
    if spec.survival[0] == "distance":        # metres walked, at most at `pace` (m/s)
        pace = spec.survival[1]
        survived = result.stats.get("distance", 0.0)
        survived = survived if pace is None else min(survived, pace * failure_time)
    return ScoredRollout(fitness=fitness(terms, spec.objective, failure, survived, spec.penalty),
                         terms=terms, failure=failure, failure_time=failure_time,
                         duration=result.duration, wall_time=wall_time, trajectory=result.trajectory)


@dataclass(frozen=True)
class _Job:
    """One rollout of a batch: its controller, muscle set (or None) and scenario (or None)."""
    controller: object
    muscles: object
    scenario: object


def _rollout(spec: RolloutSpec, model, jobs: list, progress: str | None = None) -> list:
    record = simkit.Record(groups=list(spec.record[0]), rate_hz=spec.record[1]) if spec.record else None
    controllers = [j.controller for j in jobs]
    muscles = None if jobs[0].muscles is None else [j.muscles for j in jobs]
    conditions, settings = None, None
    if jobs[0].scenario is not None:
        conditions = [j.scenario.conditions for j in jobs]
        if "target_speed" in spec.objective:              # a scenario's own target speed
            own = spec.objective["target_speed"]["speed"]
            speed = [own if j.scenario.target_speed is None else j.scenario.target_speed for j in jobs]
            settings = {"target_speed": {"speed": np.array(speed)}}
    accumulators = [Accumulator(spec.objective, model, len(jobs), settings)]
    if progress:                                         # a progress line's address
        accumulators.append(Sender(progress, len(jobs), spec.duration))
    return simkit.rollout(model, controllers, spec.duration, record=record, muscles=muscles,
                          conditions=conditions, monitors=make_monitors(spec.failures, model),
                          accumulators=accumulators)


def _rollouts_or_none(spec: RolloutSpec, model, jobs: list, progress=None) -> list:
    """RolloutResults of the batch (in batches of at most BATCH_LIMIT); if one raises, of each
    of its rows alone, None for a row that raises."""
    if len(jobs) > BATCH_LIMIT:
        return [r for s in range(0, len(jobs), BATCH_LIMIT)
                for r in _rollouts_or_none(spec, model, jobs[s:s + BATCH_LIMIT], progress)]
    try:
        return _rollout(spec, model, jobs, progress)
    except Exception as exc:
        if len(jobs) > 1:
            return [r for j in jobs for r in _rollouts_or_none(spec, model, [j], progress)]
        print(f"musclegait worker: a rollout raised {type(exc).__name__}: {exc}", file=sys.stderr)
        return [None]


def simulate_chunk(spec: RolloutSpec, X: np.ndarray, progress: str | None = None) -> list[ScoredRollout]:
    """Simulate the rows of X (n, D), or jobs (n, D + 1) with scenarios, as one batch; returns n
    ScoredRollouts in row order. progress: the address of an optimize.progress.Receiver that
    the batch tells how far it is."""
    gait, model, mset = model_for(spec)
    scenarios = [None] * len(X)
    if spec.scenarios:
        X, which = split_jobs(X)
        scenarios = [spec.scenarios[s] for s in which]
    jobs = [_Job(spec.space.controller(gait.controller, x), spec.space.muscles(mset, x), s)
            for x, s in zip(X, scenarios)]
    start = time.perf_counter()
    results = _rollouts_or_none(spec, model, jobs, progress)
    wall = (time.perf_counter() - start) / len(jobs)
    error = ScoredRollout(fitness=fitness({}, spec.objective, "error", 0.0, spec.penalty),
                          failure="error", failure_time=0.0, wall_time=wall)
    return [error if r is None else score(r, spec, wall) for r in results]
