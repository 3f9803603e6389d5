"""A biped and its muscles as an OpenSim model (`.osim`, OpenSim 4 XML), written without OpenSim.

Bodies keep our names, frames and numbers: each body frame is its CoM frame on the principal
axes (mass_center 0, diagonal inertia). Joints are CustomJoints whose named coordinates are
`storage.interop.opensim_coords.layout(biped)`; the free root is a CustomJoint to the ground with three
rotations and three translations. Shapes become display geometry (a capsule is a cylinder and two
spheres), simkit's contact spheres ContactSpheres, the ground plane a ContactHalfSpace (geometry
only: no contact forces are exported).

Muscles with the report's tendons are RigidTendonMuscles whose curves are `simkit.muscle.curves`,
written as OpenSim ExpressionBasedFunctions (OpenSim >= 4.5.2): F = Fmax (a f_al(l~) f_v(v~) +
f_pl(l~)), pennation 0, l~ = (l_MTU - l_slack)/l_opt, v~ = v_MTU/(l_opt v_max) (Lee et al. 2014;
report eq. 1–6). Our rigid tendon is this exactly, but for OpenSim capping f_pl at 10. Our
switching tendon (l_CE = l_opt and v_CE = 0 while l_MTU - l_opt >= l_slack) is the same with l~
clamped at 1, hence no passive force, while OpenSim applies f_v(v_MTU) in that regime too.
Muscles with the elastic or inextensible tendon are Millard2012EquilibriumMuscles
(`simkit.muscle.elastic` is that model: its default curves, fiber_damping 0.1, v_max 10 l_opt/s,
the pennation angle at l_opt; ignore_tendon_compliance for the inextensible one). Activation is the
muscle's control (ignore_activation_dynamics): delays and activation dynamics stay ours (a
Millard muscle then floors activation at 0.01, its activation model's minimum).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from gaits.muscles import check_against
from gaits.schema import MILLARD_TENDONS, Biped, Muscle, MuscleSet
from gaits.toml_io import CHECKS
import simkit
from simkit.muscle import curves, millard
from storage.interop.opensim_coords import NAME, euler_angles, layout
from storage.outputs import atomic_output

FORMAT_VERSION = "40000"
BODY_COLOR = (0.8, 0.75, 0.65)
CONTACT_COLOR = (0.2, 0.5, 0.9)
GROUND_COLOR = (0.85, 0.85, 0.85)


def hill_expressions(tendon: str = "rigid") -> dict[str, str | None]:
    """Lepton expressions in x of `simkit.muscle.curves` (our constants): the active and passive
    force-length curves (x = l~) and the force-velocity curve (x = v~ / v_max); None = 0."""
    g, kpe, e0, af, flen = (repr(float(c)) for c in (curves.GAMMA, curves.K_PE, curves.EPS0,
                                                       curves.A_F, curves.F_LEN))
    k = repr(2.0 + 2.0 / curves.A_F)
    l = "min(x,1)" if tendon == "switching" else "x"
    # f_v per branch, each on its own half-line (so no branch divides by zero on the other);
    # shortening faster than v_max gives 0, as ours
    conc = f"max(min(x,0)+1,0)/(1-min(x,0)/{af})"
    ecc = f"({flen}*max(x,0)*{k}+({flen}-1))/(max(x,0)*{k}+({flen}-1))"
    return {
        "active": f"exp(-({l}-1)^2/{g})",
        "passive": None if tendon == "switching" else f"max(0,(exp({kpe}*(x-1)/{e0})-1)/(exp({kpe})-1))",
        "velocity": f"step(x)*{ecc}+(1-step(x))*{conc}",
    }


def write_osim(biped: Biped, out, muscles: MuscleSet | None = None) -> Path:
    """Write `biped` (and `muscles`) as an .osim file, atomically; all checks come first."""
    text = model_xml(biped, muscles)
    with atomic_output(out, (".osim",)) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
    return Path(out)


def model_xml(biped: Biped, muscles: MuscleSet | None = None) -> str:
    """The .osim XML text; MusclegaitError when OpenSim cannot represent the biped or a muscle."""
    lay = layout(biped)
    if muscles is not None:
        check_muscles(biped, muscles)
    sim = simkit.build(biped)
    doc = ET.Element("OpenSimDocument", Version=FORMAT_VERSION)
    model = _el(doc, "Model", name=biped.name)
    _el(model, "credits", "exported by musclegait export-osim")
    _el(model, "length_units", "meters")
    _el(model, "force_units", "N")
    _el(model, "gravity", _vec((0.0, -sim.gravity, 0.0)))
    bodies = _el(_el(model, "BodySet", name="bodyset"), "objects")
    for name in [j.child for j in lay.joints]:
        _body(bodies, biped.body(name))
    joints = _el(_el(model, "JointSet", name="jointset"), "objects")
    for j in lay.joints:
        _joint(joints, j)
    forces = _el(_el(model, "ForceSet", name="forceset"), "objects")
    for m in (muscles.muscles if muscles else ()):
        tendon = muscles.tendon_of(m)
        (_millard_muscle if tendon in MILLARD_TENDONS else _muscle)(forces, m, tendon)
    contact = _el(_el(model, "ContactGeometrySet", name="contactgeometryset"), "objects")
    half = _el(contact, "ContactHalfSpace", name="ground_contact")
    _el(half, "socket_frame", "/ground")
    _el(half, "location", "0 0 0")
    _el(half, "orientation", _vec((0.0, 0.0, -math.pi / 2)))       # its x > 0 solid = our y < 0
    _appearance(half, GROUND_COLOR)
    count = {}
    for b, p, r in zip(sim.sphere_body, sim.sphere_pos, sim.sphere_radius):
        body = sim.body_names[b]
        count[body] = count.get(body, -1) + 1
        s = _el(contact, "ContactSphere", name=f"{body}_contact{count[body]}")
        _el(s, "socket_frame", f"/bodyset/{body}")
        _el(s, "location", _vec(p))
        _el(s, "orientation", "0 0 0")
        _el(s, "radius", repr(float(r)))
        _appearance(s, CONTACT_COLOR)
    ET.indent(doc, "\t")
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(doc, encoding="unicode") + "\n"


def check_muscles(biped: Biped, muscles: MuscleSet) -> None:
    """MusclegaitError naming the first muscle OpenSim cannot take: the checks of a muscle-set
    file (gaits.toml_io, gaits.muscles), plus OpenSim's names and no zero-length segment."""
    where = f"muscle set {muscles.name!r}"
    for problem in [CHECKS[MuscleSet](muscles), *(CHECKS[Muscle](m) for m in muscles.muscles)]:
        if problem:
            raise MusclegaitError(f"{where}: {problem[0]}: {problem[1]}")
    check_against(muscles, biped, where)
    for m in muscles.muscles:
        if not NAME.match(m.name):
            raise MusclegaitError(f"{where}: muscle {m.name!r}: not a valid OpenSim name "
                                  "(letters, digits, _ . - only)")
        for k, (v, w) in enumerate(zip(m.via, m.via[1:])):
            if v.body == w.body and np.allclose(v.pos, w.pos, rtol=0, atol=1e-12):
                raise MusclegaitError(f"{where}: muscle {m.name!r}: via points {k} and {k + 1} coincide")


