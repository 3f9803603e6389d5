"""Gait events and gait-cycle analysis: a simulated gait against recorded human walking.

Shared by `musclegait compare`, `plot gaitcycle` (storage.plots), the web page's gait-cycle
figure (storage.web.figures) and the tracking term (optimize.objectives). Everything is in the
reference's convention: gait2392 coordinate names and signs, degrees (`MAPPING` turns our
OpenSim coordinates, those `musclegait export --format mot` writes, into it).

Events (sample indices into the gait's time axis, per side [left, right]):
* from vertical ground forces (`force_events`; a reference GRF .mot, or our `contact` group's
  `foot_force`): a stance is an interval of vertical force >= 20 N (`THRESHOLD`) lasting at least
  `MIN_STANCE` (0.1 s), after merging intervals separated by less than `MIN_GAP` (0.05 s) of low
  force. Heel strike = the first sample of a stance (the force rising through 20 N), toe-off =
  the first sample after it below 20 N. So a brief mid-swing touch (the muscle-driven fWalk
  scuffs its swing toes for 0.03-0.04 s) is no heel strike, and a dip within a stance no toe-off;
* from the controller's stance swaps (`stance_events`): SimBiCon's swing foot becomes the stance
  foot at a swap, so foot s strikes where `stance` turns to s (no toe-offs);
* from kinematics alone (`kinematic_events`, Zeni et al. 2008): heel strike at the maximum and
  toe-off at the minimum of the foot's forward position relative to the pelvis. With joint
  coordinates only, that position is approximated in the sagittal plane of the pelvis with
  thigh and shank of equal length and the pelvis upright: x = sin(hip_flexion) +
  sin(hip_flexion - knee_flexion) (leg lengths; ankle, pelvis tilt and out-of-plane motion
  ignored). One maximum per excursion of x above its mean; excursions cut by the ends of the
  record are skipped.

Coordinates (`COMPARED`): hip flexion, adduction, rotation, knee, ankle, subtalar per side, and
the midline pelvis tilt, pelvis list (the pelvis against the ground) and lumbar extension (the
torso against the pelvis). A midline coordinate is one curve; it is cut into the strides of
each foot like the others, so it is reported per side too, "l" meaning over the left foot's
strides (pelvis list, for one, mirrors between the two). A coordinate one of the records lacks
(a biped without that joint axis, a reference file without the column) is listed as missing
with the reason, not skipped silently; r of a constant curve (a coordinate locked in the
reference's inverse kinematics, as subject01's subtalar angles) is undefined (nan).

Gait cycles: each stride (a heel strike to the next heel strike of the same foot) that starts
after `settle` seconds from the record's start is resampled to 101 points (0..100 % of the
cycle), per coordinate; the mean and SD over strides are compared: Pearson r and RMS (deg)
between the mean curves, ranges of motion, maximum and minimum and their % of the cycle; stride
time, cadence (steps/min = 120 / stride time), stance % (toe-off); with forces the vertical
force over each stance (resampled to 0..100 % of stance) in body weights: its first peak (the
maximum over 0-50 %), its second (50-100 %) and the valley between them.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from storage import muscle_timing
from storage.interop import mot, opensim_coords
from storage.outputs import atomic_output

THRESHOLD = 20.0        # N: vertical force of a foot on the ground
MIN_STANCE = 0.1        # s: shorter contacts are touches, not stances
MIN_GAP = 0.05          # s: shorter low-force dips within a stance are ignored
SETTLE = 2.0            # s: strides of our rollout starting earlier are left out
POINTS = 101            # 0, 1, ..., 100 % of the cycle
FLAT = 0.01             # deg: a curve with a smaller range is constant (no correlation r)
GRAVITY = 9.81
SIDES = ("l", "r")      # the order of foot_force's foot axis: [left, right]

# ours (storage.interop.opensim_coords names) -> gait2392: value_2392 = sign * ours. Both are rotations
# about the same anatomical axes in the same order, checked against gait2392's joint definitions
# (Delp et al. 1990; OpenSim's gait2392 model: ground_pelvis rotates pelvis_tilt, _list,
# _rotation about z (right), x (forward), y (up), in that order; `back` lumbar_extension, _bending,
# _rotation about the same; hip_r flexion, adduction, rotation about z, x, y, hip_l about z, -x,
# -y; knee_angle about z) and tested on known poses (tests/test_compare.py). Ours: flexion,
# adduction, internal rotation, dorsiflexion, inversion, toes up, posterior pelvic tilt, trunk
# extension > 0 (docs/opensim.md; storage.interop.opensim_coords.ANATOMY); gait2392 the same but
# for the knee (knee_angle < 0 is flexion). gait2392's ankle and subtalar axes are oblique (the
# ankle's 12 deg off the lateral axis, the subtalar's 38 deg off the forward one);
# ours are the lateral and forward axes: the same motions, the same signs, not the same axes.
MAPPING = (
    # ours stem, gait2392 stem, sign, meaning of gait2392 > 0
    ("hip_flexion", "hip_flexion", 1.0, "flexion"),
    ("hip_adduction", "hip_adduction", 1.0, "adduction"),
    ("hip_rotation", "hip_rotation", 1.0, "internal rotation"),
    ("knee_angle", "knee_angle", -1.0, "extension (flexion < 0)"),
    ("ankle_angle", "ankle_angle", 1.0, "dorsiflexion"),
    ("subtalar_angle", "subtalar_angle", 1.0, "inversion"),
    ("mtp_angle", "mtp_angle", 1.0, "toes up"),
    # midline coordinates (one column each, no side): the pelvis against the ground, the torso
    # against the pelvis
    ("pelvis_tilt", "pelvis_tilt", 1.0, "posterior tilt (anterior < 0)"),
    ("pelvis_list", "pelvis_list", 1.0, "right side down"),
    ("pelvis_rotation", "pelvis_rotation", 1.0, "rotation to the left"),
    ("lumbar_extension", "lumbar_extension", 1.0, "trunk extension (flexion < 0)"),
    ("lumbar_bending", "lumbar_bending", 1.0, "trunk bending to the right"),
    ("lumbar_rotation", "lumbar_rotation", 1.0, "trunk rotation to the left"),
)
# the stems above without a side: one curve, cut into the strides of each foot (the side of a
# midline curve, "pelvis_tilt_r", names the foot whose heel strikes cut it)
MIDLINE = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "lumbar_extension", "lumbar_bending",
           "lumbar_rotation")
# what compare reports, per side (hip flexion, adduction, rotation; knee; ankle;
# subtalar; pelvis tilt, list; lumbar extension)
COMPARED = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle",
            "subtalar_angle", "pelvis_tilt", "pelvis_list", "lumbar_extension")
REQUIRED = ("hip_flexion", "knee_angle")   # a record without these is no gait to compare
PLOTTED = ("hip_flexion", "knee_angle", "ankle_angle")
# the reference GRF columns (vertical force, y up): [left, right]
GRF_VERTICAL = ("1_ground_force_vy", "ground_force_vy")
REFERENCE_DIR = Path(__file__).resolve().parents[1] / "gaits" / "reference"
REFERENCE_IK = REFERENCE_DIR / "subject01_walk1_ik.mot"
REFERENCE_GRF = REFERENCE_DIR / "subject01_walk1_grf.mot"


@dataclass(frozen=True)
class Events:
    """Sample indices per side [left, right]; `toe_offs[s][k]` belongs to `heel_strikes[s][k]`
    (-1: none), or `toe_offs` is None where the source gives none."""
    heel_strikes: tuple[np.ndarray, np.ndarray]
    toe_offs: tuple[np.ndarray, np.ndarray] | None
    source: str


@dataclass(frozen=True)
class Gait:
    """One walking record: coordinates (gait2392 names and signs, degrees) on `time`, its events,
    and the vertical ground force per foot (T, 2) [left, right] in body weights (or None)."""
    name: str
    time: np.ndarray
    coords: dict
    events: Events
    force_time: np.ndarray | None = None
    force_bw: np.ndarray | None = None
    force_events: Events | None = None
    body_weight: float | None = None
    info: dict = field(default_factory=dict)


# ------------------------------------------------------------------ events

def contact_intervals(t, f, threshold=THRESHOLD, min_stance=MIN_STANCE, min_gap=MIN_GAP):
    """[(start, end)] sample indices of the stances in one foot's vertical force f (T,):
    end is the first sample after the stance below threshold (len(f) if none). Intervals
    touching the record's start are kept out (their heel strike was not seen); one cut by the
    record's end counts however short it is."""
    t, on = np.asarray(t, float), np.asarray(f, float) >= threshold
    edges = np.flatnonzero(np.diff(on.astype(np.int8))) + 1
    bounds = np.r_[0, edges, len(on)]
    spans = [[a, b] for a, b in zip(bounds[:-1], bounds[1:]) if on[a]]
    merged = []
    for a, b in spans:
        if merged and t[a] - t[merged[-1][1] - 1] - _dt(t) < min_gap and merged[-1][1] < len(t):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out = []
    for a, b in merged:
        if a == 0:
            continue
        if b == len(t) or t[b - 1] - t[a] + _dt(t) >= min_stance:    # cut by the end: kept
            out.append((int(a), int(b)))
    return out


