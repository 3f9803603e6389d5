"""A reflex controller's configuration: muscle reflexes after Geyer & Herr 2010 ("A muscle-reflex
model that encodes principles of legged mechanics produces human walking dynamics and muscle
activities", IEEE TNSRE 18(3)), driving a muscle set's sagittal leg muscles by excitations (and,
on a set with hip abductors and adductors, the frontal plane after Song & Geyer 2015), on top of
a SimBiCon controller that drives everything else (the torque-driven joints and DOFs: on
wang2012 hip ab/adduction and rotation with SimBiCon's frontal balance feedback, the back, the
arms).

The laws (simkit.reflex computes them; S0 a pre-stimulation, F~ = F / Fmax and l~ = l_CE / l_opt
of the muscle named, delayed by the law's delay; [x]+ = max(x, 0)):

stance (the leg's foot carries more than 20 N):

    SOL = S0 + SOL.gain F~_SOL
    TA  = S0 + TA.gain [l~_TA - TA.offset]+ - SOL_TA.gain F~_SOL
    GAS = S0 + GAS.gain F~_GAS
    VAS = prestim.VAS + VAS.gain F~_VAS - knee.gain [phi - knee.offset]+ (only while phi' > 0:
          the knee straightening past 170 deg; phi the knee's inner angle, pi = straight)
    GLU, HAM = prestim.trunk + [PD]+ load,  HFL = prestim.trunk + [-PD]+ load,
          PD = trunk.gain (theta - trunk.offset) + trunk.rate theta' (theta the trunk's forward
          lean, delayed by trunk.delay), load = the leg's vertical ground force / body weight
    in double support, the trailing leg (the one in stance longer): HFL += swing_init.gain,
          GLU -= swing_init.gain (swing initiation)
swing:

    HFL = S0 + HFL.gain [l~_HFL - HFL.offset]+ - HAM_HFL.gain [l~_HAM - HAM_HFL.offset]+
          + lean.gain (theta_takeoff - trunk.offset) + [P]+
    GLU = S0 + GLU.gain F~_GLU + [-P]+,  HAM = S0 + HAM.gain F~_HAM,  TA as in stance (no SOL term)
    P = place.gain (alpha_target - alpha) - place.rate alpha',  alpha_target = place.offset
          + place.cd d + place.cv v: the swing-leg placement of Song & Geyer 2015 ("A neural
          circuitry that emphasizes spinal feedback generates diverse behaviours of human
          locomotion", J Physiol 593(16)), with SIMBICON's d and v; alpha the swing thigh's
          forward angle from the vertical, d the COM ahead of the stance foot, v its forward
          speed (heading frame), all delayed by place.delay; off (gains 0) by default
    SOL, GAS, VAS = S0
muscles of the set that no law names (wang2012's RF): S0 in both phases.

The frontal plane and the knee flexor, after Song & Geyer 2015 as its first author wrote the laws
out in 3D (osim-rl's loco_reflex_song2019.LocoCtrl, modules M2, M3, M6), for a set with HAB, HAD
and BFSH per leg (h1922; `OPTIONAL_MUSCLES`, each law off where its muscle is missing):

stance:
    HAB = S0 + [-PD_f]+ load,  HAD = S0 + [PD_f]+ load    (M3: the trunk's frontal balance)
          PD_f = trunk_f.gain theta_f + trunk_f.rate theta_f', theta_f the trunk's sideways lean
          toward this leg's side (target 0), delayed by trunk_f.delay
    BFSH = S0 + BFSH.gain [phi - knee.offset]+              (M2: no knee hyperextension)
swing:
    HAB = S0 + [P_f]+,  HAD = S0 + [-P_f]+                  (M6: the swing leg's sideways placement)
          P_f = place_f.gain (beta_target - beta) - place_f.rate beta',  beta_target =
          place_f.offset + place_f.cd d_f + place_f.cv v_f: beta the swing thigh's angle from the
          vertical out to its side (abduction in the world), d_f the COM's offset from the stance
          foot toward the swing leg's side, v_f its speed that way, all delayed by place_f.delay
    BFSH = S0 + flexion.gain [phi - flexion.offset]+ (only while phi' < 0: the knee flexing; M7,
          flex the knee, delayed by knee.delay; off by default, flexion.gain 0)
Song's LocoCtrl gives HAB and HAD their own gains, equal at his initial values (HAB_3 = HAD_3:
2 / rad, 0.3 s / rad; HAB_6 = HAD_6: 2 / rad): one gain each here, as the sagittal trunk PD's is
shared by GLU, HAM and HFL. His target is c0_f = 90 deg (the leg vertical in the world's frontal
plane: place_f.offset 0) plus cv_f = 5 deg per m/s of sideways speed, with no d term (cd 0: the
paper's alpha_tgt = alpha_0 + C_d d + C_v v has one) and no rate term (place_f.rate 0); his
blend of the swing laws into the trailing leg's double support (weighted by the other leg's
load) is left out, as the sagittal laws here leave it out. His M7 flexes the swing knee until it
reaches a target (a swing sub-phase from take-off); here the law acts while the knee flexes, as
VAS's inhibition acts while it straightens, so the controller keeps no sub-phase state. The hips' ab/adduction is then
muscle-driven: SimBiCon's torques keep the hips' rotation, the back, the arms and the ankles'
inversion.

The constants' values are those of the authors' published walking model (Geyer & Herr 2010;
its control initialisation): delays 20 ms (ankle), 10 ms (knee), 5 ms (hip); the TA offset
1 - 0.5 w with w = 0.56. Adapted to bipV2: the trunk is the pelvis (the segment the hip muscles
move; SimBiCon's PD holds the torso to it), its lean measured in the pelvis' heading frame;
the knee's inner angle is pi minus bipV2's knee flexion.

A gait file names it as `[controller] kind = "reflex"`, with `[controller.reflex]` entries
overriding constants by name ("SOL.gain" = 1.3); optimizer parameters `reflex.<law>.<constant>`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from gaits.errors import MusclegaitError
from gaits.schema import Controller

# The muscles the laws name, as the set names them per side (l/r prefix): wang2012's.
REFLEX_MUSCLES = ("GLU", "HFL", "HAM", "VAS", "GAS", "SOL", "TA")
# The muscles of the frontal-plane and knee-flexor laws (Song & Geyer 2015; h1922 has them): a set
# may lack them, their laws are then off (wang2012 leaves the hips' ab/adduction to SimBiCon).
OPTIONAL_MUSCLES = ("HAB", "HAD", "BFSH")

# constant -> (default, unit, meaning)
CONSTANTS = {
    "prestim.base": (0.01, "", "S0 of every muscle where no other pre-stimulation applies"),
    "prestim.VAS": (0.08, "", "stance S0 of VAS"),
    "prestim.trunk": (0.05, "", "stance S0 of GLU, HAM, HFL (the trunk PD's muscles)"),
    "SOL.gain": (1.2, "1/Fmax", "stance SOL positive force feedback"),
    "SOL.delay": (0.020, "s", "ankle delay of the SOL force"),
    "SOL_TA.gain": (0.4, "1/Fmax_SOL", "stance SOL force inhibiting TA"),
    "SOL_TA.delay": (0.020, "s", ""),
    "TA.gain": (1.1, "1/l_opt", "TA length feedback, stance and swing"),
    "TA.offset": (0.72, "l_opt", "TA length offset (1 - 0.5 w, w = 0.56)"),
    "TA.delay": (0.020, "s", ""),
    "GAS.gain": (1.1, "1/Fmax", "stance GAS positive force feedback"),
    "GAS.delay": (0.020, "s", ""),
    "VAS.gain": (1.2, "1/Fmax", "stance VAS positive force feedback"),
    "VAS.delay": (0.010, "s", "knee delay"),
    "knee.gain": (2.0, "1/rad", "stance VAS inhibition by knee overextension"),
    "knee.offset": (math.radians(170.0), "rad", "knee inner angle where it starts"),
    "knee.delay": (0.010, "s", ""),
    "trunk.gain": (1.0 / math.radians(30.0), "1/rad", "stance hip muscles: trunk lean P gain"),
    "trunk.rate": (0.2, "s/rad", "stance hip muscles: trunk lean D gain"),
    "trunk.offset": (math.radians(6.0), "rad", "reference forward lean of the trunk"),
    "trunk.delay": (0.005, "s", "hip delay"),
    "swing_init.gain": (0.25, "", "double support: trailing leg HFL up, GLU down"),
    "HFL.gain": (0.5, "1/l_opt", "swing HFL length feedback"),
    "HFL.offset": (0.65, "l_opt", ""),
    "HFL.delay": (0.005, "s", ""),
    "HAM_HFL.gain": (4.0, "1/l_opt", "swing HAM stretch inhibiting HFL"),
    "HAM_HFL.offset": (0.85, "l_opt", ""),
    "HAM_HFL.delay": (0.005, "s", ""),
    "lean.gain": (2.0 / 100.0 * 180.0 / math.pi, "1/rad", "swing HFL from the lean at take-off"),
    "GLU.gain": (0.5, "1/Fmax", "swing GLU positive force feedback"),
    "GLU.delay": (0.005, "s", ""),
    "HAM.gain": (0.65, "1/Fmax", "swing HAM positive force feedback"),
    "HAM.delay": (0.005, "s", ""),
    # swing-leg placement after Song & Geyer 2015 (a target leg angle set by the centre of mass'
    # offset and speed, as SIMBICON places the swing foot); off (gains 0) in Geyer & Herr 2010
    "place.gain": (0.0, "1/rad", "swing HFL / GLU: P gain toward the target thigh angle"),
    "place.rate": (0.0, "s/rad", "swing HFL / GLU: D gain on the thigh's angular rate"),
    "place.offset": (0.35, "rad", "target thigh angle (forward of the vertical) at d = v = 0"),
    "place.cd": (0.0, "rad/m", "target angle per m of COM ahead of the stance foot"),
    "place.cv": (0.0, "rad s/m", "target angle per m/s of forward COM speed"),
    "place.delay": (0.005, "s", "hip delay"),
    # the frontal plane and the knee flexor (Song & Geyer 2015; the authors' initial values in
    # osim-rl's loco_reflex_song2019 with params_3D_init.txt)
    "trunk_f.gain": (2.0, "1/rad", "stance HAB / HAD: trunk sideways lean P gain"),
    "trunk_f.rate": (0.3, "s/rad", "stance HAB / HAD: trunk sideways lean D gain"),
    "trunk_f.delay": (0.005, "s", "hip delay"),
    "place_f.gain": (2.0, "1/rad", "swing HAB / HAD: P gain toward the target sideways thigh angle"),
    "place_f.rate": (0.0, "s/rad", "swing HAB / HAD: D gain on the thigh's sideways rate"),
    "place_f.offset": (0.0, "rad", "target thigh angle out to its side at d_f = v_f = 0"),
    "place_f.cd": (0.0, "rad/m", "target angle per m of COM toward the swing side of the stance foot"),
    "place_f.cv": (math.radians(5.0), "rad s/m", "target angle per m/s of COM speed toward the swing side"),
    "place_f.delay": (0.005, "s", "hip delay"),
    "BFSH.gain": (2.0, "1/rad", "stance BFSH from knee overextension past knee.offset"),
    # BFSH's swing knee flexion (Song & Geyer 2015's M7, without its swing sub-phase: while the
    # knee flexes); off (gain 0) in Geyer & Herr 2010, whose swing knee flexes only passively
    "flexion.gain": (0.0, "1/rad", "swing BFSH from the knee's extension past flexion.offset, while it flexes"),
    "flexion.offset": (math.radians(120.0), "rad", "swing knee target: inner angle (120 deg: flexed 60 deg)"),
}
# The laws' terms, as logged (channel reflex_terms) and computed by simkit.reflex.law_terms: each
# per side in the phase where it acts (0 in the other); "trunk" is the stance PD x load (> 0
# drives GLU and HAM, < 0 HFL), "place" the swing placement P (> 0 drives HFL, < 0 GLU),
# "trunk_f" the frontal PD_f x load (> 0 drives HAD, < 0 HAB), "place_f" the sideways placement
# P_f (> 0 drives HAB, < 0 HAD); every other term is the magnitude that enters its muscle's law.
TERMS = ("SOL.F", "TA.L", "SOL_TA", "GAS.F", "VAS.F", "knee", "trunk", "swing_init",
         "HFL.L", "HAM_HFL", "lean", "GLU.F", "HAM.F", "place", "trunk_f", "place_f", "BFSH.knee", "BFSH.swing")
# How each muscle's law uses the terms (for plots): (term, how) with how +1 / -1 (added /
# subtracted), "+" ([term]+ added) or "-" ([-term]+ added); its pre-stimulation completes it.
MUSCLE_TERMS = {
    "GLU": (("trunk", "+"), ("swing_init", -1), ("GLU.F", 1), ("place", "-")),
    "HFL": (("trunk", "-"), ("swing_init", 1), ("HFL.L", 1), ("HAM_HFL", -1), ("lean", 1), ("place", "+")),
    "HAM": (("trunk", "+"), ("HAM.F", 1)),
    "VAS": (("VAS.F", 1), ("knee", -1)),
    "GAS": (("GAS.F", 1),),
    "SOL": (("SOL.F", 1),),
    "TA": (("TA.L", 1), ("SOL_TA", -1)),
    "HAB": (("trunk_f", "-"), ("place_f", "+")),
    "HAD": (("trunk_f", "+"), ("place_f", "-")),
    "BFSH": (("BFSH.knee", 1), ("BFSH.swing", 1)),
}
MAX_DELAY = 0.1          # s: longer than any neural loop of a walking person; bounds the buffers


@dataclass(frozen=True)
class ReflexController:
    """SimBiCon `base` (its torques, FSM and start state) plus the reflex laws' constants
    (`values`: every name of CONSTANTS, in its order)."""
    base: Controller
    values: tuple[float, ...] = field(default_factory=lambda: tuple(v for v, _, _ in CONSTANTS.values()))
    name: str = "reflex"

    @property
    def start(self):
        return self.base.start

    def value(self, name: str) -> float:
        return self.values[list(CONSTANTS).index(name)]

    def with_values(self, changes: dict, where: str = "reflex") -> "ReflexController":
        """A copy with the named constants replaced (checked; `where` names them in errors)."""
        names = list(CONSTANTS)
        values = list(self.values)
        for name, v in changes.items():
            check_constant(name, v, where)
            values[names.index(name)] = float(v)
        return ReflexController(self.base, tuple(values), self.name)


def check_constant(name: str, value, where: str) -> None:
    if name not in CONSTANTS:
        raise MusclegaitError(f"{where}: unknown reflex constant {name!r} (known: {', '.join(CONSTANTS)})")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MusclegaitError(f"{where}.{name}: must be a finite number (got {value!r})")
    if name.endswith(".delay") and not 0 <= value <= MAX_DELAY:
        raise MusclegaitError(f"{where}.{name}: a delay must be in [0, {MAX_DELAY}] s (got {value!r})")
    if name.startswith("prestim.") and not 0 <= value <= 1:
        raise MusclegaitError(f"{where}.{name}: a pre-stimulation must be in [0, 1] (got {value!r})")


def read_table(table: dict, tables) -> ReflexController:
    """A ReflexController from a gait file's `[controller]` table of kind "reflex" (its kind,
    registered in gaits.toml_io): SimBiCon's keys, read by `tables`, and `[controller.reflex]`,
    the constants that differ from the defaults (`"SOL.gain" = 1.3` or `SOL = { gain = 1.3 }`)."""
    table = dict(table)
    constants = table.pop("reflex", {})
    if not isinstance(constants, dict):
        raise MusclegaitError(f"controller.reflex: must be a table of constants (got {constants!r})")
    flat = {}                                 # SOL.gain = 1.2 parses as {"SOL": {"gain": 1.2}}
    for law, v in constants.items():
        if isinstance(v, dict):
            flat.update({f"{law}.{k}": x for k, x in v.items()})
        else:
            flat[law] = v
    return ReflexController(tables.read(Controller, table)).with_values(flat, "controller.reflex")


def write_table(con: ReflexController, tables) -> dict:
    """The `[controller]` table of `con`: the constants that differ from the defaults, and
    its SimBiCon base's keys."""
    changed = {n: v for (n, (d, _, _)), v in zip(CONSTANTS.items(), con.values) if v != d}
    return {**({"reflex": changed} if changed else {}), **tables.write(Controller, con.base)}


def check_table(con: ReflexController, biped, tables):
    """What the biped lacks that the SimBiCon base names (gaits.toml_io.Tables.check)."""
    return tables.check(con.base, biped)
