"""The optimization loop: ask -> evaluate -> tell -> log (with the checkpoint) -> progress.

`optimize(experiment, out)` starts a run file, `resume(path)` continues one from its last
committed generation (or, when none was committed, runs its stored experiment from the start).
Each generation is committed to the run file together with the driver's state after `tell`, so
a resumed run (after Ctrl-C, SIGKILL or a finished run given more generations) asks exactly what
the uninterrupted run would have: bit-identical results.
Ctrl-C stops at once and keeps every committed generation; a new run file in which no
generation was committed is removed (nothing half-written is left).
With scenarios, each candidate runs once per scenario (one job each, split across the workers
in large batches) and the driver is told the aggregate of its per-scenario fitness.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.schema import body_order
from optimize import drivers
from optimize.actuation import TORQUE, actuation_of, muscle_set
from optimize.evaluators import make_evaluator
from optimize.experiment import EvaluatorSettings, Experiment, stored_experiment
from optimize.objectives import MUSCLE_OBJECTIVES
from optimize.params import ParamSpace
from optimize.scenarios import check_bodies, scenario_jobs
from optimize.worker import RolloutSpec, simulate_chunk, spec_for
from storage.geometry import from_biped
from storage.reader import Run
from storage.schema import PICKLED_CHECKPOINTS, RolloutRecord, pickled_checkpoints
from storage.writer import DiskFull, RunFileExists, RunWriter, locked_by_a_writer


@dataclass(frozen=True)
class Setup:
    """What an experiment resolves to before any rollout: all validation happens here."""
    experiment: Experiment
    gait: object
    space: ParamSpace
    spec: RolloutSpec
    geometry: dict


@dataclass
class GenerationReport:
    """One generation, for the progress line. best: the best fitness of a candidate whose
    rollouts all finished (none failed), since optimize or resume started; median: of this
    generation's finished rollouts' fitness (both None while none finished: a failed rollout's
    fitness is the penalty less its survival, no measure of the gait); failures (reason ->
    count) of its `rollouts`; eta_s: None without a generation or evaluation limit; lost: the
    workers that died in it (evaluators.LostWorker)."""
    generation: int
    generations: int | None
    evaluations: int
    best: float | None
    median: float | None
    failures: Counter
    rollouts_per_s: float
    eta_s: float | None
    lost: list = field(default_factory=list)
    survived: tuple[int, int] | None = None   # with scenarios: (rollouts survived, rollouts)
    rollouts: int = 0


@dataclass
class RunSummary:
    path: str
    stop: str                        # the stop reason, or "interrupted"
    generations: int                 # committed generations in the file
    new_generations: int             # of which this session ran
    evaluations: int
    best_fitness: float
    best_params: dict                # parameter name -> value
    failures: dict = field(default_factory=dict)    # reason -> count, this session
    wall_s: float = 0.0
    rerun_rollouts: int = 0          # re-run after a worker died, this session
    scenarios: int = 0               # each candidate (evaluation) ran under this many


def prepare(experiment: Experiment) -> Setup:
    """Load the gait, resolve the actuation (the experiment's, else the gait's own) and the
    parameters against it, derive the worker spec and geometry."""
    try:
        gait = load_gait(experiment.gait)
    except MusclegaitError as exc:
        raise MusclegaitError(f"{experiment.source}: gait: {exc}") from None
    experiment = dataclasses.replace(experiment, actuation=actuation_of(gait, experiment.actuation))
    if experiment.joint_damping is not None and experiment.actuation == TORQUE:
        raise MusclegaitError(f"{experiment.source}: joint_damping: is the passive viscosity of "
                              f"muscle-driven joints (the gait's actuation is torque)")
    try:
        mset = muscle_set(gait, experiment.actuation, experiment.joint_damping)
    except MusclegaitError as exc:
        raise MusclegaitError(f"{experiment.source}: actuation: {exc}") from None
    needs = [t for t in experiment.objective if t in MUSCLE_OBJECTIVES]
    if needs and mset is None:
        raise MusclegaitError(f"{experiment.source}: objective.{needs[0]}: needs muscle actuation "
                              f"(actuation is torque)")
    space = ParamSpace.build(gait.controller, list(experiment.parameters), muscles=mset)
    check_bodies(experiment.scenarios, body_order(gait.biped), experiment.source)
    return Setup(experiment, gait, space, spec_for(experiment, space),
                 from_biped(gait.biped, mset.muscles if mset else None))


def evaluator_settings(base: EvaluatorSettings, backend=None, workers=None, address=None):
    """The experiment's evaluator settings with command-line overrides (None = keep)."""
    e = EvaluatorSettings(backend or base.backend, base.workers if workers is None else workers,
                          address if address is not None else base.address)
    if e.address is not None and e.backend != "ray":
        raise MusclegaitError(f"--address is for the ray backend (backend is {e.backend!r})")
    if e.workers < 0:
        raise MusclegaitError(f"--workers must be >= 0 (got {e.workers})")
    return e


