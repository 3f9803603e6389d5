"""What the web page shows, as plain JSON-able data built from `storage.browse` and
`storage.plots` (no web framework here, so it is tested without a browser).

Rows and selections name a rollout by key "RUN:ID": RUN is the run's position in the served
list, never a path, so nothing the page sends can reach the file system.

Generations are numbered from 1 on the page, as the progress line of `musclegait optimize`
prints them ("gen 3/3" is the third); the file stores them from 0. A file written by
`musclegait simulate` (one rollout, no objective: fitness 0) is a simulation: its card says so,
its row has no fitness (it sorts after every optimization's) and it is not in the convergence
plot.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

from gaits.errors import MusclegaitError
from storage import browse, plots
from storage.reader import Run, _being_written
from storage.web.figures import GAITCYCLE, gaitcycle_figure, message_figure, plotly_figure

READ_ERRORS = (MusclegaitError, OSError, KeyError, ValueError)   # a file gone bad while served
NOT_FAILED = "(none)"           # the failure filter's entry for rollouts that did not fail
COLUMNS = [("run", "run"), ("id", "id"), ("generation", "gen"), ("index", "idx"),
           ("fitness", "fitness"), ("failure", "failure"), ("failure_time", "t fail (s)"),
           ("duration", "duration (s)")]
EMPTY_FIGURE = {"data": [], "layout": {}}


def is_simulation(run: Run) -> bool:
    """Written by `musclegait simulate` (one rollout of a gait, no optimization)."""
    return (run.meta.get("meta") or {}).get("command") == "simulate"


def card(run: Run) -> dict:
    """The run's summary (as `browse` prints it) and self-description (as `show`'s header)."""
    s, m = browse.summary(run), run.meta
    simulation = is_simulation(run)
    c = {
        **s, "best_fitness": _round(s["best_fitness"]), "name": Path(run.path).name,
        "folder": str(Path(os.path.abspath(run.path)).parent), "seed": m["seed"],
        "platform": m["platform"], "live": being_written(run),
        "kind": "simulation" if simulation else "optimization",
        "software": ", ".join(f"{k} {v}" for k, v in m["software"].items()),
        "experiment_text": m["experiment_text"], "term_names": m["term_names"],
        "failures_text": ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "none",
        "logged": ", ".join(s["groups"]) or "no trajectories",
        "plot_kinds": plots.rollout_kinds(run), "tabs": tabs(run), "error": None}
    if simulation:
        c["simulation_text"] = _simulation_text(run)
    return browse.jsonable(c)


def being_written(run: Run) -> bool:
    """A writer has the file open (or was killed with it open): the page polls it."""
    try:
        return _being_written(run.path)
    except OSError:
        return False


def _simulation_text(run: Run) -> str:
    gait = (run.meta.get("meta") or {}).get("gait") or "a gait"
    r = run.rollouts()
    if not len(r):
        return f"musclegait simulate {gait}: no rollout written"
    x = r[0]
    end = (f"failed: {x['failure']} at {float(x['failure_time']):.2f} s" if x["failure"]
           else "no failure")
    return f"musclegait simulate {gait}: {float(x['duration']):.2f} s simulated, {end}"


def tabs(run: Run) -> list[str]:
    """The page's plot tabs for the run's rollouts: `plots.rollout_kinds`, joints also from the
    body poses alone (as `musclegait plot RUN joints` draws them) and, where the run logged any
    trajectories, the gait cycle (a message where its channels are missing)."""
    kinds = plots.rollout_kinds(run)
    logged = set(run.meta["channels"])
    if "joints" not in kinds and "body_quat" in logged:
        kinds = ["joints", *kinds]
    return [*kinds, GAITCYCLE] if logged else kinds


def rows(runs: list[Run], generation=None, failure=None, only_run=None) -> list[dict]:
    """Table rows of every run (best first in each), filtered by generation (numbered from 1),
    failure reason (NOT_FAILED for none) and run position. Numbers are rounded to 6
    significant digits; a simulation's rollout has no fitness (None)."""
    out = []
    for n, run in enumerate(runs):
        if only_run is not None and n != only_run:
            continue
        name, simulation = Path(run.path).name, is_simulation(run)
        stored = None if generation is None else int(generation) - 1
        for r in browse.table(run, "fitness", None, stored,
                              "" if failure == NOT_FAILED else failure):
            out.append({"key": f"{n}:{r['id']}", "n": n, "run": name,
                        **{k: _round(v) for k, v in r.items() if k != "terms"},
                        "generation": r["generation"] + 1,
                        "fitness": None if simulation else _round(r["fitness"]),
                        "failure": r["failure"] or "-", "failure_key": r["failure"] or NOT_FAILED,
                        **{f"term:{k}": _round(v) for k, v in r["terms"].items()}})
    return out


def headers(cards: list[dict]) -> list[dict]:
    """Table columns: the rollout fields and every run's objective terms."""
    terms = dict.fromkeys(t for c in cards if not c.get("error") for t in c["term_names"])
    return [{"title": t, "key": k, "sortable": True} for k, t in COLUMNS] + [
        {"title": t, "key": f"term:{t}", "sortable": True} for t in terms]


def filter_options(runs: list[Run]) -> dict:
    """Choices of the generation (numbered from 1) and failure filters over every run."""
    gens, fails = set(), set()
    for run in runs:
        r = run.rollouts()
        gens.update(int(g) + 1 for g in r["generation"])
        fails.update(f or NOT_FAILED for f in r["failure"])
    return {"generations": sorted(gens), "failures": sorted(fails)}