def _dt(t) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def force_events(t, fy, threshold=THRESHOLD, source="force") -> Events:
    """Heel strikes and toe-offs from vertical forces fy (T, 2) [left, right] (see the module)."""
    hs, to = [], []
    for s in range(2):
        iv = contact_intervals(t, fy[:, s], threshold)
        hs.append(np.array([a for a, _ in iv], int))
        to.append(np.array([b if b < len(t) else -1 for _, b in iv], int))
    return Events(tuple(hs), tuple(to), source)


def stance_events(stance) -> Events:
    """Heel strikes from SimBiCon's stance swaps: foot s strikes where `stance` becomes s."""
    st = np.asarray(stance).astype(int)
    swaps = np.flatnonzero(np.diff(st) != 0) + 1
    return Events(tuple(swaps[st[swaps] == s] for s in range(2)), None, "stance swaps")


def foot_forward(hip_flexion_deg, knee_angle_deg) -> np.ndarray:
    """The foot's forward position relative to the hip in leg lengths (thigh = shank = 1),
    sagittal plane, from gait2392 hip_flexion and knee_angle (< 0 flexion), degrees."""
    hip = np.radians(hip_flexion_deg)
    return np.sin(hip) + np.sin(hip + np.radians(knee_angle_deg))


def _extrema(x, largest: bool) -> np.ndarray:
    """One arg-max (arg-min) per excursion of x above (below) its mean, none cut by the ends."""
    x = np.asarray(x, float)
    side = x > x.mean() if largest else x < x.mean()
    edges = np.flatnonzero(np.diff(side.astype(np.int8))) + 1
    bounds = np.r_[0, edges, len(x)]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if side[a] and a > 0 and b < len(x):
            seg = x[a:b]
            out.append(a + int(np.argmax(seg) if largest else np.argmin(seg)))
    return np.array(out, int)


