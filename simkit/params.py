"""Params: the per-biped values of a batch (leading axis B) in one bundle with one `take(rows)`,
so that a parameter group can target a muscle's Fmax as it targets a PD gain.

    controller    the controller family that runs the batch (`simkit.controllers`; SimBiCon
                  when control is given without one), or None without a controller
    control       the family's per-biped values (SimBiCon: ControlParams: PD gains, knots,
                  feedback, durations, desired heading), or None without a controller
    muscle        the muscles' per-biped values (Fmax, l_opt, l_slack; their own `take(rows)`),
                  None without muscles
    pushes        simkit.forces.Pushes: the scripted pushes of each biped, or None
    ground        simkit.contact.Ground: each biped's ground plane and friction, or None for
                  the plane y = 0 with the model's friction
    turns         Turns: a scheduled change of each biped's desired heading, or None
    control_spec  the controller structure the batch shares (not per biped; SimBiCon: ControlSpec)

Pushes live here, not in a per-rollout setting, because `pipeline.step(model, params, data)`
needs them and they can differ per biped (a batch of perturbations); the desired heading is a
controller value (SimBiCon's desiredHeading), so it lives in ControlParams; a turn replaces it
at its time (`turned`, called by the rollout loop before each step)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from simkit import batch
from simkit.contact import Ground
from simkit.controllers import SIMBICON, family_of
from simkit.forces import Pushes
from simkit.muscle import MuscleParams
from simkit.types import Model


@dataclass(frozen=True, eq=False)
class Turns:
    """A change of desired heading per biped: from time[b] (s; inf = none) on, biped b's
    desired heading is heading[b] (rad about +y)."""
    time: np.ndarray              # (B,)
    heading: np.ndarray           # (B,)

    def take(self, rows) -> "Turns":
        return batch.take(self, rows)


@dataclass(frozen=True, eq=False)
class Params:
    control: object | None = None
    muscle: object | None = None
    pushes: Pushes | None = None
    ground: Ground | None = None
    turns: Turns | None = None
    control_spec: object | None = None
    controller: object | None = None

    def __post_init__(self):
        if self.controller is None and self.control is not None:
            object.__setattr__(self, "controller", SIMBICON)

    def take(self, rows) -> "Params":
        """The bipeds `rows` (an index array, mask or slice) as a new Params."""
        return batch.take(self, rows)


def turned(params: Params, t: float) -> Params:
    """params with the turns due at time t made: their heading becomes the desired heading and
    their time inf; params itself when none is due."""
    turns = params.turns
    if turns is None or not (due := turns.time <= t).any():
        return params
    heading = np.where(due, turns.heading, params.control.desired_heading)
    return dataclasses.replace(params, control=params.controller.with_heading(params.control, heading),
                               turns=Turns(np.where(due, np.inf, turns.time), turns.heading))


def make_params(model: Model, controllers, *, pushes=(), desired_heading: np.ndarray | float = 0.0,
                muscles=None) -> Params:
    """Params of len(controllers) bipeds (controllers of one family and structure, run by
    `simkit.controllers.family_of(controllers)`) with the same pushes
    (a sequence of simkit.Push) and desired heading(s) (rad about +y, scalar or (B,)); muscles:
    one MuscleSet per biped (its muscles' Fmax, l_opt, l_slack), None for the model's own."""
    family = family_of(controllers)
    spec, cparams = family.compile(model, controllers)
    cparams.desired_heading[:] = desired_heading
    mparams = None
    if model.muscles is not None:
        mparams = (MuscleParams.defaults(model.muscles, len(controllers)) if muscles is None
                   else MuscleParams.of(model.muscles, muscles))
    return Params(control=cparams, muscle=mparams, pushes=Pushes.of(model, pushes, len(controllers)),
                  control_spec=spec, controller=family)
