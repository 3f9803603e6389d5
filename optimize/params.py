"""Named optimization parameters of a controller (and the muscle set), and the map x <-> controller.

Every parameter has a dotted name; a *group* (the part before the first dot) knows how to list,
read and write its parameters on the object it reads (`on`); the shipped groups:

    pd.<joint>.kp|kd                                PD gains (joint name or `root`)
    knot.<trajectory>.<component>.<k>               value of knot k of a target spline
    feedback.<trajectory>.<component>.cd|cv         balance feedback gains
    state.<i>.duration                              FSM state i's duration T (s): the step time
    init.heading, init.<root_pos|root_vel|root_omega>.<x|y|z>   the start state
    muscle.<muscle>.fmax|l_opt|l_slack              a muscle's properties (muscle actuation)
    reflex.<law>.<constant>                         a reflex controller's constants
                                                    (gaits.reflex.CONSTANTS: SOL.gain, TA.offset, ...)

`<trajectory>` is the trajectory's name (`SWING_Hip`, `root`, `pelvis_torso`) in FSM state 0, or
`<name>@<state>` in another state. `<component>` is the axis letter (x, y, z) when the component
turns about a coordinate axis that no other component of the trajectory uses, else its index.
Groups are a registry (`GROUPS`, filled by `register_group`; a controller family registers its
own): a group is one class with `levels`, `index`, `apply` and `on`, the type of the object it
reads and writes: the controller itself, or the object of that type one of its fields holds
(`Controller`: a SimBiCon controller, or a reflex controller's SimBiCon `base`;
`ReflexController`: none for a SimBiCon gait), or `MuscleSet` (the experiment's muscle set; with
torque actuation there is none and the group has no parameters).
"""
from __future__ import annotations

import dataclasses
import fnmatch
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from gaits.reflex import CONSTANTS as REFLEX_CONSTANTS
from gaits.reflex import ReflexController
from gaits.schema import Component, Controller, Feedback, MuscleSet

Address = tuple          # a group's private, picklable locator of one parameter


class PDGroup:
    """`pd.<joint>.kp|kd`: one gain of a `PDGain` line."""
    levels = ("joint", "gain")
    on = Controller

    def index(self, con: Controller) -> dict[str, tuple[Address, float]]:
        return {f"pd.{g.joint}.{field}": ((i, field), getattr(g, field))
                for i, g in enumerate(con.pd) for field in ("kp", "kd")}

    def apply(self, con: Controller, changes: list[tuple[Address, float]]) -> Controller:
        pd = list(con.pd)
        for (i, field), value in changes:
            pd[i] = dataclasses.replace(pd[i], **{field: value})
        return dataclasses.replace(con, pd=tuple(pd))


def _trajectory_label(state: int, joint: str) -> str:
    return joint if state == 0 else f"{joint}@{state}"


def _component_labels(components: tuple[Component, ...]) -> list[str]:
    """Axis letter for a component about a coordinate axis used once in its trajectory, else index."""
    letters = []
    for c in components:
        a = np.abs(np.asarray(c.axis, float))
        letters.append("xyz"[int(a.argmax())] if np.count_nonzero(a) == 1 else None)
    return [ch if ch and letters.count(ch) == 1 else str(i) for i, ch in enumerate(letters)]


def _components(con: Controller):
    """Yield (state index, trajectory index, component index, label prefix, component)."""
    for s, state in enumerate(con.states):
        for t, traj in enumerate(state.trajectories):
            for c, label in enumerate(_component_labels(traj.components)):
                yield s, t, c, f"{_trajectory_label(s, traj.joint)}.{label}", traj.components[c]


def _replace_components(con: Controller, new: dict[tuple[int, int, int], Component]) -> Controller:
    """Controller with the components at (state, trajectory, component) replaced."""
    states = list(con.states)
    for (s, t, c), component in new.items():
        trajs = list(states[s].trajectories)
        comps = list(trajs[t].components)
        comps[c] = component
        trajs[t] = dataclasses.replace(trajs[t], components=tuple(comps))
        states[s] = dataclasses.replace(states[s], trajectories=tuple(trajs))
    return dataclasses.replace(con, states=tuple(states))