def kinematic_events(coords: dict) -> Events:
    """Zeni et al. (2008) from coordinates alone (gait2392 names, degrees; see the module)."""
    hs, to = [], []
    for side in SIDES:
        x = foot_forward(coords[f"hip_flexion_{side}"], coords[f"knee_angle_{side}"])
        h, o = _extrema(x, True), _extrema(x, False)
        hs.append(h)
        to.append(np.array([next((int(k) for k in o if k > a), -1) for a in h], int))
    return Events(tuple(hs), tuple(to), "kinematics (Zeni et al. 2008)")


# ------------------------------------------------------------------ coordinates

def column(stem: str, side: str) -> str:
    """The gait2392 column of a coordinate stem on one side: "knee_angle_r"; a midline stem
    (pelvis, lumbar) is its own column whatever the side."""
    return stem if stem in MIDLINE else f"{stem}_{side}"


def source_column(key: str) -> str:
    """The gait2392 column a curve key ("<stem>_<side>", as `tracked_columns` names them)
    reads: itself, or for a midline coordinate ("pelvis_tilt_r") the stem ("pelvis_tilt")."""
    stem, _, side = key.rpartition("_")
    return stem if stem in MIDLINE and side in SIDES else key


def to_gait2392(ours: dict) -> dict:
    """Our coordinates {name: values} (storage.interop.opensim_coords names, degrees) -> gait2392
    names and signs, for the coordinates in MAPPING (both sides; midline ones once)."""
    out = {}
    for mine, theirs, sign, _ in MAPPING:
        for side in SIDES:
            if column(mine, side) in ours:
                out[column(theirs, side)] = sign * np.asarray(ours[column(mine, side)], float)
    return out


def storage_convention(table) -> str:
    """'gait2392' or 'musclegait' (our export: knee flexion > 0), from the knee's mean sign:
    in walking the knee is flexed most of the cycle."""
    knees = [c for c in ("knee_angle_r", "knee_angle_l") if table.has(c)]
    if not knees:
        raise MusclegaitError(f"{table.name}: no knee_angle_r/_l column: not a gait2392 or "
                              "musclegait coordinate file")
    return "musclegait" if float(np.mean(table.column(knees[0]))) > 0 else "gait2392"


def storage_coordinates(table, convention: str = "auto") -> dict:
    """{gait2392 name: degrees} of a coordinate .mot (storage.interop.mot.Storage)."""
    if convention == "auto":
        convention = storage_convention(table)
    scale = 1.0 if table.in_degrees else 180.0 / math.pi
    cols = {c: table.column(c) * scale for c in table.columns}
    if convention == "musclegait":
        return to_gait2392(cols)
    if convention != "gait2392":
        raise MusclegaitError(f"unknown convention {convention!r} (gait2392, musclegait, auto)")
    names = {column(theirs, s) for _, theirs, _, _ in MAPPING for s in SIDES}
    return {c: v for c, v in cols.items() if c in names}


def _need(coords: dict, what: str) -> None:
    missing = [f"{c}_{s}" for c in REQUIRED for s in SIDES if f"{c}_{s}" not in coords]
    if missing:
        raise MusclegaitError(f"{what}: no column {', '.join(missing)}")


def absent(coords: dict, stem: str) -> list[str]:
    """The gait2392 columns of `stem` (both sides) that `coords` lacks."""
    return sorted({column(stem, s) for s in SIDES} - set(coords))


# ------------------------------------------------------------------ loading

def reference_gait(ik=None, grf=None, convention: str = "auto") -> Gait:
    """A recorded trial: coordinates from `ik` (default the shipped subject01), events from the
    GRF file when given (or with the default ik), else from kinematics."""
    if ik is None:
        ik, grf = REFERENCE_IK, (REFERENCE_GRF if grf is None else grf)
    table = mot.read(ik)
    coords = storage_coordinates(table, convention)
    _need(coords, str(ik))
    kin = kinematic_events(coords)
    if grf is None:
        return Gait(Path(ik).name, table.time, coords, kin, info={"events": kin.source})
    g = mot.read(grf)
    for c in GRF_VERTICAL:
        if not g.has(c):
            raise MusclegaitError(f"{grf}: no column {c!r} (the vertical force: ground_force_vy "
                                  "right foot, 1_ground_force_vy left)")
    fy = np.stack([g.column(c) for c in GRF_VERTICAL], axis=1)
    fev = force_events(g.time, fy, source="ground reaction forces")
    bw = _body_weight(g.time, fy, fev)
    ev = _map_events(fev, g.time, table.time)
    return Gait(Path(ik).name, table.time, coords, ev, g.time, fy / bw, fev, bw,
                info={"events": fev.source, "grf": Path(grf).name})


def _body_weight(t, fy, ev: Events) -> float:
    """Mean total vertical force over whole strides (= body weight in steady walking)."""
    for s in range(2):
        h = ev.heel_strikes[s]
        if len(h) >= 2:
            return float(np.mean(fy[h[0]:h[-1]].sum(axis=1)))
    raise MusclegaitError("the reference forces have no whole stride: no body weight from them")


