"""Which rollouts `leg_crossing` ends, and whether their legs really cross: a top-view picture.

    python -m optimize.bench.leg_crossing OUT.png GAIT SCENARIOS.toml [GAIT SCENARIOS.toml ...]
                                         [--after 1.5] [--max 10] [--pick LABEL:SCENARIO,...]

Each gait (a name or TOML file, on the actuation it names) runs its scenario file's scenarios with
the file's failure criteria, except that leg crossing only watches, two ways: as it was before
issue 34 (the feet's lateral order in the pelvis's instantaneous heading frame) and as shipped
(`optimize.failures.LegCrossing`). A rollout the old criterion would end runs on `--after`
seconds past the flagged instant (or until another criterion ends it), so the picture shows what
the legs did next. Every rollout the old one flags (at most `--max`) gets two panels: the top view (both feet's paths, left
blue, right red; the pelvis's heading every 0.2 s as grey arrows; the desired heading as a dashed
green arrow; the flagged instant as crosses on both feet) and the feet's lateral order over time
(left foot minus right foot, m) in the pelvis frame and in the frame of the COM's travel, with the
legs' capsule gap (self_collision's distance less the radii; below 0 they overlap).
"""
from __future__ import annotations

import argparse
import math

import matplotlib
import numpy as np

import simkit
from optimize.evaluate import _gait_spec, _with_scenarios
from optimize.failures import FAILURES, SelfCollision, _segment_distance, make_monitors
from optimize.worker import model_for
from gaits.toml_io import read_text
from simkit.spatial import heading_angle

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)


class Watch:
    """A failure criterion that only records when it first flags each row; it ends the row
    `after` seconds later (the picture needs no more)."""

    def __init__(self, inner, after: float, batch: int):
        self.inner, self.after, self.name = inner, after, "watched_" + inner.name
        self.first = np.full(batch, np.nan)

    def __call__(self, model, obs):
        flagged = self.inner(model, obs)
        rows = obs.rows[flagged & np.isnan(self.first[obs.rows])]
        self.first[rows] = obs.t
        return obs.t > self.first[obs.rows] + self.after


class PelvisFrame:
    """The criterion before issue 34: the left foot right of the right foot (< margin) in the
    pelvis's instantaneous heading frame."""
    name = "leg_crossing_pelvis"

    def __init__(self, model, margin: float = 0.0):
        (self.left, _), (self.right, _) = model.foot_bodies
        self.margin = margin

    def __call__(self, model, obs):
        offset = obs.body_pos[:, self.left] - obs.body_pos[:, self.right]
        lateral = offset[:, 0] * np.cos(obs.heading) - offset[:, 2] * np.sin(obs.heading)
        return lateral < self.margin


def collect(gait: str, scenarios_file: str, after: float):
    """The model and [(scenario, RolloutResult, old flag time, new flag time)] of every scenario
    of the file (nan: not flagged)."""
    spec, _, _, g = _gait_spec(gait, None)
    spec, _ = _with_scenarios(spec, read_text(scenarios_file, "the scenario file"), scenarios_file, g)
    gait_obj, model, mset = model_for(spec)
    failures = {k: v for k, v in spec.failures.items() if k != "leg_crossing"}
    n = len(spec.scenarios)
    watch = Watch(PelvisFrame(model), after, n)
    shipped = Watch(FAILURES["leg_crossing"](model, **FAILURES["leg_crossing"].settings), math.inf, n)
    record = simkit.Record(groups=("body_poses", "com", "controller"), rate_hz=200.0)
    results = simkit.rollout(model, [gait_obj.controller] * n, spec.duration, record=record,
                             muscles=None if mset is None else [mset] * n,
                             conditions=[s.conditions for s in spec.scenarios],
                             monitors=make_monitors(failures, model) + [watch, shipped])
    return model, [(s, r, watch.first[i], shipped.first[i])
                   for i, (s, r) in enumerate(zip(spec.scenarios, results))]


def _desired(conditions, t):
    turn = conditions.turn
    return np.where(np.asarray(t) >= (math.inf if turn is None else turn[0]),
                    conditions.heading if turn is None else turn[1], conditions.heading)


