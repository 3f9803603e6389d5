"""Objective terms of a rollout, accumulated per control step, and the fitness.

Accumulator protocol (what `simkit.rollout(..., accumulators=[acc])` calls):

    acc = Accumulator(objective, model, B)    one per rollout batch of B rows
    acc.update(model, obs) -> None            at every observation, with the Observation the
                                              monitors see: the n rows still running, obs.rows
                                              (n,) their batch indices, arrays leading with n
    acc.windowed = True                       optional: update takes a window's entries at once
                                              (each row's instants up to its failure, instant by
                                              instant; obs.t and obs.rows per entry, rows repeat)
    acc.result() -> dict[str, (B,) float64]   once at the end: each term's value per row

The simulator stores row b's `{name: float(values[b])}` as `RolloutResult.terms`.

A term averages a per-observation quantity over the row's observations until it stops
(`value`), then may transform the mean (`finish`); a term with a second quantity (`extra`, e.g.
the forward speed of a cost of transport) gets both means in `finish(mean, extra_mean)`. Fitness = sum of weight x term (lower is better); a failed rollout instead gets
`penalty - survived time` (or, with `[failures] survival = "distance"`, `penalty - metres walked`
along the desired heading, as SCONE's gait measure ranks falls), so longer survival ranks better
and every fitness is finite.

A term that needs the row's whole record rather than a running mean (`tracking`) gathers what
it needs in `value` (indexing by obs.rows; it returns zeros) and computes its (B,) values in
`finish` (B = len(mean)).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from gaits.errors import MusclegaitError
from simkit import metabolics
from simkit.spatial import wrap_angle
from storage import muscle_timing
from storage.analysis import (MUSCLE_SIGNALS, cmc_curves, force_events, mean_curves, muscle_curves,
                              ours_of, reference_curves, tracked_columns, tracking_rms)
from storage.gait_metrics import gait_metrics
from storage.geometry import from_biped
from storage.interop import opensim_coords


class Term:
    """One objective term: `value(model, obs) -> (n,)` per observation, averaged per row, then
    `finish(mean (B,)) -> (B,)`. `settings` are its experiment keys with their defaults.
    `windowed = True`: `value` takes a window's entries at once (see the Accumulator protocol),
    so it computes per entry and keeps no state across calls but what `_Frames` gathers; a
    term without it gets one instant a call (and makes the rollout observe so)."""
    name = ""
    settings: dict = {}
    windowed = False

    @classmethod
    def check(cls, settings: dict) -> tuple[str, str] | None:
        """(setting, problem) if the experiment's settings cannot work, else None (at load)."""
        return None

    def __init__(self, model):
        pass

    def finish(self, mean):
        return mean


class FeedbackTorque(Term):
    """The report's objective: sum over joints of |tau~_j| (PD feedback torques), N m."""
    name = "feedback_torque"
    windowed = True

    def value(self, model, obs):
        return np.linalg.norm(obs.torque, axis=-1).sum(-1)          # (n, nj, 3) -> (n,)


class Effort(Term):
    """Sum over joints of |tau_j|^2, (N m)^2."""
    name = "effort"
    windowed = True

    def value(self, model, obs):
        return np.square(obs.torque).sum((-2, -1))


class PoseTracking(Term):
    """Sum over joints of the angle between the actual and target joint orientations
    (obs.joint_quat, obs.targets (n, nj, 4), relative to the parent), rad."""
    name = "pose_tracking"
    windowed = True

    def value(self, model, obs):
        cos_half = np.abs((obs.joint_quat * obs.targets).sum(-1))
        return (2.0 * np.arccos(np.clip(cos_half, 0.0, 1.0))).sum(-1)


class TargetSpeed(Term):
    """(mean COM speed along the desired heading - `speed`)^2, (m/s)^2; `speed` may be one
    per row (B,) (a scenario's target speed)."""
    name = "target_speed"
    windowed = True
    settings = {"speed": 1.0}

    def __init__(self, model, speed: float):
        self.speed = speed

    def value(self, model, obs):
        h = obs.desired_heading                                      # 0 faces +z
        return obs.com_vel[:, 0] * np.sin(h) + obs.com_vel[:, 2] * np.cos(h)

    def finish(self, mean):
        return np.square(mean - self.speed)


