"""How the 11-muscle-per-leg sets `gaits/bipv2/muscles/h1922.toml` and `h1922-elastic.toml` were
made: `python -m simkit.h1922_design` writes them (a test checks the shipped files equal a fresh
run). The design step is simkit.muscle.design's (the routes, the fWalk statistics, the elastic
rule); this adds the set.

h1922 has the leg muscles of SCONE's H1922 model and of Song & Geyer 2015 ("A neural circuitry
that emphasizes spinal feedback generates diverse behaviours of human locomotion", J Physiol
593(16)): per leg HAB, HAD, HFL, GLU, HAM, RF, VAS, BFSH, GAS, SOL, TA.

* GLU HFL HAM RF VAS GAS SOL TA: wang2012's (`simkit.muscle.design.WANG2012`: routes joined from
  the 56 set's uniarticular ones, Fmax and l_opt of SCONE's H0918 legs, Delp et al. 1990);
* HAB (gluteus medius 1-3), HAD (adductor longus, brevis, magnus 1-3), BFSH (biceps femoris
  short head): the 56 set's Hip_abd, Hip_add and Knee_flex routes, Fmax the sum and l_opt the
  Fmax-weighted mean of those gait2392 muscles (OpenSim's gait2392, Delp et al. 1990;
  `simkit.muscle.design.GAIT2392`).

l_opt = min(that, 0.6 mean l_MTU) and l_slack = mean l_MTU - l_opt over torque-driven fWalk, as
wang2012. The muscles drive the hips' flexion and ab/adduction, the knees and the ankles'
plantar/dorsiflexion; the hips' rotation and the ankles' inversion keep the controller's torque
(torque_dofs). Passive joint damping 2 N m s/rad (`PERSON_DAMPING`, as wang2012-damping-2).

h1922-elastic: Millard et al. 2013's muscle with gait2392's pennation and tendon ratio in every
leg muscle, by `simkit.muscle.design.elastic_variant`'s rule.

h1922-2392 and h1922-2392-elastic: h1922 and h1922-elastic with knee routes whose moment arms
follow gait2392's (`simkit.knee_routes`: HAM's and BFSH's insertions and GAS's origin next to the
knee, a patella-like point for VAS and RF). In h1922-2392-elastic those five muscles keep
gait2392's l_opt (wang2012's numbers) and pennation, with l_slack = mean l_MTU - l_opt
cos(alpha_opt) over fWalk (the relaxed fibre at l_opt at the stride's mean length, as the rigid
sets' rule): elastic_variant's rule (l_opt at the stride's longest l_MTU) would leave VAS at about
half its l_opt with the knee nearly straight in stance. The other six keep h1922-elastic's.
"""
from __future__ import annotations

import math
from dataclasses import replace

from gaits import toml_io
from gaits.library import load_gait
from gaits.schema import JointActuation, Muscle, MuscleSet, ViaPoint
from simkit import knee_routes
from simkit.muscle import design
from simkit.muscle.elastic import euler_stiffness

NAME, ELASTIC = "h1922", "h1922-elastic"
KNEE_NAME, KNEE_ELASTIC = "h1922-2392", "h1922-2392-elastic"
KNEE_MUSCLES = ("HAM", "RF", "VAS", "BFSH", "GAS")
# the muscles beside wang2012's: (name, route of the 56 set, its gait2392 muscles' action in
# simkit.muscle.design.LEG_GROUPS)
ADDED = (("HAB", "Hip_abd"), ("HAD", "Hip_add"), ("BFSH", "Knee_flex"))
ORDER = ("HAB", "HAD", "HFL", "GLU", "HAM", "RF", "VAS", "BFSH", "GAS", "SOL", "TA")


def gait2392_strength(group: str) -> tuple[float, float]:
    """(Fmax N summed, l_opt m Fmax-weighted) of a LEG_GROUPS entry's gait2392 muscles."""
    rows = [design.GAIT2392[m] for m in design.LEG_GROUPS[group]]
    fmax = sum(f for f, *_ in rows)
    return float(fmax), round(sum(f * lo for f, lo, *_ in rows) / fmax, 4)


def knee_routes_2392(m56: MuscleSet) -> dict:
    """name -> (side -> via points) of the five knee muscles' gait2392-like routes: each keeps its
    points away from the knee (the 56 set's) and gets one fitted next to it (simkit.knee_routes)."""
    kr = knee_routes
    via = lambda side, m, k: m56.muscle(f"{side}{m}").via[k]
    front = kr.from_knee(via("l", "Knee_ext", 0).pos, in_thigh=True)
    patella = kr.fit_point(front, ("VAS", "RF"), True, kr.IN_FRONT)
    ham = kr.fit_point(kr.from_knee(via("l", "Hip_ext", 1).pos, True), ("HAM",), True, kr.BEHIND_BELOW)
    bfsh = kr.fit_point(kr.from_knee(via("l", "Knee_flex", 0).pos, True), ("BFSH",), True,
                        kr.BEHIND_BELOW)
    condyle = kr.fit_point(kr.from_knee(via("l", "Ankle_pf", 0).pos, False), ("GAS",), False,
                           kr.BEHIND_ABOVE)
    routes = {}
    for side in "lr":
        shank, thigh = f"{side}Lowerleg", f"{side}Upperleg"
        at = lambda body, p, local: ViaPoint(body, local(p))
        knee_front = at(shank, patella, kr.shank_local)
        routes.setdefault("HAM", {})[side] = (via(side, "Hip_ext", 0), via(side, "Hip_ext", 1),
                                              at(shank, ham, kr.shank_local))
        routes.setdefault("RF", {})[side] = (via(side, "Hip_flex", 0), via(side, "Hip_flex", 1),
                                             via(side, "Knee_ext", 0), knee_front)
        routes.setdefault("VAS", {})[side] = (via(side, "Knee_ext", 0), knee_front)
        routes.setdefault("BFSH", {})[side] = (via(side, "Knee_flex", 0),
                                               at(shank, bfsh, kr.shank_local))
        routes.setdefault("GAS", {})[side] = (at(thigh, condyle, kr.thigh_local),
                                              via(side, "Ankle_pf", 0), via(side, "Ankle_pf", 1))
    return routes


