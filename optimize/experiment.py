"""The experiment file (TOML): what to optimize, how, and where to run it.

    name = "fwalk_pd_cma"           gait = "fWalk"        actuation = "torque" (default: the gait's)
    duration = 10.0                 dt = 0.0005           seed = 1
    engine = "compiled" | "numpy"   (what runs the rollouts: simkit.engine; same results to rounding)
    joint_damping = 2.0             (N m s/rad, muscle actuation: replaces the set's joint_damping)
    [objective]   feedback_torque = 1.0  |  target_speed = { weight = 1.0, speed = 1.2 } ...
    [failures]    penalty = 1e6, survival = "time" | "distance", com_drop = { ratio = 0.9 }, ...
    [[parameters]] select = "pd.*.kp", bounds = [0.25, 4.0], relative = "factor", precision = 1.0
    [driver]      kind = "cma" | "random", popsize, sigma0, restarts, restart_strategy
    [driver.stop] generations, evaluations, target, stagnation
    [evaluator]   backend = "serial" | "process" | "ray", workers (0 = all cores), address
    [logging]     groups = [...], rate_hz (<= 1/dt), subset = "all" | "best" | "none"
    aggregate = "mean" | "worst" | { kind = "cvar", fraction = 0.25 }
    [[scenarios]] name, pushes, heading_deg, turn, slope_deg, friction, ... | [scenarios.random]
                  (optimize.scenarios: every candidate runs under every scenario)

`load_experiment(path, overrides)` parses, applies `--set key.path=value` overrides (values are
TOML: `--set driver.popsize=8`, `--set 'logging.groups=["com"]'`, bare words are strings) and
validates everything that needs no gait; `ParamSpace.build` then checks the parameter names
against the gait. Every problem is one `MusclegaitError` line naming the key. Sizes past which
a run only wastes the machine are refused with their reason: popsize <= 10 000 (also after the
restarts' doublings), at most 1 000 scenarios and 100 000 rollouts a generation, duration <=
600 s, dt in [1e-5, 0.001] s (`simkit.build.MAX_DT`: the explicit step against the contact).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from gaits.errors import FormatError, MusclegaitError
from gaits.toml_io import read_text
from optimize.drivers import DRIVERS, DriverSettings, StopRules
from optimize.failures import FAILURES, REQUIRED_FAILURES
from optimize.objectives import OBJECTIVES
from simkit.build import MAX_DT, MIN_DT
from simkit.engine import ENGINES, check_engine
from simkit.types import DEFAULT_ENGINE
from gaits.muscles import MUSCLE_SETS
from optimize.evaluators import BACKENDS
from optimize.params import ParamSpec
from optimize.scenarios import Aggregate, Scenario, parse_aggregate, parse_scenarios
from storage.schema import GROUPS

SUBSETS = ("all", "best", "none")   # whose trajectories are kept: every rollout, each generation's best, none
RESTART_STRATEGIES = ("ipop", "bipop")
_REQUIRED = object()


@dataclass(frozen=True)
class EvaluatorSettings:
    backend: str = "process"
    workers: int = 0                 # 0 = one per core (process) / every CPU of the cluster (ray)
    address: str | None = None       # ray: "auto" | "HOST:PORT"; None starts a local Ray


@dataclass(frozen=True)
class LoggingSettings:
    groups: tuple[str, ...] = ("body_poses", "com", "feedback_torques", "contact", "controller")
    rate_hz: float = 50.0
    subset: str = "all"


@dataclass(frozen=True)
class Experiment:
    """A validated experiment. objective: term -> settings (with "weight"); failures: enabled
    failure -> settings; text: the TOML to store in the run file (overrides applied)."""
    name: str
    gait: str
    actuation: str | None            # None: the gait's own (run.prepare resolves it)
    duration: float
    dt: float
    seed: int
    objective: dict
    failures: dict
    penalty: float
    parameters: tuple[ParamSpec, ...]
    driver: DriverSettings
    evaluator: EvaluatorSettings
    logging: LoggingSettings
    text: str
    source: str
    scenarios: tuple[Scenario, ...] = ()     # none: each candidate runs once, undisturbed
    aggregate: Aggregate = Aggregate()
    engine: str = DEFAULT_ENGINE             # simkit.engine.ENGINES
    joint_damping: float | None = None       # N m s/rad: the muscle set's joint_damping, replaced
    survival: tuple = ("time", None)         # (SURVIVAL, pace m/s or None): how failed rollouts rank


class Table:
    """Typed reads from one TOML table; `finish()` rejects the keys nobody read."""

    def __init__(self, data: dict, prefix: str, source: str):
        self.data, self.prefix, self.source, self.read = data, prefix, source, set()

    def error(self, key: str, problem: str) -> FormatError:
        return FormatError(self.source, None, f"{self.prefix}{key}", problem)

    def get(self, key: str, kind: type | tuple, default=_REQUIRED, check=None, why: str = ""):
        self.read.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, "missing")
            return default
        value = self.data[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        ok = any(isinstance(value, k) and not (isinstance(value, bool) and k is not bool) for k in kinds)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            raise self.error(key, f"must be {names} (got {value!r})")
        if isinstance(value, float) and not math.isfinite(value):    # TOML has nan and inf
            raise self.error(key, f"must be a finite number (got {value!r})")
        if check is not None and not check(value):
            raise self.error(key, f"{why} (got {value!r})")
        return value

    def choice(self, key: str, options, default=_REQUIRED):
        return self.get(key, str, default, lambda v: v in options, f"must be one of {', '.join(options)}")

    def table(self, key: str) -> Table:
        return Table(self.get(key, dict, {}), f"{self.prefix}{key}.", self.source)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.read)
        if unknown:
            known = ", ".join(sorted(self.read))
            raise self.error(unknown[0], f"unknown key (known here: {known})")


# N m s/rad: the muscle sets ship 10; far beyond it the damper, not the muscles, moves the joints
MAX_JOINT_DAMPING = 100.0
# Sizes past which an experiment only wastes the machine. The driver holds a generation's
# candidates and their rollouts' results in memory (popsize 10^7 took 7.7 GB before the first
# rollout); CMA-ES's own default is 4 + 3 ln D (13 for 20 parameters), and IPOP/BIPOP restarts
# double it per restart, up to popsize * 2^restarts.
MAX_POPSIZE = 10_000
# Every candidate runs under every scenario (at most optimize.scenarios.MAX_SCENARIOS of them)
MAX_ROLLOUTS_PER_GENERATION = 100_000
# s: a rollout is simulated and its log held in memory until its generation is written: ten
# minutes of walking is 1.2 million steps at dt 0.5 ms (1e9 s would never end).
MAX_DURATION = 600.0


def _run_name(v: str) -> bool:
    """A name that makes runs/<name>-<time>.h5 a file in runs/ (not elsewhere, not hidden)."""
    return (0 < len(v) <= 200 and v.strip() == v and not v.startswith(".")
            and not any(c in v for c in "/\\") and all(c.isprintable() for c in v))


def _actuation(v: str) -> bool:
    return v == "torque" or v.lower() in (m.lower() for m in MUSCLE_SETS) or v.endswith(".toml")


def _positive(v) -> bool:
    return v > 0 and math.isfinite(v)


def _settings(t: Table, defaults: dict) -> dict:
    return {k: t.get(k, type(d), d) for k, d in defaults.items()}


def _objective(t: Table) -> dict:
    terms = {}
    for name in list(t.data):
        if name not in OBJECTIVES:
            raise t.error(name, f"unknown objective term (terms: {', '.join(OBJECTIVES)})")
        if isinstance(t.data[name], dict):
            sub = t.table(name)
            settings = {"weight": sub.get("weight", float, 1.0), **_settings(sub, OBJECTIVES[name].settings)}
            sub.finish()
        else:
            settings = {"weight": t.get(name, float), **OBJECTIVES[name].settings}
        problem = OBJECTIVES[name].check(settings) if settings["weight"] != 0 else None
        if problem:                          # e.g. tracking's coordinates or reference file
            raise t.error(f"{name}.{problem[0]}", problem[1])
        if settings["weight"] != 0:
            terms[name] = settings
    t.finish()
    if not terms:
        raise t.error("", "no objective term has a non-zero weight")
    return terms


SURVIVAL = ("time", "distance")      # what ranks failed rollouts: penalty - survived time or - m walked


def parse_failures(t: Table) -> tuple[dict, float, tuple[str, float | None]]:
    """(enabled failures -> settings, penalty, (survival, pace)) of a `[failures]` table."""
    penalty = t.get("penalty", float, 1e6, _positive, "must be positive")
    survival = t.get("survival", str, "time", lambda v: v in SURVIVAL, f"must be one of {', '.join(SURVIVAL)}")
    pace = t.get("pace", float, None, lambda v: 0 < v < math.inf, "must be a positive speed (m/s)")
    if pace is not None and survival != "distance":
        raise t.error("pace", 'caps the distance a fall is credited with: set survival = "distance"')
    enabled = {}
    for name, cls in FAILURES.items():
        value = t.data.get(name, cls.default_enabled)
        if isinstance(value, dict):
            sub = t.table(name)
            enabled[name] = _settings(sub, cls.settings)
            sub.finish()
        elif t.get(name, bool, cls.default_enabled):
            enabled[name] = dict(cls.settings)
        elif name in REQUIRED_FAILURES:
            raise t.error(name, "cannot be turned off")
    t.finish()
    return enabled, penalty, (survival, pace)


def _parameters(entries, source: str) -> tuple[ParamSpec, ...]:
    if not isinstance(entries, list) or not entries:
        raise FormatError(source, None, "parameters", "give at least one [[parameters]] entry")
    specs = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise FormatError(source, None, f"parameters[{i}]", "must be a table")
        t = Table(entry, f"parameters[{i}].", source)
        select = t.get("select", str)
        bounds = t.get("bounds", list, check=lambda b: len(b) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in b), why="must be [lo, hi]")
        if not all(map(math.isfinite, bounds)):
            raise t.error("bounds", f"must be finite numbers (got {bounds!r})")
        if bounds[0] > bounds[1]:
            raise t.error("bounds", f"lo > hi ({bounds[0]:g} > {bounds[1]:g})")
        specs.append(ParamSpec(
            select=select, bounds=(float(bounds[0]), float(bounds[1])),
            relative=t.choice("relative", ("factor", "offset"), None),
            start=t.get("start", float, None),
            scale=t.get("scale", float, None, _positive, "must be positive"),
            precision=t.get("precision", float, None, lambda v: v >= 0, "must be >= 0"),
            where=f"parameters[{i}]"))
        if specs[-1].start is not None and specs[-1].relative is None and \
                not bounds[0] <= specs[-1].start <= bounds[1]:
            raise t.error("start", f"{specs[-1].start:g} is outside bounds [{bounds[0]:g}, {bounds[1]:g}]")
        t.finish()
    return tuple(specs)


def _driver(t: Table) -> DriverSettings:
    kind = t.choice("kind", tuple(DRIVERS))
    s = t.table("stop")
    count = (lambda v: v >= 1, "must be >= 1")
    stop = StopRules(generations=s.get("generations", int, None, *count),
                     evaluations=s.get("evaluations", int, None, *count),
                     target=s.get("target", float, None),
                     stagnation=s.get("stagnation", int, None, *count))
    s.finish()
    if stop.generations is None and stop.evaluations is None:
        raise s.error("generations", "give generations or evaluations (a limit on the run)")
    least = 2 if kind == "cma" else 1
    settings = dict(kind=kind, stop=stop, popsize=t.get(
        "popsize", int, 16, lambda v: least <= v <= MAX_POPSIZE,
        f"must be >= {least} and <= {MAX_POPSIZE} (a generation's candidates and rollouts are "
        f"held in memory; CMA-ES's default is 4 + 3 ln D)"))
    if kind == "cma":
        popsize = settings["popsize"]
        grows = lambda v: 0 <= v < 64 and popsize * 2 ** v <= MAX_POPSIZE   # noqa: E731
        settings.update(sigma0=t.get("sigma0", float, 0.2, _positive, "must be positive"),
                        restarts=t.get("restarts", int, 0, grows,
                                       f"must be >= 0, and each restart doubles the population: "
                                       f"popsize {popsize} x 2^restarts must stay <= {MAX_POPSIZE}"),
                        restart_strategy=t.choice("restart_strategy", RESTART_STRATEGIES, "ipop"))
    t.finish()
    return DriverSettings(**settings)


def _evaluator(t: Table) -> EvaluatorSettings:
    e = EvaluatorSettings(backend=t.choice("backend", BACKENDS, "process"),
                          workers=t.get("workers", int, 0, lambda v: v >= 0, "must be >= 0"),
                          address=t.get("address", str, None))
    t.finish()
    if e.address is not None and e.backend != "ray":
        raise t.error("address", f"only the ray backend takes an address (backend is {e.backend!r})")
    return e


def _logging(t: Table) -> LoggingSettings:
    groups = t.get("groups", list, list(LoggingSettings.groups))
    for g in groups:
        if g not in GROUPS:               # (a controller family may have registered more)
            raise t.error("groups", f"unknown channel group {g!r} (groups: {', '.join(GROUPS)})")
    log = LoggingSettings(groups=tuple(groups),
                          rate_hz=t.get("rate_hz", float, LoggingSettings.rate_hz, _positive, "must be positive"),
                          subset=t.choice("subset", SUBSETS, "all"))
    t.finish()
    return log


def apply_override(data: dict, assignment: str) -> None:
    """Apply one `key.path=value` to the parsed TOML (in place); value is TOML, else a string."""
    key, sep, raw = assignment.partition("=")
    if not sep or not key.strip():
        raise MusclegaitError(f"--set {assignment!r}: expected key.path=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    *parents, last = key.strip().split(".")
    node = data
    for part in parents:
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise MusclegaitError(f"--set {key}: no entry {part!r} in a list of {len(node)}")
            node = node[int(part)]
        else:
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise MusclegaitError(f"--set {key}: {part!r} is not a table")
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise MusclegaitError(f"--set {key}: no entry {last!r} in a list of {len(node)}")
        node[int(last)] = value
    else:
        node[last] = value


def parse_experiment(text: str, source: str = "<experiment>", overrides=()) -> Experiment:
    """Validate an experiment given as TOML text; `overrides` are `key.path=value` strings."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(source, None, "", f"not valid TOML: {exc}") from None
    for assignment in overrides:
        apply_override(data, assignment)
    if overrides:
        import tomli_w
        header = f"# {source} with --set " + " --set ".join(overrides) + "\n"
        text = header + tomli_w.dumps(data)
    t = Table(data, "", source)
    fields = dict(
        name=t.get("name", str, Path(source).stem, _run_name,
                   "must be a plain file name (not empty, no / or \\, no leading '.' or "
                   "space): it names the run file, runs/<name>-<UTC time>.h5"),
        gait=t.get("gait", str),
        actuation=t.get("actuation", str, None, _actuation,
                        f"must be torque, a muscle set ({', '.join(MUSCLE_SETS)}) or a .toml file"),
        duration=t.get("duration", float, 10.0, lambda v: 0 < v <= MAX_DURATION,
                       f"must be in (0, {MAX_DURATION:g}] s (ten minutes of walking: each rollout's "
                       f"log is held in memory)"),
        dt=t.get("dt", float, 0.0005, lambda v: MIN_DT <= v <= MAX_DT,
                 f"must be in [{MIN_DT:g}, {MAX_DT:g}] s: the step is explicit, and against the "
                 f"contact's stiffness the gaits diverge from 1 ms on (they walk up to 0.7 ms)"),
        engine=t.get("engine", str, DEFAULT_ENGINE, lambda v: v in ENGINES,
                     f"must be one of {', '.join(ENGINES)}"),
        joint_damping=t.get("joint_damping", float, None, lambda v: 0 <= v <= MAX_JOINT_DAMPING,
                            f"must be in [0, {MAX_JOINT_DAMPING:g}] N m s/rad"),
        seed=t.get("seed", int, 1, lambda v: 1 <= v < 2**32,
                   "must be in [1, 2**32) (pycma takes 0 as 'seed from the clock')"),
        objective=_objective(t.table("objective")),
        parameters=_parameters(t.get("parameters", list, []), source),
        driver=_driver(t.table("driver")),
        evaluator=_evaluator(t.table("evaluator")),
        logging=_logging(t.table("logging")))
    fields["failures"], fields["penalty"], fields["survival"] = parse_failures(t.table("failures"))
    if fields["logging"].rate_hz > 1 / fields["dt"]:
        raise t.error("logging.rate_hz", f"must be at most {1 / fields['dt']:g} Hz, the simulation's "
                                         f"rate (1/dt: a rollout logs at most once a step)")
    if fields["joint_damping"] is not None and fields["actuation"] == "torque":
        raise t.error("joint_damping", "is the passive viscosity of muscle-driven joints (actuation is torque)")
    fields["scenarios"], fields["aggregate"] = _scenarios(t, fields, source)
    t.finish()
    return Experiment(**fields, text=text, source=source)


