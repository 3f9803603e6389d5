"""A candidate judged on a scenario set it was not optimized on: the library function behind
`musclegait evaluate GAIT|RUN.h5 --rollout best --scenarios FILE.toml`.

The scenario file holds `[[scenarios]]` / `[scenarios.random]` as an experiment does (see
optimize.scenarios), and optionally `duration` (default: the run's, or 10 s for a gait), `seed`
(of the random draws, default 1), `aggregate` and a `[failures]` table (default: the run's, or
the experiment defaults for a gait). An experiment file (it names a `gait`) gives its own
scenarios, duration, aggregate and failures: a candidate on the set it was optimized on. A gait is judged with its own parameters, a run's rollout
with its candidate's; its objective is the run's (feedback_torque for a gait).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from collections import Counter
from pathlib import Path

import h5py
import numpy as np

from gaits.builtin import gait_for
from gaits.errors import FormatError, MusclegaitError
from gaits.library import load_gait
from gaits.schema import body_order
from gaits.toml_io import read_text
from optimize.actuation import actuation_of, muscle_set
from optimize.evaluators import make_evaluator
from optimize.experiment import Table, parse_experiment, parse_failures
from optimize.failures import FAILURES
from optimize.params import ParamSpace
from optimize.progress import reporting
from optimize.run import stored_setup
from optimize.scenarios import Aggregate, check_bodies, parse_aggregate, parse_scenarios, scenario_jobs
from optimize.worker import RolloutSpec, simulate_chunk
from simkit.engine import check_engine
from storage.browse import resolve_rollout
from storage.reader import Run
from storage.text import columns, number

FILE_KEYS = ("duration", "seed", "aggregate", "failures", "scenarios")


def evaluate(source: str, scenarios_file: str, rollout: str = "best", *, actuation: str | None = None,
             backend: str = "process", workers: int = 0, address: str | None = None,
             engine: str | None = None, progress: bool = False) -> dict:
    """The outcome of `source` (a gait name or TOML file, or a run file's rollout) under every
    scenario of `scenarios_file`: survival rate, mean outcome, aggregated fitness, and each
    scenario's outcome. actuation: a gait's (None: its own; a run file's rollouts run on the
    run's). engine: what runs the rollouts (None: a run file's own, else the default;
    simkit.engine.ENGINES). progress: a progress line on stderr (optimize.progress)."""
    is_run = Path(source).is_file() and h5py.is_hdf5(source)
    if is_run and actuation is not None:
        raise MusclegaitError(f"--actuation is for a gait: the rollouts of run file {source} run "
                              "on the run's own actuation")
    spec, x, rollout_id, gait = _run_spec(source, rollout) if is_run else _gait_spec(source, actuation)
    text = read_text(scenarios_file, "the scenario file")
    spec, aggregate = _with_scenarios(spec, text, scenarios_file, gait)
    if engine is not None:
        spec = dataclasses.replace(spec, engine=check_engine(engine))
    jobs = scenario_jobs(x[None], len(spec.scenarios))
    with reporting(simulate_chunk, progress, len(jobs), spec.duration) as fn:
        evaluator = make_evaluator(backend, fn, spec, workers, address)
        try:
            outcomes = evaluator.evaluate(jobs)
        finally:
            evaluator.close()
    return _report(source, rollout_id, scenarios_file, spec, aggregate, outcomes)


def _gait_spec(name: str, actuation: str | None):
    if actuation:
        name, _ = gait_for(name, actuation)     # a shipped calibration, as `simulate` uses
    gait = load_gait(name)
    actuation = actuation_of(gait, actuation)
    muscle_set(gait, actuation)                 # one line here, not in every worker
    failures = {n: dict(c.settings) for n, c in FAILURES.items() if c.default_enabled}
    spec = RolloutSpec(name, actuation, 0.0005, 10.0, ParamSpace([]),
                       {"feedback_torque": {"weight": 1.0}}, failures, 1e6, None)
    return spec, np.zeros(0), None, gait


def _run_spec(path: str, rollout: str):
    run = Run(path)
    setup = stored_setup(run.meta, path, "evaluate (evaluate the gait itself)")
    rec = run.rollout(resolve_rollout(run, rollout), channels=[])
    spec = dataclasses.replace(setup.spec, record=None)
    return spec, np.asarray(rec.params, float), rec.id, setup.gait


def _with_scenarios(spec, text: str, path: str, gait):
    """The spec under the file's scenarios (and duration, failures), and its aggregator."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(path, None, "", f"not valid TOML: {exc}") from None
    if "gait" in data:                       # an experiment file: its own scenario set
        e = parse_experiment(text, path)
        if not e.scenarios:
            raise FormatError(path, None, "scenarios", "the experiment has no scenarios")
        check_bodies(e.scenarios, body_order(gait.biped), path)
        return dataclasses.replace(spec, duration=e.duration, scenarios=e.scenarios,
                                   failures=e.failures, penalty=e.penalty,
                                   survival=e.survival), e.aggregate
    t = Table(data, "", path)
    duration = t.get("duration", float, spec.duration, lambda v: 0 < v < math.inf, "must be positive")
    seed = t.get("seed", int, 1, lambda v: v >= 0, "must be >= 0")
    raw = t.get("scenarios", (list, dict), None)
    if raw is None:
        raise t.error("scenarios", "missing: give [[scenarios]] or [scenarios.random]")
    scenarios = parse_scenarios(raw, path, duration, seed)
    aggregate = t.get("aggregate", (str, dict), None)
    aggregate = Aggregate() if aggregate is None else parse_aggregate(aggregate, path)
    failures, penalty, survival = (spec.failures, spec.penalty, spec.survival) if "failures" not in data \
        else parse_failures(t.table("failures"))
    t.finish()
    check_bodies(scenarios, body_order(gait.biped), path)
    if "target_speed" not in spec.objective and any(s.target_speed is not None for s in scenarios):
        raise FormatError(path, None, "target_speed", "the objective has no target_speed term")
    return dataclasses.replace(spec, duration=duration, scenarios=scenarios, failures=failures,
                               penalty=penalty, survival=survival), aggregate


def _report(source, rollout_id, path, spec, aggregate, outcomes) -> dict:
    survived = [not o.failure for o in outcomes]
    F = np.array([o.fitness for o in outcomes])
    ok = [o for o in outcomes if not o.failure]
    terms = {k: float(np.mean([o.terms[k] for o in ok])) if ok else None for k in spec.objective}
    return {
        "source": source, "rollout": rollout_id, "scenarios_file": path,
        "duration": spec.duration, "scenarios": len(outcomes), "survived": int(sum(survived)),
        "survival_rate": float(np.mean(survived)), "aggregate": aggregate.describe(),
        "fitness": float(aggregate(F[None])[0]), "mean_fitness": float(F.mean()),
        "mean_time": float(np.mean([o.duration for o in outcomes])),
        "mean_terms_survived": terms,
        "failures": dict(sorted(Counter(o.failure for o in outcomes if o.failure).items())),
        "outcomes": [{"scenario": s.name, "conditions": s.describe(), "survived": not o.failure,
                      "failure": o.failure or None,
                      "failure_time": None if math.isnan(o.failure_time) else o.failure_time,
                      "duration": o.duration, "fitness": o.fitness, "terms": o.terms}
                     for s, o in zip(spec.scenarios, outcomes)],
    }


def format_report(r: dict) -> str:
    who = r["source"] if r["rollout"] is None else f"{r['source']} rollout {r['rollout']}"
    fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "none"
    terms = ", ".join(f"{k} {number(v)}" for k, v in r["mean_terms_survived"].items())
    rows = [["scenario", "survived", "failure", "t_fail", "fitness"]]
    rows += [[o["scenario"], "yes" if o["survived"] else "no", o["failure"] or "-",
              number(o["failure_time"]),
              f"{o['fitness']:.6g}"] for o in r["outcomes"]]
    return "\n".join([
        f"{who} under {r['scenarios']} scenarios of {r['scenarios_file']} ({r['duration']:g} s each)",
        f"  survived {r['survived']}/{r['scenarios']} ({r['survival_rate']:.0%}); failures: {fails}",
        f"  fitness {r['fitness']:.6g} ({r['aggregate']}), mean {r['mean_fitness']:.6g}; "
        f"mean time {r['mean_time']:.2f} s; mean terms of the survivors: {terms or '-'}",
        *("  " + line for line in columns(rows).splitlines())])
