"""Our own TOML format for bipeds, start states, controllers and gaits.

Each document names its kind in a `format` key (`FORMATS`); its other keys are the fields of
the schema dataclass, nested tables for nested dataclasses, arrays for tuples (a knot is
`[phase, value]`); a key left out takes the schema's default. Two tables may instead be a
string naming another file: a gait's `biped` (a built-in biped name such as "bipV2", or a path
ending in .toml, relative to the gait file) and a controller's `start` (a state TOML file).
A start state's `joints` is a table keyed by joint name, in the biped's joint order. A gait's
`actuation` names what drives its joints: "torque" (the default), a built-in muscle set or a
muscle-set file (relative to the gait file). A gait's `[controller]` table names its kind
(`kind = "reflex"`; none: "simbicon", the SimBiCon `Controller`): each kind, a controller
family's configuration type, registers how its table reads and writes
(`register_controller_kind`, `KINDS`).

Reading checks unknown keys, types and values (numbers finite), and that a gait's controller
names only joints its biped has; problems raise FormatError(path, None, key path, problem).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import tomli_w

from gaits import builtin
from gaits.errors import FormatError, MusclegaitError
from gaits import reflex
from gaits.schema import (ACTUATION_MODES, BIARTICULAR_MODES, DISTRIBUTIONS, JOINT_TYPES,
                          MAX_MUSCLE_DELAY, MILLARD_TENDONS, SHAPE_KINDS, STANCES, STATE_STANCES,
                          TENDON_MODELS,
                          Biped, Body, Component, ConState, Controller, Feedback, Gait, GaitState,
                          Joint, JointActuation, Muscle, MuscleSet, PDGain, Shape, Trajectory,
                          breadth_first, resolve_joint)

FORMATS = {Biped: "musclegait-biped/1", GaitState: "musclegait-state/1",
           Controller: "musclegait-controller/1", Gait: "musclegait-gait/1",
           MuscleSet: "musclegait-muscles/1"}
AXIS_COUNT = {"ball": 2, "hinge": 1, "universal": 2}
LIMIT_COUNT = {"ball": 6, "hinge": 2, "universal": 4}


def read_biped(path) -> Biped:
    return read(path, Biped)


def read_state(path) -> GaitState:
    return read(path, GaitState)


def read_controller(path) -> Controller:
    return read(path, Controller)


def read_gait(path) -> Gait:
    return read(path, Gait)


def read(path, cls):
    """The `cls` document (Biped, GaitState, Controller, Gait or MuscleSet) in TOML file `path`."""
    path = Path(path)
    return parse(load_toml(path), cls, path)


def load_toml(path) -> dict:
    """The parsed TOML of `path`; FormatError when it cannot be read, is not UTF-8 text or is
    not TOML."""
    path = Path(path)
    try:
        return tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(path, None, None, f"not valid TOML: {exc}") from None


def read_text(path, what: str = "the file") -> str:
    """The text of a UTF-8 file (TOML files are UTF-8); FormatError when it cannot be read or
    is not UTF-8 text, naming the first bad byte's line (`what` names the file in the message)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FormatError(path, None, None, f"cannot read {what}: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise FormatError(path, line, None, f"not UTF-8 text (byte 0x{data[exc.start]:02x}); "
                                            f"save {what} as UTF-8") from None


def parse(data: dict, cls, path):
    """A `cls` document from parsed TOML `data` of file `path` (its `format` key checked)."""
    data = dict(data)
    kind = data.pop("format", None)
    if kind != FORMATS[cls]:
        raise FormatError(path, None, "format", f"expected {FORMATS[cls]!r}, got {kind!r}")
    out = _from_toml(cls, data, "", Path(path))
    if cls is Gait:
        out = _with_actuation_file(out, Path(path))
    return out


def from_toml(cls, data: dict, path) -> object:
    """A `cls` document from already-parsed TOML `data` (no `format` key), checked as `read` does."""
    return _from_toml(cls, data, "", Path(path))


