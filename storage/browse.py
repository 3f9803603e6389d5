"""Summaries, rollout tables and rollout details of run files, as dicts and as text."""
from __future__ import annotations

import math
from collections import Counter

import numpy as np

from gaits.errors import MusclegaitError
from storage import candidates
from storage.reader import Run, best_index
from storage.schema import CHANNELS
from storage.text import columns, number

SORTS = ("fitness", "id", "generation")


def resolve_rollout(run: Run, spec) -> int:
    """A rollout id from "best" or an integer (string)."""
    if str(spec).lower() == "best":
        return run.best_id()
    try:
        return int(spec)
    except ValueError:
        raise MusclegaitError(f"--rollout must be 'best' or an integer id, got {spec!r}") from None


def summary(run: Run) -> dict:
    """Generations, rollouts, best fitness and id, failure counts by reason, rollouts re-run
    after a worker died (total, and per generation where any were), logging setup."""
    m, r, g = run.meta, run.rollouts(), run.generations()
    best = best_index(r["fitness"])
    return {
        "path": run.path, "created": m["created"],
        "generations": m["committed_generations"], "rollouts": m["n_rollouts"],
        "best_fitness": float(r["fitness"][best]) if best is not None else None,
        "best_id": int(r["id"][best]) if best is not None else None,
        "failures": dict(sorted(Counter(f for f in r["failure"] if f).items())),
        "rerun_rollouts": int(g["rerun_rollouts"].sum()),
        "rerun_by_generation": {int(x["generation"]): int(x["rerun_rollouts"])
                                for x in g if x["rerun_rollouts"]},
        "params": len(m["param_names"]), "groups": m["groups"], "rate_hz": m["rate_hz"],
        **candidates.scenario_summary(run),
    }


def table(run: Run, sort: str = "fitness", limit: int | None = None,
          generation: int | None = None, failure: str | None = None) -> list[dict]:
    """Rollout rows (id, generation, index, fitness, failure, failure_time, duration, wall_time,
    and the objective terms by name), sorted by `sort` (fitness: best first, nan last)."""
    if sort not in SORTS:
        raise MusclegaitError(f"unknown sort key {sort!r} (use {', '.join(SORTS)})")
    r = run.rollouts(generation=generation, failure=failure)
    keys = {"fitness": (r["id"], np.nan_to_num(r["fitness"], nan=np.inf)),
            "id": (r["id"],), "generation": (r["index"], r["generation"])}[sort]
    r = r[np.lexsort(keys)][:limit]
    terms = run.meta["term_names"]
    return [{"id": int(x["id"]), "generation": int(x["generation"]), "index": int(x["index"]),
             "fitness": float(x["fitness"]), "failure": x["failure"],
             "failure_time": float(x["failure_time"]), "duration": float(x["duration"]),
             "wall_time": float(x["wall_time"]),
             "terms": dict(zip(terms, map(float, x["terms"])))} for x in r]


def details(run: Run, spec) -> dict:
    """One rollout: params and terms by name, failure, and the channels logged (T, *shape)."""
    rec = run.rollout(resolve_rollout(run, spec))
    m = run.meta
    out = {"id": rec.id, "generation": rec.generation, "index": rec.index,
           "fitness": rec.fitness, "failure": rec.failure, "failure_time": rec.failure_time,
           "duration": rec.duration, "wall_time": rec.wall_time,
           "params": dict(zip(m["param_names"], map(float, rec.params))), "terms": rec.terms,
           "channels": {k: list(v.shape) for k, v in (rec.trajectory or {}).items()}}
    if rec.scenario >= 0:                # a run with scenarios: the rollout's and its candidate's
        out["scenario"] = {"index": rec.scenario, **run.scenarios()[rec.scenario]}
        out["rollout_fitness"] = rec.rollout_fitness
        out["candidate"] = candidates.candidate_of(run, rec.id)
    return out


