"""The bodies and joints of an OpenSim model (`document.Document`) as our Biped.

Axes: OpenSim's x forward, y up, z right are our z, y, -x (`ours`). Our body frames sit at the
centres of mass with the OpenSim bodies' axes (their inertias must be diagonal there), so a point
r of OpenSim body b is ours(r - com_b), and at the reference pose (every coordinate 0) every body
is oriented as in OpenSim at its default pose with zero coordinates.

Joints, from their spatial transforms (OpenSim's rotation1..3 about axes of the parent frame,
applied in order, each after the ones before: R = R(u1, c1) R(u2, c2) R(u3, c3)):
    three rotations, each its own coordinate        ball (swing1 = u1, twist = u3)
    two rotations                                   universal (b = u1 the parent's, a = u2)
    one rotation                                    hinge about u1
    a rotation and translations that are functions  hinge about the fixed axis that fits the
      of its coordinate (gait2392's knee)           motion best (`fitted_hinge`), reported
    the ground's joint, three rotations and three   the free root
      translations
A coordinate driving its axis through s c with s = -1 runs along -u. Constant translations move
the joint; constant rotations, rotations through other functions, and joints with no rotation
are refused in one line.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import Biped, Body, Joint, Shape, breadth_first
from storage.interop.opensim_coords import rotation
from storage.interop.osim_import.document import GROUND, Document
from storage.interop.osim_import.document import Joint as OsimJoint

FIT_SAMPLES = 200             # coordinate values the fitted hinge is fitted on
INERTIA_TOL = 1e-9            # kg m^2: products of inertia above this are refused
CAPSULE_RADIUS = 0.12         # of a limb's length: a limb's display and collision capsule
TORSO_RADIUS = 0.15           # m: the torso's sphere, at its centre of mass
ROOT_RADIUS = 0.1             # m: the root's (pelvis's) sphere
SPHERE_RADIUS = 0.04          # m: a body with no child joint other than the torso
TOE_RADIUS = 0.01             # m: the toes' contact sphere
FOOT_WIDTH = 0.4              # of the heel-to-mtp length: the contact box's width
# kg m^2 of rotor inertia on every joint DOF (`Biped.armature`): gait2392's toes (0.2 kg,
# 1e-4 kg m^2) bounce on their contact sphere at the 0.5 ms explicit step without it (the
# torque fWalk diverges at its first toe strike, 0.17 s); 0.0005 is the least that walks
ARMATURE = 0.002
SOLE = (0.005, 0.08)          # m: the plausible heights of a foot's frame above its sole
DEFAULT_SOLE = 0.02           # m: ... used when the model's default pose gives none


def ours(v) -> np.ndarray:
    """OpenSim (x forward, y up, z right) -> ours (x left, y up, z forward): (-z, y, x)."""
    v = np.asarray(v, float)
    return np.stack((-v[..., 2], v[..., 1], v[..., 0]), axis=-1)


@dataclass(frozen=True)
class JointMap:
    """How one of our joints reads OpenSim coordinates: its coordinate names in q's order and
    each one's rotation axis (ours, the parent frame; ball: all three, applied in order)."""
    joint: str
    type: str                     # free | ball | universal | hinge
    coordinates: tuple[str, ...]
    axes: tuple[tuple[float, float, float], ...]
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)   # free: the root's CoM from its OpenSim origin, our axes


@dataclass(frozen=True)
class Skeleton:
    biped: Biped
    maps: tuple[JointMap, ...]    # the root first, then our joints in breadth-first order
    notes: tuple[str, ...]        # what is approximated, one line each