# ------------------------------------------------------------------ XML pieces

def _el(parent, tag, text=None, **attrs):
    e = ET.SubElement(parent, tag, attrs)
    if text is not None:
        e.text = text
    return e


def _vec(v) -> str:
    return " ".join(repr(float(x) + 0.0) for x in v)      # + 0.0: no "-0.0"


def _appearance(parent, color):
    _el(_el(parent, "Appearance"), "color", _vec(color))


def _offset_frame(components, name, translation, orientation=(0.0, 0.0, 0.0), parent=".."):
    f = _el(components, "PhysicalOffsetFrame", name=name)
    _el(f, "socket_parent", parent)
    _el(f, "translation", _vec(translation))
    _el(f, "orientation", _vec(orientation))
    return f


def _geometry(frame, kind, name, **props):
    g = _el(_el(frame, "attached_geometry"), kind, name=name)
    _el(g, "socket_frame", "..")
    for k, v in props.items():
        _el(g, k, v)
    _appearance(g, BODY_COLOR)


def _body(bodies, body):
    e = _el(bodies, "Body", name=body.name)
    comps = _el(e, "components")
    for i, sh in enumerate(body.shapes):
        a, b = np.asarray(sh.a, float), np.asarray(sh.b, float)
        tag = f"{body.name}_shape{i}"
        if sh.kind == "sphere":
            _geometry(_offset_frame(comps, tag, a), "Sphere", f"{tag}_sphere", radius=repr(sh.radius))
        elif sh.kind == "box":
            _geometry(_offset_frame(comps, tag, (a + b) / 2), "Brick", f"{tag}_brick",
                      half_lengths=_vec(np.abs(b - a) / 2))
        else:                                   # capsule: a cylinder along y and two end spheres
            _geometry(_offset_frame(comps, tag, (a + b) / 2, _orientation_y_to(b - a)), "Cylinder",
                      f"{tag}_cylinder", radius=repr(sh.radius),
                      half_height=repr(float(np.linalg.norm(b - a) / 2)))
            for end, p in (("a", a), ("b", b)):
                _geometry(_offset_frame(comps, f"{tag}_{end}", p), "Sphere", f"{tag}_{end}_sphere",
                          radius=repr(sh.radius))
    _el(e, "mass", repr(float(body.mass)))
    _el(e, "mass_center", "0 0 0")
    _el(e, "inertia", _vec(tuple(body.inertia) + (0.0, 0.0, 0.0)))