class HeadingError(Term):
    """Mean squared deviation of the pelvis heading from the desired heading, rad^2."""
    name = "heading"
    windowed = True

    def value(self, model, obs):
        return np.square(wrap_angle(obs.heading - obs.desired_heading))


def _forward_speed(obs):
    h = obs.desired_heading                                          # 0 faces +z
    return obs.com_vel[:, 0] * np.sin(h) + obs.com_vel[:, 2] * np.cos(h)


class JointLimits(Term):
    """SCONE's DofLimits for walking: the mean over time of the squared excess (deg^2) of each
    knee beyond straight by more than `knee_hyperextension_deg` and of each ankle beyond
    +-`ankle_deg`, summed over both legs (gait2392's coordinates and signs: knee_angle > 0 is
    hyper-extension, ankle_angle > 0 dorsiflexion; storage.interop.opensim_coords, mapped by
    storage.analysis.MAPPING)."""
    name = "joint_limits"
    windowed = True
    settings = {"knee_hyperextension_deg": 0.0, "ankle_deg": 30.0}

    @classmethod
    def check(cls, settings):
        for key in cls.settings:
            if not (settings[key] >= 0 and math.isfinite(settings[key])):
                return key, f"must be >= 0 (got {settings[key]!r})"
        return None

    def __init__(self, model, knee_hyperextension_deg: float, ankle_deg: float):
        self.layout = opensim_coords.layout(model.biped)
        cols = [ours_of(f"{c}_{side}") for c in ("knee_angle", "ankle_angle") for side in "lr"]
        self.index = np.array([self.layout.names.index(n) for n, _ in cols])
        self.sign = np.array([sg for _, sg in cols])
        self.knee, self.ankle = math.radians(knee_hyperextension_deg), math.radians(ankle_deg)

    def value(self, model, obs):
        angle = opensim_coords.coordinates(self.layout, obs.q)[:, self.index] * self.sign   # rad
        knee = np.degrees(np.maximum(angle[:, :2] - self.knee, 0.0))
        ankle = np.degrees(np.maximum(np.abs(angle[:, 2:]) - self.ankle, 0.0))
        return np.square(knee).sum(1) + np.square(ankle).sum(1)


class ContactForce(Term):
    """SCONE's contact-force limit: the mean over time of the squared excess of each foot's
    vertical ground force over `limit` body weights (BW^2), summed over both feet: hard heel
    strikes (walking people: ~1.2 BW) cost, normal loading does not."""
    name = "contact_force"
    windowed = True
    settings = {"limit": 1.5}

    @classmethod
    def check(cls, settings):
        if not (settings["limit"] > 0 and math.isfinite(settings["limit"])):
            return "limit", f"must be > 0 (got {settings['limit']!r})"
        return None

    def __init__(self, model, limit: float):
        self.limit = float(limit)
        self.weight = float(model.body_mass.sum()) * model.gravity

    def value(self, model, obs):
        over = np.maximum(np.asarray(obs.foot_force)[:, :, 1] / self.weight - self.limit, 0.0)
        return np.square(over).sum(1)


class _MuscleTerm(Term):
    windowed = True

    def __init__(self, model):
        if model.muscles is None:
            raise MusclegaitError(f"objective {self.name}: needs muscle actuation (this model has none)")


class ActivationEffort(_MuscleTerm):
    """Mean over time of sum_m a_m^p / n_muscles (p = 2 or 3; Ackermann & van den Bogert 2010),
    or its muscle-volume-weighted mean (volume ~ Fmax l_opt, SCONE's muscle volume weighting)."""
    name = "activation"
    settings = {"p": 2, "volume_weighted": False}

    def __init__(self, model, p: float, volume_weighted: bool):
        super().__init__(model)
        mm = model.muscles
        self.p = p
        self.volume = metabolics.muscle_mass(mm.fmax, mm.l_opt) if volume_weighted else None

    def value(self, model, obs):
        return metabolics.activation_effort(obs.muscle.activation, self.p, self.volume)


