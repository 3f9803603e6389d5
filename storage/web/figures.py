"""`storage.plots.Figure` -> a plotly.js figure ({"data": [...], "layout": {...}}), plain dicts.

Panels become subplots on one grid whose x axes are linked (zooming one zooms all); curves of
the same label share a legend entry (clicking it toggles them in every panel). plotly.js gives
zoom, pan and hover values in the page. Only the first column carries y-axis titles (a panel
whose unit differs from its row's first says it in its title): between columns there is room
for tick labels only, even on an 800 px wide page.

Besides `storage.plots.ROLLOUT_FIGURES`, the page has the "gaitcycle" panel (`gaitcycle_figure`):
hip, knee and ankle over 0-100 % of the gait cycle, both sides, our strides' mean ± SD against
the shipped subject01 reference's, toe-offs marked (`storage.analysis.compare` with
`compare_run`'s defaults, as `musclegait compare` and `musclegait plot ... gaitcycle`). A rollout
it cannot be computed for (channel groups not logged, no whole stride) gets a one-line message
figure instead (`message_figure`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from storage import analysis
from storage.plots import Figure, Line, Panel

# matplotlib's tab10 cycle ("C0".."C9"), which plotly's default colorway also is
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
         "#7f7f7f", "#bcbd22", "#17becf")
DASH = {"solid": "solid", "dashed": "dash", "dotted": "dot"}
PANEL_HEIGHT, TITLE_PX, GAP_PX, BOTTOM_PX, XGAP = 230, 60, 58, 90, 0.06
MAX_INTEGER_TICKS = 15


def plotly_figure(figure: Figure) -> dict:
    """The figure as plotly.js data and layout (lists of floats, None for nan)."""
    n = max(len(figure.panels), 1)
    ncols = min(figure.ncols, n)
    nrows = -(-n // ncols)
    area = nrows * PANEL_HEIGHT + (nrows - 1) * GAP_PX          # the panels' grid, pixels
    height = TITLE_PX + area + BOTTOM_PX
    layout = {"title": {"text": figure.title, "font": {"size": 14}}, "height": height,
              "margin": {"l": 60, "r": 20, "t": TITLE_PX, "b": BOTTOM_PX},
              "hovermode": "x unified", "showlegend": True,
              "legend": {"orientation": "h", "y": -55 / area, "yanchor": "top"},
              "annotations": [], "plot_bgcolor": "white"}
    data, in_legend = [], set()
    row_unit = ""
    for p, panel in enumerate(figure.panels):
        row, col = divmod(p, ncols)
        if col == 0:
            row_unit = panel.ylabel
        title = panel.title
        if col and panel.ylabel and panel.ylabel != row_unit:
            title = f"{title} ({panel.ylabel})" if title else panel.ylabel
        suffix = "" if p == 0 else str(p + 1)
        width = (1 - XGAP * (ncols - 1)) / ncols
        x0 = col * (width + XGAP)
        top = 1 - row * (PANEL_HEIGHT + GAP_PX) / area
        bottom = top - PANEL_HEIGHT / area
        layout[f"xaxis{suffix}"] = {
            "domain": [x0, x0 + width], "anchor": f"y{suffix}", "showgrid": True,
            "gridcolor": "#e5e5e5", "zeroline": False,
            **({"matches": "x"} if p else {}), **(_integer_ticks(panel) if figure.integer_x
                                                   else {}),
            **({"title": {"text": figure.xlabel}} if p >= n - ncols else {})}
        layout[f"yaxis{suffix}"] = {
            "domain": [max(bottom, 0.0), min(top, 1.0)], "anchor": f"x{suffix}",
            **({"title": {"text": panel.ylabel}} if col == 0 else {}),
            "gridcolor": "#e5e5e5", "zeroline": False,
            **({"type": "log"} if figure.log_y else {}),
            **({"range": list(panel.ylim)} if panel.ylim else {})}
        if title:
            layout["annotations"].append({
                "text": f"<b>{title}</b>", "showarrow": False, "xref": "paper",
                "yref": "paper", "x": x0 + width / 2, "y": min(top, 1.0), "xanchor": "center",
                "yanchor": "bottom"})
        for line in panel.lines:
            trace = {"type": "scatter", "x": _values(line.x), "y": _values(line.y),
                     "xaxis": f"x{suffix}", "yaxis": f"y{suffix}", "name": line.label or "",
                     "mode": "markers" if line.style == "markers" else "lines",
                     "line": {"color": _color(line.color), "dash": DASH.get(line.style, "solid"),
                              "width": 1.5},
                     "marker": {"color": _color(line.color), "size": 6},
                     "legendgroup": line.label or "", "hoverlabel": {"namelength": -1}}
            if isinstance(line, Band):              # an SD band's edge: no line, filled
                trace["line"]["width"] = 0
                trace["hoverinfo"] = "skip"
                if line.fill:
                    trace["fill"] = "tonexty"
                    trace["fillcolor"] = _rgba(_color(line.color), line.alpha)
            show = bool(line.label) and line.label not in in_legend
            trace["showlegend"] = show
            if line.label:
                in_legend.add(line.label)
            elif "hoverinfo" not in trace:
                trace["hoverinfo"] = "skip" if line.style == "markers" else "x+y"
            data.append(trace)
    return {"data": data, "layout": layout}


@dataclass
class Band(Line):
    """An edge of a shaded band, drawn without a line; fill: shade down to the previous curve
    (the band's other edge, which must come just before it)."""
    fill: bool = False
    alpha: float = 0.2


GAITCYCLE = "gaitcycle"
GAITCYCLE_NEEDS = "q_qd (or body_poses) and contact (or controller)"


@functools.lru_cache(maxsize=1)
def _reference():
    return analysis.reference_gait()                # compare_run's default: subject01 IK + GRF


def gaitcycle_figure(run, rollout: int) -> Figure | str:
    """The gait-cycle panels of a rollout (rows hip flexion, knee, ankle; columns left, right):
    our mean (solid) ± SD (shaded) and the reference's (black), toe-offs dashed (ours) and
    dotted (reference); x 0-100 % of the cycle, 101 points. What `compare_run(run.path,
    rollout)` computes, from this (already open) run. A one-line message (str) where the rollout
    has no gait cycle to show."""
    logged = set(run.meta["channels"])
    if not ({"q", "body_pos"} & logged and {"foot_force", "stance"} & logged):
        return (f"gait cycle: {Path(run.path).name} did not log the channel groups it needs, "
                f"{GAITCYCLE_NEEDS}")
    try:
        ours = analysis.run_gait(run, rollout)
        result = analysis.compare(ours, _reference(), analysis.SETTLE)
    except MusclegaitError as exc:
        return "gait cycle: " + " ".join(str(exc).split())
    pct = np.linspace(0.0, 100.0, analysis.POINTS)
    panels = []
    for name in analysis.PLOTTED:
        for side in analysis.SIDES:
            c, m = result["curves"][name][side], result["coordinates"][name][side]
            p = Panel(f"{name}_{side}: r {m['r']:.2f}, RMS {m['rms']:.1f} deg", "deg")
            for who, color, label in (("reference", "black", f"reference {result['reference']}"),
                                      ("ours", "C0", "ours")):
                mean, sd = c[f"{who}_mean"], c[f"{who}_sd"]
                p.lines += [Band(pct, mean - sd, None, color),
                            Band(pct, mean + sd, None, color, fill=True),
                            Line(pct, mean, f"{label} (mean ± SD)", color)]
            lo = min(float(np.min(c[f"{w}_mean"] - c[f"{w}_sd"])) for w in ("ours", "reference"))
            hi = max(float(np.max(c[f"{w}_mean"] + c[f"{w}_sd"])) for w in ("ours", "reference"))
            for who, color, style in (("ours", "C0", "dashed"), ("reference", "black", "dotted")):
                if c[f"{who}_toe_off"] is not None:
                    x = c[f"{who}_toe_off"]
                    p.lines.append(Line(np.array([x, x]), np.array([lo, hi]), f"toe-off ({who})",
                                        color, style))
            panels.append(p)
    m = result["coordinates"][analysis.PLOTTED[0]]
    title = (f"{Path(run.path).stem}, rollout {rollout}: gait cycle vs {result['reference']} "
             f"(strides l/r: ours {m['l']['strides']}/{m['r']['strides']} after "
             f"{analysis.SETTLE:g} s, reference {m['l']['reference_strides']}/"
             f"{m['r']['reference_strides']})")
    return Figure(title, panels, 2, xlabel="% gait cycle (heel strike to heel strike)")


def message_figure(title: str, message: str) -> dict:
    """A plotly figure that only says `message` (one line), where a figure would be."""
    hidden = {"visible": False}
    return {"data": [], "layout": {
        "title": {"text": title, "font": {"size": 14}}, "height": 160,
        "margin": {"l": 20, "r": 20, "t": 60, "b": 20}, "xaxis": hidden, "yaxis": hidden,
        "plot_bgcolor": "white", "showlegend": False, "meta": {"message": message},
        "annotations": [{"text": message, "showarrow": False, "xref": "paper", "yref": "paper",
                         "x": 0.5, "y": 0.5, "xanchor": "center", "yanchor": "middle"}]}}


def _integer_ticks(panel: Panel) -> dict:
    """Whole-number ticks: every one up to MAX_INTEGER_TICKS values (generations), else
    plotly's spacing (60 generations labelled one by one overlap), never a fraction."""
    xs = {float(x) for line in panel.lines for x in np.asarray(line.x, float).ravel()}
    return {"dtick": 1} if len(xs) <= MAX_INTEGER_TICKS else {"tickformat": "d"}


def _rgba(hex_color: str, alpha: float) -> str:
    if not hex_color.startswith("#") or len(hex_color) != 7:
        hex_color = {"black": "#000000"}.get(hex_color, "#7f7f7f")
    r, g, b = (int(hex_color[i:i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r}, {g}, {b}, {alpha:g})"


def _color(name: str) -> str:
    if len(name) == 2 and name[0] == "C" and name[1].isdigit():
        return TAB10[int(name[1])]
    return name


def _values(a) -> list:
    return [v if math.isfinite(v) else None for v in np.asarray(a, dtype=float).tolist()]