def _orientation_y_to(d) -> tuple[float, float, float]:
    """Body-fixed x-y-z angles of a rotation taking +y onto direction d (an offset frame's
    `orientation`)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    y = np.array([0.0, 1.0, 0.0])
    axis, c = np.cross(y, d), float(y @ d)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + s * K + (1 - c) * K @ K                  # Rodrigues
    return tuple(float(v) for v in euler_angles(R, np.eye(3)))


def _joint(joints, j):
    e = _el(joints, "CustomJoint", name=j.name)
    parent = "ground" if j.parent is None else j.parent
    _el(e, "socket_parent_frame", f"{parent}_offset")
    _el(e, "socket_child_frame", f"{j.child}_offset")
    coords = _el(e, "coordinates")
    for c in j.coordinates:
        ce = _el(coords, "Coordinate", name=c.name)
        _el(ce, "default_value", repr(float(c.default)))
        _el(ce, "range", _vec(c.range))
        _el(ce, "clamped", "false")
    frames = _el(e, "frames")
    _offset_frame(frames, f"{parent}_offset", j.parent_pos,
                  parent="/ground" if j.parent is None else f"/bodyset/{parent}")
    _offset_frame(frames, f"{j.child}_offset", j.child_pos, parent=f"/bodyset/{j.child}")
    st = _el(e, "SpatialTransform")
    rot = [np.array(c.axis) for c in j.rotations]
    for k, axis in enumerate(rot + _complement(rot)):
        _transform_axis(st, f"rotation{k + 1}", axis, j.rotations[k].name if k < len(j.rotations) else None)
    for k in range(3):
        coord = j.translations[k] if j.translations else None
        _transform_axis(st, f"translation{k + 1}", coord.axis if coord else np.eye(3)[k],
                        coord.name if coord else None)


def _complement(axes) -> list[np.ndarray]:
    """Unit axes completing 1 or 2 independent axes to 3 (the unused, zero rotations)."""
    out = list(axes)
    for e in np.eye(3):
        if len(out) == 3:
            break
        v = e - sum((e @ u) * u for u in _orthonormal(out))
        if np.linalg.norm(v) > 1e-6:
            out.append(v / np.linalg.norm(v))
    return out[len(axes):]


def _orthonormal(axes):
    basis = []
    for a in axes:
        v = a - sum((a @ u) * u for u in basis)
        basis.append(v / np.linalg.norm(v))
    return basis


def _transform_axis(st, name, axis, coordinate):
    t = _el(st, "TransformAxis", name=name)
    _el(t, "coordinates", coordinate or "")
    _el(t, "axis", _vec(axis))
    if coordinate:
        _el(_el(t, "LinearFunction", name="function"), "coefficients", "1 0")


def _muscle_head(forces, kind, m):
    """The <kind> element of muscle m with its controls and path."""
    e = _el(forces, kind, name=m.name)
    _el(e, "min_control", "0")
    _el(e, "max_control", "1")
    points = _el(_el(_el(e, "GeometryPath", name="path"), "PathPointSet"), "objects")
    for k, v in enumerate(m.via):
        p = _el(points, "PathPoint", name=f"{m.name}-P{k + 1}")
        _el(p, "socket_parent_frame", f"/bodyset/{v.body}")
        _el(p, "location", _vec(v.pos))
    return e


def _millard_muscle(forces, m, tendon):
    """A Millard2012EquilibriumMuscle with `simkit.muscle.elastic`'s parameters."""
    e = _muscle_head(forces, "Millard2012EquilibriumMuscle", m)
    _el(e, "max_isometric_force", repr(float(m.fmax)))
    _el(e, "optimal_fiber_length", repr(float(m.l_opt)))
    _el(e, "tendon_slack_length", repr(float(m.l_slack)))
    _el(e, "pennation_angle_at_optimal", repr(math.radians(m.pennation_deg)))
    _el(e, "max_contraction_velocity", repr(millard.V_MAX))
    _el(e, "ignore_tendon_compliance", "true" if tendon == "inextensible" else "false")
    _el(e, "ignore_activation_dynamics", "true")
    _el(e, "fiber_damping", repr(millard.DAMPING))
    _el(e, "minimum_activation", "0")
    _el(e, "maximum_pennation_angle", repr(millard.MAX_PENNATION))
    _el(_el(e, "ActiveForceLengthCurve", name=f"{m.name}_ActiveForceLengthCurve"),
        "minimum_value", repr(millard.ACTIVE["ylow"]))


def _muscle(forces, m, tendon):
    e = _muscle_head(forces, "RigidTendonMuscle", m)
    _el(e, "max_isometric_force", repr(float(m.fmax)))
    _el(e, "optimal_fiber_length", repr(float(m.l_opt)))
    _el(e, "tendon_slack_length", repr(float(m.l_slack)))
    _el(e, "pennation_angle_at_optimal", "0")
    _el(e, "max_contraction_velocity", repr(float(curves.V_MAX)))
    expressions = hill_expressions(tendon)
    for prop, key in (("active_force_length_curve", "active"),
                      ("passive_force_length_curve", "passive"),
                      ("force_velocity_curve", "velocity")):
        if expressions[key] is None:
            _el(_el(e, "Constant", name=prop), "value", "0")
        else:
            f = _el(e, "ExpressionBasedFunction", name=prop)
            _el(f, "expression", expressions[key])
            _el(f, "variables", "x")