def skeleton(doc: Document) -> Skeleton:
    """Our Biped of `doc` (see the module's docstring), named as the model."""
    notes: list[str] = []
    root_joint = _root_joint(doc)
    root = root_joint.child
    bodies = {b.name: b for b in doc.bodies}
    for b in doc.bodies:
        if np.abs(b.inertia[3:]).max() > INERTIA_TOL:
            raise MusclegaitError(f"body {b.name!r}: products of inertia {b.inertia[3:].tolist()}: "
                                  f"unsupported (the body's axes must be its principal axes)")
    joints, maps = [], {root: _root_map(root_joint, bodies[root].com)}
    for oj in doc.joints:
        if oj is root_joint:
            continue
        if oj.parent == GROUND:
            raise MusclegaitError(f"joint {oj.name!r}: a second joint to the ground: unsupported")
        joint, jmap, note = _joint(oj, bodies)
        joints.append(joint)
        maps[oj.name] = jmap
        notes += note
    _check_tree(doc, root, joints)
    ordered = breadth_first(root, joints)
    feet = _feet(doc)
    shapes, sole_notes = _shapes(doc, ordered, root, feet, root_joint)
    notes += sole_notes
    ours_bodies = [Body(b.name, b.mass, _principal(b.inertia), shapes.get(b.name, ()))
                   for b in [bodies[root]] + [bodies[j.child] for j in ordered]]
    biped = Biped(doc.name, root, (0.0, 0.0, 0.0), tuple(ours_bodies), tuple(ordered),
                  armature=ARMATURE, feet=feet)
    notes += (f"every joint: {ARMATURE:g} kg m^2 of armature (the light toes at the explicit step)",)
    biped = _standing(biped)
    return Skeleton(biped, (maps[root],) + tuple(maps[j.name] for j in ordered), tuple(notes))


def _principal(inertia) -> tuple[float, float, float]:
    """Our (Ixx, Iyy, Izz) of OpenSim's diagonal (about x forward, y up, z right)."""
    return float(inertia[2]), float(inertia[1]), float(inertia[0])


def _root_joint(doc: Document) -> OsimJoint:
    to_ground = [j for j in doc.joints if j.parent == GROUND]
    if len(to_ground) != 1:
        raise MusclegaitError(f"the model has {len(to_ground)} joints to the ground; one free "
                              f"joint to its root body is supported")
    j = to_ground[0]
    free = (len([r for r in j.rotations if r.coordinate]) == 3 and
            len([t for t in j.translations if t.coordinate]) == 3 and
            all(a.function.identity_slope == 1.0 for a in j.rotations + j.translations))
    if not free or np.any(j.parent_offset != 0) or np.any(j.child_offset != 0):
        raise MusclegaitError(f"joint {j.name!r}: the ground's joint must be free (three rotations "
                              f"and three translations, each its own coordinate, no offsets)")
    return j


def _root_map(j: OsimJoint, com) -> JointMap:
    return JointMap(j.name, "free", tuple(a.coordinate for a in j.rotations + j.translations),
                    tuple(_tuple(ours(a.axis)) for a in j.rotations + j.translations),
                    _tuple(ours(com)))


def _joint(oj: OsimJoint, bodies) -> tuple[Joint, JointMap, list[str]]:
    where = f"joint {oj.name!r}"
    for r in oj.rotations:
        if r.coordinate is None and not r.function.is_zero:
            raise MusclegaitError(f"{where}: {r.name} is a constant rotation: unsupported")
    active = [r for r in oj.rotations if r.coordinate is not None]
    if not active:
        raise MusclegaitError(f"{where}: no rotation (a weld): unsupported")
    if len({r.coordinate for r in active}) < len(active):
        raise MusclegaitError(f"{where}: one coordinate drives two rotations: unsupported")
    moving = [t for t in oj.translations if t.coordinate is not None]
    offset = sum((t.function(0.0) * t.axis for t in oj.translations if t.coordinate is None),
                 np.zeros(3))
    if moving and (len(active) != 1 or any(t.coordinate != active[0].coordinate for t in moving)):
        raise MusclegaitError(f"{where}: translations driven by coordinates: supported only as "
                              f"functions of a hinge's own coordinate (a knee)")
    axes = []
    for r in active:
        slope = r.function.identity_slope
        if slope is None:
            raise MusclegaitError(f"{where}: {r.name} follows {r.coordinate} through a "
                                  f"{r.function.kind}: unsupported (a coordinate must drive its "
                                  f"rotation directly)")
        axes.append(ours(slope * r.axis))
    coords = {c.name: c for c in oj.coordinates}
    ranges = [coords[r.coordinate].range for r in active]
    parent_com, child_com = bodies[oj.parent].com, bodies[oj.child].com
    p_at, c_at, notes = oj.parent_offset + offset, oj.child_offset, []
    if moving:
        hinge, d, note = fitted_hinge(oj, active[0], moving)
        p_at, c_at = p_at + hinge, c_at - d
        notes.append(note)
    jtype = {1: "hinge", 2: "universal", 3: "ball"}[len(active)]
    if jtype == "ball":
        _check_orthonormal(axes, where)
        sign = float(np.sign(np.cross(axes[0], axes[2]) @ axes[1]))   # our swing2 = +-u2
        (lo2, hi2) = ranges[1] if sign > 0 else (-ranges[1][1], -ranges[1][0])
        limits = (*ranges[0], lo2, hi2, *ranges[2])
        jaxes = (axes[0], axes[2])
    elif jtype == "universal":
        if abs(axes[0] @ axes[1]) > 1 - 1e-9:
            raise MusclegaitError(f"{where}: two parallel rotation axes: unsupported")
        limits, jaxes = (*ranges[1], *ranges[0]), (axes[1], axes[0])   # (a, b) = (u2, u1)
    else:
        limits, jaxes = tuple(ranges[0]), (axes[0],)
    joint = Joint(oj.name, jtype, oj.parent, oj.child, _tuple(ours(p_at - parent_com)),
                  _tuple(ours(c_at - child_com)), tuple(_tuple(a) for a in jaxes),
                  tuple(float(v) for v in limits))
    return joint, JointMap(oj.name, jtype, tuple(r.coordinate for r in active),
                           tuple(_tuple(a) for a in axes)), notes