class MetabolicPower(_MuscleTerm):
    """Mean whole-body metabolic power (W) of the muscles by `energy_model` (simkit.metabolics:
    umberger2003, umberger2010, uchida2016, wang2012), plus that model's basal rate if `basal`."""
    name = "metabolic_power"
    settings = {"energy_model": "umberger2010", "basal": True}

    def __init__(self, model, energy_model: str, basal: bool):
        super().__init__(model)
        self.energy = metabolics.energy_model(energy_model)
        self.mass = model.total_mass
        self.body_mass = self.mass if basal else None

    def value(self, model, obs):
        return metabolics.muscle_power(model.muscles, obs.muscle, self.energy, self.body_mass).whole_body


class CostOfTransport(MetabolicPower):
    """Metabolic cost of transport, J/(kg m): mean metabolic power / (body mass x mean forward
    COM speed along the desired heading; speeds under 0.05 m/s count as 0.05)."""
    name = "metabolic"

    def extra(self, model, obs):
        return _forward_speed(obs)

    def finish(self, mean, extra_mean):
        return mean / (self.mass * np.maximum(extra_mean, 0.05))


TRACKING_MISS = 90.0     # deg: the tracking value of a rollout with no whole stride after settle


@functools.lru_cache(maxsize=16)
def _reference_curves(reference: str, reference_grf: str, columns: tuple) -> dict:
    return reference_curves(reference or None, reference_grf or None, columns)


class _Frames:
    """What a whole-record term gathers: every 1 / rate_hz s of simulated time, the arrays of
    the rows observed at that instant, kept per row for `rows(B)`."""

    def __init__(self, rate_hz: float):
        self.rate_hz, self.next_t, self.chunks = rate_hz, -math.inf, []

    def add(self, model, obs, arrays) -> None:
        """Keep arrays(obs) -> {name: (entries, ...)} at the observation's instants that are due.
        (A stand-in observation without the simulator's full state gathers nothing.)"""
        if getattr(obs, "foot_force", None) is None or np.shape(obs.q)[-1] != model.nq:
            return
        t = np.reshape(obs.t, -1)
        if len(t) == 1 and len(obs.rows) > 1:               # one instant: t a float
            t = np.full(len(obs.rows), t[0])
        new = np.r_[True, t[1:] != t[:-1]]                   # an instant's first entry
        due = []
        for j, i in enumerate(np.flatnonzero(new)):
            if t[i] >= self.next_t - 1e-6:
                self.next_t = float(t[i]) + 1.0 / self.rate_hz
                due.append(j)
        if not due:
            return
        keep = np.flatnonzero(np.isin(np.cumsum(new) - 1, due))
        got = arrays(obs)
        self.chunks.append((np.array(obs.rows)[keep], t[keep],
                            {k: np.asarray(v)[keep] for k, v in got.items()}))   # (a copy)

    def rows(self, batch: int) -> list:
        """Per row b: None (fewer than two frames) or {"t": (T,), name: (T, ...)}."""
        if not self.chunks:
            return [None] * batch
        rows = np.concatenate([c[0] for c in self.chunks])
        t = np.concatenate([c[1] for c in self.chunks])
        arrays = {n: np.concatenate([c[2][n] for c in self.chunks]) for n in self.chunks[0][2]}
        order = np.argsort(rows, kind="stable")          # by row, in time order within a row
        ends = np.searchsorted(rows[order], np.arange(batch + 1))
        out = []
        for b in range(batch):
            mine = order[ends[b]:ends[b + 1]]
            if len(mine) < 2:
                out.append(None)
                continue
            rec = {"t": t[mine]}
            rec.update({n: a[mine] for n, a in arrays.items()})
            out.append(rec)
        return out


