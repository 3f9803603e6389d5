"""Muscle energetics: per-muscle metabolic power (W) of Hill muscles, and activation effort.

Shapes: B bipeds, nm muscles; states are (B, nm), per-muscle constants (nm,). The fibre velocity
v_ce is in m/s with OpenSim's sign: negative = shortening (concentric), positive = lengthening.
`muscle_power` reads the muscle stage's fibre: with an elastic tendon its own l_CE, v_CE and
active force (simkit.muscle.elastic), with the report's tendons the MTU's or none.

Models (`MODELS`, chosen by name with `energy_model`):
- `umberger2003`: Umberger, Gerritsen & Martin 2003 (Comput Methods Biomech Biomed Engin
  6:99-111): activation-maintenance heat, shortening/lengthening heat, mechanical work of the
  contractile element, aerobic scaling S = 1.5, heat rate floored at 1 W/kg. Negative work
  (lengthening) is counted, so it lowers the total, which may go below zero; alpha_L = 4 alpha_S,ST.
- `umberger2010`: Umberger 2010 (J R Soc Interface 7:1329-40) as OpenSim's
  `Umberger2010MuscleMetabolicsProbe` computes it with `include_negative_mechanical_work`,
  `use_Bhargava_recruitment_model` and `forbid_negative_total_power` off (the probe's own words:
  "the model as published in Umberger (2010)"): negative work is not counted (W_dot = 0 while
  lengthening) and alpha_L = 0.3 alpha_S,ST.
- `uchida2016`: the probe's defaults (Uchida et al. 2016, PLOS ONE 11:e0150378): `umberger2003`
  plus Bhargava et al. 2004's orderly recruitment (the recruited slow-twitch fraction grows from
  the muscle's own as excitation falls) and the heat raised where needed so that each muscle's
  total is never negative.
- `wang2012`: Wang, Hamner, Delp & Koltun 2012 (ACM TOG 31(4):25), the model their optimization
  minimized, written after Bhargava et al. 2004 (J Biomech 37:81-88), as SCONE implements it
  (`EffortMeasure::GetWang2012`): activation heat 40/133 W/kg (slow/fast) of sin/1-cos of the
  excitation, maintenance heat 74/111 W/kg of the activation times a piecewise-linear fibre-length
  factor, shortening heat 0.25 F |v| while shortening, positive work only, no S, no heat floor,
  basal 1.51 W/kg. The constants and the use of activation (not excitation) in the maintenance
  heat are read from SCONE's code, not checked against the paper's equations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError

SPECIFIC_TENSION = 0.25e6   # Pa: OpenSim's metabolics probes and SCONE's default (mammalian muscle)
DENSITY = 1059.7            # kg/m^3: Ward & Lieber 2005, J Biomech 38:2317-20
FAST_TWITCH = 0.5           # fraction where a muscle gives none: OpenSim's and SCONE's default
V_MAX = 10.0                # l_opt/s: max shortening velocity of the Hill model (Thelen 2003)


def muscle_mass(fmax, l_opt, specific_tension=SPECIFIC_TENSION, density=DENSITY) -> np.ndarray:
    """(nm,) kg: m = Fmax / sigma * rho * l_opt (PCSA x optimal fibre length x density)."""
    return np.asarray(fmax, float) / specific_tension * density * np.asarray(l_opt, float)


@dataclass(frozen=True)
class MuscleConstants:
    """Per-muscle constants, each (nm,): mass kg, fast-twitch fraction, l_opt m, v_max l_opt/s."""
    mass: np.ndarray
    fast_twitch: np.ndarray
    l_opt: np.ndarray
    v_max: np.ndarray


def muscle_constants(fmax, l_opt, fast_twitch=None, *, names=None, v_max=V_MAX, mass=None,
                     specific_tension=SPECIFIC_TENSION, density=DENSITY) -> MuscleConstants:
    """From a muscle set's figures, (nm,) each: fast_twitch entries None (or no list) take
    FAST_TWITCH; mass None is computed by `muscle_mass`. names (nm,) only label errors."""
    fmax, l_opt = np.asarray(fmax, float), np.asarray(l_opt, float)
    nm = fmax.shape[0]
    names = list(names) if names is not None else [f"#{i}" for i in range(nm)]
    ft = [FAST_TWITCH] * nm if fast_twitch is None else fast_twitch
    ft = np.array([FAST_TWITCH if f is None else f for f in ft], float)
    for value, label in ((fmax, "fmax"), (l_opt, "l_opt")):
        if not np.all(value > 0):
            raise MusclegaitError(f"muscle {names[int(np.argmin(value > 0))]}: {label} must be > 0")
    bad = ~((ft >= 0) & (ft <= 1))
    if bad.any():
        i = int(np.argmax(bad))
        raise MusclegaitError(f"muscle {names[i]}: fast_twitch {ft[i]} is outside [0, 1]")
    m = muscle_mass(fmax, l_opt, specific_tension, density) if mass is None else np.asarray(mass, float)
    return MuscleConstants(m, ft, l_opt, np.broadcast_to(np.asarray(v_max, float), (nm,)))


@dataclass(frozen=True)
class MetabolicRates:
    """Metabolic power, W. Per muscle (B, nm): activation_maintenance (Umberger H_AM; Wang A+M),
    shortening and lengthening heat (Umberger H_SL split by the sign of v_ce; Wang S, zero while
    lengthening), work (the mechanical work rate as the model counts it), total (what the model
    charges: heat after its floor or non-negativity rule, plus work; it is the sum of the terms
    except where a floor acted). basal (B,): whole-body basal rate (zero without a body mass)."""
    activation_maintenance: np.ndarray
    shortening: np.ndarray
    lengthening: np.ndarray
    work: np.ndarray
    total: np.ndarray
    basal: np.ndarray

    @property
    def whole_body(self) -> np.ndarray:
        """(B,) W: basal + the sum of the muscles' totals."""
        return self.basal + self.total.sum(-1)