def _tuple(v) -> tuple[float, float, float]:
    return tuple(float(x) + 0.0 for x in v)


def _check_orthonormal(axes, where):
    if abs(axes[0] @ axes[1]) > 1e-6 or abs(axes[1] @ axes[2]) > 1e-6 or abs(axes[0] @ axes[2]) > 1e-6:
        raise MusclegaitError(f"{where}: the three rotation axes are not orthogonal: unsupported")


def fitted_hinge(oj: OsimJoint, rot, moving) -> tuple[np.ndarray, np.ndarray, str]:
    """The fixed hinge standing in for a rotation whose child also translates with its
    coordinate c: the point h (parent joint frame) and the offset d with the child's joint frame
    at h + R(u, c) d, least squares over FIT_SAMPLES values of c across its range (linear in
    h, d). Returns (h, d, the note saying the fit's worst and rms error)."""
    coord = next(c for c in oj.coordinates if c.name == rot.coordinate)
    c = np.linspace(*coord.range, FIT_SAMPLES)
    slope = rot.function.identity_slope
    R = rotation([rot.axis], (slope * c)[:, None])                      # (N, 3, 3)
    target = sum(t.function(c)[:, None] * t.axis for t in moving)      # (N, 3) parent frame
    A = np.concatenate((np.broadcast_to(np.eye(3), R.shape), R), axis=2).reshape(-1, 6)
    x, *_ = np.linalg.lstsq(A, target.reshape(-1), rcond=None)
    error = np.linalg.norm((A @ x).reshape(-1, 3) - target, axis=1)
    note = (f"joint {oj.name}: its translations along {rot.coordinate} become a fixed hinge "
            f"axis (least squares over {np.degrees(coord.range[0]):.0f}..{np.degrees(coord.range[1]):.0f} deg): "
            f"the child's frame off by {1000 * error.max():.1f} mm at worst, "
            f"{1000 * np.sqrt((error ** 2).mean()):.1f} mm rms")
    return x[:3], x[3:], note


def _check_tree(doc: Document, root: str, joints) -> None:
    children = {}
    for j in joints:
        if j.child in children or j.child == root:
            raise MusclegaitError(f"body {j.child!r} has two parent joints: closed loops are unsupported")
        children[j.child] = j
    order = breadth_first(root, joints)
    if len(order) != len(doc.bodies) - 1:
        missing = sorted({b.name for b in doc.bodies} - {root} - {j.child for j in order})
        raise MusclegaitError(f"bodies not connected to the root {root!r}: {', '.join(missing)}")


def _feet(doc: Document) -> tuple[str, str]:
    """[left, right] foot bodies: OpenSim's calcn_l and calcn_r (gait2392, Rajagopal)."""
    names = {b.name for b in doc.bodies}
    for feet in (("calcn_l", "calcn_r"), ("foot_l", "foot_r")):
        if set(feet) <= names:
            return feet
    raise MusclegaitError("no foot bodies: expected calcn_l and calcn_r (or foot_l and foot_r)")


