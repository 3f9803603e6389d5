"""An OpenSim model's muscles (`document.Muscle`) as our MuscleSet on its imported biped.

Each muscle keeps its name, F_max, l_opt, l_slack and pennation at l_opt, and becomes Millard et
al. 2013's damped equilibrium muscle (`simkit.muscle.elastic`, OpenSim's
Millard2012EquilibriumMuscle with its default curves, fiber_damping 0.1, v_max 10 l_opt/s): the
"elastic" tendon, or the "inextensible" one where the model ignores its tendon's compliance or
where an elastic one would be too stiff for the explicit step (`elastic.euler_stiffness` at
`DT`). Settings of the file that differ from those are reported, not kept; a Thelen2003Muscle
gets Millard's curves in place of Thelen's (reported).

Paths are straight lines between fixed via points. Conditional and moving path points that
depend on one coordinate are placed by `fit.fit_points` (fitted to the model's own MTU length
along that coordinate); where they depend on several, a ConditionalPathPoint is kept where its
coordinate's default value (the model's default pose) lies in its range, and dropped otherwise,
and a MovingPathPoint is fixed where it is at the default pose (each reported).
tests/test_import_osim.py measures what these cost in MTU lengths and moment arms against
OpenSim on the recorded trial (docs/import-osim.md).
"""
from __future__ import annotations

import math

import numpy as np

import simkit
from gaits.muscles import crossed_joints
from gaits.schema import JointActuation, Muscle, MuscleSet, ViaPoint
from simkit.muscle import elastic, millard
from simkit.muscle.model import EULER_LIMIT
from storage.interop.osim_import.document import Document
from storage.interop.osim_import.fit import fit_points
from storage.interop.osim_import.skeleton import Skeleton, ours

DT = 0.0005                   # s: the step the tendons must be stable at (simkit.build's default)
JOINT_DAMPING = 10.0          # N m s/rad: passive viscosity of every muscle-driven DOF (as muscle-56)
# OpenSim's property -> our value, per curve (simkit.muscle.millard: the damped model's defaults)
CURVES = {
    "ActiveForceLengthCurve": {
        "min_norm_active_fiber_length": millard.ACTIVE["x0"],
        "transition_norm_fiber_length": millard.ACTIVE["x1"],
        "max_norm_active_fiber_length": millard.ACTIVE["x3"],
        "shallow_ascending_slope": millard.ACTIVE["dydx"],
        "minimum_value": millard.ACTIVE["ylow"]},
    "ForceVelocityCurve": {
        "concentric_slope_at_vmax": millard.VELOCITY["dydx_c"],
        "concentric_slope_near_vmax": millard.VELOCITY["dydx_near_c"],
        "isometric_slope": millard.VELOCITY["dydx_iso"],
        "eccentric_slope_at_vmax": millard.VELOCITY["dydx_e"],
        "eccentric_slope_near_vmax": millard.VELOCITY["dydx_near_e"],
        "max_eccentric_velocity_force_multiplier": millard.VELOCITY["fmax_e"],
        "concentric_curviness": millard.VELOCITY["conc_curviness"],
        "eccentric_curviness": millard.VELOCITY["ecc_curviness"]},
    "FiberForceLengthCurve": {
        "strain_at_zero_force": millard.PASSIVE["e_zero"],
        "strain_at_one_norm_force": millard.PASSIVE["e_iso"],
        "stiffness_at_low_force": millard.PASSIVE["k_low"],
        "stiffness_at_one_norm_force": millard.PASSIVE["k_iso"],
        "curviness": millard.PASSIVE["curviness"]},
    "TendonForceLengthCurve": {
        "strain_at_one_norm_force": millard.TENDON["e_iso"],
        "stiffness_at_one_norm_force": millard.TENDON["k_iso"],
        "norm_force_at_toe_end": millard.TENDON["f_toe"],
        "curviness": millard.TENDON["curviness"]},
}


