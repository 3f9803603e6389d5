"""When a gait's muscles fire over the gait cycle, against walking people's EMG and OpenSim's CMC.

References (gaits/reference/, sources in its README):
* `emg_windows.toml`: per muscle group (SOL, GAS, TA, VAS, GLU, HAM, HFL, RF, HAB; HAD and BFSH
  without a window) the on-window(s) and peak range of walking people's EMG in % of the gait
  cycle (0 % = heel strike; Perry & Burnfield 2010, Winter 1991), and the group's gait2392
  muscles;
* `subject01_walk1_cmc_controls.sto`: OpenSim's CMC excitations of gait2392 for subject01
  walk 1, right leg; a group's CMC curve is the mean of its gait2392 muscles' excitations
  (storage.analysis cuts it at the trial's right heel strikes, 0.618 and 1.853 s).

Our muscles map onto the groups by name (`GROUP_OF`; `group_of`): a side letter and a stem,
"lSOL" is the left SOL. The stems of wang2012 (Geyer & Herr 2010's names) and of sets named
the same way (lHAB, lBFSH, ...) are the groups themselves; muscle-56's one-joint muscles (one
pair per joint axis, simkit.muscle.design) map onto the group that acts the same way on that
joint: hip extensor GLU, hip flexor HFL, hip abductor HAB, adductor HAD, knee extensor VAS,
knee flexor HAM (one-joint, as BFSH, but the hamstrings are the knee flexors the table gives a
window), plantarflexor SOL (one-joint, as the soleus), dorsiflexor TA. Muscles of other joints
(trunk, arms, toes) map onto none.

Per muscle, from its mean curve over its own side's strides (0..100 %, as storage.analysis
cuts and resamples them; activation, compared with EMG as in Song & Geyer 2015, or excitation):
* peak: the % of the cycle of the curve's maximum;
* on-windows: where the curve is at or above half its range (min + ON_LEVEL (max - min)),
  [start, end] % (wrapping through heel strike when it is on at both ends of the cycle), runs
  less than MERGE_GAP (5 %) apart joined into one burst (a chattering reflex muscle's mean curve
  dips below the level for single points);
* in window: the peak inside one of the group's windows; `distance`: how far outside, in % of
  the cycle, around the cycle (0 inside); `peak_distance` the same to the table's peak range;
* on inside: the share (%) of the curve's on-time that lies inside the group's windows;
* r CMC: Pearson r between the curve and the group's CMC curve.
A curve with a range below FLAT has no peak (nan), no on-window and is in no window.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gaits.errors import FormatError
from gaits.toml_io import load_toml
from storage.interop import mot

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "gaits" / "reference"
TABLE = REFERENCE_DIR / "emg_windows.toml"
CMC = REFERENCE_DIR / "subject01_walk1_cmc_controls.sto"
CMC_SIDE = "r"          # the CMC trial covers one whole stride: the right foot's
ON_LEVEL = 0.5          # a muscle is on at or above half its range
FLAT = 1e-3             # a curve with a smaller range (of activation or excitation) never fires
CYCLE = 100.0           # % of the gait cycle
MERGE_GAP = 5.0         # %: on-runs apart by less (~60 ms of a 1.2 s stride) are one burst
MISS_DISTANCE = 50.0    # %: a flat curve's distance (half the cycle, as far as a peak can be)

# our muscle stems -> the table's groups (see the module)
GROUP_OF = {
    # wang2012 (Geyer & Herr 2010) and any set named the same way: the stem is the group
    **{g: g for g in ("SOL", "GAS", "TA", "VAS", "GLU", "HAM", "HFL", "RF", "HAB", "HAD", "BFSH")},
    # muscle-56: one-joint muscles per joint direction
    "Hip_ext": "GLU", "Hip_flex": "HFL", "Hip_abd": "HAB", "Hip_add": "HAD",
    "Knee_ext": "VAS", "Knee_flex": "HAM", "Ankle_pf": "SOL", "Ankle_df": "TA",
}


@dataclass(frozen=True)
class Group:
    """One row of the EMG table: `on` windows and `peak` range in % (None: no window given)."""
    name: str
    muscle: str
    on: tuple[tuple[float, float], ...] | None
    peak: tuple[float, float] | None
    cmc: tuple[str, ...]
    sources: tuple[str, ...]
    note: str


# ------------------------------------------------------------------ the references

def load_table(path=TABLE) -> dict[str, Group]:
    """The EMG table {group: Group}; FormatError naming the file and the item."""
    data = load_toml(path)
    if data.get("format") != "musclegait-emg-windows/1":
        raise FormatError(path, None, "format", f"{data.get('format')!r}, not "
                          "'musclegait-emg-windows/1'")
    groups = data.get("groups")
    if not isinstance(groups, dict) or not groups:
        raise FormatError(path, None, "groups", "no [groups.NAME] tables")
    return {name: _group(path, name, row) for name, row in groups.items()}


def _group(path, name: str, row: dict) -> Group:
    on = _percents(path, f"groups.{name}.on", row.get("on"), pairs=True)
    peak = _percents(path, f"groups.{name}.peak", row.get("peak"), pairs=False)
    if (on is None) != (peak is None):
        raise FormatError(path, None, f"groups.{name}", "give both `on` and `peak`, or neither")
    cmc = row.get("cmc", [])
    if not (isinstance(cmc, list) and all(isinstance(c, str) for c in cmc)):
        raise FormatError(path, None, f"groups.{name}.cmc", "expected a list of gait2392 muscle names")
    return Group(name, str(row.get("muscle", name)), on, peak, tuple(cmc),
                 tuple(row.get("sources", ())), str(row.get("note", "")))


def _percents(path, where: str, value, pairs: bool):
    """[[start, end], ...] (pairs) or [low, high] in 0..100 % as tuples; None when absent."""
    if value is None:
        return None
    items = value if pairs and isinstance(value, list) else [value]
    if not (isinstance(value, list) and items and all(_pair(v) for v in items)):
        raise FormatError(path, None, where, f"expected {'[[start, end], ...]' if pairs else '[low, high]'} "
                          "in 0..100 % of the cycle")
    return tuple(tuple(map(float, v)) for v in items) if pairs else tuple(map(float, value))


def _pair(v) -> bool:
    return (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
            and all(0.0 <= x <= CYCLE for x in v))


def cmc_signals(table: dict[str, Group], path=CMC) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(time (T,), {group: (T,) mean CMC excitation of its gait2392 muscles}) of the groups with
    CMC muscles, from the shipped CMC controls (right leg)."""
    store = mot.read(path)
    out = {}
    for name, g in table.items():
        if g.cmc:
            out[name] = np.mean([store.column(f"{m}_{CMC_SIDE}") for m in g.cmc], axis=0)
    return store.time, out