def _shapes(doc, joints, root, feet, root_joint) -> tuple[dict, list[str]]:
    """Each body's shapes (our frames): a foot's contact box from its heel (its frame's origin)
    to its toes' joint, as wide as FOOT_WIDTH of that, its bottom on the sole; the toes' sphere
    on the sole at twice their centre of mass forward; limbs a capsule from their joint to
    their child's; the torso and end bodies a sphere at their centre of mass."""
    bodies = {b.name: b for b in doc.bodies}
    by_parent = {}
    for j in joints:
        by_parent.setdefault(j.parent, []).append(j)
    height, note = _sole_heights(doc, root_joint, feet)
    out, notes = {}, [note] if note else []
    for name, b in bodies.items():
        com = b.com
        kids = by_parent.get(name, [])
        own = next((j for j in joints if j.child == name), None)
        if name in feet:
            toe = kids[0] if kids else None
            length = _os_point(toe.parent_pos, com)[0] if toe else 0.15
            sole = -height[name]
            lo = ours(np.array([0.0, sole, -FOOT_WIDTH * length / 2]) - com)
            hi = ours(np.array([length, sole + 0.02, FOOT_WIDTH * length / 2]) - com)
            out[name] = (Shape("box", _tuple(np.minimum(lo, hi)), _tuple(np.maximum(lo, hi))),)
        elif own is not None and own.parent in feet:
            sole = -height[name]
            tip = np.array([2 * com[0], sole + TOE_RADIUS, com[2]])
            out[name] = (Shape("sphere", _tuple(ours(tip - com)), radius=TOE_RADIUS),)
        elif name == "torso" or not kids or name == root:
            radius = {"torso": TORSO_RADIUS, root: ROOT_RADIUS}.get(name, SPHERE_RADIUS)
            out[name] = (Shape("sphere", (0.0, 0.0, 0.0), radius=radius),)
        else:
            a, b_ = np.array(own.child_pos), np.array(kids[0].parent_pos)
            length = float(np.linalg.norm(b_ - a))
            out[name] = (Shape("capsule", _tuple(a), _tuple(b_), CAPSULE_RADIUS * length),)
    return out, notes


def _os_point(ours_point, com) -> np.ndarray:
    """The OpenSim body-frame point of our CoM-frame point."""
    p = np.asarray(ours_point, float)
    return np.array([p[2], p[1], -p[0]]) + com


def _sole_heights(doc, root_joint, feet) -> tuple[dict, str | None]:
    """Each foot body's and its toes' frame height above the ground in the model's default pose
    (the root at its default height, every other coordinate 0): where its sole is. Outside SOLE,
    DEFAULT_SOLE under the foot (and the note saying so)."""
    up = max(root_joint.translations, key=lambda t: t.axis[1])
    ty = next(c for c in root_joint.coordinates if c.name == up.coordinate)
    origin = {root_joint.child: np.array([0.0, ty.default, 0.0])}
    pending = [j for j in doc.joints if j is not root_joint]
    while pending:
        for j in [j for j in pending if j.parent in origin]:
            t = sum((a.function(0.0) * a.axis for a in j.translations), np.zeros(3))
            origin[j.child] = origin[j.parent] + j.parent_offset + t - j.child_offset
            pending.remove(j)
    toes = {j.child: j.parent for j in doc.joints if j.parent in feet}
    heights = {f: float(origin[f][1]) for f in feet}
    note = None
    if not all(SOLE[0] <= h <= SOLE[1] for h in heights.values()):
        note = (f"the default pose puts the feet {', '.join(f'{h:.3f}' for h in heights.values())} m "
                f"above the ground: the soles are set {DEFAULT_SOLE} m under the foot frames")
        heights = {f: DEFAULT_SOLE for f in feet}
    for t, f in toes.items():
        heights[t] = heights[f] + float(origin[t][1] - origin[f][1])
    return heights, note


def _standing(biped: Biped) -> Biped:
    """The biped with its root where the reference pose stands its lowest contact point on
    y = 0 (every body at the identity: positions add along the tree)."""
    pos = {biped.root: np.zeros(3)}
    for j in biped.joints:
        pos[j.child] = pos[j.parent] + np.array(j.parent_pos) - np.array(j.child_pos)
    low = []
    for f in biped.feet:
        for s in biped.body(f).shapes:
            low.append(pos[f][1] + min(s.a[1], s.b[1]))
    for b in biped.bodies:
        for s in b.shapes:
            if s.kind == "sphere" and b.name not in biped.feet:
                low.append(pos[b.name][1] + s.a[1] - s.radius)
    return replace(biped, root_position=(0.0, -float(min(low)), 0.0))
