"""What drives a gait's joints: `torque` (SimBiCon's ideal torques) or a muscle set — a built-in
name (`gaits.muscles.MUSCLE_SETS`: muscle-56, wang2012, ...) or a muscle-set TOML file."""
from __future__ import annotations

import dataclasses

from gaits.muscles import MUSCLE_SETS, load_muscles

TORQUE = "torque"
ACTUATIONS = (TORQUE,) + MUSCLE_SETS


def muscle_set(gait, actuation: str = TORQUE, joint_damping: float | None = None):
    """The muscle set of `actuation` on the gait's biped, None for torque actuation;
    joint_damping (N m s/rad) replaces the set's passive viscosity of every muscle-driven joint
    (the set's joint_damping and the entries that give their own)."""
    if actuation == TORQUE:
        return None
    mset = load_muscles(actuation, gait.biped)
    if joint_damping is None:
        return mset
    own = tuple(dataclasses.replace(a, damping=joint_damping) if a.mode == "muscle" and a.damping > 0 else a
                for a in mset.actuation)              # entries with their own damping too
    return dataclasses.replace(mset, joint_damping=joint_damping, actuation=own)


def build_model(gait, muscles=None, dt: float = 0.0005, engine: str | None = None):
    """The simkit Model of `gait` driven by the MuscleSet `muscles` (None: torques), run by
    `engine` (simkit.engine.ENGINES; None: the default)."""
    import simkit
    return simkit.build(gait, dt=dt, muscles=muscles, engine=engine)
