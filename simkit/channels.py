"""The trajectory channels, by group: the one registry of what a rollout can log and a run file
holds (storage.schema uses it as the format's). Each channel has a per-step shape in named dims
— model dims nb (bodies), nj (joints), nq, nv (coordinates, velocities), nm (muscles) and the
fixed dims of `DIMS` (xyz 3, wxyz 4, foot 2 [left, right], and those a family registers, such as
the reflexes' reflex_term) — its dtype in the run file, its unit and its meaning. Every sample
also has TIME, the simulated time.

`simkit.rollout` fills the shipped groups from each recorded step. A controller family logs its
own with `register_group`: its channels, the fixed dims they name and `read(params, data)`, the
channels' values at the step from the batch's Params and Data (on either engine: both keep the
family's values in `params.control` and its state in `data.control`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from gaits.errors import MusclegaitError

TIME = "time"
MODEL_DIMS = ("nb", "nj", "nq", "nv", "nm")      # sized by the model (storage.geometry.dims)


@dataclass(frozen=True)
class Channel:
    """One logged quantity; `shape` is the per-step shape in named dims, e.g. ("nb", "xyz")."""
    name: str
    shape: tuple[str, ...]
    dtype: str
    unit: str
    doc: str


def _group(*channels) -> tuple[Channel, ...]:
    return tuple(Channel(*c) for c in channels)


# `time` is float64, unlike the float32 channels: times are compared with and subtracted from one
# another (frame sampling, `replay --time`, failure times), where float32's 7 digits leave ~1e-6 s
# of rounding at 10 s; it costs 4 bytes more per sample.
TIME_CHANNEL = Channel(TIME, (), "f8", "s", "simulated time of the sample")
DIMS: dict[str, tuple[str, ...]] = {"xyz": ("x", "y", "z"), "wxyz": ("w", "x", "y", "z"),
                                    "foot": ("left", "right")}
GROUPS: dict[str, tuple[Channel, ...]] = {
    "body_poses": _group(("body_pos", ("nb", "xyz"), "f4", "m", "body CoM positions, world"),
                         ("body_quat", ("nb", "wxyz"), "f4", "", "body orientations (local to world)")),
    "q_qd": _group(("q", ("nq",), "f4", "", "generalized coordinates"),
                   ("qd", ("nv",), "f4", "", "generalized velocities")),
    "com": _group(("com", ("xyz",), "f4", "m", "whole-body centre of mass, world"),
                  ("com_vel", ("xyz",), "f4", "m/s", "centre-of-mass velocity, world")),
    "feedback_torques": _group(("torque", ("nj", "xyz"), "f4", "N m", "PD feedback torques, world frame")),
    "controller": _group(("phase", (), "f4", "", "FSM phase t/T"),
                         ("stance", (), "i1", "", "stance foot: 0 left, 1 right"),
                         ("joint_quat", ("nj", "wxyz"), "f4", "", "joint orientations (child to parent)"),
                         ("target_quat", ("nj", "wxyz"), "f4", "", "target joint orientations (to parent)")),
    "contact": _group(("foot_force", ("foot", "xyz"), "f4", "N", "ground force on foot+toes, world"),
                      ("foot_cop", ("foot", "xyz"), "f4", "m", "centre of pressure per foot, world")),
    "excitations": _group(("excitation", ("nm",), "f4", "", "excitation u (delayed desired activation)")),
    "activations": _group(("activation", ("nm",), "f4", "", "muscle activation a"),
                          ("desired_activation", ("nm",), "f4", "", "desired activation (from torques)")),
    "muscle_forces": _group(("muscle_force", ("nm",), "f4", "N", "muscle-tendon force"),
                            ("muscle_length", ("nm",), "f4", "m", "muscle-tendon length")),
    "fibres": _group(("fibre_length", ("nm",), "f4", "m", "fibre length l_CE"),
                     ("fibre_length_norm", ("nm",), "f4", "", "fibre length l_CE / l_opt"),
                     ("fibre_velocity", ("nm",), "f4", "m/s", "fibre velocity (negative: shortening)"),
                     ("pennation", ("nm",), "f4", "rad", "pennation angle of the fibres"),
                     ("tendon_strain", ("nm",), "f4", "", "tendon strain l_T / l_slack - 1"),
                     ("tendon_force", ("nm",), "f4", "N", "tendon force")),
    "metabolics": _group(("metabolic_power", ("nm",), "f4", "W",
                          "metabolic power per muscle (Umberger 2010, no basal rate)")),
}
MUSCLE_GROUPS = ["excitations", "activations", "muscle_forces", "fibres", "metabolics"]  # need muscles
CHANNELS: dict[str, Channel] = {c.name: c for cs in GROUPS.values() for c in cs}


@dataclass(frozen=True)
class FamilyGroup:
    """A group a controller family logs: `family` (its `name`) runs the rollouts that can
    record it; read(params, data) -> {channel: (B, *shape) array} at the step."""
    family: str
    read: Callable


FAMILY_GROUPS: dict[str, FamilyGroup] = {}


def register_group(name: str, channels: tuple[Channel, ...], *, family: str, read: Callable,
                   muscles: bool = False, dims: dict | None = None) -> None:
    """Log the channel group `name` (its Channel records) in rollouts of controller family
    `family` (its `name`), from read(params, data) -> {channel: (B, *shape)}; muscles: only a
    model with muscles records it; dims: the fixed dims its shapes name, {dim: entry labels}.
    Registering the same group again (a module imported twice) replaces it; a shipped group's
    name, another group's channel or a dim with other labels is one line."""
    owned = {c.name for c in GROUPS.get(name, ())}
    clash = [c.name for c in channels if c.name in CHANNELS and c.name not in owned]
    dims = {dim: tuple(labels) for dim, labels in (dims or {}).items()}
    if name in GROUPS and name not in FAMILY_GROUPS:
        raise MusclegaitError(f"channel group {name!r} is a shipped group")
    if clash:
        raise MusclegaitError(f"channel group {name!r}: channel {clash[0]!r} is another group's")
    for dim, labels in dims.items():
        if DIMS.get(dim, labels) != labels:
            raise MusclegaitError(f"channel group {name!r}: dim {dim!r} has other labels already")
    for c in channels:
        unknown = [d for d in c.shape if d not in DIMS and d not in dims and d not in MODEL_DIMS]
        if unknown:
            raise MusclegaitError(f"channel {c.name!r}: unknown dim {unknown[0]!r} (give it in dims)")
    DIMS.update(dims)
    for c in GROUPS.get(name, ()):
        del CHANNELS[c.name]
    GROUPS[name] = tuple(channels)
    CHANNELS.update({c.name: c for c in channels})
    FAMILY_GROUPS[name] = FamilyGroup(family, read)
    if muscles and name not in MUSCLE_GROUPS:
        MUSCLE_GROUPS.append(name)


def recordable_groups(model=None, family: str | None = None) -> tuple[str, ...]:
    """The groups a rollout of `model` records: the muscle groups only with muscles; a family's
    groups only for that family's controllers (any family's when `family` is None)."""
    with_muscles = model is not None and model.muscles is not None
    return tuple(g for g in GROUPS if (with_muscles or g not in MUSCLE_GROUPS)
                 and (family is None or g not in FAMILY_GROUPS or FAMILY_GROUPS[g].family == family))