# ------------------------------------------------------------------ mapping

def group_of(name: str) -> tuple[str, str] | None:
    """(side, group) of one of our muscles ("lSOL" -> ("l", "SOL"), "rHip_ext" -> ("r",
    "GLU")), or None for a muscle no group stands for."""
    side, stem = name[:1], name[1:]
    group = GROUP_OF.get(stem)
    return (side, group) if side in ("l", "r") and group else None


def mapped(names, table: dict[str, Group]) -> dict[str, tuple[str, str]]:
    """{name: (side, group)} of the muscles that map onto a group of `table`, in their order."""
    out = {}
    for n in names:
        got = group_of(n)
        if got and got[1] in table:
            out[n] = got
    return out


# ------------------------------------------------------------------ a curve's timing

def _bins(curve) -> np.ndarray:
    """The cycle's points 0..99 % (the last point, 100 %, is the next heel strike: 0 % again)."""
    c = np.asarray(curve, float)
    return c[:-1] if len(c) == int(CYCLE) + 1 else c


def is_flat(curve) -> bool:
    return not float(np.ptp(curve)) >= FLAT


def peak_percent(curve) -> float:
    """% of the cycle of the curve's maximum (nan for a flat curve)."""
    c = _bins(curve)
    return float("nan") if is_flat(c) else float(CYCLE * np.argmax(c) / len(c))


def on_mask(curve, level: float = ON_LEVEL) -> np.ndarray:
    """(points,) bool: the curve at or above min + level (max - min); none for a flat curve."""
    c = _bins(curve)
    if is_flat(c):
        return np.zeros(len(c), bool)
    return c >= c.min() + level * (c.max() - c.min())