def muscle_set(doc: Document, skel: Skeleton, name: str) -> tuple[MuscleSet, list[str]]:
    """The MuscleSet of doc's muscles on its imported skeleton (every joint a muscle crosses
    muscle-driven, the others torque-driven), and
    the notes on what was approximated or left out, one line each."""
    defaults = {c.name: c.default for j in doc.joints for c in j.coordinates}
    coms = {b.name: b.com for b in doc.bodies}
    sim = simkit.build(skel.biped, DT, engine="numpy")
    muscles, notes, counts = [], [], {"kept": 0, "dropped": 0, "moving": 0}
    for m in doc.muscles:
        fitted = fit_points(doc, sim, skel.maps, m, coms)
        if fitted is None:
            via = _via(m, defaults, coms, counts, notes)
        else:
            via = [ViaPoint(body, pos) for body, pos in fitted[0]]
            notes.append(fitted[2])
        tendon = _tendon(m, notes)
        muscles.append(Muscle(m.name, tuple(via), float(m.fmax), float(m.l_opt), float(m.l_slack),
                              tendon=tendon, pennation_deg=float(math.degrees(m.pennation))))
        notes += _settings(m)
    if any(counts.values()):
        notes.insert(0, f"conditional path points: {counts['kept']} kept (active at the default "
                        f"pose), {counts['dropped']} dropped; moving path points: "
                        f"{counts['moving']} fixed at the default pose")
    thelen = sum(m.type != "Millard2012EquilibriumMuscle" for m in doc.muscles)
    if thelen:
        notes.append(f"{thelen} Thelen2003Muscles read as Millard2012EquilibriumMuscles (Millard's "
                     f"curves in place of Thelen's)")
    crossed = {j for m in muscles for j in crossed_joints(skel.biped, m)}
    uncrossed = tuple(j.name for j in skel.biped.joints if j.name not in crossed)
    if uncrossed:
        notes.append(f"no muscle crosses {', '.join(uncrossed)}: driven by the controller's torque")
    return MuscleSet(name, tuple(muscles), tuple(JointActuation(j, "torque") for j in uncrossed),
                     default="muscle", tendon="elastic", joint_damping=JOINT_DAMPING), notes


def _via(m, defaults, coms, counts, notes) -> list[ViaPoint]:
    via: list[ViaPoint] = []
    for p in m.points:
        if p.type == "ConditionalPathPoint":
            lo, hi = p.range
            active = lo <= defaults[p.coordinate] <= hi
            counts["kept" if active else "dropped"] += 1
            notes.append(f"muscle {m.name}: conditional point {p.name} ({p.coordinate} in "
                         f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f} deg) "
                         f"{'kept' if active else 'dropped'}")
            if not active:
                continue
        location = p.location
        if p.type == "MovingPathPoint":
            location = np.array([f(defaults[c]) for c, f in p.moving])
            counts["moving"] += 1
        point = ViaPoint(p.body, tuple(float(v) + 0.0 for v in ours(location - coms[p.body])))
        if via and via[-1].body == point.body and np.allclose(via[-1].pos, point.pos, atol=1e-9):
            continue                   # a repeated point: no segment
        via.append(point)
    return via


def _tendon(m, notes) -> str:
    if m.rigid_tendon:
        return "inextensible"
    stiff = elastic.euler_stiffness(m.l_opt / m.l_slack, m.pennation, DT)
    if stiff > EULER_LIMIT:
        notes.append(f"muscle {m.name}: inextensible tendon (l_slack/l_opt "
                     f"{m.l_slack / m.l_opt:.2f}: an elastic one needs |lambda| dt {stiff:.2f} > "
                     f"{EULER_LIMIT:g} at dt {DT:g} s)")
        return "inextensible"
    return "elastic"


def _settings(m) -> list[str]:
    """Notes on the muscle's settings that are not ours (kept at ours)."""
    out = []
    if abs(m.v_max - millard.V_MAX) > 1e-9:
        out.append(f"muscle {m.name}: max_contraction_velocity {m.v_max:g} (ours: {millard.V_MAX:g})")
    for key, value in m.properties.items():
        if key in CURVES:
            for prop, ours_value in CURVES[key].items():
                text = value.findtext(prop)
                if text is not None and abs(float(text) - ours_value) > 1e-6:
                    out.append(f"muscle {m.name}: {key}.{prop} {float(text):g} (ours: {ours_value:g})")
        elif key == "fiber_damping" and abs(float(value) - millard.DAMPING) > 1e-9:
            out.append(f"muscle {m.name}: fiber_damping {float(value):g} (ours: {millard.DAMPING:g})")
    return out