def _panels(ax_top, ax_lat, model, label, scenario, result, flagged, new, after):
    tr = result.trajectory
    t, pos = tr["time"], tr["body_pos"]
    (left, _), (right, _) = model.foot_bodies
    pelvis = model.body_names.index(model.biped.root)
    heading = heading_angle(tr["body_quat"][:, pelvis])
    lo = max(0.0, flagged - 2.0)
    keep = (t >= lo) & (t <= flagged + after)
    k = int(np.argmin(np.abs(t - flagged)))
    # top view: forward (+z at heading 0) to the right, the biped's left (+x) up
    for body, colour in ((left, "tab:blue"), (right, "tab:red")):
        ax_top.plot(pos[keep, body, 2], pos[keep, body, 0], color=colour, lw=1.2)
        ax_top.plot(pos[k, body, 2], pos[k, body, 0], "x", color=colour, ms=9, mew=2)
    for i in np.flatnonzero(keep)[::40]:
        p, h = pos[i, pelvis], heading[i]
        ax_top.annotate("", (p[2] + 0.12 * math.cos(h), p[0] + 0.12 * math.sin(h)), (p[2], p[0]),
                        arrowprops=dict(arrowstyle="->", color="0.45", lw=1))
    d, p = float(_desired(scenario.conditions, flagged)), pos[k, pelvis]
    ax_top.annotate("", (p[2] + 0.3 * math.cos(d), p[0] + 0.3 * math.sin(d)), (p[2], p[0]),
                    arrowprops=dict(arrowstyle="->", color="tab:green", lw=1.5, ls="--"))
    ax_top.set_aspect("equal", adjustable="datalim")
    ax_top.tick_params(labelsize=6)
    end = result.failure or "walks on"
    now = "not flagged" if np.isnan(new) else f"flagged at {new:.2f} s"
    ax_top.set_title(f"{label} {scenario.name}: old flags {flagged:.2f} s, then {end}"
                     f"{'' if not result.failure else f' at {result.failure_time:.2f} s'}; "
                     f"shipped criterion: {now}", fontsize=7)
    # lateral order over time
    offset = pos[:, left] - pos[:, right]
    in_pelvis = offset[:, 0] * np.cos(heading) - offset[:, 2] * np.sin(heading)
    com = tr["com"]
    travel = np.array([_travel_heading(t, com, i, _desired(scenario.conditions, t[i]))
                       for i in range(len(t))])
    in_travel = offset[:, 0] * np.cos(travel) - offset[:, 2] * np.sin(travel)
    ax_lat.plot(t[keep], in_pelvis[keep], color="0.4", lw=1, label="pelvis frame")
    ax_lat.plot(t[keep], in_travel[keep], color="k", lw=1.2, label="COM-travel frame")
    ax_lat.plot(t[keep], _capsule_gap(model, tr)[keep], color="tab:orange", lw=1, label="capsule gap")
    ax_lat.axhline(0.0, color="0.7", lw=0.8)
    ax_lat.axvline(flagged, color="tab:purple", lw=0.8, ls=":")
    if not np.isnan(new):
        ax_lat.axvline(new, color="tab:red", lw=1.0)
    ax_lat.tick_params(labelsize=6)
    ax_lat.legend(fontsize=5, loc="upper left", ncol=3)


def _travel_heading(t, com, i, fallback, window=1.0, least=0.1):
    """The heading of the COM's travel over the last `window` s (LegCrossing's frame)."""
    j = int(np.searchsorted(t, t[i] - window))
    step = com[i] - com[j]
    return math.atan2(step[0], step[2]) if math.hypot(step[0], step[2]) > least else float(fallback)


def _capsule_gap(model, tr):
    """(T,) the smallest distance between the legs' capsules less their radii (m)."""
    sc = SelfCollision(model, depth=0.0)
    pos, quat = tr["body_pos"], tr["body_quat"]
    obs = type("Obs", (), {"body_pos": pos, "body_quat": quat})
    a, b = sc._world(obs, sc.body_a, sc.ends_a), sc._world(obs, sc.body_b, sc.ends_b)
    return (_segment_distance(a[:, :, 0], a[:, :, 1], b[:, :, 0], b[:, :, 1]) - sc.reach).min(1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out")
    ap.add_argument("pairs", nargs="+", help="GAIT SCENARIOS.toml, repeated")
    ap.add_argument("--after", type=float, default=1.5)
    ap.add_argument("--max", type=int, default=10)
    ap.add_argument("--pick", default="", help="draw only these, e.g. fWalk:held-01,fWalk:held-03")
    a = ap.parse_args(argv)
    if len(a.pairs) % 2:
        ap.error("give GAIT SCENARIOS.toml pairs")
    cases = []
    for gait, file in zip(a.pairs[::2], a.pairs[1::2]):
        model, runs = collect(gait, file, a.after)
        label = gait.rsplit("/", 1)[-1].removesuffix(".toml")
        for s, r, old, new in runs:
            print(f"{label} {s.name}: old flags {old:.3f} s, shipped {new:.3f} s; ends "
                  f"{r.failure or 'walking'} {r.failure_time:.2f}", flush=True)
        cases += [(model, label, s, r, old, new) for s, r, old, new in runs if not np.isnan(old)]
    if a.pick:
        order = a.pick.split(",")
        cases = sorted((c for c in cases if f"{c[1]}:{c[2].name}" in order),
                       key=lambda c: order.index(f"{c[1]}:{c[2].name}"))
    cases = cases[:a.max]
    if not cases:
        print("no rollout flagged")
        return
    cols = 2
    rows = math.ceil(len(cases) / cols)
    fig, axes = plt.subplots(2 * rows, cols, figsize=(8 * cols, 4.2 * rows),
                             gridspec_kw={"height_ratios": [2.2, 1] * rows}, squeeze=False)
    for i, (model, label, s, r, old, new) in enumerate(cases):
        row, col = 2 * (i // cols), i % cols
        _panels(axes[row, col], axes[row + 1, col], model, label, s, r, old, new, a.after)
    for j in range(len(cases), rows * cols):
        axes[2 * (j // cols), j % cols].axis("off")
        axes[2 * (j // cols) + 1, j % cols].axis("off")
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)
    print(f"wrote {a.out} ({len(cases)} rollouts)")


if __name__ == "__main__":
    main()
