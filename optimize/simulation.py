"""One rollout of a gait with its outcome: the library function behind `musclegait simulate`.

The command imports this module for SIMULATE_FAILURES to build its `--help`, which must load no
NumPy and no simulator (tests/test_cli_startup.py: 0.3-0.5 s of a start); so the project imports
sit in the functions that run a rollout."""
from __future__ import annotations

import math
import time
from pathlib import Path

from gaits.errors import MusclegaitError
from optimize.progress import ProgressLine, SimulatedTime

SIMULATE_FAILURES = ("com_drop", "heading", "diverged")    # with their default thresholds


def simulate(gait_name: str, duration: float = 10.0, heading: float = 0.0, pushes=(),
             out: str | None = None, rate_hz: float = 100.0, groups=None,
             actuation: str | None = None, failures=SIMULATE_FAILURES, metrics: bool = False,
             engine: str | None = None, progress: bool = False) -> dict:
    """Run one rollout; returns the outcome dict printed by the command. actuation: torque or a
    muscle set (None: the gait's own); engine: what runs it (simkit.engine.ENGINES; None: the
    default)."""
    _check_options(duration, heading, out, rate_hz, failures)
    gait, actuation, model, mset, calibrated = _prepared(gait_name, actuation, engine, pushes)
    record = _user_record(model, groups, rate_hz) if out else None
    writer = _open_writer(out, gait, _gait_source(gait_name, gait), model, record, actuation, mset) \
        if out else None
    try:
        result, wall = _run(gait, model, duration, heading, pushes, failures,
                            _with_metric_groups(record) if metrics else record, progress)
        outcome = _outcome(gait, model, actuation, calibrated, duration, result, wall)
        if metrics:
            outcome["metrics"] = _metrics(gait, model, result, heading)
            result.trajectory = _kept(result.trajectory, record)
        if writer is not None:
            _write(writer, result, wall)
            outcome["out"] = out
    except BaseException:
        if writer is not None:           # the file this call created: no empty run file
            writer.close()               # left behind to refuse the next try
            Path(out).unlink(missing_ok=True)
        raise
    return outcome


def _check_options(duration, heading, out, rate_hz, failures) -> None:
    from optimize.failures import FAILURES  # import cost: see the module docstring
    if not 0 < duration < math.inf:
        raise MusclegaitError(f"--duration must be positive and finite, got {duration}")
    if not math.isfinite(heading):
        raise MusclegaitError(f"--heading must be finite, got {heading}")
    if out and not 0 < rate_hz < math.inf:
        raise MusclegaitError(f"--rate must be positive and finite, got {rate_hz}")
    unknown = [f for f in failures if f not in FAILURES]
    if unknown:
        raise MusclegaitError(f"--failures: unknown {unknown[0]!r} (known: {', '.join(FAILURES)})")


def _prepared(gait_name, actuation, engine, pushes):
    """(Gait, its actuation, Model, MuscleSet or None, the shipped calibration used or None).
    A built-in gait given another actuation runs its shipped calibration for it, if any."""
    # import cost: see the module docstring
    from gaits.builtin import gait_for
    from gaits.library import load_gait
    from optimize.actuation import actuation_of, build_model, muscle_set
    source, calibrated = gait_for(gait_name, actuation) if actuation else (gait_name, None)
    gait = load_gait(source)
    actuation = actuation_of(gait, actuation)
    mset = muscle_set(gait, actuation)
    model = build_model(gait, mset, engine=engine)
    for p in pushes:
        if p.body not in model.body_names:
            raise MusclegaitError(f"--push: no body {p.body!r}; bodies: {', '.join(model.body_names)}")
    return gait, actuation, model, mset, calibrated


def _user_record(model, groups, rate_hz):
    """The simkit.Record of --groups (default groups when None), checked against the model."""
    import simkit  # import cost: see the module docstring
    if rate_hz > 1 / model.dt:
        raise MusclegaitError(f"--rate must be at most {1 / model.dt:g} Hz, the simulation's rate "
                              f"(1/dt: a rollout logs at most once a step), got {rate_hz:g}")
    record = simkit.Record(rate_hz=rate_hz) if groups is None else simkit.Record(tuple(groups), rate_hz)
    available = simkit.rollout_channel_groups(model)
    unknown = set(record.groups) - set(available)
    if unknown:
        raise MusclegaitError(f"--groups: unknown or not simulated: {', '.join(sorted(unknown))} "
                              f"(available: {', '.join(available)})")
    return record


METRIC_GROUPS = ("body_poses", "com", "controller", "contact")     # what gait_metrics reads