def format_summary(s: dict) -> str:
    fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "none"
    best = (f"{s['best_fitness']:.6g} (rollout {s['best_id']})" if s["best_id"] is not None
            else "-")
    return "\n".join([
        f"{s['path']}  (created {s['created']})",
        f"  generations {s['generations']}, rollouts {s['rollouts']}, parameters {s['params']}",
        f"  best fitness {best}",
        f"  failures: {fails}",
        f"  re-run after a worker died: {_reruns(s)}",
        f"  logged: {', '.join(s['groups']) or 'no trajectories'} at {s['rate_hz']:g} Hz",
        *([f"  scenarios {s['scenarios']} (fitness: {s['aggregate']} over them), candidates "
           f"{s['candidates']}, survived {_share(s['survival'])} of the rollouts"]
          if "scenarios" in s else [])])


def _share(x) -> str:
    return "-" if x is None else f"{x:.0%}"


def _reruns(s: dict) -> str:
    if not s["rerun_rollouts"]:
        return "none"
    gens = ", ".join(f"{n} in generation {g}" for g, n in s["rerun_by_generation"].items())
    return f"{s['rerun_rollouts']} rollouts ({gens})"


def format_comparison(summaries: list[dict]) -> str:
    """One line per run: generations, rollouts, best fitness and id, failed share."""
    rows = [["run", "generations", "rollouts", "best", "best id", "failed"]]
    rows += [[s["path"], str(s["generations"]), str(s["rollouts"]),
              "-" if s["best_fitness"] is None else f"{s['best_fitness']:.6g}",
              "-" if s["best_id"] is None else str(s["best_id"]),
              f"{sum(s['failures'].values()) / max(s['rollouts'], 1):.0%}"] for s in summaries]
    return columns(rows)


def format_table(rows: list[dict]) -> str:
    terms = list(rows[0]["terms"]) if rows else []
    head = ["id", "gen", "idx", "fitness", "failure", "t_fail", "duration", *terms]
    body = [[str(r["id"]), str(r["generation"]), str(r["index"]), f"{r['fitness']:.6g}",
             r["failure"] or "-", number(r["failure_time"]), number(r["duration"]),
             *(number(r["terms"][t]) for t in terms)] for r in rows]
    return columns([head, *body])


def format_details(d: dict) -> str:
    fail = f"{d['failure']} at {number(d['failure_time'])} s" if d["failure"] else "none"
    lines = [f"rollout {d['id']}  (generation {d['generation']}, index {d['index']})",
             f"  fitness {d['fitness']:.6g}, duration {d['duration']:.3f} s, "
             f"wall {d['wall_time']:.3f} s",
             f"  failure: {fail}",
             "  params:", *(f"    {k} = {v:.6g}" for k, v in d["params"].items()),
             "  terms:", *(f"    {k} = {v:.6g}" for k, v in d["terms"].items()),
             "  channels:" + ("" if d["channels"] else " none")]
    lines += [f"    {k} {tuple(v)}  {'s' if k == 'time' else CHANNELS[k].unit if k in CHANNELS else '?'}"
              for k, v in d["channels"].items()]       # ?: a family's channel, its module not imported
    if "scenario" in d:
        sc = d["scenario"]
        lines[1:2] = [f"  scenario {sc['name']} (index {sc['index']}): "
                      f"{candidates.conditions_line(sc['conditions'])}",
                      f"  fitness {d['rollout_fitness']:.6g} under it; its candidate's "
                      f"{d['fitness']:.6g}, duration {d['duration']:.3f} s, wall {d['wall_time']:.3f} s"]
        lines += ["  " + line for line in candidates.format_candidates([d["candidate"]]).splitlines()]
    return "\n".join(lines)


def jsonable(x):
    """x with nan/inf floats as None (JSON has no nan) and numpy scalars as Python ones."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    return None if isinstance(x, float) and not math.isfinite(x) else x