def optimize(experiment: Experiment, out=None, *, backend=None, workers=None, address=None,
             fn=simulate_chunk, progress=None) -> RunSummary:
    """Run an experiment into a new run file `out` (default: runs/<name>-<UTC time>.h5).
    backend/workers/address override the experiment's evaluator; fn is the worker function
    (see evaluators); progress(GenerationReport) is called once each generation is committed
    (by the writer's background thread, while the next generation runs)."""
    setup = prepare(experiment)
    settings = evaluator_settings(experiment.evaluator, backend, workers, address)
    if out is None:
        out = Path("runs") / f"{experiment.name}-{datetime.now(timezone.utc):%Y%m%d-%H%M%S}.h5"
    out = Path(out)
    if out.exists():
        raise MusclegaitError(_existing_out(out))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MusclegaitError(f"{out}: cannot create its folder {out.parent} "
                              f"({exc.strerror})") from None
    try:                                 # exclusive: of two runs given one --out, one gets it
        writer = RunWriter.create(
            out, experiment_text=experiment.text, seed=experiment.seed, geometry=setup.geometry,
            param_names=setup.space.names, term_names=list(experiment.objective),
            groups=setup.spec.record[0] if setup.spec.record else [],
            rate_hz=experiment.logging.rate_hz,
            meta={"source": experiment.source, "engine": experiment.engine,
                  "actuation": setup.experiment.actuation},
            scenarios=[(s.name, s.describe()) for s in experiment.scenarios],
            aggregate=experiment.aggregate.describe())
    except RunFileExists:
        raise MusclegaitError(_existing_out(out)) from None
    try:
        driver = drivers.DRIVERS[experiment.driver.kind](setup.space, experiment.driver, experiment.seed)
        return _run(setup, driver, writer, settings, fn, progress)
    except DiskFull as exc:
        writer.close()
        if writer.generations:
            raise
        full = DiskFull(exc.where, "no generation was committed (the run file is removed); "
                                   "free space and run it again")
        full.hard_exit = exc.hard_exit
        raise full from None
    finally:
        writer.close()
        if writer.generations == 0:
            out.unlink(missing_ok=True)


