"""An OpenSim 4 model file (.osim XML) read into plain records with xml.etree (no OpenSim).

What a gait model of the gait2392 family uses is read: bodies (mass, centre of mass, inertia),
CustomJoints and PinJoints (their offset frames, coordinates and spatial transforms), and the
muscles (Millard2012EquilibriumMuscle, Thelen2003Muscle) with their path points (fixed,
conditional, moving). What cannot be imported stops the import with one line naming it (a
joint or muscle type, wrapping surfaces, constraints, a missing body); what is left out on
purpose (markers, contact geometry, other forces, display meshes) is listed in `dropped`.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from storage.interop.osim_import.functions import Function, floats, read_function

JOINT_TYPES = ("CustomJoint", "PinJoint")
MUSCLE_TYPES = ("Millard2012EquilibriumMuscle", "Thelen2003Muscle")
POINT_TYPES = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")
GROUND = "ground"
MIN_VERSION = 40000           # OpenSim 4's layout (offset frames inside joints, sockets)


@dataclass(frozen=True)
class Body:
    name: str
    mass: float
    com: np.ndarray               # (3,) in the body frame (OpenSim axes: x forward, y up, z right)
    inertia: np.ndarray           # (6,) Ixx Iyy Izz Ixy Ixz Iyz about the centre of mass


@dataclass(frozen=True)
class Coordinate:
    name: str
    default: float
    range: tuple[float, float]
    locked: bool = False


@dataclass(frozen=True)
class TransformAxis:
    name: str                     # rotation1..3, translation1..3
    coordinate: str | None        # the coordinate driving it, None = a constant
    axis: np.ndarray              # (3,) unit, in the joint's parent frame
    function: Function


@dataclass(frozen=True)
class Joint:
    name: str
    type: str
    parent: str                   # a body name or GROUND
    child: str
    parent_offset: np.ndarray     # (3,) the joint frame's origin in the parent body frame
    child_offset: np.ndarray      # (3,) ... in the child body frame
    coordinates: tuple[Coordinate, ...]
    rotations: tuple[TransformAxis, ...]
    translations: tuple[TransformAxis, ...]


@dataclass(frozen=True)
class PathPoint:
    name: str
    type: str                     # POINT_TYPES
    body: str
    location: np.ndarray          # (3,) body frame
    coordinate: str | None = None           # conditional: the coordinate it depends on
    range: tuple[float, float] | None = None    # conditional: where it is active
    moving: tuple[tuple[str, Function], ...] = ()   # moving: (coordinate, function) for x, y, z


@dataclass(frozen=True)
class Muscle:
    name: str
    type: str
    fmax: float
    l_opt: float
    l_slack: float
    pennation: float              # rad, at l_opt
    v_max: float                  # l_opt / s
    points: tuple[PathPoint, ...]
    rigid_tendon: bool = False    # ignore_tendon_compliance
    properties: dict = field(default_factory=dict)   # curve and damping settings given


@dataclass(frozen=True)
class Document:
    name: str
    gravity: np.ndarray
    credits: str
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    muscles: tuple[Muscle, ...]
    dropped: tuple[str, ...]      # what the file has that is left out, one line each

    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)


def read_document(path) -> Document:
    """The Document of the .osim file at `path`; MusclegaitError naming what stops it."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise MusclegaitError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ET.ParseError as exc:
        raise MusclegaitError(f"{path}: not an OpenSim model (not XML: {exc})") from None
    model = root.find("Model")
    if root.tag != "OpenSimDocument" or model is None:
        raise MusclegaitError(f"{path}: not an OpenSim model (no OpenSimDocument/Model)")
    version = root.get("Version", "0")
    if not version.isdigit() or int(version) < MIN_VERSION:
        raise MusclegaitError(f"{path}: OpenSim file version {version}: only OpenSim 4 models "
                              f"(Version >= {MIN_VERSION}) are read; open and save it in OpenSim 4")
    dropped: list[str] = []
    bodies = _bodies(model, path)
    names = {b.name for b in bodies} | {GROUND}
    joints = _joints(model, names, path)
    coords = {c.name: j.name for j in joints for c in j.coordinates}
    muscles = _forces(model, names, coords, path, dropped)
    _refuse_constraints(model, path)
    _note_dropped(model, dropped)
    return Document(model.get("name", path.stem), floats(model.findtext("gravity") or "0 -9.80665 0", "gravity"),
                    " ".join((model.findtext("credits") or "").split()), bodies, joints, muscles,
                    tuple(dropped))


def _children(e, tag) -> list:
    """The child elements of e's `tag` element (none if it has none)."""
    found = e.find(tag)
    return [] if found is None else list(found)


def _objects(model, set_tag) -> list:
    return _children(model, f"{set_tag}/objects")


