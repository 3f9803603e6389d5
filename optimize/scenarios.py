"""Scenarios of a robust optimization: named sets of conditions every candidate is
simulated under, and the aggregation of its per-scenario fitness.

In an experiment (or a `musclegait evaluate --scenarios` file):

    aggregate = "mean" | "worst" | { kind = "cvar", fraction = 0.25 }
    [[scenarios]]
    name = "shove"
    pushes = [{ body = "torso", force = [150, 0, 0], start = 2.0, duration = 0.1, phase = 0.25 }]
    heading_deg = 0.0                  # desired heading
    turn = { time = 3.0, by_deg = 20.0 }   # the desired heading changes at a time
    slope_deg = 2.0                    # the ground plane rises 2° toward
    slope_direction_deg = 0.0          #   this heading (0 = forward, +z)
    friction = 0.6                     # ground μ (static = dynamic)
    target_speed = 1.2                 # for the target_speed objective term
    noise = { q = 0.01, qd = 0.05, seed = 3 }   # Gaussian noise on the start state
    [[scenarios]]
    name = "random"
    [scenarios.random]                 # `count` scenarios random-0, random-1, ...
    count = 16
    pushes = [{ body = ["torso", "pelvis"], force = [[-200, 200], 0, 0], phase = [0, 1],
                start = [1.0, 3.0], duration = 0.1 }]
    slope_deg = [-3, 3]

In `random`, a [lo, hi] pair is drawn uniformly and a list of names picks one; the draws come
from `seed` (default: the experiment's seed) and the entry's position, once, when the experiment
is read. A push with a `phase` (of the gait cycle, [0, 1): 0 = start of a left stance, 0.5 of a
right one) starts the first time the walker reaches that phase at or after `start`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gaits.errors import FormatError
from simkit.conditions import Conditions
from simkit.forces import Push

MAX_SLOPE_DEG = 30.0
# Every candidate runs under every scenario (a generation is popsize x scenarios rollouts), and
# every scenario is drawn and kept when the experiment is read: a `random` count of 10^7 took
# 2 GB and never started. A thousand is far more than a robust optimization needs.
MAX_SCENARIOS = 1_000
SEED_LIMIT = 2**32             # seeds in [0, 2**32): NumPy's generators take no negative seed
SCENARIO_KEYS = ("name", "pushes", "heading_deg", "turn", "slope_deg", "slope_direction_deg",
                 "friction", "target_speed", "noise")
PUSH_KEYS = ("body", "force", "start", "duration", "phase")


@dataclass(frozen=True)
class Scenario:
    """One scenario: its name, the simulator's conditions and the target speed (m/s) for the
    target_speed objective term (None: the term's own)."""
    name: str
    conditions: Conditions
    target_speed: float | None = None

    def describe(self) -> dict:
        """The conditions in the experiment file's keys and units (what a run file stores):
        only what differs from flat, undisturbed ground. As a [[scenarios]] entry it reads
        back as this scenario."""
        c, out = self.conditions, {}
        if c.pushes:
            out["pushes"] = [{"body": p.body, "force": list(p.force), "start": p.start,
                              "duration": p.duration, **({} if p.phase is None else {"phase": p.phase})}
                             for p in c.pushes]
        if c.heading:
            out["heading_deg"] = math.degrees(c.heading)
        if c.turn is not None:
            out["turn"] = {"time": c.turn[0], "by_deg": math.degrees(c.turn[1] - c.heading)}
        if c.slope:
            out["slope_deg"] = math.degrees(c.slope)
            if c.slope_direction:
                out["slope_direction_deg"] = math.degrees(c.slope_direction)
        if c.friction is not None:
            out["friction"] = c.friction
        if self.target_speed is not None:
            out["target_speed"] = self.target_speed
        if c.noise is not None:
            out["noise"] = {"q": c.noise[0], "qd": c.noise[1], "seed": c.noise[2]}
        return out


@dataclass(frozen=True)
class Aggregate:
    """How a candidate's per-scenario fitness values become one: `mean`, `worst` (the
    largest) or `cvar` (the mean of the worst `fraction` of them, at least one)."""
    kind: str = "mean"
    fraction: float = 0.25

    def __call__(self, F: np.ndarray) -> np.ndarray:
        """F (lambda, S) per-scenario fitness (lower is better) -> (lambda,)."""
        F = np.asarray(F, float)
        if self.kind == "mean":
            return F.mean(axis=1)
        if self.kind == "worst":
            return F.max(axis=1)
        worst = max(1, math.ceil(self.fraction * F.shape[1] - 1e-9))
        return -np.sort(-F, axis=1)[:, :worst].mean(axis=1)

    def describe(self) -> str:
        return f"cvar {self.fraction:g}" if self.kind == "cvar" else self.kind


AGGREGATORS = ("mean", "worst", "cvar")


class _Reader:
    """Typed reads of one scenario entry with error messages naming its key path."""

    def __init__(self, source: str, prefix: str):
        self.source, self.prefix = source, prefix

    def error(self, key: str, problem: str) -> FormatError:
        return FormatError(self.source, None, f"{self.prefix}{key}".rstrip("."), problem)

    def number(self, value, key: str, check=None, why: str = "") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number (got {value!r})")
        if not math.isfinite(value):
            raise self.error(key, f"must be a finite number (got {value!r})")
        if check is not None and not check(value):
            raise self.error(key, f"{why} (got {value!r})")
        return float(value)

    def table(self, value, key: str, known) -> dict:
        if not isinstance(value, dict):
            raise self.error(key, f"must be a table (got {value!r})")
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", f"unknown key (known here: {', '.join(known)})")
        return value


class _Fixed:
    """Values of a [[scenarios]] entry: each given as it is."""

    def __init__(self, reader: _Reader):
        self.r = reader

    def number(self, value, key, check=None, why=""):
        return self.r.number(value, key, check, why)

    def body(self, value, key):
        if not isinstance(value, str):
            raise self.r.error(key, f"must be a body name (got {value!r})")
        return value

    def integer(self, value, key, check=None, why=""):
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.r.error(key, f"must be an integer (got {value!r})")
        if check is not None and not check(value):
            raise self.r.error(key, f"{why} (got {value!r})")
        return value


class _Drawn(_Fixed):
    """Values of a `random` table: a [lo, hi] pair is drawn uniformly, a list of names picks
    one; every range is checked against the limits whole, before any draw is used."""

    def __init__(self, reader: _Reader, rng: np.random.Generator):
        super().__init__(reader)
        self.rng = rng

    def number(self, value, key, check=None, why=""):
        if isinstance(value, list):
            if len(value) != 2:
                raise self.r.error(key, f"a range must be [lo, hi] (got {value!r})")
            lo, hi = (self.r.number(v, key, check, why) for v in value)
            if lo > hi:
                raise self.r.error(key, f"lo > hi ({lo:g} > {hi:g})")
            return float(self.rng.uniform(lo, hi))
        return self.r.number(value, key, check, why)

    def body(self, value, key):
        if isinstance(value, list):
            if not value:
                raise self.r.error(key, "an empty list of bodies")
            return self.body(value[int(self.rng.integers(len(value)))], key)
        return super().body(value, key)


def _scenario(values: _Fixed, entry: dict, name: str, duration: float, seed_of_noise) -> Scenario:
    """One scenario from an entry's keys (fixed values, or drawn by a _Drawn)."""
    r = values.r
    inside = (lambda v: 0 <= v < duration, f"is outside the rollout [0, {duration:g}) s")
    pushes = []
    raw = entry.get("pushes", [])
    if not isinstance(raw, list):
        raise r.error("pushes", "must be a list of push tables")
    for i, p in enumerate(raw):
        key = f"pushes[{i}]"
        p = r.table(p, key, PUSH_KEYS)
        for need in ("body", "force", "duration"):
            if need not in p:
                raise r.error(f"{key}.{need}", "missing")
        force = p["force"]
        if not isinstance(force, list) or len(force) != 3:
            raise r.error(f"{key}.force", f"must be [x, y, z] newtons (got {force!r})")
        body = values.body(p["body"], f"{key}.body")
        force = tuple(values.number(v, f"{key}.force") for v in force)
        start = values.number(p.get("start", 0.0), f"{key}.start", *inside)
        length = values.number(p["duration"], f"{key}.duration", lambda v: v > 0, "must be positive")
        phase = None if "phase" not in p else values.number(
            p["phase"], f"{key}.phase", lambda v: 0 <= v <= 1, "must be in [0, 1]") % 1.0
        pushes.append(Push(body, force, start, length, phase))
    heading = math.radians(values.number(entry.get("heading_deg", 0.0), "heading_deg"))
    turn = None
    if "turn" in entry:
        t = r.table(entry["turn"], "turn", ("time", "by_deg"))
        for need in ("time", "by_deg"):
            if need not in t:
                raise r.error(f"turn.{need}", "missing")
        turn = (values.number(t["time"], "turn.time", *inside),
                heading + math.radians(values.number(t["by_deg"], "turn.by_deg")))
    slope = values.number(entry.get("slope_deg", 0.0), "slope_deg", lambda v: abs(v) <= MAX_SLOPE_DEG,
                          f"must be within ±{MAX_SLOPE_DEG:g}°")
    direction = values.number(entry.get("slope_direction_deg", 0.0), "slope_direction_deg")
    friction = None if "friction" not in entry else values.number(
        entry["friction"], "friction", lambda v: v > 0, "must be positive")
    speed = None if "target_speed" not in entry else values.number(entry["target_speed"], "target_speed")
    noise = None
    if "noise" in entry:
        n = r.table(entry["noise"], "noise", ("q", "qd", "seed"))
        std = (lambda v: v >= 0, "must be >= 0")
        noise = (values.number(n.get("q", 0.0), "noise.q", *std),
                 values.number(n.get("qd", 0.0), "noise.qd", *std),
                 values.integer(n["seed"], "noise.seed", lambda v: 0 <= v < SEED_LIMIT,
                                "must be in [0, 2**32) (it seeds NumPy's generator)")
                 if "seed" in n else seed_of_noise())
    return Scenario(name, Conditions(tuple(pushes), heading, turn, math.radians(slope),
                                     math.radians(direction), friction, noise), speed)


def parse_scenarios(raw, source: str, duration: float, seed: int) -> tuple[Scenario, ...]:
    """The scenarios of an experiment's `scenarios` value: a list of [[scenarios]] entries
    (each fixed, or with a `random` table), or a table with only `random`."""
    if isinstance(raw, dict):
        raw = [{"name": "random", **raw}] if set(raw) == {"random"} else [raw]
    if not isinstance(raw, list):
        raise FormatError(source, None, "scenarios", "must be [[scenarios]] entries")
    out: list[Scenario] = []
    for i, entry in enumerate(raw):
        r = _Reader(source, f"scenarios[{i}].")
        entry = r.table(entry, "", SCENARIO_KEYS + ("random",))
        name = entry.get("name", f"scenario-{i}")
        if not isinstance(name, str) or not name:
            raise r.error("name", f"must be a non-empty string (got {name!r})")
        if "random" not in entry:
            if len(out) == MAX_SCENARIOS:
                raise FormatError(source, None, "scenarios", f"more than {MAX_SCENARIOS} scenarios: "
                                  f"every candidate runs under every one")
            noise_seed = np.random.SeedSequence([seed, i]).generate_state(1)[0]
            out.append(_scenario(_Fixed(r), entry, name, duration, lambda: int(noise_seed)))
            continue
        extra = sorted(set(entry) - {"name", "random"})
        if extra:
            raise r.error(extra[0], "put the conditions of generated scenarios in its `random` table")
        out.extend(_generated(entry["random"], name, source, i, duration, seed,
                              MAX_SCENARIOS - len(out)))
    if not out:
        raise FormatError(source, None, "scenarios", "an empty scenario set (give at least one)")
    names = [s.name for s in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise FormatError(source, None, "scenarios", f"two scenarios named {twice[0]!r}")
    return tuple(out)


def _generated(table, name: str, source: str, i: int, duration: float, seed: int,
               room: int = MAX_SCENARIOS) -> list[Scenario]:
    """The `count` scenarios of a `random` table; `room`: how many more the set may take."""
    r = _Reader(source, f"scenarios[{i}].random.")
    table = r.table(table, "", SCENARIO_KEYS[1:] + ("count", "seed"))
    count = table.get("count")
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= MAX_SCENARIOS:
        raise r.error("count", f"must be an integer in [1, {MAX_SCENARIOS}] (got {count!r}): every "
                               f"candidate runs under every scenario")
    if count > room:
        raise r.error("count", f"{count} more scenarios make more than {MAX_SCENARIOS} in all: "
                               f"every candidate runs under every scenario")
    own = table.get("seed", seed)
    if isinstance(own, bool) or not isinstance(own, int) or not 0 <= own < SEED_LIMIT:
        raise r.error("seed", f"must be an integer in [0, 2**32) (got {own!r})")
    rng = np.random.default_rng([own, i])
    draw = _Drawn(r, rng)
    width = len(str(count - 1))
    return [_scenario(draw, table, f"{name}-{k:0{width}d}", duration,
                      lambda: int(rng.integers(2**31))) for k in range(count)]


def parse_aggregate(raw, source: str) -> Aggregate:
    """`aggregate = "mean" | "worst" | "cvar"` or `{ kind = "cvar", fraction = 0.25 }`."""
    r = _Reader(source, "aggregate")
    fraction = Aggregate.fraction
    if isinstance(raw, dict):
        raw = r.table(raw, "", ("kind", "fraction"))
        if "fraction" in raw:
            fraction = r.number(raw["fraction"], ".fraction", lambda v: 0 < v <= 1, "must be in (0, 1]")
        kind = raw.get("kind", "cvar")
    else:
        kind = raw
    if kind not in AGGREGATORS:
        raise r.error("", f"unknown aggregator {kind!r} (aggregators: {', '.join(AGGREGATORS)})")
    if fraction != Aggregate.fraction and kind != "cvar":
        raise r.error(".fraction", f"only the cvar aggregator takes a fraction (kind is {kind!r})")
    return Aggregate(kind, fraction)


def check_bodies(scenarios, bodies, source: str) -> None:
    """Every push names a body of the biped (FormatError naming the scenario otherwise)."""
    for s in scenarios:
        for k, p in enumerate(s.conditions.pushes):
            if p.body not in bodies:
                raise FormatError(source, None, f"scenario {s.name!r}: pushes[{k}].body",
                                  f"no body {p.body!r} (bodies: {', '.join(bodies)})")


def scenario_jobs(X: np.ndarray, n_scenarios: int) -> np.ndarray:
    """(lambda * S, D + 1) jobs: each candidate row of X (lambda, D) once per scenario, the
    scenario's index appended; candidate-major, so a worker's chunk holds whole candidates."""
    X = np.asarray(X, float)
    return np.column_stack((np.repeat(X, n_scenarios, axis=0),
                            np.tile(np.arange(n_scenarios, dtype=float), len(X))))


def split_jobs(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jobs (n, D + 1) -> (parameter vectors (n, D), scenario indices (n,) int)."""
    J = np.asarray(J, float)
    return J[:, :-1], J[:, -1].astype(int)
