"""Readers of SimBiCon 1.5's own files: `.rbs` (bodies and the articulated figure), `.sbc`
(controller) and `.rs` (reduced character state); see SimBiCon notes (docs/simbicon.md) §2.

Lexical rules (SimBiCon notes §2.0): lines are read one by one (at most 195 characters), trimmed;
blank lines and lines starting with `#` are skipped; a line's keyword is the first entry of the
format's keyword table that prefixes it, the rest of the line holds the arguments. A line that
matches no keyword is skipped as the original does ("Ignoring input line"), and so reported: a
`ReadNote` warning `file:line: ignored: text`; so is a body left to the original's default mass
or inertia (1 kg, 1 1 1), which the original takes silently. A keyword out of place, a wrong
argument count or a bad value raises `FormatError(path, line, keyword, problem)`.
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

from gaits.errors import FormatError
from gaits.schema import (MAX_MUSCLE_DELAY, STANCES, STATE_STANCES, Biped, Body, Component,
                          ConState, Controller, Feedback, GaitState, Joint, JointActuation,
                          JointState, Muscle, MuscleSet, PDGain, Shape, Trajectory, ViaPoint,
                          breadth_first, resolve_joint)
from gaits.toml_io import limits_problem, via_problem

MAX_LINE = 195


class ReadNote(UserWarning):
    """What a reader let pass where SimBiCon does: `what` is "ignored: <the line>" or
    "default: ..."; the message is `file:line: what`. `import-simbicon` prints each one
    (`--strict` makes it an error)."""

    def __init__(self, path, line: int, what: str):
        self.path, self.line, self.what = str(path), line, what
        super().__init__(f"{self.path}:{line}: {what}")


# Keyword tables in the original's matching order (RBUtils.cpp, ConUtils.cpp), less '#'.
RBS_KEYWORDS = (
    "RigidBody", "/End", "A_RigidBody", "mesh", "mass", "moi", "colour", "root",
    "ArticulatedFigure", "child", "parent", "/ArticulatedFigure", "name", "Joint", "/Joint",
    "jointPPos", "jointCPos", "CDP_Sphere", "CDP_Capsule", "CDP_Plane", "static", "position",
    "orientation", "velocity", "angularVelocity", "frictionCoefficient",
    "restitutionCoefficient", "minBoundingSphere", "hingeJoint", "jointLimits", "universalJoint",
    "ballInSocketJoint", "CDP_Box", "planar", "ODEGroundParameters", "softBody",
    # the muscle extension of the report's code (t-bonis/SimBiCon bipV2M.rbs, SimBiCon notes §7)
    "Muscle", "/Muscle", "maxForce", "optimalLength", "slackLength", "delay", "actuationType")
ACTUATION_TYPES = ("torque", "muscle")
SBC_KEYWORDS = (
    "PDParams", "/PDParams", "ConState", "/ConState", "nextState", "description", "transitionOn",
    "stateStance", "startingStance", "startAtState", "loadCharacterState", "time", "trajectory",
    "/trajectory", "baseTrajectory", "/baseTrajectory", "rotationAxis",
    "reverseTargetAngleOnStance", "feedbackProjectionAxis", "feedback", "/feedback", "cd", "cv",
    "loadRBFile", "loadController", "component", "/component", "strengthTrajectory",
    "/strengthTrajectory", "characterFrameRelative", "stanceHipDamping", "stanceHipMaxVelocity",
    "dMin", "dMax", "vMin", "vMax", "dTrajX", "/dTrajX", "dTrajZ", "/dTrajZ", "vTrajX",
    "/vTrajX", "vTrajZ", "/vTrajZ", "rootPredictiveTorqueScale", "minFeedback", "maxFeedback")

JOINT_KEYWORDS = {"ballInSocketJoint": "ball", "hingeJoint": "hinge", "universalJoint": "universal"}
AXIS_COUNTS = {"ball": (6, 9), "hinge": (3,), "universal": (6,)}
LIMIT_COUNTS = {"ball": 6, "hinge": 2, "universal": 4}
# Body keywords that a musclegait biped cannot represent (it starts from the reference pose,
# every body dynamic and 3D); in a free `RigidBody` block they are read and dropped with it.
UNSUPPORTED_IN_BIPED = ("static", "planar", "orientation", "velocity", "angularVelocity",
                        "CDP_Plane")
BODY_ARGS = {"mesh": None, "colour": 4, "static": 0, "planar": 0, "position": 3,
             "orientation": 4, "velocity": 3, "angularVelocity": 3, "ODEGroundParameters": 2,
             "CDP_Plane": 6}   # keywords read only for their argument count (None: any text)


class _Lines:
    """The significant lines of one file as (line number, keyword or None, arguments)."""

    def __init__(self, path, keywords=()):
        self.path, self.keywords, self.n = Path(path), keywords, 0
        try:
            text = self.path.read_text(encoding="latin-1")
        except OSError as exc:
            raise FormatError(path, None, None, f"cannot read the file: {exc.strerror}") from None
        self._lines = iter(text.removesuffix("\n").split("\n"))

    def __iter__(self):
        return self

    def __next__(self):
        for raw in self._lines:
            self.n += 1
            if len(raw.rstrip("\r")) > MAX_LINE:
                raise self.error(None, f"line longer than {MAX_LINE} characters")
            line = raw.strip()
            if line and not line.startswith("#"):
                for kw in self.keywords:
                    if line.startswith(kw):
                        return self.n, kw, line[len(kw):].strip()
                return self.n, None, line
        raise StopIteration

    def block(self, start: str, end: str):
        """The lines up to the one with keyword `end`, which is consumed."""
        opened = self.n
        for item in self:
            if item[1] == end:
                return
            yield item
        raise FormatError(self.path, opened, start, f"no {end} before the end of the file")

    def error(self, keyword, problem):
        return FormatError(self.path, self.n, keyword, problem)

    def skip(self, text):
        self.note(self.n, f"ignored: {text}")

    def note(self, line: int, what: str):
        warnings.warn(ReadNote(self.path, line, what))

    def numbers(self, keyword, args, *counts, kind=float):
        tokens = args.split()
        if counts == (0,) and tokens:
            raise self.error(keyword, f"takes no arguments, got {args!r}")
        if len(tokens) not in counts:
            expected = " or ".join(map(str, counts))
            raise self.error(keyword, f"expected {expected} numbers, got {len(tokens)}")
        try:
            values = tuple(kind(t) + kind(0) for t in tokens)     # + 0 turns -0.0 into 0.0
        except ValueError:
            raise self.error(keyword, f"not a number in {args!r}") from None
        if not all(map(math.isfinite, values)):
            raise self.error(keyword, f"not a finite number in {args!r}")
        return values

    def number(self, keyword, args, kind=float):
        return self.numbers(keyword, args, 1, kind=kind)[0]

    def word(self, keyword, args, choices=None):
        if len(args.split()) != 1 or (choices and args not in choices):
            expect = " | ".join(choices) if choices else "one name"
            raise self.error(keyword, f"expected {expect}, got {args!r}")
        return args

    def unit(self, keyword, vector):
        norm = math.sqrt(sum(c * c for c in vector))
        if norm == 0:
            raise self.error(keyword, "the axis is zero")
        return tuple(c / norm + 0.0 for c in vector)

    def positive(self, keyword, value, what):
        if value <= 0:
            raise self.error(keyword, f"{what} must be > 0, got {value}")
        return value

    def once(self, keyword, fields: dict, field: str):
        if field in fields:
            raise self.error(keyword, f"a second {keyword} here")

    def unexpected(self, keyword, where):
        return self.error(keyword, f"unexpected inside {where}")


# ---------------------------------------------------------------------------------- .rbs

def read_rbs(path) -> Biped:
    """The articulated figure of a `.rbs` file as a Biped named after the file. Bodies and joints
    are in breadth-first order from the root (bodies[i + 1] is joints[i].child); free
    `RigidBody` blocks (ground, props) are checked and left out."""
    return _read_rbs(path)[0]


def read_rbs_muscles(path) -> MuscleSet | None:
    """The `Muscle … /Muscle` blocks and joints' `actuationType` of a `.rbs` file (the report's
    muscle extension, SimBiCon notes §7) as a MuscleSet named after the file, or None if it has none.
    Joints without an `actuationType` line are torque-driven."""
    _, muscles, actuation = _read_rbs(path)
    if not muscles:
        return None
    return MuscleSet(name=Path(path).stem, muscles=tuple(muscles),
                     actuation=tuple(JointActuation(j, mode) for j, mode in actuation.items()))


def _read_rbs(path):
    r = _Lines(path, RBS_KEYWORDS)
    bodies: dict[str, tuple[Body, tuple]] = {}      # name -> (body, position)
    figure = None
    for n, kw, args in r:
        if kw in ("RigidBody", "A_RigidBody"):
            body, position = _read_body(r, kw)
            if kw == "A_RigidBody":
                if body.name in bodies:
                    raise FormatError(r.path, n, kw, f"a second body named {body.name!r}")
                bodies[body.name] = (body, position)
        elif kw == "ArticulatedFigure":
            if figure:
                raise r.error(kw, "a second ArticulatedFigure (musclegait reads one)")
            figure = _read_figure(r, bodies)
        elif kw:
            raise r.unexpected(kw, "the file (top level)")
        else:
            r.skip(args)
    if figure is None:
        raise FormatError(r.path, None, "ArticulatedFigure", "the file has no ArticulatedFigure")
    root, joints, muscles, actuation = figure
    order = [root] + [j.child for j in joints]
    loose = [name for name in bodies if name not in order]
    if loose:
        raise FormatError(r.path, None, "A_RigidBody",
                          f"{', '.join(loose)} not connected to the figure's root {root!r}")
    biped = Biped(name=r.path.stem, root=root, root_position=bodies[root][1],
                  bodies=tuple(bodies[name][0] for name in order), joints=joints)
    return biped, muscles, actuation


def _read_body(r: _Lines, block: str):
    f = {"name": None, "mass": 1.0, "inertia": (1.0, 1.0, 1.0), "friction": 1.5,
         "restitution": 0.8}                         # the original's defaults (RBProperties)
    shapes, position, opened, given = [], (0.0, 0.0, 0.0), r.n, set()
    for n, kw, args in r.block(block, "/End"):
        given.add(kw)
        if kw == "name":
            f["name"] = r.word(kw, args)
        elif kw == "mass":
            f["mass"] = r.positive(kw, r.number(kw, args), "the mass")
        elif kw == "moi":
            f["inertia"] = r.numbers(kw, args, 3)
            if min(f["inertia"]) <= 0:
                raise r.error(kw, "the principal moments of inertia must be > 0")
        elif kw == "CDP_Sphere":
            v = r.numbers(kw, args, 4)
            shapes.append(Shape("sphere", v[:3], radius=r.positive(kw, v[3], "the radius")))
        elif kw == "CDP_Capsule":
            v = r.numbers(kw, args, 7)
            shapes.append(Shape("capsule", v[:3], v[3:6], r.positive(kw, v[6], "the radius")))
        elif kw == "CDP_Box":
            v = r.numbers(kw, args, 6)
            shapes.append(Shape("box", v[:3], v[3:]))
        elif kw == "frictionCoefficient":
            f["friction"] = r.number(kw, args)
            if f["friction"] < 0:
                raise r.error(kw, "the friction coefficient must be >= 0")
        elif kw == "restitutionCoefficient":
            f["restitution"] = r.number(kw, args)
            if not 0 <= f["restitution"] <= 1:
                raise r.error(kw, "the restitution coefficient must be in [0, 1]")
        elif kw in BODY_ARGS:
            if block == "A_RigidBody" and kw in UNSUPPORTED_IN_BIPED:
                raise r.error(kw, "not supported in a musclegait biped")
            if BODY_ARGS[kw] is not None:
                values = r.numbers(kw, args, BODY_ARGS[kw])
                position = values if kw == "position" else position
        elif kw:
            raise r.unexpected(kw, block)
        else:
            r.skip(args)
    if block == "A_RigidBody":
        if f["name"] is None:
            raise r.error(block, "the body has no name")
        for kw, default in (("mass", "1 kg"), ("moi", "1 1 1 kg m^2")):
            if kw not in given:
                r.note(opened, f"default: body {f['name']!r} has no {kw} line: {default}, as in "
                               "SimBiCon")
    return Body(shapes=tuple(shapes), **f), position


def _read_figure(r: _Lines, bodies: dict):
    root, joints, parents = None, [], {}             # parents: child body -> joint name
    muscles, actuation = [], {}                      # actuation: joint name -> mode
    for n, kw, args in r.block("ArticulatedFigure", "/ArticulatedFigure"):
        if kw == "root":
            if root:
                raise r.error(kw, "the figure already has a root")
            root = _body_name(r, kw, args, bodies)
        elif kw in JOINT_KEYWORDS:
            joint, mode = _read_joint(r, kw, args, bodies, parents)
            if any(j.name == joint.name for j in joints):
                raise r.error(kw, f"a second joint named {joint.name!r}")
            parents[joint.child] = joint.name
            joints.append(joint)
            if mode is not None:
                actuation[joint.name] = mode
        elif kw == "Muscle":
            muscle = _read_muscle(r, bodies)
            if any(m.name == muscle.name for m in muscles):
                raise r.error(kw, f"a second muscle named {muscle.name!r}")
            muscles.append(muscle)
        elif kw:
            raise r.unexpected(kw, "ArticulatedFigure")
        elif args.split()[0].endswith("Joint"):
            raise r.error(args.split()[0], "unknown joint type; expected one of "
                          + ", ".join(JOINT_KEYWORDS))
        else:
            r.skip(args)
    if root is None:
        raise r.error("ArticulatedFigure", "the figure has no root")
    if root in parents:
        raise r.error("root", f"the root {root!r} may not have a parent (joint {parents[root]!r})")
    return root, tuple(breadth_first(root, joints)), muscles, actuation


def _read_muscle(r: _Lines, bodies: dict) -> Muscle:
    """One `Muscle … /Muscle` block: name, maxForce, optimalLength, slackLength, via points as
    `A_RigidBody <body>` followed by `position x y z` (body CoM frame), delay (s)."""
    f = {"name": None, "fmax": None, "l_opt": None, "l_slack": None, "delay": None}
    keys = {"maxForce": "fmax", "optimalLength": "l_opt", "slackLength": "l_slack"}
    via, body = [], None
    for n, kw, args in r.block("Muscle", "/Muscle"):
        if kw == "name":
            f["name"] = r.word(kw, args)
        elif kw in keys:
            f[keys[kw]] = r.positive(kw, r.number(kw, args), kw)
        elif kw == "delay":
            f["delay"] = r.number(kw, args)
            if not 0 <= f["delay"] <= MAX_MUSCLE_DELAY:
                raise r.error(kw, f"the delay must be in [0, {MAX_MUSCLE_DELAY:g}] s (longer than "
                                  f"any neural loop of a walking person), got {f['delay']:g}")
        elif kw == "A_RigidBody":
            if body is not None:
                raise r.error(kw, f"the via point on {body!r} has no position")
            body = _body_name(r, kw, args, bodies)
        elif kw == "position":
            if body is None:
                raise r.error(kw, "a via point position needs an A_RigidBody line before it")
            via.append(ViaPoint(body, r.numbers(kw, args, 3)))
            body = None
            problem = via_problem(via[-2:], len(via) - 2)
            if problem:
                raise r.error(kw, problem)
        elif kw:
            raise r.unexpected(kw, "Muscle")
        else:
            r.skip(args)
    name = f["name"] or "(unnamed)"
    if f["name"] is None:
        raise r.error("Muscle", "the muscle has no name")
    for key, k in (("maxForce", "fmax"), ("optimalLength", "l_opt"), ("slackLength", "l_slack")):
        if f[k] is None:
            raise r.error("Muscle", f"muscle {name!r} has no {key}")
    if body is not None:
        raise r.error("A_RigidBody", f"muscle {name!r}: the via point on {body!r} has no position")
    if len(via) < 2:
        raise r.error("Muscle", f"muscle {name!r} needs at least 2 via points, has {len(via)}")
    return Muscle(via=tuple(via), **f)


def _body_name(r: _Lines, kw, args, bodies):
    name = r.word(kw, args)
    if name not in bodies:
        raise r.error(kw, f"no A_RigidBody named {name!r} above")
    return name


def _read_joint(r: _Lines, kw, args, bodies, parents) -> Joint:
    jtype = JOINT_KEYWORDS[kw]
    v = r.numbers(kw, args, *AXIS_COUNTS[jtype])
    axes = [r.unit(kw, v[i:i + 3]) for i in range(0, len(v), 3)]
    if len(axes) == 3:                     # ball 9-number form: swing1 swing2 twist
        swing1, swing2, twist = axes
        implied = r.unit(kw, _cross(swing1, twist))
        if max(abs(a - b) for a, b in zip(swing2, implied)) > 1e-9:
            raise r.error(kw, "swing2 must be swing1 x twist (musclegait derives it)")
        axes = [swing1, twist]
    f = {"name": None, "parent": None, "child": None, "parent_pos": (0.0, 0.0, 0.0),
         "child_pos": (0.0, 0.0, 0.0), "limits": ()}
    mode = None
    for n, k, a in r.block(kw, "/Joint"):
        if k == "name":
            f["name"] = r.word(k, a)
        elif k in ("parent", "child"):
            if f[k]:
                raise r.error(k, f"the joint already has a {k}")
            f[k] = _body_name(r, k, a, bodies)
            if k == "child" and f[k] in parents:
                raise r.error(k, f"body {f[k]!r} already has a parent (joint {parents[f[k]]!r})")
        elif k in ("jointPPos", "jointCPos"):
            f["parent_pos" if k == "jointPPos" else "child_pos"] = r.numbers(k, a, 3)
        elif k == "jointLimits":
            f["limits"] = r.numbers(k, a, LIMIT_COUNTS[jtype])
            problem = limits_problem(f["limits"])
            if problem:
                raise r.error(k, problem)
        elif k == "actuationType":
            mode = r.word(k, a, ACTUATION_TYPES)
        elif k:
            raise r.unexpected(k, kw)
        else:
            r.skip(a)
    for key in ("name", "parent", "child"):
        if f[key] is None:
            raise r.error(kw, f"the joint has no {key}")
    if f["parent"] == f["child"]:
        raise r.error(kw, f"joint {f['name']!r} links body {f['child']!r} to itself")
    return Joint(type=jtype, axes=tuple(axes), **f), mode


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


# ---------------------------------------------------------------------------------- .sbc

SETTINGS = {"stanceHipDamping": "stance_hip_damping",
            "stanceHipMaxVelocity": "stance_hip_max_velocity",
            "rootPredictiveTorqueScale": "root_predictive_torque_scale"}
PROFILES = {"dTrajX": "d_traj_x", "dTrajZ": "d_traj_z", "vTrajX": "v_traj_x", "vTrajZ": "v_traj_z"}
FEEDBACK_NUMBERS = {"cd": "cd", "cv": "cv", "dMin": "d_min", "dMax": "d_max", "vMin": "v_min",
                    "vMax": "v_max"}


def read_sbc(path, biped: Biped) -> Controller:
    """A `.sbc` controller for `biped` (joint names are checked against it), named after the
    file. `loadCharacterState` reads its `.rs` at once: the path as written, relative to the
    `.sbc` file, or else its file name next to the `.sbc` file."""
    r = _Lines(path, SBC_KEYWORDS)
    gains: dict[str, PDGain] = {}
    states: list[ConState] = []
    settings = {}
    stance = "left"                                  # the original's initial stance
    for n, kw, args in r:
        if kw == "PDParams":
            _read_gains(r, biped, gains)
        elif kw == "ConState":
            index = r.number(kw, args, kind=int)
            if index != len(states):
                raise r.error(kw, f"expected state {len(states)} (states are numbered 0, 1, ... "
                                  f"in file order), got {index}")
            states.append(_read_state(r, index, biped))
        elif kw in SETTINGS:
            settings[SETTINGS[kw]] = r.number(kw, args)
            if kw == "stanceHipMaxVelocity" and settings[SETTINGS[kw]] < 0:
                raise r.error(kw, f"must be >= 0 rad/s, got {args}")
        elif kw == "startAtState":                   # enters the state: applies its stance
            index = r.number(kw, args, kind=int)
            if not 0 <= index < len(states):
                raise r.error(kw, f"state {index} is not defined above")
            settings["start_state"] = index
            stance = _enter(states[index].stance, stance)
        elif kw == "startingStance":
            stance = r.word(kw, args, STANCES)
        elif kw == "loadCharacterState":
            settings["start"] = read_rs(_find_rs(r, kw, args), biped)
        elif kw:
            raise r.unexpected(kw, "the controller (top level)")
        else:
            r.skip(args)
    if not states:
        raise FormatError(r.path, None, "ConState", "the controller has no ConState")
    return Controller(name=r.path.stem, pd=tuple(gains.values()), states=tuple(states),
                      starting_stance=stance, **settings)


def _enter(state_stance: str, stance: str) -> str:
    if state_stance == "reverse":
        return STANCES[1 - STANCES.index(stance)]
    return stance if state_stance == "same" else state_stance


def _find_rs(r: _Lines, kw, args) -> Path:
    written = Path(args.replace("\\", "/"))
    for candidate in (r.path.parent / written, r.path.parent / written.name):
        if args and candidate.is_file():
            return candidate
    raise r.error(kw, f"cannot find {args!r} relative to the .sbc file, nor its name next to it")


def _read_gains(r: _Lines, biped: Biped, gains: dict):
    """One PDParams block: `name Kp Kd MaxTorque ScaleX ScaleY ScaleZ`, or `name Kp` (then
    Kd = Kp/10, MaxTorque 10000, Scale = the child's moments of inertia over their maximum);
    a later line for the same name overrides an earlier one."""
    for n, kw, args in r.block("PDParams", "/PDParams"):
        if kw == "PDParams":
            continue
        if kw:
            raise r.unexpected(kw, "PDParams")
        name, *rest = args.split(None, 1)
        rest = rest[0] if rest else ""
        v = r.numbers(name, rest, *((6,) if name == "root" else (1, 6)))
        if name != "root" and name not in {j.name for j in biped.joints}:
            raise r.error(name, f"biped {biped.name!r} has no joint named {name!r}")
        if min(v) < 0:
            raise r.error(name, f"gains, the torque limit and the scales must be >= 0, got {rest!r} "
                                f"(a negative gain pushes away from the target)")
        if len(v) == 1:
            moi = biped.body(biped.joint(name).child).inertia
            gains[name] = PDGain(name, v[0], v[0] / 10, 10000.0, tuple(m / max(moi) for m in moi))
        else:
            gains[name] = PDGain(name, v[0], v[1], v[2], v[3:])


def _read_state(r: _Lines, index: int, biped: Biped) -> ConState:
    f = {"index": index}
    trajectories = []
    for n, kw, args in r.block("ConState", "/ConState"):
        if kw == "description":
            f["description"] = args
        elif kw == "nextState":
            f["next_state"] = r.number(kw, args, kind=int)
        elif kw == "transitionOn":
            f["transition"] = r.word(kw, args, ("footDown", "timeUp"))
        elif kw == "stateStance":
            f["stance"] = r.word(kw, args, STATE_STANCES)
        elif kw == "time":
            f["duration"] = r.positive(kw, r.number(kw, args), "the state time")
        elif kw in PROFILES:
            r.once(kw, f, PROFILES[kw])
            f[PROFILES[kw]] = _read_knots(r, kw)
        elif kw == "trajectory":
            trajectories.append(_read_trajectory(r, kw, args, biped))
        elif kw:
            raise r.unexpected(kw, "ConState")
        else:
            r.skip(args)
    if "duration" not in f:
        raise r.error("ConState", f"state {index} has no time")
    return ConState(trajectories=tuple(trajectories), **f)


def _read_trajectory(r: _Lines, kw, args, biped: Biped) -> Trajectory:
    name = r.word(kw, args)
    joints = {j.name for j in biped.joints}
    for stance in STANCES:
        target = resolve_joint(name, stance)
        if name != "root" and target not in joints:
            raise r.error(kw, f"{name!r} names joint {target!r}, which biped {biped.name!r} lacks")
    f = {"joint": name}
    components = []
    for n, k, a in r.block(kw, "/trajectory"):
        if k == "characterFrameRelative":
            r.numbers(k, a, 0)
            f["character_frame"] = True
        elif k == "strengthTrajectory":
            r.once(k, f, "strength")
            f["strength"] = _read_knots(r, k)
            if any(v < 0 for _, v in f["strength"]):
                raise r.error(k, "strengths must be >= 0 (a negative one turns the joint's "
                                 "torque around)")
        elif k == "component":
            components.append(_read_component(r, k))
        elif k:
            raise r.unexpected(k, "trajectory")
        else:
            r.skip(a)
    return Trajectory(components=tuple(components), **f)


def _read_component(r: _Lines, kw) -> Component:
    f = {}
    for n, k, a in r.block(kw, "/component"):
        if k == "rotationAxis":
            f["axis"] = r.unit(k, r.numbers(k, a, 3))
        elif k == "reverseTargetAngleOnStance":
            side = r.word(k, a, STANCES)
            if f.setdefault("reverse_on", side) != side:
                raise r.error(k, "the component already reverses on the other stance")
        elif k == "feedback":
            r.word(k, a, ("linear",))
            f["feedback"] = _read_feedback(r, k)
        elif k == "baseTrajectory":
            r.once(k, f, "knots")
            f["knots"] = _read_knots(r, k)
        elif k:
            raise r.unexpected(k, "component")
        else:
            r.skip(a)
    if "axis" not in f:
        raise r.error(kw, "the component has no rotationAxis")
    return Component(**f)


def _read_feedback(r: _Lines, kw) -> Feedback:
    f = {}
    for n, k, a in r.block(kw, "/feedback"):
        if k == "feedbackProjectionAxis":
            f["axis"] = r.unit(k, r.numbers(k, a, 3))
        elif k in FEEDBACK_NUMBERS:
            f[FEEDBACK_NUMBERS[k]] = r.number(k, a)
        elif k:
            raise r.unexpected(k, "feedback")
        else:
            r.skip(a)
    if "axis" not in f:
        raise r.error(kw, "the feedback has no feedbackProjectionAxis")
    for lo, hi in (("dMin", "dMax"), ("vMin", "vMax")):
        a, b = f.get(FEEDBACK_NUMBERS[lo], -math.inf), f.get(FEEDBACK_NUMBERS[hi], math.inf)
        if a > b:
            raise FormatError(r.path, r.n, kw, f"{lo} > {hi} ({a:g} > {b:g})")
    return Feedback(**f)


def _read_knots(r: _Lines, kw):
    """A block of `phase value` lines, phases increasing."""
    knots = []
    for n, k, a in r.block(kw, "/" + kw):
        if k:
            raise r.unexpected(k, kw)
        phase, value = r.numbers(kw, a, 2)
        if knots and phase <= knots[-1][0]:
            raise r.error(kw, f"knot phases must increase: {phase} after {knots[-1][0]}")
        knots.append((phase, value))
    return tuple(knots)


# ---------------------------------------------------------------------------------- .rs

def read_rs(path, biped: Biped) -> GaitState:
    """A `.rs` state, read by position: heading, root position, orientation, velocity and
    angular velocity, then orientation and angular velocity of each of `biped`'s joints in its
    (breadth-first) order; the `# name` comments are only labels."""
    r = _Lines(path)
    names = [j.name for j in biped.joints]
    layout = [("heading", 1), ("root position", 3), ("root orientation", 4),
              ("root velocity", 3), ("root angular velocity", 3)]
    layout += [(f"{name} {what}", k) for name in names
               for what, k in (("orientation", 4), ("angular velocity", 3))]
    v = []
    for (what, k), (n, _, args) in zip(layout, r):
        v.append(r.numbers(what, args, k))
        if k == 4 and not any(v[-1]):
            raise r.error(what, "a zero quaternion is no orientation")
    if len(v) < len(layout):
        found = max(0, (len(v) - 5) // 2)
        raise FormatError(r.path, r.n or None, None, f"the file ends after {found} joints; "
                          f"biped {biped.name!r} has {len(names)}")
    if next(r, None):
        raise r.error(None, f"more lines than the {len(names)} joints of biped {biped.name!r}")
    joints = tuple((name, JointState(v[5 + 2 * i], v[6 + 2 * i])) for i, name in enumerate(names))
    return GaitState(heading=v[0][0], root_pos=v[1], root_quat=v[2], root_vel=v[3],
                     root_omega=v[4], joints=joints)