class Tracking(Term):
    """RMS difference (deg) over the gait cycle between the rollout's mean stride curves and a
    recorded trial's, averaged over the tracked columns (gait2392 names and signs, as
    `musclegait compare`: a stem such as "knee_angle" is both sides, "knee_angle_r" one side).

    The rollout's own states, sampled at 100 Hz (every other 5 ms observation): our OpenSim
    coordinates (storage.interop.opensim_coords, unwrapped, degrees, mapped by storage.analysis.MAPPING)
    and the vertical foot forces; heel strikes by compare's rule (storage.analysis.force_events);
    the strides starting `settle` s or later after the start, each resampled to 0..100 % and
    averaged (storage.analysis.mean_curves); the same per column of the reference, over all its
    strides (default: the shipped subject01 IK with its GRF events; a `reference` without a
    `reference_grf` gets its events from kinematics). A row without a whole stride of a side it
    needs after `settle` (e.g. it fell or ran too short) gets TRACKING_MISS (90 deg), a large
    finite value, so it stays a scored rollout rather than a "diverged" one."""
    name = "tracking"
    windowed = True
    settings = {"reference": "", "reference_grf": "", "coordinates": list(("hip_flexion", "knee_angle",
                                                                          "ankle_angle")),
                "settle": 2.0}
    rate_hz = 100.0

    @classmethod
    def check(cls, settings):
        try:
            columns = tracked_columns(settings["coordinates"])
        except MusclegaitError as exc:
            return "coordinates", str(exc)
        if not (settings["settle"] >= 0 and math.isfinite(settings["settle"])):
            return "settle", f"must be >= 0 (got {settings['settle']!r})"
        if settings["reference_grf"] and not settings["reference"]:
            return "reference_grf", "give the reference (IK .mot) it belongs to"
        try:
            _reference_curves(settings["reference"], settings["reference_grf"], tuple(columns))
        except MusclegaitError as exc:
            return "reference", str(exc)
        return None

    def __init__(self, model, reference: str, reference_grf: str, coordinates, settle: float):
        self.columns = tracked_columns(coordinates)
        self.reference = _reference_curves(reference, reference_grf, tuple(self.columns))
        self.settle = float(settle)
        self.layout = opensim_coords.layout(model.biped)
        ours = [ours_of(c) for c in self.columns]
        self.index = np.array([self.layout.names.index(n) for n, _ in ours])
        self.sign = np.array([sg for _, sg in ours])
        self.frames = _Frames(self.rate_hz)

    def value(self, model, obs):
        """Gathers the observation (every 1 / rate_hz s); the term's value comes from `finish`."""
        self.frames.add(model, obs, lambda o: {
            "q": opensim_coords.coordinates(self.layout, o.q)[:, self.index],
            "fy": np.array(o.foot_force[:, :, 1], float)})
        return np.zeros(len(obs.rows))

    def finish(self, mean):
        return self.values(len(mean))

    def values(self, batch: int) -> np.ndarray:
        """(batch,) RMS differences (deg) of the gathered rows; TRACKING_MISS without strides."""
        out = np.full(batch, TRACKING_MISS)
        for b, rec in enumerate(self.frames.rows(batch)):
            if rec is None:
                continue
            t, c, fy = rec["t"], rec["q"], rec["fy"]
            with np.errstate(invalid="ignore"):
                deg = self.sign * np.degrees(np.unwrap(c, axis=0))
            if not (np.isfinite(deg).all() and np.isfinite(fy).all()):
                continue
            curves = mean_curves(t, dict(zip(self.columns, deg.T)), force_events(t, fy),
                                 self.columns, self.settle)
            if curves is not None:
                out[b] = tracking_rms(curves, self.reference)
        return out