def resume(path, generations: int | None = None, *, backend=None, workers=None, address=None,
           fn=simulate_chunk, progress=None) -> RunSummary:
    """Continue a run file from its last committed generation: until the experiment's stop
    rules, or for exactly `generations` more generations (replacing the stored limits). A file
    with no committed generation (its optimizer killed in the first) starts its stored
    experiment afresh: the same seed gives the results of a run never interrupted."""
    run = Run(path)                      # the whole layout checked: nothing written to a bad file
    meta = run.meta
    setup = stored_setup(meta, path, "resume (browse, plot, replay or export it)")
    if meta["version"] <= PICKLED_CHECKPOINTS:
        raise MusclegaitError(f"{path}: {pickled_checkpoints(meta['version'])}")
    experiment = setup.experiment
    settings = evaluator_settings(experiment.evaluator, backend, workers, address)
    if meta["committed_generations"]:
        driver = _checkpoint(run, setup, meta["committed_generations"])
    else:                                # killed in its first generation: start it afresh
        driver = drivers.DRIVERS[experiment.driver.kind](setup.space, experiment.driver, experiment.seed)
    if generations is not None:
        if generations < 1:
            raise MusclegaitError(f"--generations must be >= 1 (got {generations})")
        driver.stop_rules = drivers.StopRules(generations=driver.generation + generations)
    if stop := driver.stop():
        return _summary(setup, driver, str(path), stop, meta["committed_generations"], 0, Counter(), 0.0)
    with RunWriter.open_append(path) as writer:
        return _run(setup, driver, writer, settings, fn, progress)


def _checkpoint(run, setup: Setup, committed: int):
    """The driver in the state stored with the last committed generation (data only: see
    optimize.drivers.state); one line when it is not a state of the experiment's driver."""
    arrays, attrs = run.checkpoint(-1)
    e = setup.experiment
    try:
        return drivers.DRIVERS[e.driver.kind].from_state(setup.space, e.driver, e.seed, arrays, attrs)
    except drivers.BadState as exc:
        raise MusclegaitError(f"{run.path}: the checkpoint of its last committed generation (of "
                              f"{committed}) cannot be resumed ({exc}); the file is damaged") from None


def _existing_out(path: Path) -> str:
    """Why `optimize --out` refuses an existing file, in words that agree with `resume`."""
    if not path.is_file():
        return f"{path}: already exists and is not a file; choose another --out"
    if locked_by_a_writer(path):
        return (f"{path}: already exists, and another process is writing it (an optimization "
                "running into it now); choose another --out")
    try:
        meta = Run(path).meta
    except MusclegaitError as exc:
        problem = str(exc).removeprefix(f"{path}: ")
        return f"{path}: already exists ({problem}); choose another --out"
    if _is_simulation(meta):
        return f"{path}: already exists (a `musclegait simulate --out` file); choose another --out"
    n = meta["committed_generations"]
    if n == 0:
        return (f"{path}: already exists with no committed generation (stopped during the "
                f"first): `musclegait resume {path}` runs its stored experiment from the start, "
                "or choose another --out")
    return (f"{path}: already exists with {n} committed generation{'s' * (n > 1)}: "
            f"`musclegait resume {path}` continues it, or choose another --out")


def _is_simulation(meta: dict) -> bool:
    """A run file written by `musclegait simulate --out` (one rollout, no experiment)."""
    return meta["meta"].get("command") == "simulate"


def stored_setup(meta: dict, path, nothing_to: str) -> Setup:
    """The Setup of the experiment a run file holds (`storage.reader.Run(path).meta`), as it ran
    (its engine: optimize.experiment.stored_experiment); one line for a simulation's file, which
    holds no experiment: "... nothing to `nothing_to`"."""
    if _is_simulation(meta):
        raise MusclegaitError(f"{path}: holds a simulation (`musclegait simulate --out`, gait "
                              f"{meta['meta'].get('gait', '?')}), not an optimization: nothing to "
                              f"{nothing_to}")
    return prepare(stored_experiment(meta, path))


def _run(setup: Setup, driver, writer, settings: EvaluatorSettings, fn, progress) -> RunSummary:
    evaluator = make_evaluator(settings.backend, fn, setup.spec, settings.workers, settings.address)
    start, failures, stop, first = time.perf_counter(), Counter(), "", writer.generations
    rerun, best = 0, None
    try:
        while not (stop := driver.stop()):
            report = _generation(setup, driver, evaluator, writer, progress, best)
            best = report.best
            failures.update(report.failures)
            rerun += sum(lost.rerun for lost in report.lost)
        writer.wait()                    # the last generation's commit (and its progress)
    except KeyboardInterrupt:
        stop = "interrupted"
    finally:
        evaluator.close()
    writer.wait()                        # the writer commits the last generation in a thread
    return _summary(setup, driver, str(writer.path), stop, writer.generations,
                    writer.generations - first, failures, time.perf_counter() - start, rerun)


