"""One rollout of a gait with its outcome: the library function behind `musclegait simulate`."""
from __future__ import annotations

import math
import time
from pathlib import Path

from gaits.errors import MusclegaitError

SIMULATE_FAILURES = ("com_drop", "heading", "diverged")    # with their default thresholds


def simulate(gait_name: str, duration: float = 10.0, heading: float = 0.0, pushes=(),
             out: str | None = None, rate_hz: float = 100.0, groups=None,
             actuation: str = "torque", failures=SIMULATE_FAILURES, metrics: bool = False,
             engine: str | None = None) -> dict:
    """Run one rollout; returns the outcome dict printed by the command. engine: what runs it
    (simkit.engine.ENGINES; None: the default)."""
    import simkit
    from gaits.library import load_gait
    from optimize.failures import FAILURES, make_monitors

    if not 0 < duration < math.inf:
        raise MusclegaitError(f"--duration must be positive and finite, got {duration}")
    if not math.isfinite(heading):
        raise MusclegaitError(f"--heading must be finite, got {heading}")
    if out and not 0 < rate_hz < math.inf:
        raise MusclegaitError(f"--rate must be positive and finite, got {rate_hz}")
    from optimize.actuation import build_model, muscle_set
    from gaits.builtin import gait_for
    source, calibrated = gait_for(gait_name, actuation)
    gait = load_gait(source)
    mset = muscle_set(gait, actuation)
    model = build_model(gait, mset, engine=engine)
    for p in pushes:
        if p.body not in model.body_names:
            raise MusclegaitError(f"--push: no body {p.body!r}; bodies: {', '.join(model.body_names)}")
    record = None
    if out:
        record = simkit.Record(rate_hz=rate_hz) if groups is None else simkit.Record(tuple(groups), rate_hz)
        unknown = set(record.groups) - set(simkit.rollout_channel_groups(model))
        if unknown:
            raise MusclegaitError(f"--groups: unknown or not simulated: {', '.join(sorted(unknown))} "
                                  f"(available: {', '.join(simkit.rollout_channel_groups(model))})")
    unknown = [f for f in failures if f not in FAILURES]
    if unknown:
        raise MusclegaitError(f"--failures: unknown {unknown[0]!r} (known: {', '.join(FAILURES)})")
    writer = _open_writer(out, gait, model, record, actuation, mset) if out else None
    try:
        run_record = record
        if metrics:                 # the metrics need these groups; the run file keeps the user's own
            need = ("body_poses", "com", "controller", "contact")
            run_record = simkit.Record(tuple(dict.fromkeys((record.groups if record else ()) + need)),
                                       record.rate_hz if record else 100.0)
        from optimize.objectives import Accumulator
        objective = Accumulator({"feedback_torque": {"weight": 1.0}}, model, 1)
        t0 = time.perf_counter()
        result = simkit.rollout(model, [gait.controller], duration,
                                monitors=make_monitors({n: FAILURES[n].settings for n in failures}, model),
                                accumulators=[objective], record=run_record, pushes=tuple(pushes),
                                desired_heading=heading)[0]
        wall = time.perf_counter() - t0
        outcome = {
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
        if metrics:
            from storage.gait_metrics import gait_metrics
            from storage.geometry import from_biped
            geometry = from_biped(gait.biped, body_names=model.body_names)
            outcome["metrics"] = gait_metrics(result.trajectory, geometry, heading)
            if record is None:
                result.trajectory = None
            else:
                keep = {"time"} | {c for g in record.groups for c in simkit.channels.GROUPS[g]}
                result.trajectory = {k: v for k, v in result.trajectory.items() if k in keep}
        if writer is not None:
            _write(writer, result, wall)
            outcome["out"] = out
    except BaseException:
        if writer is not None:           # the file this call created: no empty run file
            writer.close()               # left behind to refuse the next try
            Path(out).unlink(missing_ok=True)
        raise
    return outcome


def _open_writer(out, gait, model, record, actuation, mset):
    from storage.geometry import from_biped
    from storage.writer import RunWriter
    muscles = None if mset is None else mset.muscles
    return RunWriter.create(out, experiment_text=f"# musclegait simulate {gait.name} --actuation {actuation}\n", seed=0,
                            geometry=from_biped(gait.biped, muscles, body_names=model.body_names),
                            param_names=[], term_names=[], groups=list(record.groups),
                            rate_hz=record.rate_hz, meta={"command": "simulate", "gait": gait.name})


def _write(writer, result, wall):
    import numpy as np
    from storage.schema import RolloutRecord
    rec = RolloutRecord(id=0, generation=0, index=0, params=np.zeros(0), fitness=0.0, terms={},
                        failure=result.failure, failure_time=result.failure_time,
                        duration=result.duration, wall_time=wall, trajectory=result.trajectory)
    with writer:
        writer.write_generation(0, [rec])