class KnotGroup:
    """`knot.<trajectory>.<component>.<k>`: the value (not the phase) of a spline knot."""
    levels = ("trajectory", "component", "knot")
    on = Controller

    def index(self, con):
        return {f"knot.{label}.{k}": ((s, t, c, k), value)
                for s, t, c, label, comp in _components(con)
                for k, (_, value) in enumerate(comp.knots)}

    def apply(self, con, changes):
        new: dict[tuple[int, int, int], Component] = {}
        for (s, t, c, k), value in changes:
            comp = new.get((s, t, c)) or con.states[s].trajectories[t].components[c]
            knots = list(comp.knots)
            knots[k] = (knots[k][0], value)
            new[(s, t, c)] = dataclasses.replace(comp, knots=tuple(knots))
        return _replace_components(con, new)


class FeedbackGroup:
    """`feedback.<trajectory>.<component>.cd|cv`: a linear balance feedback gain."""
    levels = ("trajectory", "component", "gain")
    on = Controller

    def index(self, con):
        return {f"feedback.{label}.{field}": ((s, t, c, field), getattr(comp.feedback, field))
                for s, t, c, label, comp in _components(con) if comp.feedback is not None
                for field in ("cd", "cv")}

    def apply(self, con, changes):
        new: dict[tuple[int, int, int], Component] = {}
        for (s, t, c, field), value in changes:
            comp = new.get((s, t, c)) or con.states[s].trajectories[t].components[c]
            fb: Feedback = dataclasses.replace(comp.feedback, **{field: value})
            new[(s, t, c)] = dataclasses.replace(comp, feedback=fb)
        return _replace_components(con, new)


class StateGroup:
    """`state.<i>.duration`: FSM state i's duration T (s; the phase is t / T, so T sets the
    step time and the cadence)."""
    levels = ("state", "field")
    on = Controller

    def index(self, con):
        return {f"state.{st.index}.duration": ((i,), st.duration) for i, st in enumerate(con.states)}

    def apply(self, con, changes):
        states = list(con.states)
        for (i,), value in changes:
            states[i] = dataclasses.replace(states[i], duration=value)
        return dataclasses.replace(con, states=tuple(states))


class InitGroup:
    """`init.heading`, `init.<root_pos|root_vel|root_omega>.<x|y|z>`: the controller's start state."""
    levels = ("field", "axis")
    on = Controller
    vectors = ("root_pos", "root_vel", "root_omega")

    def index(self, con):
        if con.start is None:
            return {}
        names = {"init.heading": (("heading", None), con.start.heading)}
        for field in self.vectors:
            for i, axis in enumerate("xyz"):
                names[f"init.{field}.{axis}"] = ((field, i), getattr(con.start, field)[i])
        return names

    def apply(self, con, changes):
        fields = {}
        for (field, i), value in changes:
            if i is None:
                fields[field] = value
            else:
                vec = list(fields.get(field, getattr(con.start, field)))
                vec[i] = value
                fields[field] = tuple(vec)
        return dataclasses.replace(con, start=dataclasses.replace(con.start, **fields))


class MuscleGroup:
    """`muscle.<muscle>.fmax|l_opt|l_slack`: a muscle's Fmax, optimal fibre or tendon slack length."""
    levels = ("muscle", "property")
    on = MuscleSet
    fields = ("fmax", "l_opt", "l_slack")

    def index(self, mset):
        return {f"muscle.{m.name}.{f}": ((i, f), getattr(m, f))
                for i, m in enumerate(mset.muscles) for f in self.fields}

    def apply(self, mset, changes):
        muscles = list(mset.muscles)
        for (i, field), value in changes:
            muscles[i] = dataclasses.replace(muscles[i], **{field: value})
        return dataclasses.replace(mset, muscles=tuple(muscles))


class ReflexGroup:
    """`reflex.<law>.<constant>`: a constant of a reflex controller's laws (gaits.reflex)."""
    levels = ("law", "constant")
    on = ReflexController

    def index(self, con):
        return {f"reflex.{name}": (name, v) for name, v in zip(REFLEX_CONSTANTS, con.values)}

    def apply(self, con, changes):
        return con.with_values(dict(changes))


