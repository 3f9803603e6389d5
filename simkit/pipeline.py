"""One simulation step as a list of stages, each `stage(model, [params,] data) -> data`.

    forward:  kinematics -> controller (its family's stage: simkit.controllers) -> actuation
              (torque | passive springs | muscles)
    advance:  contact -> applied forces (pushes) -> passive -> dynamics -> integration
              -> controller phase advance
    step = advance after forward

`forward` computes everything that depends on the current state alone, so an observation
between the two halves sees one consistent instant (what `rollout` does); `advance` moves the
state by model.dt. Order as SimBiCon (SimBiCon notes §3.1): the controller computes torques from the
current state and the contact forces of the previous step (data.foot_force, set by the last
contact stage, or by `init`); the physics advances; the controller's phase advances and it may
switch stance on the new contact forces. The stages hold the physics; this file only orders
them. The muscle stage (`simkit.muscle.stage`) runs inside `actuation.stage`."""
from __future__ import annotations

import numpy as np

from simkit import actuation, contact, dynamics, forces, integrator, kinematics, passive
from simkit.data import Data
from simkit.params import Params
from simkit.types import Model


def init(model: Model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0) -> Data:
    """Data at a start state q (B, nq), qd (B, nv): the controller's start state, and the
    kinematics and ground forces of that state (what the first control step reads)."""
    family = params.controller
    cstate = None if family is None else family.init(params.control_spec, params.control, q.shape[0])
    data = Data(t=t, q=q, qd=qd, control=cstate)
    data = kinematics.stage(model, data)
    return contact.stage(model, params, data)


def forward(model: Model, params: Params, data: Data, *, targets: bool = False) -> Data:
    """The stages of the current state; `targets`: also the controller's target orientations."""
    data = kinematics.stage(model, data)
    if params.controller is None:
        data.torque = data.targets = data.excitation = None
    else:
        data = params.controller.stage(model, params, data, targets=targets)
    data = actuation.stage(model, params, data)
    return data


def advance(model: Model, params: Params, data: Data) -> Data:
    """The physics of one step from a forwarded Data, then the controller's phase advance."""
    data = contact.stage(model, params, data)
    data = forces.stage(model, params, data)
    data = passive.stage(model, data)
    data = dynamics.stage(model, data)
    data = integrator.stage(model, data)
    if params.controller is not None:
        data = params.controller.phase_stage(model, params, data)
    return data


def step(model: Model, params: Params, data: Data, *, targets: bool = False) -> Data:
    """One step of model.dt: every stage, in order."""
    return advance(model, params, forward(model, params, data, targets=targets))