def _generation(setup: Setup, driver, evaluator, writer, progress=None,
                best=None) -> GenerationReport:
    """One generation: ask, evaluate, tell, then hand it to the writer; progress(report) is
    called once it is committed (in the writer's thread: a progress line never names a
    generation that a kill right after it would lose). best: the report's best before it."""
    generation, first = driver.generation, driver.evaluations
    S = len(setup.spec.scenarios)
    t0 = time.perf_counter()
    X = driver.ask()
    outcomes = evaluator.evaluate(scenario_jobs(X, S) if S else X)
    lost = list(evaluator.lost)
    own = np.array([o.fitness for o in outcomes])
    F = setup.experiment.aggregate(own.reshape(len(X), S)) if S else own
    driver.tell(X, F)
    keep = _trajectory_kept(setup.experiment.logging.subset, F)
    names = list(setup.experiment.objective)
    records = []
    for j, o in enumerate(outcomes):
        i, s = divmod(j, S) if S else (j, -1)          # candidate in the generation, scenario
        records.append(RolloutRecord(
            id=first * max(S, 1) + j, generation=generation, index=i, params=X[i], fitness=F[i],
            terms={k: o.terms.get(k, math.nan) for k in names}, failure=o.failure,
            failure_time=o.failure_time, duration=o.duration, wall_time=o.wall_time,
            trajectory=o.trajectory if keep[i] else None, candidate=first + i, scenario=s,
            rollout_fitness=o.fitness))
    writer.wait()                        # the previous generation's commit, overlapped
    seconds = time.perf_counter() - t0
    failures = Counter(o.failure for o in outcomes if o.failure)
    finished = np.array([not o.failure for o in outcomes])
    whole = finished.reshape(len(X), S).all(1) if S else finished    # candidates, none failed
    best = min([best, *F[whole]], key=lambda f: math.inf if f is None else f)
    report = GenerationReport(
        generation=generation, generations=driver.stop_rules.generations,
        evaluations=driver.evaluations, best=None if best is None else float(best),
        median=float(np.median(own[finished])) if finished.any() else None, failures=failures,
        rollouts_per_s=len(outcomes) / seconds, eta_s=_eta(driver, seconds, len(F)), lost=lost,
        survived=(len(outcomes) - sum(failures.values()), len(outcomes)) if S else None,
        rollouts=len(outcomes))
    writer.write_generation(generation, records, driver.state(),
                            rerun_rollouts=sum(w.rerun for w in lost),
                            on_commit=(lambda: progress(report)) if progress else None)
    return report


def _trajectory_kept(subset: str, F: np.ndarray) -> np.ndarray:
    """(lambda,) bool: whose trajectory is stored under the logging subset."""
    if subset == "all":
        return np.ones(len(F), bool)
    return np.arange(len(F)) == np.argmin(F) if subset == "best" else np.zeros(len(F), bool)


def _eta(driver, gen_seconds: float, popsize: int) -> float | None:
    rules = driver.stop_rules
    left = [g - driver.generation for g in [rules.generations] if g is not None]
    left += [math.ceil((e - driver.evaluations) / popsize) for e in [rules.evaluations] if e is not None]
    return max(0, min(left)) * gen_seconds if left else None


def _summary(setup, driver, path, stop, generations, new, failures, wall, rerun=0) -> RunSummary:
    best = {} if driver.best_x is None else dict(zip(setup.space.names, driver.best_x.tolist()))
    return RunSummary(path, stop, generations, new, driver.evaluations, driver.best_f, best,
                      dict(failures), wall, rerun, len(setup.experiment.scenarios))