GROUPS: dict[str, object] = {}     # group name -> group
NEEDS: dict[str, str] = {}         # group name -> what a gait needs for its parameters, in words


def register_group(name: str, group, needs: str) -> None:
    """Offer the parameters `<name>.<...>` of `group` (levels, index, apply, on: see the module
    docstring); `needs` says what an experiment without its subject lacks ("a reflex
    controller"), for the message that then names no parameter."""
    if "." in name or not name:
        raise MusclegaitError(f"parameter group {name!r}: a group's name is one word (no dots)")
    GROUPS[name] = group
    NEEDS[name] = needs


register_group("pd", PDGroup(), "a SimBiCon controller")
register_group("knot", KnotGroup(), "a SimBiCon controller")
register_group("feedback", FeedbackGroup(), "a SimBiCon controller")
register_group("state", StateGroup(), "a SimBiCon controller")
register_group("init", InitGroup(), "a SimBiCon controller")
register_group("muscle", MuscleGroup(), "muscle actuation (the experiment's is torque)")
register_group("reflex", ReflexGroup(), "a reflex controller")


def subjects_of(con, muscles=None) -> dict:
    """What the groups' `on` name, by type: the controller, the objects of a group's type its
    fields hold (a reflex controller's SimBiCon `base`), and the muscle set (absent ones: not
    in the dict)."""
    subjects = {type(con): con, **{type(v): v for _, v in _parts(con)}}
    if muscles is not None:
        subjects[MuscleSet] = muscles
    return subjects


def _parts(con) -> list[tuple[str, object]]:
    """(field, value) of the controller's fields that hold an object some group reads."""
    if not dataclasses.is_dataclass(con):
        return []
    types = {g.on for g in GROUPS.values()}
    return [(f.name, getattr(con, f.name)) for f in dataclasses.fields(con)
            if type(getattr(con, f.name)) in types]


@dataclass(frozen=True)
class ParamSpec:
    """One `[[parameters]]` entry of an experiment: a name or glob pattern and its settings.

    bounds: (lo, hi), read as absolute values, or, with relative = "factor" / "offset", as
    factors of / offsets from the gait's own value. start, scale and precision are absolute;
    None means: start = the gait's value, scale = hi - lo, precision = 0 (continuous).
    """
    select: str
    bounds: tuple[float, float]
    relative: str | None = None
    start: float | None = None
    scale: float | None = None
    precision: float | None = None
    where: str = "parameters"        # for error messages, e.g. "parameters[2]"


@dataclass(frozen=True)
class Param:
    """One optimized parameter: bounds [lo, hi], start value, scale (CMA-ES std multiplier) and
    random-search grid step `precision` (0 = continuous)."""
    name: str
    lo: float
    hi: float
    start: float
    scale: float
    precision: float
    address: Address


def _explain_no_match(con, subjects: dict, pattern: str) -> str:
    """Why `pattern` names no parameter: the first name level that matches nothing."""
    group_name, _, rest = pattern.partition(".")
    if group_name not in GROUPS:
        return f"unknown parameter group {group_name!r} (groups: {', '.join(GROUPS)})"
    group = GROUPS[group_name]
    if group.on not in subjects:
        theirs = "" if group.on is MuscleSet else f" (the gait's controller is a {type(con).__name__})"
        return f"the {group_name} parameters need {NEEDS[group_name]}{theirs}"
    names = [n.split(".")[1:] for n in group.index(subjects[group.on])]
    wanted = rest.split(".")
    for level, label in enumerate(group.levels):
        part = wanted[level] if level < len(wanted) else ""
        options = sorted({n[level] for n in names if len(n) > level})
        if not any(fnmatch.fnmatchcase(o, part) for o in options):
            shown = ", ".join(options) if options else "none"
            return f"no {label} {part!r} in {group_name} parameters of {_named(con)} (have: {shown})"
        names = [n for n in names if fnmatch.fnmatchcase(n[level], part)]
    return f"{pattern!r} matches no parameter of {_named(con)}"


def _named(con) -> str:
    return getattr(con, "name", None) or f"the {type(con).__name__}"