class MuscleTiming(_MuscleTerm):
    """When the muscles fire, as `musclegait compare` times them (storage.muscle_timing): over
    the rollout's strides starting `settle` s or later (heel strikes from the foot forces, as
    compare's), each mapped muscle's mean `signal` curve (activation or excitation, sampled at
    100 Hz); the term is `window` x the sum over the muscles of the peak's distance outside its
    EMG window (% of the cycle) + `cmc` x the sum of 1 - r against the group's CMC curve. A row
    without a whole stride of each side after `settle` gets the worst value the measure can
    take (muscle_timing.worst_penalty: every peak half a cycle out, every r = -1)."""
    name = "muscle_timing"
    settings = {"window": 1.0, "cmc": 0.0, "signal": "activation", "settle": 2.0}
    rate_hz = 100.0

    @classmethod
    def check(cls, settings):
        for key in ("window", "cmc"):
            if not (settings[key] >= 0 and math.isfinite(settings[key])):
                return key, f"must be a number >= 0 (got {settings[key]!r})"
        if not (settings["window"] or settings["cmc"]):
            return "window", "window and cmc are both 0: the term would measure nothing"
        if settings["signal"] not in MUSCLE_SIGNALS:
            return "signal", f"{settings['signal']!r} is none of {', '.join(MUSCLE_SIGNALS)}"
        if not (settings["settle"] >= 0 and math.isfinite(settings["settle"])):
            return "settle", f"must be >= 0 (got {settings['settle']!r})"
        return None

    def __init__(self, model, window: float, cmc: float, signal: str, settle: float):
        super().__init__(model)
        self.table = muscle_timing.load_table()
        names = model.muscles.names
        timed = muscle_timing.mapped(names, self.table)
        if not timed:
            raise MusclegaitError(f"objective {self.name}: none of the muscles ({', '.join(names)}) "
                                  "maps onto a muscle group (storage.muscle_timing.GROUP_OF)")
        self.names, self.index = list(timed), np.array([names.index(n) for n in timed])
        self.window, self.cmc, self.signal, self.settle = float(window), float(cmc), signal, float(settle)
        self.cmc_curves = cmc_curves()
        groups = [self.table[g] for _, g in timed.values()]
        self.worst = muscle_timing.worst_penalty(sum(g.on is not None for g in groups),
                                                 sum(g.name in self.cmc_curves for g in groups),
                                                 self.window, self.cmc)
        self.frames = _Frames(self.rate_hz)

    def value(self, model, obs):
        """Gathers the observation (every 1 / rate_hz s); the term's value comes from `finish`."""
        self.frames.add(model, obs, lambda o: {"u": getattr(o.muscle, self.signal)[:, self.index],
                                              "fy": np.array(o.foot_force[:, :, 1], float)})
        return np.zeros(len(obs.rows))

    def finish(self, mean):
        out = np.full(len(mean), self.worst)
        for b, rec in enumerate(self.frames.rows(len(mean))):
            if rec is None or not (np.isfinite(rec["u"]).all() and np.isfinite(rec["fy"]).all()):
                continue
            t = rec["t"]
            curves = muscle_curves(t, dict(zip(self.names, rec["u"].T)), force_events(t, rec["fy"]),
                                   self.table, self.settle)
            if curves is not None:
                out[b] = muscle_timing.penalty(muscle_timing.timing(curves, self.table, self.cmc_curves),
                                               self.window, self.cmc)
        return out


MEASURE_MISS = 10.0    # cm: the value of a gait-measure term when the rollout has no measurable step


class _GaitMeasure(Term):
    """A term from `storage.gait_metrics` of the rollout's own record (body poses, stance and
    foot forces gathered at 100 Hz; the measures' first step skipped, as there): `score` of the
    measure (lengths in cm) against the term's `limit` setting (the same unit); MEASURE_MISS
    when the rollout has no measurable step (it fell or ran too short)."""
    rate_hz = 100.0
    windowed = True
    measure = ""           # the gait_metrics key
    limit = ""             # the setting it is scored against
    unit = 100.0           # cm per m

    def __init__(self, model, **settings):
        self.geometry = from_biped(model.biped, body_names=model.body_names)
        self.feet = model.biped.feet
        self.frames = _Frames(self.rate_hz)
        self.bound = self.unit * settings[self.limit]

    def value(self, model, obs):
        self.frames.add(model, obs, lambda o: {"body_pos": o.body_pos, "body_quat": o.body_quat,
                                              "stance": o.stance, "foot_force": o.foot_force,
                                              "com": o.com})
        return np.zeros(len(obs.rows))

    def finish(self, mean):
        out = np.full(len(mean), MEASURE_MISS)
        for b, rec in enumerate(self.frames.rows(len(mean))):
            if rec is not None and np.isfinite(rec["body_pos"]).all():
                rec["time"] = rec.pop("t")
                got = gait_metrics(rec, self.geometry, feet=self.feet)[self.measure]
                if math.isfinite(got):
                    out[b] = self.score(self.unit * got)
        return out


