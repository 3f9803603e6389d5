"""Plots of runs and rollouts: one description of each figure, drawn by matplotlib (Agg; PNG or
SVG by the output's extension) here and by plotly in the web browser (`storage.web.figures`).

convergence: best and median fitness per generation (and best so far), one or more runs;
joints: joint angles (rotation-vector components in the parent frame) against their targets
(from the body poses, without targets, when the controller group is not logged);
torques: PD feedback torques (world frame); muscles: desired activation, excitation and
activation per muscle (the report's fig. 15), and with the fibres group its fibre (l_CE/l_opt,
v_CE/l_opt, pennation) and tendon (strain, force); reflexes: a reflex controller's law terms per leg
muscle with its excitation; grf: ground reaction forces per foot;
gaitcycle: hip, knee and ankle over 0-100 % of the gait cycle, both sides, our strides' mean ± SD
against a recorded trial's, toe-offs marked (`storage.analysis.compare_run` and
`plot_comparison`, as `musclegait compare --out` draws it; the web page draws the same curves as its own figure, storage.web.figures.gaitcycle_figure).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from gaits.reflex import MUSCLE_TERMS, TERMS
from storage import analysis
from storage.interop.export import rotation_vectors, with_joint_orientations
from storage.outputs import atomic_output
from storage.reader import Run

SUFFIXES = (".png", ".svg")
AXES = "xyz"
STYLES = {"solid": "-", "dashed": "--", "dotted": ":", "markers": "."}   # -> matplotlib


@dataclass
class Line:
    """One curve. color: "C0".."C9" (the tab10 cycle, shared by matplotlib and plotly) or a
    colour name; label None keeps it out of the legend (e.g. a target drawn like its actual)."""
    x: np.ndarray
    y: np.ndarray
    label: str | None
    color: str
    style: str = "solid"


@dataclass
class Panel:
    title: str
    ylabel: str = ""
    lines: list[Line] = field(default_factory=list)
    ylim: tuple[float, float] | None = None


@dataclass
class Figure:
    """Panels on a grid of `ncols` columns sharing the x axis `xlabel`."""
    title: str
    panels: list[Panel]
    ncols: int
    xlabel: str = "time (s)"
    log_y: bool = False
    integer_x: bool = False


def convergence_figure(runs: list[Run]) -> Figure:
    """Best (solid: best so far, dots: per generation) and median fitness per generation."""
    panel = Panel("", "fitness (lower is better)")
    values = []
    for n, run in enumerate(runs):
        g, label, color = run.generations(), Path(run.path).stem, f"C{n % 10}"
        x = g["generation"]
        panel.lines += [Line(x, np.fmin.accumulate(g["best_fitness"]), f"{label} best", color),
                        Line(x, g["best_fitness"], None, color, "markers"),
                        Line(x, g["median_fitness"], f"{label} median", color, "dashed")]
        values.append(np.r_[g["best_fitness"], g["median_fitness"]])
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    return Figure("convergence: " + ", ".join(Path(r.path).stem for r in runs), [panel], 1,
                  xlabel="generation", integer_x=True,
                  log_y=bool(len(v) and v.min() > 0 and v.max() > 100 * v.min()))


def joints_figure(run: Run, rollout: int, names=None) -> Figure:
    """Actual (solid) and target (dashed) rotation-vector components of each joint, degrees.
    Without the controller group the angles come from the body poses and there are no targets."""
    has_targets = "target_quat" in run.meta["channels"]
    rec = with_joint_orientations(run, rollout, ["target_quat"] if has_targets else [])
    t, tr = rec.trajectory["time"], rec.trajectory
    actual = np.degrees(rotation_vectors(tr["joint_quat"]))
    target = np.degrees(rotation_vectors(tr["target_quat"])) if has_targets else None
    curves = [actual] if target is None else [actual, target]
    panels = []
    for j, name in _select(run.geometry()["joint_names"], names, "joint"):
        p = Panel(name, "deg")
        for k, a in enumerate(AXES):
            if max(np.ptp(c[:, j, k]) for c in curves) > 1e-3:
                p.lines.append(Line(t, actual[:, j, k], a, f"C{k}"))
                if target is not None:
                    p.lines.append(Line(t, target[:, j, k], None, f"C{k}", "dashed"))
        panels.append(p)
    what = ("joint angles (solid) and targets (dashed)" if has_targets else
            "joint angles (from body poses; targets not logged)")
    return Figure(_title(run, rec, what), panels, 3)


def torques_figure(run: Run, rollout: int, names=None) -> Figure:
    """Feedback torque components (world frame) and magnitude of each joint."""
    rec = run.rollout(rollout, ["torque"])
    t, tau = rec.trajectory["time"], rec.trajectory["torque"]
    panels = [Panel(name, "N m", [*(Line(t, tau[:, j, k], a, f"C{k}") for k, a in enumerate(AXES)),
                                  Line(t, np.linalg.norm(tau[:, j], axis=-1), "|τ|", "black",
                                       "dotted")])
              for j, name in _select(run.geometry()["joint_names"], names, "joint")]
    return Figure(_title(run, rec, "feedback torques (world frame)"), panels, 3)


FIBRE_CHANNELS = ("fibre_length", "fibre_length_norm", "fibre_velocity", "pennation",
                  "tendon_strain", "tendon_force")


def muscles_figure(run: Run, rollout: int, names=None) -> Figure:
    """Desired activation, excitation and activation of each muscle (those logged); with the
    fibres group, beside each its fibre (l_CE/l_opt, v_CE/l_opt, pennation) and its tendon
    (strain in %, force in kN)."""
    logged = run.meta["channels"]
    shown = [c for c in ("desired_activation", "excitation", "activation") if c in logged]
    fibres = all(c in logged for c in FIBRE_CHANNELS)
    if not run.meta["dims"]["nm"]:
        raise MusclegaitError(f"{run.path}: the muscles plot needs a muscle-actuated run; this "
                              "one has no muscles (torque actuation)")
    if not shown and not fibres:
        raise MusclegaitError(f"{run.path}: the muscles plot needs the excitations, activations "
                              "or fibres channel group, which this run did not log")
    rec = run.rollout(rollout, shown + list(FIBRE_CHANNELS if fibres else ()))
    tr, t = rec.trajectory, rec.trajectory["time"]
    panels = []
    for m, name in _select(run.geometry()["muscle_names"], names, "muscle"):
        if shown:
            panels.append(Panel(name, "", [Line(t, tr[c][:, m], c.replace("_", " "), f"C{i}")
                                           for i, c in enumerate(shown)], ylim=(-0.05, 1.05)))
        if fibres:
            norm = tr["fibre_length_norm"][:, m]
            with np.errstate(invalid="ignore", divide="ignore"):
                rate = tr["fibre_velocity"][:, m] * norm / tr["fibre_length"][:, m]
            panels += [Panel(f"{name}: fibre", "l_opt, l_opt/s, rad",
                             [Line(t, norm, "l_CE/l_opt", "C3"), Line(t, rate, "v_CE/l_opt", "C4"),
                              Line(t, tr["pennation"][:, m], "pennation", "C5", "dashed")]),
                       Panel(f"{name}: tendon", "%, kN",
                             [Line(t, 100 * tr["tendon_strain"][:, m], "strain %", "C6"),
                              Line(t, tr["tendon_force"][:, m] / 1000, "force kN", "C7")])]
    what = "muscle activation" + (", fibres and tendons" if fibres else "")
    return Figure(_title(run, rec, what), panels, (len(shown) > 0) + 2 * fibres if fibres else 4)


def reflexes_figure(run: Run, rollout: int, names=None) -> Figure:
    """Per leg muscle of a reflex controller, its excitation and the law terms that make it
    (gaits.reflex.MUSCLE_TERMS), each as it enters: subtracted terms negative."""
    if "reflex_terms" not in run.meta["channels"]:
        raise MusclegaitError(f"{run.path}: the reflexes plot needs the reflex_terms channel group "
                              "(a reflex controller's rollout, recorded with it)")
    chans = ["reflex_terms"] + (["excitation"] if "excitation" in run.meta["channels"] else [])
    rec = run.rollout(rollout, chans)
    t, terms = rec.trajectory["time"], rec.trajectory["reflex_terms"]
    muscles = list(run.geometry()["muscle_names"])
    panels = []
    laws = [f"{s}{m}" for s in "lr" for m in MUSCLE_TERMS if f"{s}{m}" in muscles]   # the set's (h1922: 22)
    for m, name in _select(laws, names, "reflex muscle"):
        side, law = "lr".index(name[0]), name[1:]
        lines = []
        if "excitation" in rec.trajectory and name in muscles:
            lines.append(Line(t, rec.trajectory["excitation"][:, muscles.index(name)], "excitation", "black"))
        for k, (term, how) in enumerate(MUSCLE_TERMS[law]):
            x = terms[:, side, TERMS.index(term)]
            y = np.maximum(x, 0.0) if how == "+" else np.maximum(-x, 0.0) if how == "-" else how * x
            lines.append(Line(t, y, f"{'−' if how == -1 else ''}{term}", f"C{k}", "dashed"))
        panels.append(Panel(name, "", lines))
    return Figure(_title(run, rec, "reflex law terms and excitation"), panels, 4)


def metabolics_figure(run: Run, rollout: int, names=None, top: int = 12) -> Figure:
    """Metabolic power of each muscle over time, the costliest first (the `top` of them unless
    `names` are given); the mean power is in each panel's title."""
    if "metabolic_power" not in run.meta["channels"]:
        raise MusclegaitError(f"{run.path}: the metabolics plot needs the metabolics channel group, "
                              "which this run did not log")
    rec = run.rollout(rollout, ["metabolic_power"])
    t, p = rec.trajectory["time"], rec.trajectory["metabolic_power"]
    chosen = _select(run.geometry()["muscle_names"], names, "muscle")
    if not names:
        chosen = sorted(chosen, key=lambda mn: -float(p[:, mn[0]].mean()))[:top]
    panels = [Panel(f"{name} ({p[:, m].mean():.1f} W)", "W", [Line(t, p[:, m], None, "C3")])
              for m, name in chosen]
    total = float(p.sum(1).mean()) if len(p) else 0.0
    return Figure(_title(run, rec, f"metabolic power per muscle (all muscles: {total:.0f} W)"), panels, 4)