def on_windows(curve, level: float = ON_LEVEL, gap: float = MERGE_GAP) -> list[tuple[float, float]]:
    """The curve's on-windows [(start, end)] in % (see the module; start > end wraps), runs
    apart by less than `gap` % joined."""
    on = on_mask(curve, level)
    scale = CYCLE / len(on)
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
    bounds = np.r_[0, edges, len(on)]
    runs = [[a, b - 1] for a, b in zip(bounds[:-1], bounds[1:]) if on[a]]
    joined = [runs[0]]
    for a, b in runs[1:]:
        if (a - joined[-1][1] - 1) * scale < gap:
            joined[-1][1] = b
        else:
            joined.append([a, b])
    wrap_gap = (len(on) - 1 - joined[-1][1] + joined[0][0]) * scale      # off through heel strike
    if len(joined) > 1 and wrap_gap < gap:
        first = joined.pop(0)
        joined[-1][1] = first[1]
    elif len(joined) == 1 and wrap_gap < gap:
        return [(0.0, CYCLE)]
    return [(float(a * scale), float(b * scale)) for a, b in joined]


def inside(p: float, windows) -> bool:
    """% p lies in one of the windows (start > end wraps through 0)."""
    if not np.isfinite(p):
        return False
    p = p % CYCLE
    return any((a <= p <= b) if a <= b else (p >= a or p <= b) for a, b in windows)


def _around(x: float, y: float) -> float:
    d = abs(x - y) % CYCLE
    return min(d, CYCLE - d)


def distance(p: float, windows) -> float:
    """How far (% of the cycle, around it) p lies outside the windows: 0 inside."""
    if not np.isfinite(p):
        return float("nan")
    if inside(p, windows):
        return 0.0
    return min(min(_around(p, a), _around(p, b)) for a, b in windows)


def share_inside(curve, windows, level: float = ON_LEVEL) -> float:
    """% of the curve's on-time inside the windows (nan when it is never on)."""
    on = on_mask(curve, level)
    if not on.any():
        return float("nan")
    pct = CYCLE * np.arange(len(on)) / len(on)
    return float(CYCLE * np.mean([inside(p, windows) for p in pct[on]]))


def pearson(x, y) -> float:
    """Pearson r of two curves; nan where one is flat."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if is_flat(x) or is_flat(y):
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def curve_timing(curve, group: Group, cmc_curve=None) -> dict:
    """One curve's timing against its group (see the module)."""
    p = peak_percent(curve)
    out = {"group": group.name, "peak_percent": p, "on": on_windows(curve)}
    if group.on is not None:
        out.update(in_window=inside(p, group.on), distance=distance(p, group.on),
                   peak_distance=distance(p, [group.peak]), on_inside=share_inside(curve, group.on))
    out["r_cmc"] = pearson(curve, cmc_curve) if cmc_curve is not None else float("nan")
    return out


def timing(curves: dict, table: dict[str, Group], cmc: dict | None = None) -> dict:
    """Our muscles' timing: curves {muscle name: mean (101,) curve} of mapped muscles (`mapped`),
    cmc {group: its CMC curve over the same cycle}. Returns {"muscles": {name: side, group,
    peak_percent, on, in_window, distance, peak_distance, on_inside, r_cmc}, "reference":
    {group: the table's windows and sources, and the CMC curve's own peak and window}}."""
    cmc = cmc or {}
    groups = mapped(curves, table)
    muscles = {n: {"side": side, **curve_timing(curves[n], table[g], cmc.get(g))}
               for n, (side, g) in groups.items()}
    reference = {}
    for g in dict.fromkeys(g for _, g in groups.values()):
        row = table[g]
        ref = {"muscle": row.muscle, "on": row.on, "peak": row.peak, "sources": row.sources,
               "cmc_muscles": [f"{m}_{CMC_SIDE}" for m in row.cmc]}
        if g in cmc:
            p = peak_percent(cmc[g])
            ref.update(cmc_peak_percent=p, cmc_on=on_windows(cmc[g]),
                       cmc_in_window=inside(p, row.on) if row.on else None)
        reference[g] = ref
    return {"muscles": muscles, "reference": reference}


def penalty(result: dict, window: float = 1.0, cmc: float = 0.0) -> float:
    """window x the sum over the muscles with a window of the peak's distance outside it (%;
    a flat curve MISS_DISTANCE) + cmc x the sum over the muscles with a CMC curve of 1 - r
    (a flat curve: 1, as r = 0)."""
    total = 0.0
    for m in result["muscles"].values():
        if window and "distance" in m:
            total += window * (m["distance"] if np.isfinite(m["distance"]) else MISS_DISTANCE)
        if cmc and m["group"] in result["reference"] and "cmc_peak_percent" in result["reference"][m["group"]]:
            total += cmc * (1.0 - m["r_cmc"] if np.isfinite(m["r_cmc"]) else 1.0)
    return total