def _scenarios(t: Table, fields: dict, source: str) -> tuple[tuple[Scenario, ...], Aggregate]:
    """The scenario set and its aggregator; a target speed needs the target_speed term."""
    raw = t.get("scenarios", (list, dict), None)
    aggregate = t.get("aggregate", (str, dict), None)
    if raw is None:
        if aggregate is not None:
            raise t.error("aggregate", "aggregates over scenarios: give [[scenarios]]")
        return (), Aggregate()
    scenarios = parse_scenarios(raw, source, fields["duration"], fields["seed"])
    rollouts = fields["driver"].popsize * len(scenarios)
    if rollouts > MAX_ROLLOUTS_PER_GENERATION:
        raise t.error("scenarios", f"{fields['driver'].popsize} candidates x {len(scenarios)} "
                                   f"scenarios = {rollouts} rollouts a generation, more than "
                                   f"{MAX_ROLLOUTS_PER_GENERATION}: lower driver.popsize or the scenarios")
    if "target_speed" not in fields["objective"]:
        for s in scenarios:
            if s.target_speed is not None:
                raise t.error(f"scenario {s.name!r}: target_speed",
                              "the objective has no target_speed term to aim it at")
    return scenarios, Aggregate() if aggregate is None else parse_aggregate(aggregate, source)