class ToeClearance(_GaitMeasure):
    """Shortfall (cm) of the mean mid-swing toe clearance below `clearance` (m; 0 when it is
    reached): max(0, 100 (clearance - measured)). `simulate --metrics`' toe_clearance."""
    name = measure = "toe_clearance"
    settings = {"clearance": 0.01}
    limit = "clearance"

    def score(self, cm):
        return max(0.0, self.bound - cm)


class Slip(_GaitMeasure):
    """Mean stance-foot slip (cm) above `allowed` (m; 0 within it): max(0, 100 (measured -
    allowed)). `simulate --metrics`' slip."""
    name = measure = "slip"
    settings = {"allowed": 0.0}
    limit = "allowed"

    def score(self, cm):
        return max(0.0, cm - self.bound)


class Cadence(_GaitMeasure):
    """|cadence - `cadence`| (steps/min): walking steps (stance swaps) per minute of the
    rollout against a target, e.g. a recorded trial's (subject01: 120 / 1.224 s = 98)."""
    name = measure = limit = "cadence"
    settings = {"cadence": 98.0}
    unit = 1.0

    def score(self, value):
        return abs(value - self.bound)


OBJECTIVES = {cls.name: cls for cls in (FeedbackTorque, Effort, PoseTracking, TargetSpeed,
                                        HeadingError, JointLimits, ContactForce, ActivationEffort,
                                        MetabolicPower, CostOfTransport, Tracking, MuscleTiming,
                                        ToeClearance, Slip, Cadence)}
MUSCLE_OBJECTIVES = tuple(n for n, c in OBJECTIVES.items() if issubclass(c, _MuscleTerm))


class Accumulator:
    """Per-row running means of the experiment's objective terms over a batch of B rollouts.

    objective: {name: settings incl. "weight"} (the experiment's `objective`); settings:
    {name: {setting: (batch,) array}} per-row values replacing some (a scenario's target speed).
    """

    def __init__(self, objective: dict, model, batch: int, settings: dict | None = None):
        settings = settings or {}
        self.terms = {name: OBJECTIVES[name](model, **{**{k: v for k, v in s.items() if k != "weight"},
                                                       **settings.get(name, {})})
                      for name, s in objective.items()}
        self.sums = {name: np.zeros(batch) for name in self.terms}
        self.extras = {name: np.zeros(batch) for name, t in self.terms.items() if hasattr(t, "extra")}
        self.count = np.zeros(batch)

    @property
    def windowed(self) -> bool:
        """Every term takes windows (else the rollout hands this one instant at a time)."""
        return all(t.windowed for t in self.terms.values())

    def update(self, model, obs) -> None:
        # a row's entries add in time order (np.add.at), as one instant a call would
        np.add.at(self.count, obs.rows, 1)
        for name, term in self.terms.items():
            with np.errstate(invalid="ignore", over="ignore"):
                np.add.at(self.sums[name], obs.rows, term.value(model, obs))
                if name in self.extras:
                    np.add.at(self.extras[name], obs.rows, term.extra(model, obs))

    def result(self) -> dict[str, np.ndarray]:
        with np.errstate(invalid="ignore", divide="ignore"):
            return {name: (term.finish(self.sums[name] / self.count, self.extras[name] / self.count)
                           if name in self.extras else term.finish(self.sums[name] / self.count))
                    for name, term in self.terms.items()}


def fitness(terms: dict, objective: dict, failure: str, survived: float, penalty: float) -> float:
    """The scalar to minimize: sum of weight x term, or `penalty - survived` if it failed (the
    survived time, s, or distance, m)."""
    if failure:
        return penalty - (survived if np.isfinite(survived) else 0.0)
    return float(sum(s["weight"] * terms[name] for name, s in objective.items()))
