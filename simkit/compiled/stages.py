"""The step's optional stages, dispatched on the type of their record when the step compiles.

A batch hands the step one record per optional stage, or None where its model lacks the
feature (no controller, no muscles, no passive-mode springs). Each function here is a Numba
`overload`: for None it compiles to nothing (a constant), for a record to that stage's kernel.
So a step is specialised per combination of the stages a model uses, without stand-in tables,
and Numba caches each combination under its own signature.

Controllers dispatch on the record's namedtuple class: a controller family's kernel module
registers its record type and its kernels with `register_controller(Record, kernels)`, where
`kernels` has these njit functions, with these argument names (C: the family's record; b: the
biped; the step inlines their Python functions, so a record is copied once per call):

    start(C, b)                                   the start state (= family.init)
    forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u) -> bool
        torques (nj, 3) on each joint's child (zeros if it gives none) and, when it drives the
        muscles itself, their excitations u (nm,): returns True then (= family.stage);
        MU the muscle record (or None), mout (N_OUTPUTS, nm) the last muscle step's outputs
    advance(C, b, foot_force, dt) -> bool         the phase after the physics; True: swapped
    phase(C, b) -> (float, int)                   the gait phase and stance (phase pushes)
    turn(C, b, heading)                           a new desired heading (a scheduled turn)
"""
from __future__ import annotations

from numba.core.errors import TypingError
from numba.extending import overload

from simkit.actuation_kernel import spring_forces
from simkit.compiled.optional import is_none as _is_none
from simkit.muscle.kernel import muscle_step

_CONTROLLERS: dict[type, object] = {}


def register_controller(record_type: type, kernels) -> None:
    """Run a controller family whose compiled record is a `record_type` namedtuple with
    `kernels` (see the module docstring)."""
    _CONTROLLERS[record_type] = kernels


def _kernels(C):
    cls = getattr(C, "instance_class", None)
    if cls not in _CONTROLLERS:
        raise TypingError(f"no compiled controller family is registered for {C}")
    return _CONTROLLERS[cls]


# The stubs: only their overloads run (inside kernels).
def control_start(C, b):
    pass


def control_forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u):
    pass


def control_advance(C, b, foot_force, dt):
    pass


def control_phase(C, b):
    pass


def control_turn(C, b, heading):
    pass


def muscle_forward(MU, b, K, torque, dt, f_muscle, out, excited, u):
    pass


def spring_forward(SP, q, qd, K, out):
    pass


@overload(control_start, inline="always")
def _control_start(C, b):
    if _is_none(C):
        return lambda C, b: None
    return _kernels(C).start.py_func          # inlined itself: one copy of the record, not two


@overload(control_forward, inline="always")
def _control_forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u):
    if _is_none(C):
        return lambda C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u: False
    return _kernels(C).forward.py_func


@overload(control_advance, inline="always")
def _control_advance(C, b, foot_force, dt):
    if _is_none(C):
        return lambda C, b, foot_force, dt: False
    return _kernels(C).advance.py_func


@overload(control_phase, inline="always")
def _control_phase(C, b):
    if _is_none(C):
        return lambda C, b: (0.0, 0)
    return _kernels(C).phase.py_func


@overload(control_turn, inline="always")
def _control_turn(C, b, heading):
    if _is_none(C):
        return lambda C, b, heading: None
    return _kernels(C).turn.py_func


@overload(muscle_forward, inline="always")
def _muscle_forward(MU, b, K, torque, dt, f_muscle, out, excited, u):
    if _is_none(MU):
        return lambda MU, b, K, torque, dt, f_muscle, out, excited, u: None
    def impl(MU, b, K, torque, dt, f_muscle, out, excited, u):
        muscle_step(MU.T, MU.P, b, MU.S, MU.E, K, torque, dt, f_muscle, out, MU.W, excited, u)
    return impl


@overload(spring_forward, inline="always")
def _spring_forward(SP, q, qd, K, out):
    if _is_none(SP):
        return lambda SP, q, qd, K, out: None
    return lambda SP, q, qd, K, out: spring_forces(SP, q, qd, K, out)