def stored_experiment(meta: dict, path) -> Experiment:
    """The experiment a run file holds (`storage.reader.Run(path).meta`), with the engine its
    rollouts ran on: the one recorded in its meta, or "numpy" for files written before the
    compiled engine (which all ran on NumPy), so that `resume` continues them bit for bit; and,
    where the experiment names no actuation, the one its meta records (its gait's when it ran;
    torque for files written before gaits named theirs)."""
    import dataclasses
    experiment = parse_experiment(meta["experiment_text"], f"{path} (stored experiment)")
    actuation = experiment.actuation or meta["meta"].get("actuation", "torque")
    return dataclasses.replace(experiment, actuation=actuation,
                               engine=check_engine(meta["meta"].get("engine", "numpy")))


def load_experiment(path: str | Path | None, overrides=()) -> Experiment:
    """Read and validate an experiment file; None gives the embedded default (`DEFAULT_EXPERIMENT`)."""
    if path is None:
        return parse_experiment(DEFAULT_EXPERIMENT, "<default experiment: quickstart>", overrides)
    path = Path(path)
    text = read_text(path, "the experiment file")
    return parse_experiment(text, str(path), overrides)


# The experiment `musclegait optimize` runs when given no file: experiments/quickstart.toml
# (a test keeps the two identical).
DEFAULT_EXPERIMENT = """\
# Quickstart: CMA-ES on the PD gains of fWalk's legs, small enough for a laptop (about 10 s on
# 2 cores). `musclegait optimize` without a file runs this experiment. Gains within 0.7-1.4x
# fWalk's and a step of 0.15 of that range keep most rollouts walking (leg crossing ends the
# others): the best and the median feedback torque fall over the 8 generations.
name = "quickstart"
gait = "fWalk"
actuation = "torque"
duration = 3.0
seed = 1

[objective]
feedback_torque = 1.0        # the report's objective: mean over time of sum_j |tau_j|

[failures]
com_drop = { ratio = 0.9 }
heading = { max_deviation_deg = 45.0 }
leg_crossing = true

[[parameters]]
select = "pd.[lr]Hip.k?"
bounds = [0.7, 1.4]
relative = "factor"

[[parameters]]
select = "pd.[lr]Knee.k?"
bounds = [0.7, 1.4]
relative = "factor"

[[parameters]]
select = "pd.[lr]Ankle.k?"
bounds = [0.7, 1.4]
relative = "factor"

[driver]
kind = "cma"
popsize = 8
sigma0 = 0.15
stop = { generations = 8 }

[evaluator]
backend = "process"

[logging]
groups = ["body_poses", "com", "feedback_torques", "contact"]
rate_hz = 30.0
subset = "all"
"""