def _map_events(ev: Events, t_from, t_to) -> Events:
    """Events on one time axis -> the nearest samples of another (-1 kept, out of range dropped)."""
    def near(idx):
        idx = np.asarray(idx, int)
        good = idx >= 0
        tt = np.asarray(t_from)[np.where(good, idx, 0)]
        k = np.clip(np.searchsorted(t_to, tt), 1, len(t_to) - 1)
        k = np.where(np.abs(t_to[k - 1] - tt) <= np.abs(t_to[k] - tt), k - 1, k)
        inside = (tt >= t_to[0]) & (tt <= t_to[-1])
        return np.where(good & inside, k, -1)
    hs = [near(h) for h in ev.heel_strikes]
    to = [near(o) for o in ev.toe_offs] if ev.toe_offs is not None else None
    keep = [h >= 0 for h in hs]
    return Events(tuple(h[k] for h, k in zip(hs, keep)),
                  tuple(o[k] for o, k in zip(to, keep)) if to else None, ev.source)


def run_gait(run, rollout: int, events: str = "contact") -> Gait:
    """A logged rollout (storage.reader.Run) as a Gait. events: 'contact' (foot_force),
    'stance' (the controller's swaps) or 'kinematics' (Zeni, from the coordinates)."""
    from storage.interop.export import run_biped   # import cost: h5py, 0.1 s (see compare_run)
    logged = run.meta["channels"]
    needs = []
    if "q" not in logged and "body_pos" not in logged:
        needs.append("q_qd (or body_poses)")
    if events == "contact" and "foot_force" not in logged:
        if "stance" in logged:
            events = "stance"
        else:
            needs.append("contact (or controller)")
    elif events == "stance" and "stance" not in logged:
        needs.append("controller")
    if events not in ("contact", "stance", "kinematics"):
        raise MusclegaitError(f"unknown events {events!r} (contact, stance, kinematics)")
    if needs:
        raise MusclegaitError(f"{run.path}: comparing a gait needs the channel groups "
                              f"{' and '.join(needs)} recorded (logged: {', '.join(logged) or 'none'}); "
                              "record them, e.g. `musclegait simulate GAIT --groups "
                              "q_qd,contact,controller --out RUN.h5`")
    biped = run_biped(run)
    lay = opensim_coords.layout(biped)
    chans = ["q"] if "q" in logged else ["body_pos", "body_quat"]
    chans += [c for c in ("foot_force", "stance") if c in logged]
    rec = run.rollout(rollout, chans)
    tr = rec.trajectory
    if tr is None or len(tr["time"]) < 2:
        raise MusclegaitError(f"{run.path}: rollout {rec.id} has no logged trajectory")
    if "q" in tr:
        q = tr["q"].astype(float)
    else:
        q = opensim_coords.q_from_poses(lay, run.geometry()["body_names"],
                                        tr["body_pos"].astype(float), tr["body_quat"].astype(float))
    c = opensim_coords.coordinates(lay, q)
    rot = np.array([not k.translation for k in lay.coordinates])
    c[:, rot] = np.degrees(np.unwrap(c[:, rot], axis=0))
    coords = to_gait2392(dict(zip(lay.names, c.T)))
    _need(coords, f"{run.path}: the biped's coordinates")
    t = np.asarray(tr["time"], float)
    fy = tr["foot_force"][:, :, 1].astype(float) if "foot_force" in tr else None
    bw = float(np.sum(run.geometry()["body_mass"])) * GRAVITY
    fev = force_events(t, fy, source="contact forces") if fy is not None else None
    if events == "contact":
        ev = fev
    elif events == "stance":
        ev = stance_events(tr["stance"])
        if fev is not None:                                   # toe-offs from the forces
            ev = Events(ev.heel_strikes, tuple(
                np.array([_next_after(fev.toe_offs[s], a) for a in ev.heel_strikes[s]], int)
                for s in range(2)), ev.source)
    else:
        ev = kinematic_events(coords)
    return Gait(f"{Path(run.path).name} rollout {rec.id}", t, coords, ev,
                t if fy is not None else None, fy / bw if fy is not None else None, fev, bw,
                info={"events": ev.source, "rollout": int(rec.id), "failure": rec.failure or None})


def _next_after(idx, a) -> int:
    return next((int(k) for k in idx if k > a), -1)


# ------------------------------------------------------------------ cycles and measures

def strides(events: Events, side: int, t, settle: float = 0.0) -> list[tuple[int, int, int]]:
    """(heel strike, next heel strike, toe-off or -1) of one side's strides that start at least
    `settle` s after the record's start."""
    h = events.heel_strikes[side]
    to = events.toe_offs[side] if events.toe_offs is not None else np.full(len(h), -1)
    out = []
    for k in range(len(h) - 1):
        if t[h[k]] - t[0] >= settle - 1e-9:
            o = int(to[k]) if to[k] >= 0 and h[k] < to[k] < h[k + 1] else -1
            out.append((int(h[k]), int(h[k + 1]), o))
    return out


def normalise(t, x, spans, points: int = POINTS) -> np.ndarray:
    """(n strides, points) x resampled over each (start, end, ...) from 0 to 100 %."""
    p = np.linspace(0.0, 1.0, points)
    return np.array([np.interp(t[a] + p * (t[b] - t[a]), t, x) for a, b, *_ in spans]).reshape(-1, points)