def grf_figure(run: Run, rollout: int) -> Figure:
    """Ground reaction force on each foot: lateral x, vertical y, forward z."""
    rec = run.rollout(rollout, ["foot_force"])
    t, f = rec.trajectory["time"], rec.trajectory["foot_force"]
    panels = [Panel(what, "N", [Line(t, f[:, foot, k], side, f"C{foot}")
                                for foot, side in enumerate(("left", "right"))])
              for k, what in enumerate(("lateral x", "vertical y", "forward z"))]
    return Figure(_title(run, rec, "ground reaction forces"), panels, 3)


# the per-rollout figures and the channels each needs (any one of them, for muscles)
ROLLOUT_FIGURES = {"joints": (joints_figure, ("joint_quat",)),
                   "torques": (torques_figure, ("torque",)),
                   "grf": (grf_figure, ("foot_force",)),
                   "muscles": (muscles_figure, ("desired_activation", "excitation", "activation",
                                                "fibre_length_norm")),
                   "metabolics": (metabolics_figure, ("metabolic_power",)),
                   "reflexes": (reflexes_figure, ("reflex_terms",))}


def rollout_kinds(run: Run) -> list[str]:
    """The per-rollout figures this run logged the channels for."""
    logged = set(run.meta["channels"])
    return [k for k, (_, need) in ROLLOUT_FIGURES.items() if logged & set(need)]