def h1922(m56: MuscleSet, mean_length, knee_routes_of=None) -> MuscleSet:
    """The set (see the module docstring); mean_length(muscle) -> its mean l_MTU over fWalk;
    knee_routes_of: knee_routes_2392's routes for h1922-2392, else the 56 set's (h1922)."""
    wang = {name: (points, fmax, l_opt) for name, points, fmax, l_opt in design.WANG2012}
    for name, route in ADDED:
        wang[name] = ([(route, 0), (route, 1)], *gait2392_strength(route))
    muscles = []
    for side in "lr":
        for name in ORDER:
            points, fmax, l_opt = wang[name]
            via = tuple(m56.muscle(f"{side}{m}").via[k] for m, k in points)
            if knee_routes_of and name in knee_routes_of:
                via = knee_routes_of[name][side]
            m = Muscle(f"{side}{name}", via, float(fmax), l_opt, 1.0)
            length = mean_length(m)
            l_opt = round(min(l_opt, 0.6 * length), 4)
            muscles.append(replace(m, l_opt=l_opt, l_slack=round(length - l_opt, 4)))
    act = []
    for side in "lr":
        act += [JointActuation(f"{side}Hip", "muscle", torque_dofs=(1,)),
                JointActuation(f"{side}Knee", "muscle"),
                JointActuation(f"{side}Ankle", "muscle", torque_dofs=(0,))]
    return MuscleSet(KNEE_NAME if knee_routes_of else NAME, tuple(muscles), tuple(act),
                     distribution="static", joint_damping=design.PERSON_DAMPING)


def h1922_elastic(mset: MuscleSet, length_range) -> MuscleSet:
    """`mset` with elastic_variant's Millard muscles; that function finds a muscle's gait2392
    group by its name (wang2012's, or the 56 set's actions), so HAB, HAD and BFSH pass under
    their routes' action names and get theirs back."""
    alias = dict(ADDED)
    back = {v: k for k, v in alias.items()}
    rename = lambda m, names: replace(m, name=m.name[0] + names.get(m.name[1:], m.name[1:]))
    as_wang = replace(mset, name="wang2012", muscles=tuple(rename(m, alias) for m in mset.muscles))
    out = design.elastic_variant(as_wang, length_range)
    return replace(out, name=ELASTIC, muscles=tuple(rename(m, back) for m in out.muscles))


def h1922_2392_elastic(mset: MuscleSet, length_range, mean_length, dt: float = 0.0005) -> MuscleSet:
    """h1922-2392 with Millard muscles (see the module docstring): the knee muscles' tendons
    slack at the stride's mean l_MTU less the pennated l_opt, the rest as h1922_elastic."""
    out = h1922_elastic(mset, length_range)
    muscles = []
    for rigid, m in zip(mset.muscles, out.muscles):
        if m.name[1:] in KNEE_MUSCLES:
            group = dict(ADDED).get(m.name[1:], m.name[1:])
            pen = round(design.gait2392_tendon(group)[1], 1)
            l_opt = rigid.l_opt                 # wang2012's (gait2392's) l_opt, as h1922's
            l_slack = round(mean_length(rigid) - l_opt * math.cos(math.radians(pen)), 4)
            stiff = euler_stiffness(l_opt / l_slack, math.radians(pen), dt) > 2.0
            m = replace(m, l_opt=l_opt, l_slack=l_slack, pennation_deg=pen,
                        tendon="inextensible" if stiff else "elastic")
        muscles.append(m)
    return replace(out, name=KNEE_ELASTIC, muscles=tuple(muscles))


def main():
    gait = load_gait("fWalk")
    p99, mean_length, length_range = design._gait_statistics(gait)
    m56 = design.muscle_56(gait.biped, p99, mean_length)
    header = "Generated by `python -m simkit.h1922_design` (see its docstring for the sources)."
    base = h1922(m56, mean_length)
    knee = h1922(m56, mean_length, knee_routes_2392(m56))
    for mset in (base, h1922_elastic(base, length_range), knee,
                 h1922_2392_elastic(knee, length_range, mean_length)):
        toml_io.write(mset, design.OUT / f"{mset.name}.toml", header=header)
        print(f"wrote {design.OUT / mset.name}.toml: {len(mset.muscles)} muscles")


if __name__ == "__main__":
    main()