def _bodies(model, path) -> tuple[Body, ...]:
    out = []
    for e in _objects(model, "BodySet"):
        name = e.get("name")
        if e.tag != "Body":
            raise MusclegaitError(f"{path}: body {name!r}: unsupported body type {e.tag}")
        where = f"{path}: body {name!r}"
        inertia = floats(e.findtext("inertia"), f"{where}: inertia")
        if len(inertia) == 3:
            inertia = np.concatenate((inertia, np.zeros(3)))
        if len(inertia) != 6:
            raise MusclegaitError(f"{where}: inertia has {len(inertia)} numbers, expected 6")
        out.append(Body(name, float(floats(e.findtext("mass"), f"{where}: mass")[0]),
                        floats(e.findtext("mass_center"), f"{where}: mass_center"), inertia))
    if not out:
        raise MusclegaitError(f"{path}: the model has no bodies")
    return tuple(out)


def _frame_body(socket: str, bodies, where) -> str:
    """The body a frame path names: /bodyset/NAME, /ground, or a bare body name."""
    name = socket.rstrip("/").rsplit("/", 1)[-1]
    if name not in bodies:
        raise MusclegaitError(f"{where}: no body {name!r} in the model (it names {socket!r})")
    return name


def _joint_frame(e, socket_tag, bodies, where):
    """(body, offset (3,)) of a joint's parent or child frame: an offset frame in its <frames>
    (no rotation: our joint frames keep the bodies' axes) or a body itself."""
    socket = (e.findtext(socket_tag) or "").strip()
    frames = {f.get("name"): f for f in _children(e, "frames")}
    frame = frames.get(socket.rstrip("/").rsplit("/", 1)[-1])
    if frame is None:
        return _frame_body(socket, bodies, where), np.zeros(3)
    if frame.tag != "PhysicalOffsetFrame":
        raise MusclegaitError(f"{where}: unsupported frame type {frame.tag}")
    orientation = floats(frame.findtext("orientation") or "0 0 0", f"{where}: orientation")
    if np.any(orientation != 0):
        raise MusclegaitError(f"{where}: frame {frame.get('name')!r} is rotated "
                              f"({' '.join(map(str, orientation))} rad): unsupported (a joint "
                              f"frame here keeps its body's axes)")
    parent = _frame_body(frame.findtext("socket_parent") or "", bodies, where)
    return parent, floats(frame.findtext("translation") or "0 0 0", f"{where}: translation")


def _joints(model, bodies, path) -> tuple[Joint, ...]:
    out = []
    for e in _objects(model, "JointSet"):
        name = e.get("name")
        where = f"{path}: joint {name!r}"
        if e.tag not in JOINT_TYPES:
            raise MusclegaitError(f"{where}: unsupported joint type {e.tag} (supported: "
                                  f"{', '.join(JOINT_TYPES)})")
        parent, p_off = _joint_frame(e, "socket_parent_frame", bodies, where)
        child, c_off = _joint_frame(e, "socket_child_frame", bodies, where)
        coords = tuple(_coordinate(c, where) for c in _children(e, "coordinates"))
        if e.tag == "PinJoint":             # one rotation about the joint frame's z
            if len(coords) != 1:
                raise MusclegaitError(f"{where}: a PinJoint has one coordinate")
            rot = (TransformAxis("rotation1", coords[0].name, np.array([0.0, 0.0, 1.0]),
                                 Function("LinearFunction", (1.0, 0.0))),)
            tr = ()
        else:
            st = e.find("SpatialTransform")
            if st is None:
                raise MusclegaitError(f"{where}: a CustomJoint without a SpatialTransform")
            axes = [_transform_axis(t, {c.name for c in coords}, where) for t in st]
            rot = tuple(a for a in axes if a.name.startswith("rotation"))
            tr = tuple(a for a in axes if a.name.startswith("translation"))
        out.append(Joint(name, e.tag, parent, child, p_off, c_off, coords, rot, tr))
    return tuple(out)


def _coordinate(e, where) -> Coordinate:
    name = e.get("name")
    rng = floats(e.findtext("range") or "-3.14159 3.14159", f"{where}: coordinate {name!r}: range")
    return Coordinate(name, float(floats(e.findtext("default_value") or "0", where)[0]),
                      (float(rng[0]), float(rng[1])),
                      (e.findtext("locked") or "false").strip() == "true")


def _transform_axis(e, coords, where) -> TransformAxis:
    names = (e.findtext("coordinates") or "").split()
    axis_where = f"{where}: {e.get('name')}"
    if len(names) > 1:
        raise MusclegaitError(f"{axis_where}: driven by {len(names)} coordinates ({' '.join(names)}): "
                              f"unsupported (one coordinate per transform axis)")
    if names and names[0] not in coords:
        raise MusclegaitError(f"{axis_where}: no coordinate {names[0]!r} in the joint")
    axis = floats(e.findtext("axis"), f"{axis_where}: axis")
    if len(axis) != 3 or np.linalg.norm(axis) == 0:
        raise MusclegaitError(f"{axis_where}: the axis needs 3 numbers, not all 0")
    fn = next((c for c in e if c.tag not in ("coordinates", "axis")), None)
    function = Function("Constant", (0.0,)) if fn is None and not names else read_function(fn, axis_where)
    return TransformAxis(e.get("name"), names[0] if names else None, axis / np.linalg.norm(axis), function)