def draw(figure: Figure, out) -> Path:
    """Draw a figure with matplotlib into `out` (.png or .svg), atomically."""
    from matplotlib.figure import Figure as MplFigure
    from matplotlib.ticker import MaxNLocator
    n = len(figure.panels)
    ncols = min(figure.ncols, max(n, 1))
    nrows = max(1, -(-n // ncols))
    fig = MplFigure(figsize=(4.5 * ncols, 2.8 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_axis_off()
    for ax in axes[max(0, n - ncols):n]:
        ax.set_xlabel(figure.xlabel)
    fig.suptitle(figure.title)
    for ax, panel in zip(axes, figure.panels):
        for line in panel.lines:
            ax.plot(line.x, line.y, STYLES[line.style], color=line.color, label=line.label)
        ax.set(title=panel.title, ylabel=panel.ylabel)
        if panel.ylim:
            ax.set_ylim(*panel.ylim)
        if figure.log_y:
            ax.set_yscale("log")
        if figure.integer_x:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if any(line.label for line in panel.lines):
            ax.legend(fontsize="x-small" if n > 1 else "small", loc="upper right" if n > 1
                      else "best")
    with atomic_output(out, SUFFIXES) as tmp:
        fig.savefig(tmp, format=tmp.suffix[1:], dpi=110)
    return Path(out)


def convergence(runs: list[Run], out) -> Path:
    return draw(convergence_figure(runs), out)


def joints(run: Run, rollout: int, out, names=None) -> Path:
    return draw(joints_figure(run, rollout, names), out)


def torques(run: Run, rollout: int, out, names=None) -> Path:
    return draw(torques_figure(run, rollout, names), out)


def muscles(run: Run, rollout: int, out, names=None) -> Path:
    return draw(muscles_figure(run, rollout, names), out)


def metabolics(run: Run, rollout: int, out, names=None) -> Path:
    return draw(metabolics_figure(run, rollout, names), out)


def reflexes(run: Run, rollout: int, out, names=None) -> Path:
    return draw(reflexes_figure(run, rollout, names), out)


def grf(run: Run, rollout: int, out) -> Path:
    return draw(grf_figure(run, rollout), out)


def gaitcycle(run: Run, rollout: int, out, reference=None, reference_grf=None) -> Path:
    """Gait cycles of one rollout against a recorded trial (default the shipped subject01 IK and
    GRF, as `musclegait compare`): `storage.analysis.compare_run` then `plot_comparison`. Needs
    the q_qd (or body_poses) and contact (or controller) channel groups."""
    if reference_grf and not reference:
        raise MusclegaitError("--reference-grf needs --reference (the trial's coordinates)")
    result = analysis.compare_run(run.path, rollout, reference, reference_grf)
    return analysis.plot_comparison(result, out)


KINDS = {"convergence": convergence, "joints": joints, "torques": torques, "muscles": muscles,
         "metabolics": metabolics, "reflexes": reflexes, "grf": grf, "gaitcycle": gaitcycle}


def _select(all_names, wanted, what) -> list[tuple[int, str]]:
    if not wanted:
        return list(enumerate(all_names))
    unknown = [n for n in wanted if n not in all_names]
    if unknown:
        raise MusclegaitError(f"no {what} {unknown[0]!r} (known: {', '.join(all_names) or 'none'})")
    return [(all_names.index(n), n) for n in wanted]


def _title(run: Run, rec, what: str) -> str:
    fail = f", failed ({rec.failure}) at {rec.failure_time:.2f} s" if rec.failure else ""
    return f"{Path(run.path).stem}, rollout {rec.id}: {what}{fail}"
