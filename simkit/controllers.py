"""The controller seam: what a family of controllers gives the step, so that the pipeline, the
rollout and the muscle stage need not know which family drives a batch.

A *controller* is one biped's configuration (a `gaits.schema.Controller` for SimBiCon); its
*family* (`family_of(controller)`) is the code that runs a batch of them: the protocol
`ControllerFamily` (compile, init, start, stage, phase_stage, with_heading; its one statement,
which the docs include).

Families: SimBiCon (`SIMBICON`, `simkit.control`) and the muscle reflexes of Geyer & Herr 2010
on top of it (`REFLEX`, `simkit.reflex`, configured by `gaits.reflex.ReflexController`, logging
the channel group `reflex_terms`). A new family registers its controller type with
`register(ControllerType, family)`; its gait-file section, parameter group and logged channels
with `gaits.toml_io.register_controller_kind`, `optimize.params.register_group` and
`simkit.channels.register_group`. The compiled engine runs a family that names a
`kernel_module`; others run on the NumPy engine."""
from __future__ import annotations

import dataclasses
from typing import Protocol

from gaits.errors import MusclegaitError
from gaits.reflex import TERMS, ReflexController
from gaits.schema import Controller
from simkit import channels, control
from simkit.reflex import ReflexFamily, recorded_terms


# --8<-- [start:protocol]
class ControllerFamily(Protocol):
    """What a family of controllers gives the step, for a batch of B bipeds (rows).

    `Params.controller` holds the family, `Params.control_spec` and `Params.control` its spec
    and values, `Data.control` its state. A family that drives the muscles directly sets
    `data.excitation`: the muscle stage takes it as the neural excitation u (clipped to [0, 1])
    and runs activation, fibre and force from it, skipping its own torque-to-force conversion
    and delay (the controller owns its delays). One that gives torques sets `data.torque`, which
    the torque-driven joints take and, without excitations, the muscle stage converts
    (`simkit.muscle.stage`)."""
    name: str

    def compile(self, model, controllers) -> tuple[object, object]:
        """(spec, params): the static structure the batch shares, and the per-biped values of
        len(controllers) rows: a dataclass of B-leading arrays with `take(rows)` and a (B,)
        `desired_heading`."""

    def init(self, spec, params, B: int):
        """The start state of B bipeds: `take(rows)` and the (B,) arrays `stance` (0 left,
        1 right) and `phase` (in [0, 1]), all that monitors, the record and phase pushes read."""

    def start(self, controller):
        """The controller's start state (a gaits.schema.GaitState-like record with the root's
        pose and velocity and the joints' angles), or None for the model's reference pose."""

    def stage(self, model, params, data, targets: bool = False):
        """Before the physics: data.torque (B, nj, 3; on each joint's child, world) and/or
        data.excitation (B, nm), and data.targets (or None)."""

    def phase_stage(self, model, params, data):
        """After the physics: data.control (the new state) and data.swapped ((B,) bool)."""

    def with_heading(self, values, heading):
        """`values` with the desired heading (B,) replaced (a scheduled turn)."""
# --8<-- [end:protocol]

    # optional, for the compiled engine: kernel_module, the name of the module holding the
    # family's compiled side `COMPILED` (record, take, state, desired_heading, gives_torque)
    # and registering its record's kernels (simkit.compiled.stages.register_controller)


class SimbiconFamily:
    """SimBiCon's FSM, trajectories and PD feedback (`simkit.control`)."""
    name = "simbicon"

    def compile(self, model, controllers):
        return control.compile_controllers(model, controllers)

    def init(self, spec, params, B: int):
        return control.init_control(spec, params, B)

    def start(self, controller):
        return controller.start

    def stage(self, model, params, data, targets: bool = False):
        return control.stage(model, params, data, targets=targets)

    def phase_stage(self, model, params, data):
        return control.phase_stage(model, params, data)

    def with_heading(self, values, heading):
        return dataclasses.replace(values, desired_heading=heading)

    kernel_module = "simkit.control.kernel"   # its compiled side (simkit.compiled.engine imports it)


SIMBICON = SimbiconFamily()
REFLEX = ReflexFamily()
_FAMILIES: dict[type, ControllerFamily] = {Controller: SIMBICON, ReflexController: REFLEX}
channels.register_group(      # the reflexes' logged law terms (gaits.reflex.TERMS), per side
    "reflex_terms", (channels.Channel("reflex_terms", ("foot", "reflex_term"), "f4", "",
                                      "the reflex laws' terms per side (excitation units)"),),
    family=REFLEX.name, read=lambda params, data: {"reflex_terms": recorded_terms(params, data)},
    muscles=True, dims={"reflex_term": TERMS})


def register(controller_type: type, family: ControllerFamily) -> None:
    """Run controllers of `controller_type` with `family`."""
    _FAMILIES[controller_type] = family


def family_of(controllers) -> ControllerFamily:
    """The family of a batch's controllers (all of one family)."""
    families = {id(f): f for f in map(_family, {type(c) for c in controllers})}
    if len(families) != 1:
        raise MusclegaitError("a batch runs controllers of one family (got "
                              f"{', '.join(sorted(f.name for f in families.values()))})")
    return next(iter(families.values()))


def _family(kind: type) -> ControllerFamily:
    for base in kind.__mro__:
        if base in _FAMILIES:
            return _FAMILIES[base]
    raise MusclegaitError(f"no controller family runs {kind.__name__} controllers (known: "
                          f"{', '.join(sorted(k.__name__ for k in _FAMILIES))})")