def _forces(model, bodies, coords, path, dropped) -> tuple[Muscle, ...]:
    out, other = [], {}
    for e in _objects(model, "ForceSet"):
        if "Muscle" not in e.tag:
            other[e.tag] = other.get(e.tag, 0) + 1
            continue
        where = f"{path}: muscle {e.get('name')!r}"
        if e.tag not in MUSCLE_TYPES:
            raise MusclegaitError(f"{where}: unsupported muscle type {e.tag} (supported: "
                                  f"{', '.join(MUSCLE_TYPES)})")
        if (e.findtext("appliesForce") or "true").strip() == "false":
            dropped.append(f"muscle {e.get('name')}: appliesForce is false (left out)")
            continue
        out.append(_muscle(e, bodies, coords, where))
    for tag, n in other.items():
        dropped.append(f"{n} {tag} (not a muscle: left out)")
    return tuple(out)


def _number(e, tag, where, default=None) -> float:
    text = e.findtext(tag)
    if text is None:
        if default is None:
            raise MusclegaitError(f"{where}: no {tag}")
        return default
    return float(floats(text, f"{where}: {tag}")[0])


def _muscle(e, bodies, coords, where) -> Muscle:
    path_el = e.find("GeometryPath")
    if path_el is None:
        raise MusclegaitError(f"{where}: no GeometryPath")
    wraps = path_el.find("PathWrapSet/objects")
    if wraps is not None and len(wraps):
        raise MusclegaitError(f"{where}: wraps over {', '.join(w.findtext('wrap_object') or '?' for w in wraps)}: "
                              f"wrapping surfaces are unsupported (paths are straight between via points)")
    points = tuple(_point(p, bodies, coords, f"{where}: {p.get('name')}")
                   for p in _children(path_el, "PathPointSet/objects"))
    if len(points) < 2:
        raise MusclegaitError(f"{where}: a path needs 2 or more points, it has {len(points)}")
    props = {c.tag: c for c in e if c.tag.endswith("Curve") and len(c)}
    props.update({t: e.findtext(t) for t in ("fiber_damping", "default_activation", "activation_time_constant",
                                            "deactivation_time_constant", "FmaxTendonStrain",
                                            "FmaxMuscleStrain", "KshapeActive", "KshapePassive",
                                            "Af", "Flen") if e.find(t) is not None})
    return Muscle(e.get("name"), e.tag, _number(e, "max_isometric_force", where),
                  _number(e, "optimal_fiber_length", where), _number(e, "tendon_slack_length", where),
                  _number(e, "pennation_angle_at_optimal", where, 0.0),
                  _number(e, "max_contraction_velocity", where, 10.0), points,
                  (e.findtext("ignore_tendon_compliance") or "false").strip() == "true", props)


def _point(p, bodies, coords, where) -> PathPoint:
    if p.tag not in POINT_TYPES:
        raise MusclegaitError(f"{where}: unsupported path point type {p.tag} (supported: "
                              f"{', '.join(POINT_TYPES)})")
    body = _frame_body(p.findtext("socket_parent_frame") or p.findtext("body") or "", bodies, where)
    if p.tag == "MovingPathPoint":
        moving = []
        for axis in "xyz":
            coord = _coordinate_name(p.findtext(f"socket_{axis}_coordinate"), coords, where)
            moving.append((coord, read_function(next(iter(p.find(f"{axis}_location")), None), f"{where}: {axis}_location")))
        return PathPoint(p.get("name"), p.tag, body, np.array([f(0.0) for _, f in moving], float),
                         moving=tuple(moving))
    location = floats(p.findtext("location"), f"{where}: location")
    if p.tag == "ConditionalPathPoint":
        rng = floats(p.findtext("range"), f"{where}: range")
        return PathPoint(p.get("name"), p.tag, body, location,
                         _coordinate_name(p.findtext("socket_coordinate"), coords, where),
                         (float(rng[0]), float(rng[1])))
    return PathPoint(p.get("name"), p.tag, body, location)


def _coordinate_name(socket, coords, where) -> str:
    name = (socket or "").rstrip("/").rsplit("/", 1)[-1]
    if name not in coords:
        raise MusclegaitError(f"{where}: no coordinate {name!r} in the model")
    return name


def _refuse_constraints(model, path) -> None:
    for c in _objects(model, "ConstraintSet"):
        enforced = (c.findtext("isEnforced") or "true").strip() == "true" and \
            (c.findtext("isDisabled") or "false").strip() != "true"
        if enforced:
            raise MusclegaitError(f"{path}: constraint {c.get('name')!r} ({c.tag}): constraints are "
                                  f"unsupported (every coordinate here is independent)")


def _note_dropped(model, dropped) -> None:
    for set_tag, what in (("MarkerSet", "markers"), ("ContactGeometrySet", "contact geometries"),
                          ("ProbeSet", "probes"), ("ControllerSet", "controllers")):
        n = len(_objects(model, set_tag))
        if n:
            dropped.append(f"{n} {what} (left out)")
    meshes = sum(1 for _ in model.iter("Mesh"))
    if meshes:
        dropped.append(f"{meshes} display meshes (left out: the bodies get simple shapes)")