def curve_measures(x, y) -> dict:
    """Pearson r and RMS difference of two curves (same length, deg); r is nan where a curve is
    constant (range < FLAT: e.g. a coordinate locked in the reference's inverse kinematics, as
    subject01's subtalar angles, 5.04 and 15.1 deg give or take 2e-5)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    dx, dy = x - x.mean(), y - y.mean()
    den = math.sqrt(float(dx @ dx) * float(dy @ dy))
    flat = any(float(np.ptp(v)) < FLAT for v in (x, y))
    return {"r": float(dx @ dy) / den if den > 0 and not flat else float("nan"),
            "rms": float(np.sqrt(np.mean((x - y) ** 2)))}


def _shape(curve) -> dict:
    pct = np.linspace(0.0, 100.0, len(curve))
    return {"rom": float(curve.max() - curve.min()),
            "max": float(curve.max()), "max_percent": float(pct[int(np.argmax(curve))]),
            "min": float(curve.min()), "min_percent": float(pct[int(np.argmin(curve))])}


def _timing(g: Gait, settle: float) -> dict:
    """Stride time, stance % and cadence; from the force samples where the events came from
    forces (the reference's GRF is sampled faster than its coordinates)."""
    out = {}
    by_force = g.force_events is not None and g.events.source == g.force_events.source
    t, ev = (g.force_time, g.force_events) if by_force else (g.time, g.events)
    for s, side in enumerate(SIDES):
        sp = strides(ev, s, t, settle)
        times = [t[b] - t[a] for a, b, _ in sp]
        stance = [100.0 * (t[o] - t[a]) / (t[b] - t[a]) for a, b, o in sp if o >= 0]
        out[side] = {"strides": len(sp),
                     "stride_time": float(np.mean(times)) if times else float("nan"),
                     "stance_percent": float(np.mean(stance)) if stance else float("nan")}
    st = [out[s]["stride_time"] for s in SIDES if out[s]["strides"]]
    out["stride_time"] = float(np.mean(st)) if st else float("nan")
    out["cadence"] = 120.0 / out["stride_time"] if st else float("nan")
    return out


def _force_measures(g: Gait, settle: float) -> dict | None:
    if g.force_bw is None or g.force_events is None:
        return None
    out = {}
    t = g.force_time
    for s, side in enumerate(SIDES):
        rows = []
        for a, o in zip(g.force_events.heel_strikes[s], g.force_events.toe_offs[s]):
            if o < 0 or t[a] - t[0] < settle - 1e-9:
                continue
            c = normalise(t, g.force_bw[:, s], [(a, o)])[0]
            i1, i2 = int(np.argmax(c[:51])), 50 + int(np.argmax(c[50:]))
            rows.append((c[i1], c[i1:i2 + 1].min(), c[i2]))
        out[side] = ({"stances": len(rows), **dict(zip(("peak1", "valley", "peak2"),
                                                      map(float, np.mean(rows, axis=0))))}
                     if rows else {"stances": 0, "peak1": float("nan"), "valley": float("nan"),
                                   "peak2": float("nan")})
    return out


def compare(ours: Gait, ref: Gait, settle: float = SETTLE, coordinates=COMPARED) -> dict:
    """Our gait against the reference (the module's measures). Strides of `ours` start after
    `settle` s, the reference's anywhere. 'coordinates' and 'curves' hold {stem: {side: ...}}
    (a midline stem per side too: its one curve cut at that foot's heel strikes; 'curves' the
    mean/SD curves for plots); 'missing' {stem: why} the coordinates one of the records lacks."""
    result = {"ours": ours.name, "reference": ref.name, "settle": settle,
              "events": {"ours": ours.events.source, "reference": ref.events.source},
              "timing": {"ours": _timing(ours, settle), "reference": _timing(ref, 0.0)},
              "coordinates": {}, "curves": {}, "missing": {}}
    for name in coordinates:                   # what either record lacks: said, not skipped
        why = [f"{who} has no {' or '.join(cols)}" for who, cols in
               (("ours", absent(ours.coords, name)), ("the reference", absent(ref.coords, name)))
               if cols]
        if why:
            result["missing"][name] = "; ".join(why)
    coordinates = [n for n in coordinates if n not in result["missing"]]
    for s, side in enumerate(SIDES):
        so, sr = strides(ours.events, s, ours.time, settle), strides(ref.events, s, ref.time, 0.0)
        if not so:
            raise MusclegaitError(f"{ours.name}: no whole {'left right'.split()[s]} stride after "
                                  f"{settle:g} s (heel strikes at "
                                  f"{', '.join(f'{ours.time[k]:.2f}' for k in ours.events.heel_strikes[s]) or 'none'} s)")
        if not sr:
            raise MusclegaitError(f"{ref.name}: no whole {'left right'.split()[s]} stride in the reference")
        toe = {n: [100.0 * (g.time[o] - g.time[a]) / (g.time[b] - g.time[a]) for a, b, o in sp if o >= 0]
               for n, g, sp in (("ours", ours, so), ("reference", ref, sr))}
        for name in coordinates:
            col = column(name, side)            # midline: one column, cut at this foot's strikes
            co, cr = normalise(ours.time, ours.coords[col], so), normalise(ref.time, ref.coords[col], sr)
            mo, mr = co.mean(0), cr.mean(0)
            m = curve_measures(mo, mr)
            result["coordinates"].setdefault(name, {})[side] = {
                **m, "strides": len(so), "reference_strides": len(sr),
                "ours": _shape(mo), "reference": _shape(mr)}
            result["curves"].setdefault(name, {})[side] = {
                "ours_mean": mo, "ours_sd": co.std(0), "reference_mean": mr, "reference_sd": cr.std(0),
                "ours_toe_off": float(np.mean(toe["ours"])) if toe["ours"] else None,
                "reference_toe_off": float(np.mean(toe["reference"])) if toe["reference"] else None}
    fo, fr = _force_measures(ours, settle), _force_measures(ref, 0.0)
    result["vertical_force"] = None if fo is None or fr is None else {
        "ours": fo, "reference": fr, "body_weight": {"ours": ours.body_weight, "reference": ref.body_weight}}
    return result


def compare_run(path, rollout="best", reference=None, reference_grf=None, settle: float = SETTLE,
                events: str = "contact", convention: str = "auto") -> dict:
    """`musclegait compare`: one rollout of a run file against a recorded trial (default the
    shipped subject01 IK and GRF). Without --reference-grf a given --reference gets its events
    from kinematics."""
    # import cost: h5py and the run-file reader, 0.1 s, which the tracking term
    # (optimize.objectives) in worker processes, reading no run file, would pay
    from storage.browse import resolve_rollout
    from storage.reader import Run
    ref = reference_gait(reference, reference_grf, convention)
    run = Run(str(path))
    rid = resolve_rollout(run, rollout)
    ours = run_gait(run, rid, events)
    out = compare(ours, ref, settle)
    out["run"], out["rollout"] = str(path), rid
    out["muscles"], out["muscle_curves"] = run_muscle_timing(run, rid, ours, settle)
    return out


def summary_lines(result: dict) -> list[str]:
    """The human-readable report of `compare`."""
    t_o, t_r = result["timing"]["ours"], result["timing"]["reference"]
    lines = [f"{result['ours']} vs {result['reference']} (strides after {result['settle']:g} s; "
             f"events: ours {result['events']['ours']}, reference {result['events']['reference']})",
             f"  stride time {t_o['stride_time']:.3f} s vs {t_r['stride_time']:.3f} s, cadence "
             f"{t_o['cadence']:.1f} vs {t_r['cadence']:.1f} steps/min",
             "  strides (ours l/r, reference l/r): "
             f"{t_o['l']['strides']}/{t_o['r']['strides']}, {t_r['l']['strides']}/{t_r['r']['strides']}; "
             f"stance % l {t_o['l']['stance_percent']:.1f} vs {t_r['l']['stance_percent']:.1f}, "
             f"r {t_o['r']['stance_percent']:.1f} vs {t_r['r']['stance_percent']:.1f}",
             f"  {'coordinate':<16} {'side':<4} {'r':>6} {'RMS deg':>8} {'ROM ours':>9} {'ROM ref':>8} "
             f"{'max ours (%)':>14} {'max ref (%)':>13} {'min ours (%)':>14} {'min ref (%)':>13}"]
    constant = []
    for name, per in result["coordinates"].items():
        for side, m in per.items():
            o, r = m["ours"], m["reference"]
            r_text = f"{m['r']:6.2f}" if math.isfinite(m["r"]) else f"{'n/a':>6}"
            for who, x in (("ours", o), ("the reference's", r)):
                said = f"{who} {name}_{side} ({x['max']:.1f} deg)"
                if not math.isfinite(m["r"]) and x["rom"] < FLAT and said not in constant:
                    constant.append(said)
            lines.append(f"  {name:<16} {side:<4} {r_text} {m['rms']:8.1f} {o['rom']:9.1f} "
                         f"{r['rom']:8.1f} {o['max']:7.1f} ({o['max_percent']:3.0f}) "
                         f"{r['max']:6.1f} ({r['max_percent']:3.0f}) "
                         f"{o['min']:7.1f} ({o['min_percent']:3.0f}) {r['min']:6.1f} ({r['min_percent']:3.0f})")
    midline = [n for n in result["coordinates"] if n in MIDLINE]
    if midline:
        lines.append(f"  ({', '.join(midline)}: one curve each, cut at each foot's heel strikes; "
                     "side = that foot)")
    if constant:
        lines.append(f"  (r n/a where a curve is constant: {', '.join(constant)})")
    for name, why in result.get("missing", {}).items():
        lines.append(f"  not compared: {name} ({why})")
    vf = result.get("vertical_force")
    if vf:
        for side in SIDES:
            o, r = vf["ours"][side], vf["reference"][side]
            lines.append(f"  vertical force {side} (BW): peaks {o['peak1']:.2f}/{o['peak2']:.2f}, valley "
                         f"{o['valley']:.2f} vs {r['peak1']:.2f}/{r['peak2']:.2f}, {r['valley']:.2f}")
    shown = set(result["coordinates"]) | set(result.get("missing", {}))
    lines.append("  (gait2392 signs, > 0 is: " + "; ".join(
        f"{theirs} {meaning}" for _, theirs, _, meaning in MAPPING if theirs in shown) + ")")
    return lines


def plot_comparison(result: dict, out) -> Path:
    """Gait-cycle figure: hip/knee/ankle, both sides, our mean ± SD vs the reference's, toe-offs
    dashed (ours) and dotted (reference); with muscle timing (`run_muscle_timing`) a panel per
    muscle group: our muscles' mean curves against the EMG windows and the CMC curve."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(out)
    names = [n for n in PLOTTED if n in result["curves"]]
    timed = result.get("muscle_curves")
    groups = list(result["muscles"]["reference"]) if timed else []
    rows = len(names) + (len(groups) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(10, 2.8 * rows), squeeze=False, sharex=True)
    pct = np.linspace(0.0, 100.0, POINTS)
    for i, name in enumerate(names):
        for j, side in enumerate(SIDES):
            ax, c = axes[i, j], result["curves"][name][side]
            m = result["coordinates"][name][side]
            ax.fill_between(pct, c["ours_mean"] - c["ours_sd"], c["ours_mean"] + c["ours_sd"],
                            color="C0", alpha=0.25, lw=0)
            ax.plot(pct, c["ours_mean"], color="C0", label="ours (mean ± SD)")
            ax.fill_between(pct, c["reference_mean"] - c["reference_sd"],
                            c["reference_mean"] + c["reference_sd"], color="k", alpha=0.12, lw=0)
            ax.plot(pct, c["reference_mean"], color="k", label="reference")
            if c["ours_toe_off"] is not None:
                ax.axvline(c["ours_toe_off"], color="C0", ls="--", lw=1)
            if c["reference_toe_off"] is not None:
                ax.axvline(c["reference_toe_off"], color="k", ls=":", lw=1)
            ax.set_title(f"{name}_{side}: r {m['r']:.2f}, RMS {m['rms']:.1f} deg", fontsize=9)
            ax.set_ylabel("deg")
            if i == len(names) - 1:
                ax.set_xlabel("% gait cycle (heel strike to heel strike; toe-off dashed)")
    for k, group in enumerate(groups):
        ax = axes[len(names) + k // 2, k % 2]
        muscle_timing.draw_group(ax, group, result["muscles"], timed)
        ax.set_ylabel(result["muscles"]["signal"])
        if k >= len(groups) - 2:
            ax.set_xlabel("% gait cycle (EMG window shaded, its peak range darker)")
    if len(groups) % 2:
        axes[-1, 1].axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{result['ours']} vs {result['reference']}", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.3 / fig.get_figheight()))    # room for the title
    with atomic_output(out, (".png", ".svg", ".pdf")) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out


# ------------------------------------------------------------------ tracking a reference
# (what optimize.objectives' `tracking` term computes per rollout, from the rollout's own states)

TRACKED = PLOTTED       # the tracking term's default coordinates: hip flexion, knee, ankle


def known_coordinates() -> tuple[str, ...]:
    """The gait2392 coordinate stems MAPPING knows (what `compare` and tracking name)."""
    return tuple(theirs for _, theirs, _, _ in MAPPING)


def tracked_columns(coordinates) -> list[str]:
    """Curve keys ("knee_angle_r", ...: a gait2392 coordinate over one foot's strides) of
    coordinate names: a stem ("knee_angle") is both sides [l, r], a sided name ("knee_angle_r")
    itself; a midline stem ("pelvis_tilt", one column) the same: "pelvis_tilt_r" is its curve
    over the right foot's strides (`source_column`); MusclegaitError naming the known ones."""
    stems = known_coordinates()
    out = []
    for name in coordinates:
        if not isinstance(name, str):
            raise MusclegaitError(f"coordinate {name!r} is not a name (known: {', '.join(stems)}, "
                                  "each also with _l or _r)")
        stem, _, side = name.rpartition("_")
        if name in stems:
            cols = [f"{name}_{s}" for s in SIDES]
        elif stem in stems and side in SIDES:
            cols = [name]
        else:
            raise MusclegaitError(f"unknown coordinate {name!r} (known: {', '.join(stems)}, "
                                  "each also with _l or _r)")
        out += [c for c in cols if c not in out]
    if not out:
        raise MusclegaitError(f"no coordinates to track (known: {', '.join(stems)})")
    return out


def ours_of(key: str) -> tuple[str, float]:
    """(our coordinate name, sign) of a curve key or gait2392 column: value_2392 = sign * ours."""
    stem, _, side = key.rpartition("_")
    if key in MIDLINE:
        stem, side = key, SIDES[0]
    mine, sign = next((m, sg) for m, theirs, sg, _ in MAPPING if theirs == stem)
    return column(mine, side), sign


def mean_curves(time, coords: dict, events: Events, columns, settle: float = 0.0) -> dict | None:
    """{key: mean (POINTS,) curve} over the strides (`strides`) of each curve key's side
    starting `settle` s after the record's start, resampled by `normalise` (what `compare`
    compares); `coords` holds the keys themselves or their gait2392 columns (`source_column`).
    None if a side some key needs has no whole stride."""
    t = np.asarray(time, float)
    spans, out = {}, {}
    for col in columns:
        s = SIDES.index(col.rpartition("_")[2])
        if s not in spans:
            spans[s] = strides(events, s, t, settle)
            if not spans[s]:
                return None
        x = coords[col] if col in coords else coords[source_column(col)]
        out[col] = normalise(t, np.asarray(x, float), spans[s]).mean(0)
    return out


def reference_curves(ik=None, grf=None, columns=None, convention: str = "auto") -> dict:
    """{column: mean curve} of a recorded trial (`reference_gait`: default the shipped subject01
    IK with its GRF events) over all its strides; MusclegaitError (one line) if it cannot be read,
    lacks a column or has no whole stride of a side."""
    ref = reference_gait(ik, grf, convention)
    columns = tracked_columns(TRACKED) if columns is None else list(columns)
    missing = [c for c in columns if source_column(c) not in ref.coords]
    if missing:
        raise MusclegaitError(f"{ref.name}: no column "
                              f"{', '.join(dict.fromkeys(source_column(c) for c in missing))}")
    curves = mean_curves(ref.time, ref.coords, ref.events, columns, 0.0)
    if curves is None:
        raise MusclegaitError(f"{ref.name}: no whole stride of each side in the reference "
                              f"(events from {ref.events.source})")
    return curves


def tracking_rms(ours: dict, reference: dict) -> float:
    """Mean over the columns of the RMS difference (deg) between two sets of mean curves."""
    return float(np.mean([curve_measures(ours[c], reference[c])["rms"] for c in reference]))


def trajectory_gait(biped, trajectory: dict, name: str = "rollout") -> Gait:
    """An in-memory rollout trajectory (simkit's {time, q, foot_force}, e.g. Record groups q_qd
    and contact) as a Gait with contact events: what `run_gait` makes of the logged rollout."""
    lay = opensim_coords.layout(biped)
    t = np.asarray(trajectory["time"], float)
    c = opensim_coords.coordinates(lay, np.asarray(trajectory["q"], float))
    rot = np.array([not k.translation for k in lay.coordinates])
    c[:, rot] = np.degrees(np.unwrap(c[:, rot], axis=0))
    coords = to_gait2392(dict(zip(lay.names, c.T)))
    fy = np.asarray(trajectory["foot_force"], float)[:, :, 1]
    bw = float(biped.total_mass) * GRAVITY
    ev = force_events(t, fy, source="contact forces")
    return Gait(name, t, coords, ev, t, fy / bw, ev, bw, info={"events": ev.source})


# ------------------------------------------------------------------ muscle timing
# (storage.muscle_timing measures; cut here into strides as the coordinates are)

# what `compare` times, the first one logged: activation (the force's drive, what predictive
# simulations set against EMG, e.g. Song & Geyer 2015), else excitation
MUSCLE_SIGNALS = ("activation", "excitation")


def muscle_curves(time, signals: dict, events: Events, table, settle: float = 0.0) -> dict | None:
    """{muscle: mean curve over its own side's strides} of the muscles in `signals` ({name:
    (T,)}) that map onto a group of `table` (muscle_timing.mapped); None if a side they need has
    no whole stride after `settle`."""
    keys = {f"{name}_{side}": name for name, (side, _) in muscle_timing.mapped(signals, table).items()}
    got = mean_curves(time, {k: signals[n] for k, n in keys.items()}, events, list(keys), settle)
    return None if got is None else {keys[k]: c for k, c in got.items()}


@functools.cache
def cmc_curves() -> dict:
    """{group: CMC curve (POINTS,)} of the shipped CMC excitations over subject01's one right
    stride (its GRF heel strikes, 0.618 to 1.853 s; resampled as `normalise` does)."""
    ref = reference_gait()
    (a, b, _), = strides(ref.force_events, SIDES.index(muscle_timing.CMC_SIDE), ref.force_time)
    t0, t1 = ref.force_time[a], ref.force_time[b]
    t, signals = muscle_timing.cmc_signals(muscle_timing.load_table())
    if not t[0] <= t0 < t1 <= t[-1]:
        raise MusclegaitError(f"{muscle_timing.CMC}: covers {t[0]:g}-{t[-1]:g} s, not the right "
                              f"stride {t0:.3f}-{t1:.3f} s")
    at = t0 + np.linspace(0.0, 1.0, POINTS) * (t1 - t0)
    return {g: np.interp(at, t, x) for g, x in signals.items()}


def run_muscle_timing(run, rollout: int, gait: Gait, settle: float) -> tuple[dict | None, dict | None]:
    """(compare's "muscles" entry, the curves for its figure) of a logged rollout: None, None for
    a run without muscles; a "why" where no muscle signal was logged."""
    names = [str(n) for n in run.geometry().get("muscle_names", ())]
    if not names:
        return None, None
    logged = run.meta["channels"]
    signal = next((c for c in MUSCLE_SIGNALS if c in logged), None)
    if signal is None:
        return {"signal": None, "why": "record the activations or excitations group, e.g. "
                                       "`--groups q_qd,contact,activations`"}, None
    tr = run.rollout(rollout, [signal]).trajectory
    if len(tr["time"]) != len(gait.time) or not np.allclose(tr["time"], gait.time):
        raise MusclegaitError(f"{run.path}: rollout {rollout}'s {signal} is not on its coordinates' "
                              "time axis")
    table = muscle_timing.load_table()
    curves = muscle_curves(gait.time, dict(zip(names, np.asarray(tr[signal], float).T)), gait.events,
                           table, settle) or {}
    cmc = cmc_curves()
    result = {"signal": signal, **muscle_timing.timing(curves, table, cmc),
              "unmapped": [n for n in names if n not in curves]}
    return result, {"ours": curves, "cmc": cmc}