@dataclass(frozen=True)
class Umberger:
    """Umberger et al. 2003 and its variants; rates in W/kg of muscle, then times the mass.

    recruitment: Bhargava et al. 2004's recruited slow-twitch ratio r(u); negative_work: count
    W_dot < 0 while lengthening and use alpha_L = 4 alpha_S,ST (else W_dot >= 0, 0.3 alpha_S,ST);
    forbid_negative: raise the SL heat so that AM + SL + W >= 0; aerobic: S; min_heat: floor
    on AM + SL in W/kg (Umberger 2003 p. 104, as OpenSim cites it; 0 = none); basal: W/kg of body mass."""
    recruitment: bool
    negative_work: bool
    forbid_negative: bool
    aerobic: float = 1.5
    min_heat: float = 1.0
    basal: float = 1.2          # W/kg: standing (Umberger 2003 p. 105, OpenSim's default)

    def rates(self, c: MuscleConstants, u, a, l_norm, v_ce, f_active, f_al, f_passive):
        r = 1.0 - c.fast_twitch                                    # slow-twitch ratio
        if self.recruitment:                                       # Bhargava 2004, as OpenSim
            slow = r * np.sin(0.5 * np.pi * u)
            fast = (1.0 - r) * (1.0 - np.cos(0.5 * np.pi * u))
            r = np.where(u == 0, 1.0, slow / np.where(u == 0, 1.0, slow + fast))
        big_a = np.where(u > a, u, 0.5 * (u + a))                  # A: u if u > a, else (u+a)/2
        beyond = l_norm > 1.0                                      # descending limb
        h_am = 128.0 * (1.0 - r) + 25.0                            # 1.28 %FT + 25 W/kg
        am = self.aerobic * big_a ** 0.6 * np.where(beyond, h_am * (0.4 + 0.6 * f_al), h_am)
        v_norm = v_ce / c.l_opt                                    # l_opt/s, not v/v_max
        alpha_fast = 153.0 / c.v_max
        alpha_slow = 100.0 / (c.v_max / 2.5)                       # v_max,ST = v_max,FT / 2.5
        slow_heat = np.minimum(-alpha_slow * v_norm, 100.0)        # ST fibres cap at 100 W/kg
        sl_short = self.aerobic * big_a ** 2 * (slow_heat * r - alpha_fast * v_norm * (1.0 - r))
        alpha_len = (4.0 if self.negative_work else 0.3) * alpha_slow
        sl_long = self.aerobic * big_a * alpha_len * v_norm
        sl = np.where(v_norm <= 0, sl_short, sl_long) * np.where(beyond, f_al, 1.0)
        w = -np.maximum(f_active, 0.0) * v_ce / c.mass
        if not self.negative_work:
            w = np.where(v_ce <= 0, w, 0.0)
        if self.forbid_negative:                                   # Uchida 2016: E_dot >= 0
            sl = sl - np.minimum(am + sl + w, 0.0)
        heat = np.maximum(am + sl, self.min_heat) if self.min_heat else am + sl
        m = c.mass
        return am * m, sl * m, w * m, (heat + w) * m


