"""Muscle sets by name or path, derived sets, and which joints a muscle crosses.

A muscle-set TOML (`format = "musclegait-muscles/1"`, the fields of `gaits.schema.MuscleSet`) may
instead derive from another set: `extends = "muscle-56"` (a built-in name or a path relative to
the file) takes the base's muscles and settings, its own `actuation` entries override the base's
per joint, and any other MuscleSet key it gives (name, default, biarticular, tendon) replaces the
base's. Muscles of a derived set that cross no muscle-driven joint any more are dropped (the
report's "muscles everywhere but the hips" has no hip muscles).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from gaits.builtin import MUSCLE_DIR, MUSCLE_SETS
from gaits.errors import FormatError, MusclegaitError
from gaits.schema import Biped, JointActuation, Muscle, MuscleSet
from gaits.toml_io import FORMATS, from_toml, load_toml, parse


def muscle_set_path(name_or_path) -> Path:
    """The TOML file of a built-in set (case-insensitive name) or the path given."""
    text = str(name_or_path)
    for name in MUSCLE_SETS:
        if text.lower() == name.lower():
            return MUSCLE_DIR / f"{name}.toml"
    path = Path(text)
    if path.suffix == ".toml" or path.is_file():
        return path
    raise MusclegaitError(f"unknown muscle set {text!r}: expected one of {', '.join(MUSCLE_SETS)} "
                          f"or the path to a muscle-set .toml file")


def load_muscles(name_or_path, biped: Biped) -> MuscleSet:
    """A built-in muscle set or a muscle-set TOML file, derived sets resolved, checked against
    `biped` (its bodies and joints)."""
    mset = _load(muscle_set_path(name_or_path), biped, depth=0)
    check_against(mset, biped, muscle_set_path(name_or_path))
    return mset


def _load(path: Path, biped: Biped, depth: int) -> MuscleSet:
    data = load_toml(path)
    if "extends" not in data:
        return parse(data, MuscleSet, path)
    if data.get("format") != FORMATS[MuscleSet]:
        raise FormatError(path, None, "format", f"expected {FORMATS[MuscleSet]!r}, got {data.get('format')!r}")
    if depth > 8:
        raise FormatError(path, None, "extends", "derived muscle sets nest too deeply (a cycle?)")
    ref = data["extends"]
    if not isinstance(ref, str):
        raise FormatError(path, None, "extends", "expected a muscle-set name or path")
    if "muscles" in data:
        raise FormatError(path, None, "muscles", "a derived set (extends) takes its base's muscles")
    try:
        base_path = muscle_set_path(ref if ref.lower() in map(str.lower, MUSCLE_SETS)
                                    else path.parent / ref)
    except MusclegaitError as exc:
        raise FormatError(path, None, "extends", str(exc)) from None
    base = _load(base_path, biped, depth + 1)
    # validate the overrides with the regular reader, on a document holding only them
    own = {k: v for k, v in data.items() if k not in ("extends",)}
    own.setdefault("name", base.name)
    overrides = _parse_overrides(own, path)
    actuation = {a.joint: a for a in base.actuation}
    actuation.update({a.joint: a for a in overrides.actuation})
    settings = [f.name for f in dataclasses.fields(MuscleSet) if f.name not in ("muscles", "actuation")]
    fields = {k: getattr(overrides, k) for k in settings if k in own}     # every setting it gives
    derived = dataclasses.replace(base, actuation=tuple(actuation.values()), **fields)
    kept = tuple(m for m in derived.muscles
                 if any(derived.mode(j) == "muscle" for j in crossed_joints(biped, m)))
    return dataclasses.replace(derived, muscles=kept)


def _parse_overrides(own: dict, path: Path) -> MuscleSet:
    """The derived file's own keys, checked by the regular reader (as a set with no muscles)."""
    doc = {k: v for k, v in own.items() if k != "format"}
    doc.setdefault("muscles", [])
    return from_toml(MuscleSet, doc, path)


def path_joints(biped: Biped, body_a: str, body_b: str) -> tuple[str, ...]:
    """Joints on the tree path from body_a to body_b, in path order."""
    parent_joint = {j.child: j for j in biped.joints}

    def up(body):                      # joints from `body` up to the root
        out = []
        while body in parent_joint:
            out.append(parent_joint[body].name)
            body = parent_joint[body].parent
        return out

    ja, jb = up(body_a), up(body_b)
    common = set(ja) & set(jb)
    return tuple([j for j in ja if j not in common] + [j for j in jb if j not in common][::-1])


def crossed_joints(biped: Biped, muscle: Muscle) -> tuple[str, ...]:
    """Joints on the tree paths between consecutive via points' bodies, in path order."""
    seen: list[str] = []
    for a, b in zip(muscle.via, muscle.via[1:]):
        seen += [j for j in path_joints(biped, a.body, b.body) if j not in seen]
    return tuple(seen)


def check_against(mset: MuscleSet, biped: Biped, source) -> None:
    """Every via point on a body of `biped`, every actuation entry on one of its joints, every
    muscle crossing some joint."""
    bodies = {b.name for b in biped.bodies}
    joints = {j.name for j in biped.joints}
    for m in mset.muscles:
        for v in m.via:
            if v.body not in bodies:
                raise MusclegaitError(f"{source}: muscle {m.name!r}: biped {biped.name!r} has no "
                                      f"body {v.body!r}")
        if not crossed_joints(biped, m):
            raise MusclegaitError(f"{source}: muscle {m.name!r}: its via points are all on "
                                  f"{m.via[0].body!r}, it crosses no joint")
    for a in mset.actuation:
        if a.joint not in joints:
            raise MusclegaitError(f"{source}: actuation: biped {biped.name!r} has no joint {a.joint!r}")
    crossed = {j for m in mset.muscles for j in crossed_joints(biped, m)}
    dofs = {"ball": 3, "universal": 2, "hinge": 1}
    for j in biped.joints:
        act = joint_actuation(mset, j.name)
        if act.mode == "muscle" and j.name not in crossed and \
                len(set(act.torque_dofs)) < dofs.get(j.type, 3):
            why = "actuation" if any(a.joint == j.name for a in mset.actuation) else \
                f'default = "{mset.default}"'
            has = "the set has no muscles" if not mset.muscles else "no muscle of the set crosses it"
            raise MusclegaitError(f"{source}: joint {j.name!r} is muscle-driven ({why}) but {has}: "
                                  f"it would have no actuator; drive it by torque or add muscles")


def joint_actuation(mset: MuscleSet, joint: str) -> JointActuation:
    """The actuation entry of `joint` (the set's default mode if not listed)."""
    for a in mset.actuation:
        if a.joint == joint:
            return a
    return JointActuation(joint, mset.default)