def _resolve(spec: ParamSpec, name: str, value: float, address: Address) -> Param:
    lo, hi = spec.bounds
    if spec.relative == "factor":
        lo, hi = sorted((lo * value, hi * value))
    elif spec.relative == "offset":
        lo, hi = value + lo, value + hi
    where = f"{spec.where} ({name})"
    if not lo < hi:
        raise MusclegaitError(f"{where}: empty range [{lo:g}, {hi:g}] around the gait's value {value:g}")
    start = value if spec.start is None else spec.start
    if not lo <= start <= hi:
        origin = "the gait's value" if spec.start is None else "start"
        raise MusclegaitError(f"{where}: {origin} {start:g} is outside the bounds [{lo:g}, {hi:g}]")
    precision = spec.precision or 0.0
    if precision and np.floor(hi / precision) < np.ceil(lo / precision):
        raise MusclegaitError(f"{where}: no multiple of precision {precision:g} in [{lo:g}, {hi:g}]")
    scale = hi - lo if spec.scale is None else spec.scale
    return Param(name, float(lo), float(hi), float(start), float(scale), float(precision), address)


class ParamSpace:
    """The optimized parameters, in order; arrays are (D,).

    `controller(base, x)` writes the vector x (D,) into a copy of `base`; `vector(con)` reads it
    back. Both only touch the named fields, so x -> Controller -> x is the identity.
    """

    def __init__(self, params: list[Param]):
        self.params = tuple(params)
        self.names = [p.name for p in params]
        self.lower = np.array([p.lo for p in params])
        self.upper = np.array([p.hi for p in params])
        self.x0 = np.array([p.start for p in params])
        self.scale = np.array([p.scale for p in params])
        self.precision = np.array([p.precision for p in params])

    @property
    def dim(self) -> int:
        return len(self.params)

    @classmethod
    def build(cls, con: Controller, specs: list[ParamSpec], muscles=None) -> ParamSpace:
        """Resolve the specs against a controller (and the muscle set, if muscle-actuated); a
        later spec overrides an earlier one's names."""
        subjects = subjects_of(con, muscles)
        available = {name: (group, addr, value) for group_name, group in GROUPS.items()
                     if group.on in subjects
                     for name, (addr, value) in group.index(subjects[group.on]).items()}
        chosen: dict[str, Param] = {}
        for spec in specs:
            names = [n for n in available if fnmatch.fnmatchcase(n, spec.select)]
            if not names:
                raise MusclegaitError(f"{spec.where}: select {spec.select!r}: "
                                      f"{_explain_no_match(con, subjects, spec.select)}")
            for name in names:
                chosen[name] = _resolve(spec, name, available[name][2], available[name][1])
        if not chosen:
            raise MusclegaitError("parameters: the experiment optimizes no parameter")
        return cls(list(chosen.values()))

    def controller(self, base, x: np.ndarray):
        """A copy of the controller `base` with x (D,) written into the named parameters of it
        and of the objects its fields hold (a reflex controller's SimBiCon base)."""
        out = self._apply(base, x)
        parts = {name: self._apply(value, x) for name, value in _parts(out)}
        return dataclasses.replace(out, **parts) if parts else out

    def muscles(self, base, x: np.ndarray):
        """A copy of the MuscleSet `base` with x (D,) written into the named muscle parameters
        (`base` itself when there are none, or no muscles)."""
        return base if base is None else self._apply(base, x)

    def _apply(self, base, x):
        """`base` with the parameters of the groups on its type written in."""
        by_group: dict[str, list] = defaultdict(list)
        for p, value in zip(self.params, np.asarray(x, float)):
            by_group[p.name.partition(".")[0]].append((p.address, float(value)))
        for group_name, changes in by_group.items():
            if GROUPS[group_name].on is type(base):
                base = GROUPS[group_name].apply(base, changes)
        return base

    def vector(self, con, muscles=None) -> np.ndarray:
        """The parameters' values in `con` (and `muscles`): (D,)."""
        subjects = subjects_of(con, muscles)
        values = {}
        for group_name in {p.name.partition(".")[0] for p in self.params}:
            group = GROUPS[group_name]
            if group.on in subjects:
                values.update({n: v for n, (_, v) in group.index(subjects[group.on]).items()})
        return np.array([values[p.name] for p in self.params])