def worst_penalty(n_windows: int, n_cmc: int, window: float = 1.0, cmc: float = 0.0) -> float:
    """The penalty of a rollout with no stride to measure: every peak MISS_DISTANCE out of its
    window and every r = -1."""
    return window * MISS_DISTANCE * n_windows + cmc * 2.0 * n_cmc


# ------------------------------------------------------------------ report

def _windows_text(windows) -> str:
    return ", ".join(f"{a:.0f}-{b:.0f}" for a, b in windows) if windows else "-"


def _cell(value: float, fmt: str, width: int, missing: str = "-") -> str:
    return f"{value:{width}{fmt}}" if np.isfinite(value) else f"{missing:>{width}}"


def summary_lines(result: dict) -> list[str]:
    """`compare`'s text lines for result["muscles"] (storage.analysis.run_muscle_timing's)."""
    timed = result.get("muscles")
    if timed is None:
        return []
    if not timed.get("signal"):
        return [f"  muscle timing: not measured ({timed['why']})"]
    lines = [f"  muscle timing ({timed['signal']}, mean over strides; 0 % = heel strike; on = at or "
             f"above half its range; r against CMC, gait2392 subject01 right stride):",
             f"  {'muscle':<12} {'group':<5} {'peak %':>6} {'window':>13} {'in':>4} {'off by':>6} "
             f"{'on-window(s)':>16} {'on inside':>9} {'r CMC':>6}"]
    ref = timed["reference"]
    for name, m in timed["muscles"].items():
        if "in_window" in m:               # a group with an EMG window
            verdict = f"{'yes' if m['in_window'] else 'no':>4} {_cell(m['distance'], '.0f', 6)}"
            share = _cell(m["on_inside"], ".0f", 8) + ("%" if np.isfinite(m["on_inside"]) else " ")
        else:
            verdict, share = f"{'-':>4} {'-':>6}", f"{'-':>9}"
        lines.append(f"  {name:<12} {m['group']:<5} {_cell(m['peak_percent'], '.0f', 6, 'flat')} "
                     f"{_windows_text(ref[m['group']]['on']):>13} {verdict} "
                     f"{_windows_text(m['on']):>16} {share} {_cell(m['r_cmc'], '.2f', 6, 'n/a')}")
    cmc = [f"{g} {r['cmc_peak_percent']:.0f} %"
           + {None: "", True: " (in)", False: " (out)"}[r["cmc_in_window"]]
           for g, r in ref.items() if "cmc_peak_percent" in r]
    if cmc:
        lines.append(f"  CMC peaks: {', '.join(cmc)}")
    unmapped = timed.get("unmapped", [])
    if unmapped:
        lines.append(f"  not timed: {len(unmapped)} muscles no group stands for "
                     f"({', '.join(unmapped[:4])}{', ...' if len(unmapped) > 4 else ''})")
    lines.append("  (windows: Perry & Burnfield 2010, Winter 1991: gaits/reference/emg_windows.toml)")
    return lines


def draw_group(ax, group: str, result: dict, curves: dict) -> None:
    """One panel of `compare`'s figure: the group's EMG windows (shaded) and peak range
    (darker), our muscles' mean curves (curves["ours"], labelled with their peak) and the CMC
    curve (curves["cmc"], black, dashed). result: `timing`'s."""
    ref = result["reference"][group]
    for a, b in ref["on"] or ():
        for lo, hi in ((a, b),) if a <= b else ((a, CYCLE), (0.0, b)):
            ax.axvspan(lo, hi, color="C2", alpha=0.15, lw=0)
    if ref["peak"]:
        ax.axvspan(*ref["peak"], color="C2", alpha=0.3, lw=0)
    for k, (name, m) in enumerate((n, m) for n, m in result["muscles"].items() if m["group"] == group):
        curve = curves["ours"][name]
        peak = f"peak {m['peak_percent']:.0f} %" if np.isfinite(m["peak_percent"]) else "flat"
        r = f", r {m['r_cmc']:.2f}" if np.isfinite(m["r_cmc"]) else ""
        ax.plot(np.linspace(0.0, CYCLE, len(curve)), curve, color=f"C{k}", label=f"{name}: {peak}{r}")
    if group in curves["cmc"]:
        c = curves["cmc"][group]
        ax.plot(np.linspace(0.0, CYCLE, len(c)), c, color="k", ls="--", label="CMC (gait2392)")
    ax.set_xlim(0.0, CYCLE)
    ax.set_title(f"{group}: {ref['muscle']}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