def dumps(obj, *, header: str = "", biped_ref: str | None = None) -> str:
    """TOML text of a Biped, GaitState, Controller or Gait, after `header` as comment lines.
    A gait's biped is written as the reference `biped_ref` if given, else inline."""
    data = {"format": FORMATS[type(obj)], **_to_toml(type(obj), obj)}
    if biped_ref is not None:
        data["biped"] = biped_ref
    comments = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    return comments + _compact(tomli_w.dumps(data))


def write(obj, path, *, header: str = "", biped_ref: str | None = None) -> Path:
    """Write `dumps(obj, ...)` to `path` atomically (a temporary file renamed over it)."""
    path = Path(path)
    text = dumps(obj, header=header, biped_ref=biped_ref)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("x", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


# ------------------------------------------------------------------ dataclass <-> TOML values

def _to_toml(tp, value):
    if dataclasses.is_dataclass(tp):
        hints, out = typing.get_type_hints(tp), {}
        for f in dataclasses.fields(tp):
            v = getattr(value, f.name)
            if not _is_default(f, v):
                own = FIELD_WRITERS.get((tp, f.name))
                out[f.name] = own(v) if own else _to_toml(hints[f.name], v)
        return out
    args = typing.get_args(tp)
    if typing.get_origin(tp) is types.UnionType:            # X | None
        return _to_toml(args[0], value)
    if _named(tp):
        return {name: _to_toml(_named(tp), item) for name, item in value}
    if typing.get_origin(tp) is tuple:
        return [_to_toml(t, v) for t, v in zip(_item_types(args, len(value)), value)]
    return value


def _is_default(f: dataclasses.Field, value) -> bool:
    if f.default is not dataclasses.MISSING:
        return value == f.default
    return f.default_factory is not dataclasses.MISSING and value == f.default_factory()


def _named(tp):
    """For tuple[tuple[str, X], ...] (entries named by a string, written as a table): X."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and args[1:] == (...,):
        inner = typing.get_args(args[0])
        if typing.get_origin(args[0]) is tuple and len(inner) == 2 and inner[0] is str:
            return inner[1]
    return None


def _item_types(args, n):
    return args[:1] * n if args[1:] == (...,) else args


def _from_toml(tp, value, where: str, path: Path):
    return _reader(tp)(value, where, path)


def _fail(path: Path, where: str, problem: str) -> FormatError:
    return FormatError(path, None, where or "(document)", problem)


@functools.cache
def _reader(tp):
    """The conversion of a TOML value to type `tp`, worked out once per type: reader(value,
    where, path). (Introspecting the types per value made reading fWalk and muscle-56 take
    50 ms; worked out once, 20 ms.)"""
    if dataclasses.is_dataclass(tp):
        return _dataclass_reader(tp)
    args = typing.get_args(tp)
    if typing.get_origin(tp) is types.UnionType:            # X | None
        return _reader(args[0])
    if _named(tp):
        return _named_reader(_reader(_named(tp)))
    if typing.get_origin(tp) is tuple:
        if args[1:] == (...,):
            return _array_reader(_reader(args[0]))
        return _fixed_array_reader(tuple(_reader(t) for t in args))
    if tp is float:
        return _read_float
    return _scalar_reader(tp)


def _named_reader(item):
    def read_named(value, where, path):
        if not isinstance(value, dict):
            raise _fail(path, where, "expected a table of named entries")
        return tuple((k, item(v, f"{where}.{k}", path)) for k, v in value.items())
    return read_named


def _array_reader(item):
    def read_array(value, where, path):
        if not isinstance(value, list):
            raise _fail(path, where, "expected an array")
        return tuple(item(v, f"{where}[{i}]", path) for i, v in enumerate(value))
    return read_array


def _fixed_array_reader(items):
    def read_fixed_array(value, where, path):
        if not isinstance(value, list):
            raise _fail(path, where, "expected an array")
        if len(items) != len(value):
            raise _fail(path, where, f"expected an array of {len(items)} items, got {len(value)}")
        return tuple(item(v, f"{where}[{i}]", path) for i, (item, v) in enumerate(zip(items, value)))
    return read_fixed_array


def _read_float(value, where, path):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):                  # TOML has nan and inf
            raise _fail(path, where, f"must be a finite number, got {value!r}")
        return float(value)
    raise _fail(path, where, f"expected {_TYPE_NAMES[float]}, got {value!r}")


def _scalar_reader(tp):
    def read_scalar(value, where, path):
        if isinstance(value, tp) and not (tp is int and isinstance(value, bool)):
            return value
        raise _fail(path, where, f"expected {_TYPE_NAMES[tp]}, got {value!r}")
    return read_scalar


_TYPE_NAMES = {float: "a number", int: "an integer", str: "a string", bool: "true or false",
               dict: "a table"}


def _dataclass_reader(cls):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    required = [name for name, f in fields.items()
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    hints = typing.get_type_hints(cls)
    readers = {name: FIELD_READERS.get((cls, name)) or _reader(hints[name]) for name in fields}

    def read_dataclass(value, where, path):
        if isinstance(value, str) and cls in FILE_REFERENCES:
            return FILE_REFERENCES[cls](value, where, path)
        if not isinstance(value, dict):
            raise _fail(path, where, "expected a table")
        key = (lambda name: f"{where}.{name}" if where else name)
        for name in value:
            if name not in fields:
                raise FormatError(path, None, key(name),
                                  f"unknown key (expected one of: {', '.join(fields)})")
        for name in required:
            if name not in value:
                raise FormatError(path, None, key(name), "missing")
        obj = cls(**{name: readers[name](v, key(name), path) for name, v in value.items()})
        problem = CHECKS[cls](obj) if cls in CHECKS else None
        if problem:
            raise FormatError(path, None, key(problem[0]), problem[1])
        return obj
    return read_dataclass


def _biped_reference(ref: str, where: str, path: Path) -> Biped:
    if ref.endswith(".toml"):
        return read_biped(path.parent / ref)
    try:
        return read_biped(builtin.biped_path(ref))
    except MusclegaitError as exc:
        raise FormatError(path, None, where, str(exc)) from None


def _state_reference(ref: str, where: str, path: Path) -> GaitState:
    return read_state(path.parent / ref)


FILE_REFERENCES = {Biped: _biped_reference, GaitState: _state_reference}


def _with_actuation_file(gait: Gait, path: Path) -> Gait:
    """The gait with its actuation's muscle-set file (relative to the gait file) as a path
    from the working folder; a file that is not there is one line."""
    if not gait.actuation.endswith(".toml"):
        return gait
    muscles = path.parent / gait.actuation
    if not muscles.is_file():
        raise FormatError(path, None, "actuation", f"no muscle-set file {muscles} (a path is "
                                                   f"relative to the gait file)")
    return dataclasses.replace(gait, actuation=str(muscles))


# ------------------------------------------------------------------ controller kinds

@dataclass(frozen=True)
class ControllerKind:
    """How a gait file's `[controller]` table of one `kind` becomes a controller and back.
    read(table, tables) -> the controller, from the table without its `kind` key; write(
    controller, tables) -> that table; check(controller, biped, tables) -> (key, problem) or
    None, what the gait's biped lacks (the key from the gait document: "controller.pd[0].joint").
    `tables` (`Tables`) converts dataclasses as this module does. A MusclegaitError that read
    raises becomes the file's FormatError."""
    name: str
    type: type
    read: Callable
    write: Callable
    check: Callable | None = None


DEFAULT_KIND = "simbicon"              # a [controller] table without `kind`: written without it too
KINDS: dict[str, ControllerKind] = {}


def register_controller_kind(name: str, controller_type: type, read: Callable, write: Callable,
                             check: Callable | None = None) -> None:
    """Read a gait file's `[controller]` table whose `kind = name` as a `controller_type`, and
    write one back (see ControllerKind)."""
    KINDS[name] = ControllerKind(name, controller_type, read, write, check)


def kind_of(controller) -> ControllerKind:
    """The registered kind of a controller (by its type); one line for a type none registered."""
    for base in type(controller).__mro__:
        for kind in KINDS.values():
            if kind.type is base:
                return kind
    raise MusclegaitError(f"a gait file cannot name {type(controller).__name__} controllers (no "
                          f"kind registered for it; kinds: {', '.join(KINDS)})")


class Tables:
    """What a controller kind reads and writes with: this module's checked conversion of a
    dataclass (the schema's, or the kind's own) from and to a TOML table, and the checks of a
    SimBiCon controller or a start state against the gait's biped."""

    def __init__(self, path: Path):
        self.path = path

    def read(self, cls, value, key: str = "controller"):
        """A `cls` read from the TOML `value` at `key` of the gait document."""
        return _from_toml(cls, value, key, self.path)

    @staticmethod
    def write(cls, value) -> dict:
        return _to_toml(cls, value)

    @staticmethod
    def check(value, biped: Biped):
        """(key, problem) or None: a Controller or a GaitState (a controller's `start`) that
        names joints the biped lacks."""
        if isinstance(value, Controller):
            return _controller_problem(value, biped)
        return None if value is None else _start_problem(value, biped)


def _read_controller_table(value, where: str, path: Path):
    """A gait's controller from its `[controller]` table, by the table's kind."""
    if not isinstance(value, dict):
        raise _fail(path, where, "expected a table")
    table = dict(value)
    name = table.pop("kind", DEFAULT_KIND)
    if not isinstance(name, str) or name not in KINDS:
        raise FormatError(path, None, f"{where}.kind", f"must be {' or '.join(KINDS)} (got {name!r})")
    other = next((k for k in table if k in KINDS and k != name), None)
    if other:                      # e.g. [controller.reflex] under a SimBiCon controller
        raise FormatError(path, None, f"{where}.{other}", f"the settings of a {other} controller; "
                                                          f"set {where}.kind = \"{other}\"")
    try:
        return KINDS[name].read(table, Tables(path))
    except FormatError:
        raise
    except MusclegaitError as exc:
        raise FormatError(path, None, None, str(exc)) from None


def _write_controller_table(controller) -> dict:
    kind = kind_of(controller)
    table = kind.write(controller, Tables(Path()))
    return table if kind.name == DEFAULT_KIND else {"kind": kind.name, **table}


FIELD_READERS = {(Gait, "controller"): _read_controller_table}     # (dataclass, field) -> reader
FIELD_WRITERS = {(Gait, "controller"): _write_controller_table}


# ------------------------------------------------------------------ value checks

def _check_shape(s: Shape):
    if s.kind not in SHAPE_KINDS:
        return "kind", f"expected one of {', '.join(SHAPE_KINDS)}, got {s.kind!r}"
    if s.kind != "box" and s.radius <= 0:
        return "radius", "must be > 0"


def _check_body(b: Body):
    if b.mass <= 0:
        return "mass", "must be > 0"
    if min(b.inertia) <= 0:
        return "inertia", "the principal moments must be > 0"
    if b.friction < 0:
        return "friction", "must be >= 0"
    if not 0 <= b.restitution <= 1:
        return "restitution", "must be in [0, 1]"


def _zero(v) -> bool:
    return not any(v)


def _check_joint(j: Joint):
    if j.type not in JOINT_TYPES:
        return "type", f"expected one of {', '.join(JOINT_TYPES)}, got {j.type!r}"
    if len(j.axes) != AXIS_COUNT[j.type]:
        return "axes", f"a {j.type} joint has {AXIS_COUNT[j.type]} axes"
    for i, axis in enumerate(j.axes):
        if _zero(axis):
            return f"axes[{i}]", f"joint {j.name!r}: a zero axis has no direction"
    if len(j.limits) not in (0, LIMIT_COUNT[j.type]):
        return "limits", f"a {j.type} joint has {LIMIT_COUNT[j.type]} limits (or none)"
    problem = limits_problem(j.limits)
    if problem:
        return "limits", f"joint {j.name!r}: {problem}"


def limits_problem(limits) -> str | None:
    """The first (lo, hi) pair of joint limits with lo > hi, said in one line; else None."""
    for i in range(0, len(limits) - 1, 2):
        lo, hi = limits[i], limits[i + 1]
        if lo > hi:
            return f"the lower limit is above the upper one in pair {i // 2 + 1} ({lo:g} > {hi:g})"
    return None


def _check_state_value(g: GaitState):
    if _zero(g.root_quat):
        return "root_quat", "a zero quaternion is no orientation"
    for name, js in g.joints:
        if _zero(js.quat):
            return f"joints.{name}.quat", "a zero quaternion is no orientation"


def _check_pd(g: PDGain):
    for key in ("kp", "kd", "max_torque"):
        if getattr(g, key) < 0:
            return key, f"joint {g.joint!r}: must be >= 0 (got {getattr(g, key):g}): a negative " \
                        f"gain pushes away from the target"
    if min(g.scale) < 0:
        return "scale", f"joint {g.joint!r}: must be >= 0 per axis (got {list(g.scale)})"


def _check_feedback(f: Feedback):
    if _zero(f.axis):
        return "axis", "a zero projection axis has no direction"
    if f.d_min > f.d_max:
        return "d_min", f"d_min > d_max ({f.d_min:g} > {f.d_max:g})"
    if f.v_min > f.v_max:
        return "v_min", f"v_min > v_max ({f.v_min:g} > {f.v_max:g})"


def _check_biped(b: Biped):
    if not b.armature >= 0:
        return "armature", "must be >= 0 (kg m^2)"
    names = [body.name for body in b.bodies]
    if not names or names[0] != b.root:
        return "bodies", f"the root {b.root!r} must be the first body"
    if len(set(names)) < len(names):
        return "bodies", "body names must be unique"
    children = {}
    for i, j in enumerate(b.joints):
        for side in ("parent", "child"):
            if getattr(j, side) not in names:
                return f"joints[{i}].{side}", f"biped has no body {getattr(j, side)!r}"
        if j.child == b.root:
            return f"joints[{i}].child", f"the root {b.root!r} may not have a parent"
        if j.child in children:
            return f"joints[{i}].child", f"body {j.child!r} already has a parent ({children[j.child]})"
        children[j.child] = j.name
    order = [j.name for j in breadth_first(b.root, b.joints)]
    if len(order) != len(names) - 1:
        return "joints", f"every body must be connected to the root {b.root!r} by the joints"
    if order != [j.name for j in b.joints]:
        return "joints", f"must be in breadth-first order from the root: {', '.join(order)}"


def _check_knots(knots):
    return any(b[0] <= a[0] for a, b in zip(knots, knots[1:]))


def _check_component(c: Component):
    if _zero(c.axis):
        return "axis", "a zero rotation axis has no direction"
    if _check_knots(c.knots):
        return "knots", "phases must increase"
    if c.reverse_on not in (None, *STANCES):
        return "reverse_on", f"expected {' or '.join(STANCES)}, got {c.reverse_on!r}"


def _check_trajectory(t: Trajectory):
    if _check_knots(t.strength):
        return "strength", "phases must increase"
    if any(v < 0 for _, v in t.strength):
        return "strength", f"trajectory {t.joint!r}: strengths must be >= 0 (a negative one " \
                           f"turns the joint's torque around)"


def _check_state(s: ConState):
    if s.duration <= 0:
        return "duration", "must be > 0"
    if s.transition not in ("footDown", "timeUp"):
        return "transition", f"expected footDown or timeUp, got {s.transition!r}"
    if s.stance not in STATE_STANCES:
        return "stance", f"expected left, right, reverse or same, got {s.stance!r}"
    for name in ("d_traj_x", "d_traj_z", "v_traj_x", "v_traj_z"):
        if _check_knots(getattr(s, name)):
            return name, "phases must increase"


def _check_controller(c: Controller):
    if [s.index for s in c.states] != list(range(len(c.states))):
        return "states", "state indices must be 0, 1, 2, ... in order"
    if not 0 <= c.start_state < len(c.states):
        return "start_state", f"no state {c.start_state}"
    if c.starting_stance not in STANCES:
        return "starting_stance", f"expected left or right, got {c.starting_stance!r}"
    if c.stance_hip_max_velocity < 0:
        return "stance_hip_max_velocity", f"must be >= 0 rad/s (got {c.stance_hip_max_velocity:g})"
    for s in c.states:                   # -1, the default: state 0 (SimBiCon's setFSMStateTo)
        if not -1 <= s.next_state < len(c.states):
            return f"states[{s.index}].next_state", f"no state {s.next_state} (the states: " \
                f"{', '.join(map(str, range(len(c.states))))}; -1 or none given: state 0)"


def _check_gait(g: Gait):
    """The actuation is torque, a built-in muscle set or a muscle-set file; the controller names
    only the biped's joints (its kind's check)."""
    if g.actuation != "torque" and g.actuation.lower() not in map(str.lower, builtin.MUSCLE_SETS) \
            and not g.actuation.endswith(".toml"):
        return "actuation", f"expected torque, a muscle set ({', '.join(builtin.MUSCLE_SETS)}) or a " \
                            f"muscle-set .toml file, got {g.actuation!r}"
    kind = kind_of(g.controller)
    return kind.check(g.controller, g.biped, Tables(Path())) if kind.check else None


def _controller_problem(con: Controller, biped: Biped):
    """A SimBiCon controller may name only the biped's joints (and 'root')."""
    joints = [j.name for j in biped.joints]
    for i, gain in enumerate(con.pd):
        if gain.joint != "root" and gain.joint not in joints:
            return f"controller.pd[{i}].joint", f"biped {biped.name!r} has no joint {gain.joint!r}"
    for i, state in enumerate(con.states):
        for k, t in enumerate(state.trajectories):
            for stance in STANCES:
                target = resolve_joint(t.joint, stance)
                if t.joint != "root" and target not in joints:
                    return (f"controller.states[{i}].trajectories[{k}].joint",
                            f"{t.joint!r} names joint {target!r}, which biped {biped.name!r} lacks")
    return None if con.start is None else _start_problem(con.start, biped)


def _start_problem(start: GaitState, biped: Biped):
    joints = [j.name for j in biped.joints]
    if [name for name, _ in start.joints] != joints:
        return "controller.start.joints", f"expected the joints of biped {biped.name!r} in " \
                                          f"order: {', '.join(joints)}"


def _check_muscle(m: Muscle):
    if len(m.via) < 2:
        return "via", f"muscle {m.name!r} needs at least 2 via points, has {len(m.via)}"
    for key in ("fmax", "l_opt", "l_slack"):
        if not getattr(m, key) > 0:
            return key, f"muscle {m.name!r}: must be > 0 (got {getattr(m, key)!r})"
    if m.delay is not None and not 0 <= m.delay <= MAX_MUSCLE_DELAY:
        return "delay", f"muscle {m.name!r}: must be in [0, {MAX_MUSCLE_DELAY:g}] s (got " \
                        f"{m.delay:g}): longer than any neural loop of a walking person, and " \
                        f"each muscle buffers delay/dt steps of excitation"
    problem = via_problem(m.via)
    if problem:
        return "via", f"muscle {m.name!r}: {problem}"
    if m.fast_twitch is not None and not 0 <= m.fast_twitch <= 1:
        return "fast_twitch", f"muscle {m.name!r}: must be in [0, 1]"
    if m.tendon is not None and m.tendon not in TENDON_MODELS:
        return "tendon", f"muscle {m.name!r}: expected one of {', '.join(TENDON_MODELS)}, got {m.tendon!r}"
    if not 0 <= m.pennation_deg < 90:
        return "pennation_deg", f"muscle {m.name!r}: must be in [0, 90) degrees (got " \
                                f"{m.pennation_deg:g}): at 90 the fibres pull across the tendon"


def via_problem(via, first: int = 0) -> str | None:
    """Two consecutive via points at one place of one body (a segment of no length has no
    direction: the path's force would be NaN), said in one line; else None. `first`: the
    index of via[0] in its muscle."""
    for i, (a, b) in enumerate(zip(via, via[1:]), first):
        if a.body == b.body and a.pos == b.pos:
            return f"via points {i} and {i + 1} coincide (on {a.body!r} at {list(a.pos)})"
    return None


def _check_actuation(a: JointActuation):
    if a.mode not in ACTUATION_MODES:
        return "mode", f"joint {a.joint!r}: expected one of {', '.join(ACTUATION_MODES)}, got {a.mode!r}"
    if not (a.stiffness >= 0 and a.damping >= 0):
        return "stiffness", f"joint {a.joint!r}: stiffness and damping must be >= 0"
    if any(d not in (0, 1, 2) for d in a.torque_dofs):
        return "torque_dofs", f"joint {a.joint!r}: DOF indices are 0, 1 or 2"


def _check_muscle_set(s: MuscleSet):
    names = [m.name for m in s.muscles]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        return "muscles", f"muscle names must be unique ({', '.join(dup)} repeated)"
    joints = [a.joint for a in s.actuation]
    dup = sorted({n for n in joints if joints.count(n) > 1})
    if dup:
        return "actuation", f"joint {dup[0]!r} is listed twice"
    if s.default not in ACTUATION_MODES:
        return "default", f"expected one of {', '.join(ACTUATION_MODES)}, got {s.default!r}"
    if s.biarticular not in BIARTICULAR_MODES:
        return "biarticular", f"expected one of {', '.join(BIARTICULAR_MODES)}, got {s.biarticular!r}"
    if s.tendon not in TENDON_MODELS:
        return "tendon", f"expected one of {', '.join(TENDON_MODELS)}, got {s.tendon!r}"
    for m in s.muscles:
        if m.pennation_deg and s.tendon_of(m) not in MILLARD_TENDONS:
            return "muscles", f"muscle {m.name!r}: pennation_deg {m.pennation_deg:g} needs a " \
                              f"tendon of {' or '.join(MILLARD_TENDONS)} (the {s.tendon_of(m)} " \
                              f"tendon's muscle has no pennation)"
    if s.distribution not in DISTRIBUTIONS:
        return "distribution", f"expected one of {', '.join(DISTRIBUTIONS)}, got {s.distribution!r}"
    if not s.joint_damping >= 0:
        return "joint_damping", "must be >= 0"


CHECKS = {Shape: _check_shape, Body: _check_body, Joint: _check_joint, Biped: _check_biped,
          GaitState: _check_state_value, PDGain: _check_pd, Feedback: _check_feedback,
          Component: _check_component, Trajectory: _check_trajectory, ConState: _check_state,
          Controller: _check_controller, Gait: _check_gait, Muscle: _check_muscle,
          JointActuation: _check_actuation, MuscleSet: _check_muscle_set}

register_controller_kind(DEFAULT_KIND, Controller, lambda table, tables: tables.read(Controller, table),
                         lambda con, tables: tables.write(Controller, con),
                         lambda con, biped, tables: tables.check(con, biped))
register_controller_kind("reflex", reflex.ReflexController, reflex.read_table, reflex.write_table,
                         reflex.check_table)


# ------------------------------------------------------------------ layout

# tomli_w puts every array item on its own line; join arrays of numbers, and arrays of such
# arrays, onto one line when it stays within 100 characters. (tomli_w writes strings on one
# line, so a line holding only a number and a comma is always an array item.)
_NUMBERS = re.compile(r"\[\n(?: *[-+0-9.eEinfa]+,\n)+ *\]")
_ROWS = re.compile(r"\[\n(?: *\[[^\n\"\[]*\],\n)+ *\]")


def _compact(text: str) -> str:
    for pattern in (_NUMBERS, _ROWS):
        def join(m, text=text):
            items = [item.strip().rstrip(",") for item in m.group(0)[2:].splitlines()[:-1]]
            line = "[" + ", ".join(items) + "]"
            column = m.start() - text.rfind("\n", 0, m.start()) - 1
            return line if column + len(line) <= 100 else m.group(0)
        text = pattern.sub(join, text)
    return text
