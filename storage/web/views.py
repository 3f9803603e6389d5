"""What the web page shows, as plain JSON-able data built from `storage.browse` and
`storage.plots` (no web framework here, so it is tested without a browser).

Rows and selections name a rollout by key "RUN:ID": RUN is the run's position in the served
list, never a path, so nothing the page sends can reach the file system.
"""
from __future__ import annotations

import math
from pathlib import Path

from gaits.errors import MusclegaitError
from storage import browse, plots
from storage.reader import Run
from storage.web.figures import GAITCYCLE, gaitcycle_figure, message_figure, plotly_figure

NOT_FAILED = "(none)"           # the failure filter's entry for rollouts that did not fail
COLUMNS = [("run", "run"), ("id", "id"), ("generation", "gen"), ("index", "idx"),
           ("fitness", "fitness"), ("failure", "failure"), ("failure_time", "t fail (s)"),
           ("duration", "duration (s)")]


def card(run: Run) -> dict:
    """The run's summary (as `browse` prints it) and self-description (as `show`'s header)."""
    s, m = browse.summary(run), run.meta
    return browse.jsonable({
        **s, "best_fitness": _round(s["best_fitness"]), "name": Path(run.path).name, "seed": m["seed"], "platform": m["platform"],
        "software": ", ".join(f"{k} {v}" for k, v in m["software"].items()),
        "experiment_text": m["experiment_text"], "term_names": m["term_names"],
        "failures_text": ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "none",
        "logged": ", ".join(s["groups"]) or "no trajectories",
        "plot_kinds": plots.rollout_kinds(run), "tabs": tabs(run), "error": None})


def tabs(run: Run) -> list[str]:
    """The page's plot tabs for the run's rollouts: `plots.rollout_kinds` and, where the run
    logged any trajectories, the gait cycle (a message where its channels are missing)."""
    kinds = plots.rollout_kinds(run)
    return [*kinds, GAITCYCLE] if run.meta["channels"] else kinds


def rows(runs: list[Run], generation=None, failure=None, only_run=None) -> list[dict]:
    """Table rows of every run (best first in each), filtered by generation, failure reason
    (NOT_FAILED for none) and run position. Numbers are rounded to 6 significant digits."""
    out = []
    for n, run in enumerate(runs):
        if only_run is not None and n != only_run:
            continue
        name = Path(run.path).name
        for r in browse.table(run, "fitness", None, generation,
                              "" if failure == NOT_FAILED else failure):
            out.append({"key": f"{n}:{r['id']}", "run": name,
                        **{k: _round(v) for k, v in r.items() if k != "terms"},
                        "failure": r["failure"] or "-",
                        **{f"term:{k}": _round(v) for k, v in r["terms"].items()}})
    return out


def headers(cards: list[dict]) -> list[dict]:
    """Table columns: the rollout fields and every run's objective terms."""
    terms = dict.fromkeys(t for c in cards if not c.get("error") for t in c["term_names"])
    return [{"title": t, "key": k, "sortable": True} for k, t in COLUMNS] + [
        {"title": t, "key": f"term:{t}", "sortable": True} for t in terms]


def filter_options(runs: list[Run]) -> dict:
    """Choices of the generation and failure filters over every run."""
    gens, fails = set(), set()
    for run in runs:
        r = run.rollouts()
        gens.update(int(g) for g in r["generation"])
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
    """The rollout as `show` prints it."""
    d = browse.jsonable(browse.details(run, rollout))
    d["fitness"] = _round(d["fitness"])
    d["params_text"] = ", ".join(f"{k} = {v:.6g}" for k, v in d["params"].items())
    d["terms_text"] = ", ".join(f"{k} = {v:.6g}" for k, v in d["terms"].items()
                                if v is not None)
    return d


def convergence(runs: list[Run]) -> dict:
    return plotly_figure(plots.convergence_figure(runs))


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


def _round(v):
    if isinstance(v, float):
        return float(f"{v:.6g}") if math.isfinite(v) else None
    return v