def parse_key(key, runs: list) -> tuple[int, int]:
    """(run position, rollout id) of a "RUN:ID" key; MusclegaitError when it names no run."""
    try:
        n, rid = (int(v) for v in str(key).split(":"))
    except ValueError:
        raise MusclegaitError(f"not a rollout key: {key!r}") from None
    if not 0 <= n < len(runs):
        raise MusclegaitError(f"no run number {n}")
    return n, rid


def details(run: Run, rollout: int) -> dict:
    """The rollout as `show` prints it (generation numbered from 1); params_text / terms_text
    empty where it has none (a simulation)."""
    d = browse.jsonable(browse.details(run, rollout))
    d["generation"] += 1
    d["fitness"] = None if is_simulation(run) else _round(d["fitness"])
    d["params_text"] = ", ".join(f"{k} = {v:.6g}" for k, v in d["params"].items())
    d["terms_text"] = ", ".join(f"{k} = {v:.6g}" for k, v in d["terms"].items()
                                if v is not None)
    d["run"] = Path(run.path).name
    return d


def convergence(runs: list[Run]) -> dict:
    """Best and median fitness per generation (from 1) of the optimizations among `runs`;
    a message figure when there is none (simulations have no generations to compare)."""
    optimizations = [r for r in runs if not is_simulation(r)]
    if not optimizations:
        sims = [Path(r.path).name for r in runs]
        why = (f"no optimization served: {', '.join(sims)} {'is a' if len(sims) == 1 else 'are'}"
               f" simulation{'' if len(sims) == 1 else 's'} (one rollout, no generations)"
               if sims else "no readable run file")
        return message_figure("convergence", why)
    figure = plots.convergence_figure(optimizations)
    for panel in figure.panels:
        for line in panel.lines:
            line.x = line.x + 1
    return plotly_figure(figure)


def rollout_figure(run: Run, rollout: int, kind: str) -> dict:
    """A per-rollout plot (`plots.ROLLOUT_FIGURES`, or the gait cycle) as a plotly figure."""
    if kind == GAITCYCLE:
        return gaitcycle(run, rollout)
    if kind not in plots.ROLLOUT_FIGURES:
        raise MusclegaitError(f"unknown plot {kind!r}")
    return plotly_figure(plots.ROLLOUT_FIGURES[kind][0](run, rollout))


def gaitcycle(run: Run, rollout: int) -> dict:
    """The gait-cycle panels (`figures.gaitcycle_figure`) as a plotly figure, or a figure that
    says in one line why the rollout has none (its layout.meta.message)."""
    fig = gaitcycle_figure(run, rollout)
    if isinstance(fig, str):
        return message_figure(f"{Path(run.path).stem}, rollout {rollout}: gait cycle", fig)
    return plotly_figure(fig)


def figure_view(runs: list[Run], key, kind) -> dict:
    """One tab's plot of the rollout `key`: {rollout_fig, rollout_error}. A figure that cannot
    be drawn (unknown kind, a file gone bad) is a message figure saying why, never blank axes."""
    try:
        n, rid = parse_key(key, runs)
        name = Path(runs[n].path).name
        if kind is None:
            return {"rollout_fig": EMPTY_FIGURE,
                    "rollout_error": f"{name} logged no trajectory channels to plot"}
        return {"rollout_fig": rollout_figure(runs[n], rid, kind), "rollout_error": None}
    except READ_ERRORS as exc:
        why = " ".join(str(exc).split())
        return {"rollout_fig": message_figure(f"{kind or 'plot'}: not drawn", why),
                "rollout_error": why}


def rollout_view(runs: list[Run], cards: list[dict], key, kind=None) -> dict:
    """What one tab shows for its chosen rollout `key`: details, plot tabs and which to show
    (`kind`, or the first tab when the run has no such tab); its figure comes from
    `figure_view` (the tab may have chosen another meanwhile). Never raises for a bad key or
    file: rollout_error says why, in a message figure too."""
    out = {"selected": key, "details": None, "plot_kinds": [], "plot_kind": None,
           "rollout_fig": EMPTY_FIGURE, "rollout_error": None}
    if key is None:
        return out
    try:
        n, rid = parse_key(key, runs)
        if cards[n].get("error"):
            raise MusclegaitError(cards[n]["error"])
        out["details"] = details(runs[n], rid)
    except READ_ERRORS as exc:
        why = " ".join(str(exc).split())
        return {**out, "rollout_error": why,
                "rollout_fig": message_figure("rollout not shown", why)}
    kinds = cards[n].get("tabs") or []
    out["plot_kinds"] = kinds
    out["plot_kind"] = kind if kind in kinds else (kinds[0] if kinds else None)
    if out["plot_kind"] is None:
        out.update(figure_view(runs, key, None))
    return out


def default_key(runs: list[Run], ok: list[int]):
    """The best rollout of the first readable optimization that has one (as `show` defaults),
    else of the first readable run."""
    order = sorted(ok, key=lambda n: _safe_simulation(runs[n]))
    for n in order:
        try:
            return f"{n}:{runs[n].best_id()}"
        except READ_ERRORS:
            continue
    return None


def _safe_simulation(run: Run) -> bool:
    try:
        return is_simulation(run)
    except READ_ERRORS:
        return True


def _round(v):
    if isinstance(v, float):
        return float(f"{v:.6g}") if math.isfinite(v) else None
    return v