@dataclass(frozen=True)
class Wang2012:
    """Wang et al. 2012 after Bhargava et al. 2004, as SCONE's `GetWang2012`; rates in W."""
    basal: float = 1.51         # W/kg of body mass (SCONE's Wang2012 basal)

    def rates(self, c: MuscleConstants, u, a, l_norm, v_ce, f_active, f_al, f_passive):
        r = 1.0 - c.fast_twitch
        act = 40.0 * r * np.sin(0.5 * np.pi * u) + 133.0 * (1 - r) * (1 - np.cos(0.5 * np.pi * u))
        keep = 74.0 * r * np.sin(0.5 * np.pi * a) + 111.0 * (1 - r) * (1 - np.cos(0.5 * np.pi * a))
        g = np.interp(l_norm, [0.5, 1.0, 1.5], [0.5, 1.0, 0.0])   # 0.5 below, 0 beyond 1.5
        v_short = np.maximum(-v_ce, 0.0)                          # shortening speed, m/s
        s = 0.25 * np.maximum(f_active + f_passive, 0.0) * v_short
        w = np.maximum(f_active, 0.0) * v_short                   # positive work only
        am = c.mass * (act + g * keep)
        return am, s, w, am + s + w


MODELS = {
    "umberger2003": Umberger(recruitment=False, negative_work=True, forbid_negative=False),
    "umberger2010": Umberger(recruitment=False, negative_work=False, forbid_negative=False),
    "uchida2016": Umberger(recruitment=True, negative_work=True, forbid_negative=True),
    "wang2012": Wang2012(),
}


def energy_model(name: str) -> Umberger | Wang2012:
    """The model called `name` in MODELS (case-insensitive)."""
    try:
        return MODELS[name.lower()]
    except KeyError:
        raise MusclegaitError(f"unknown metabolic model {name!r} (known: {', '.join(MODELS)})") from None


def metabolic_rates(model: str | Umberger | Wang2012, constants: MuscleConstants, *, excitation,
                    activation, fibre_length, fibre_velocity, active_force, force_length,
                    passive_force=0.0, body_mass=None) -> MetabolicRates:
    """Metabolic power of each muscle, (B, nm) states:
    excitation u and activation a in [0, 1]; fibre_length l_ce/l_opt; fibre_velocity v_ce m/s
    (negative = shortening); active_force Fmax a f_al f_v in N (contractile element, no passive);
    force_length the active force-length factor f_al(l_ce/l_opt) (Umberger's F_iso, as OpenSim
    uses it); passive_force N (only Wang's shortening heat, which uses the whole fibre force).
    body_mass: kg, scalar or (B,), for the basal rate; None leaves it out.
    model: a MODELS name, or a model object (e.g. `dataclasses.replace(MODELS[...], min_heat=0)`)."""
    m = energy_model(model) if isinstance(model, str) else model
    u = np.asarray(excitation, float)
    am, sl, w, total = m.rates(constants, u, np.asarray(activation, float),
                               np.asarray(fibre_length, float), np.asarray(fibre_velocity, float),
                               np.asarray(active_force, float), np.asarray(force_length, float),
                               np.asarray(passive_force, float))
    shortening = np.asarray(fibre_velocity) <= 0
    mass = np.zeros(u.shape[:-1]) if body_mass is None else np.broadcast_to(body_mass, u.shape[:-1])
    return MetabolicRates(am, np.where(shortening, sl, 0.0), np.where(shortening, 0.0, sl), w, total,
                          m.basal * np.asarray(mass, float))


def activation_effort(activation, p: float = 2, volume=None) -> np.ndarray:
    """(B,): mean over muscles of a^p for activations (B, nm); with volume (nm,) (or any weights,
    e.g. mass), the volume-weighted mean sum_m V_m a_m^p / sum_m V_m (SCONE's
    use_muscle_volume_weighting). The objective integrates it over time."""
    ap = np.asarray(activation, float) ** p
    if volume is None:
        return ap.mean(-1)
    v = np.asarray(volume, float)
    return ap @ v / v.sum()


def muscle_power(mm, out, model: str = "umberger2010", body_mass=None) -> MetabolicRates:
    """The rates of a MuscleModel's muscles from one step's `simkit.muscle.MuscleOutputs` (B, nm);
    masses from the set's Fmax and l_opt (not a biped's optimized values)."""
    c = muscle_constants(mm.fmax, mm.l_opt, list(mm.fast_twitch) or None, names=mm.names)
    return metabolic_rates(model, c, excitation=out.excitation, activation=out.activation,
                           fibre_length=out.fibre_length_norm, fibre_velocity=out.fibre_velocity,
                           active_force=out.active_force, force_length=out.force_length,
                           passive_force=out.passive_force, body_mass=body_mass)
