"""What drives a gait's joints: `torque` (SimBiCon's ideal torques) or a muscle set — a built-in
name (`gaits.muscles.MUSCLE_SETS`: muscle-56, wang2012, ...) or a muscle-set TOML file.

A gait file names the actuation it was calibrated with (`Gait.actuation`); every command runs
it on that one unless given another (`--actuation`, an experiment's `actuation`)."""
from __future__ import annotations

import dataclasses

from gaits.errors import MusclegaitError
from gaits.muscles import MUSCLE_SETS, load_muscles
from gaits.reflex import REFLEX_MUSCLES, ReflexController
import simkit

TORQUE = "torque"
ACTUATIONS = (TORQUE,) + MUSCLE_SETS


def actuation_of(gait, override: str | None = None) -> str:
    """What `gait` runs on: `override` when given (--actuation), else its own."""
    return gait.actuation if override is None else override


def needed_muscles(controller) -> tuple[str, ...]:
    """The muscles `controller` drives by name: a reflex controller's laws' muscles on both
    sides (lGLU ... rTA); none for SimBiCon's (it asks every muscle for torques)."""
    if isinstance(controller, ReflexController):
        return tuple(f"{side}{m}" for side in "lr" for m in REFLEX_MUSCLES)
    return ()


def muscle_set(gait, actuation: str = TORQUE, joint_damping: float | None = None):
    """The muscle set of `actuation` on the gait's biped, None for torque actuation;
    joint_damping (N m s/rad) replaces the set's passive viscosity of every muscle-driven joint
    (the set's joint_damping and the entries that give their own). A set that lacks muscles the
    gait's controller drives is one line naming them."""
    mset = None if actuation == TORQUE else load_muscles(actuation, gait.biped)
    _check_needs(gait, actuation, mset)
    if mset is None or joint_damping is None:
        return mset
    own = tuple(dataclasses.replace(a, damping=joint_damping) if a.mode == "muscle" and a.damping > 0 else a
                for a in mset.actuation)              # entries with their own damping too
    return dataclasses.replace(mset, joint_damping=joint_damping, actuation=own)


def _check_needs(gait, actuation: str, mset) -> None:
    names = {m.name for m in mset.muscles} if mset else set()
    missing = [m for m in needed_muscles(gait.controller) if m not in names]
    if not missing:
        return
    own = f" (the gait's own actuation: {gait.actuation})" if gait.actuation != actuation else ""
    if mset is None:
        raise MusclegaitError(f"gait {gait.name!r}: its reflex controller drives the muscles "
                              f"{', '.join(missing)}, and torque actuation has none{own}")
    raise MusclegaitError(f"gait {gait.name!r}: its reflex controller drives muscles that the set "
                          f"{actuation} lacks: {', '.join(missing)}{own}")


def build_model(gait, muscles=None, dt: float = 0.0005, engine: str | None = None):
    """The simkit Model of `gait` driven by the MuscleSet `muscles` (None: torques), run by
    `engine` (simkit.engine.ENGINES; None: the default)."""
    return simkit.build(gait, dt=dt, muscles=muscles, engine=engine)