def _with_metric_groups(record):
    """The record the rollout needs for --metrics: the user's groups and METRIC_GROUPS."""
    import simkit  # import cost: see the module docstring
    groups = tuple(dict.fromkeys((record.groups if record else ()) + METRIC_GROUPS))
    return simkit.Record(groups, record.rate_hz if record else 100.0)


def _run(gait, model, duration, heading, pushes, failures, record, progress=False):
    """(RolloutResult, wall seconds) of the one rollout, with the report's objective (and, with
    muscles, the metabolic cost of transport: Umberger 2010 with the basal rate); progress: a
    progress line on stderr while it runs (optimize.progress)."""
    # import cost: see the module docstring
    import simkit
    from optimize.failures import FAILURES, make_monitors
    from optimize.objectives import Accumulator
    terms = {"feedback_torque": {"weight": 1.0}}
    if model.muscles is not None:
        terms["metabolic"] = {"weight": 1.0, "energy_model": "umberger2010", "basal": True}
    objective = Accumulator(terms, model, 1)
    line = ProgressLine(duration) if progress else None
    t0 = time.perf_counter()
    try:
        result = simkit.rollout(model, [gait.controller], duration,
                                monitors=make_monitors({n: FAILURES[n].settings for n in failures}, model),
                                accumulators=[objective, *([SimulatedTime(line)] if line else [])],
                                record=record, pushes=tuple(pushes), desired_heading=heading)[0]
    finally:
        if line:
            line.close()
    return result, time.perf_counter() - t0


def _outcome(gait, model, actuation, calibrated, duration, result, wall) -> dict:
    return {
        "gait": gait.name, "actuation": actuation, "engine": model.engine,
        "calibrated": calibrated.name if calibrated else None,      # the shipped gains used
        "duration": duration, "simulated": result.duration,
        "survived": not result.failure, "failure": result.failure or None,
        "failure_time": None if math.isnan(result.failure_time) else result.failure_time,
        "steps": result.steps, **result.stats,
        "feedback_torque": result.terms["feedback_torque"],   # the report's objective, N m
        "wall_time": wall,
        "realtime_factor": result.duration / wall if wall > 0 else None,
    }


def _metrics(gait, model, result, heading) -> dict:
    """storage.gait_metrics' measures, and with muscles the cost of transport, J/(kg m)."""
    # import cost: see the module docstring
    from storage.gait_metrics import gait_metrics
    from storage.geometry import from_biped
    out = gait_metrics(result.trajectory, from_biped(gait.biped, body_names=model.body_names), heading,
                      gait.biped.feet)
    if "metabolic" in result.terms:
        out["cost_of_transport"] = result.terms["metabolic"]
    return out


def _kept(trajectory, record):
    """The trajectory as the user's record asked for it (the metrics' extra groups dropped)."""
    import simkit  # import cost: see the module docstring
    if record is None:
        return None
    keep = {"time"} | {c.name for g in record.groups for c in simkit.channels.GROUPS[g]}
    return {k: v for k, v in trajectory.items() if k in keep}


def _gait_source(gait_name, gait) -> str:
    """What the run file records as its gait, for `compare` and `export` to load its biped: a
    built-in gait's name, else the gait file's absolute path (its name may be no built-in's)."""
    from gaits.builtin import GAITS  # import cost: see the module docstring
    if str(gait_name).lower() in (g.lower() for g in GAITS):
        return gait.name
    return str(Path(gait_name).resolve())


def _open_writer(out, gait, source, model, record, actuation, mset):
    # import cost: see the module docstring
    from storage.geometry import from_biped
    from storage.writer import RunWriter
    muscles = None if mset is None else mset.muscles
    return RunWriter.create(out, experiment_text=f"# musclegait simulate {gait.name} --actuation {actuation}\n", seed=0,
                            geometry=from_biped(gait.biped, muscles, body_names=model.body_names),
                            param_names=[], term_names=[], groups=list(record.groups),
                            rate_hz=record.rate_hz,
                            meta={"command": "simulate", "gait": source, "actuation": actuation})


def _write(writer, result, wall):
    # import cost: see the module docstring
    import numpy as np
    from storage.schema import RolloutRecord
    rec = RolloutRecord(id=0, generation=0, index=0, params=np.zeros(0), fitness=0.0, terms={},
                        failure=result.failure, failure_time=result.failure_time,
                        duration=result.duration, wall_time=wall, trajectory=result.trajectory)
    with writer:
        writer.write_generation(0, [rec])
