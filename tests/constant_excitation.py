"""A toy controller family written against the controller protocol (simkit.controllers) on both
engines: every muscle excited at a constant `excitation` from ON_AT s on, 0 before; no torques.
The NumPy side is `ConstantFamily`; the compiled side is `ConstantCompiled` (its record) and the
kernels below (`simkit.compiled.stages`); then what the rest of the project reads of it: its
gait-file section (`[controller] kind = "constant-excitation"`, `excitation = 0.3`, an optional
`start`), its parameter group (`constant.excitation`) and its logged channel group
(`constant_excitation`: the excitation it gives, per biped). The last lines register all of it,
as a family of the user's own would."""
import dataclasses
from collections import namedtuple
from types import SimpleNamespace

import numpy as np

import optimize.params
from gaits import toml_io
from gaits.schema import GaitState
from simkit import batch, channels, controllers
from simkit.compiled.cache import kernel
from simkit.compiled.stages import register_controller

ON_AT = 0.1          # s: the excitation switches on here


@dataclasses.dataclass(frozen=True)
class ConstantExcitation:
    """Every muscle excited at `excitation` from ON_AT s on, 0 before; no torques."""
    excitation: float
    start: GaitState | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Values:
    excitation: np.ndarray          # (B,)
    desired_heading: np.ndarray     # (B,)

    def take(self, rows):
        return batch.take(self, rows)


@dataclasses.dataclass(eq=False)
class State:
    stance: np.ndarray
    phase: np.ndarray

    def take(self, rows):
        return batch.take(self, rows)


class ConstantFamily:
    name = "constant-excitation"

    def compile(self, model, cons):
        return None, Values(np.array([c.excitation for c in cons]), np.zeros(len(cons)))

    def init(self, spec, params, B):
        return State(np.zeros(B, np.int64), np.zeros(B))

    def start(self, controller):
        return controller.start

    def stage(self, model, params, data, targets=False):
        on = params.control.excitation if data.t >= ON_AT - 1e-9 else np.zeros(data.B)
        data.torque = data.targets = None
        data.excitation = np.repeat(on[:, None], model.muscles.nm, axis=1)
        return data

    def phase_stage(self, model, params, data):
        data.swapped = np.zeros(data.B, bool)
        return data

    def with_heading(self, values, heading):
        return dataclasses.replace(values, desired_heading=heading)

    kernel_module = __name__          # its compiled side: COMPILED below




# ---- the compiled side

ConstantRecord = namedtuple("ConstantRecord", ["excitation", "heading", "stance", "phase"])  # (B,) each


class ConstantCompiled:
    gives_torque = False

    def record(self, model, spec, values, B):
        return ConstantRecord(np.array(values.excitation, float), np.array(values.desired_heading, float),
                              np.zeros(B, np.int64), np.zeros(B))

    def take(self, C, rows):
        return batch.take_rows(C, rows)

    def state(self, rec, t):
        return State(rec.stance.copy(), rec.phase.copy())

    def desired_heading(self, rec):
        return rec.heading


COMPILED = ConstantCompiled()


@kernel(inline="always")
def _start(C, b):
    pass


@kernel(inline="always")
def _forward(C, b, t, K, q, qd, foot_force, MU, mout, torque, target, want_targets, u):
    on = C.excitation[b] if t >= ON_AT - 1e-9 else 0.0
    for m in range(u.shape[0]):
        u[m] = on
    return True


@kernel(inline="always")
def _advance(C, b, foot_force, dt):
    return False


@kernel(inline="always")
def _phase(C, b):
    return C.phase[b], C.stance[b]


@kernel(inline="always")
def _turn(C, b, heading):
    C.heading[b] = heading


# ---- the gait file, the optimizer and the run file

def _check(con, biped, tables):
    """(key, problem) or None: the excitation is a neural one, in [0, 1]; the start state names
    the biped's joints."""
    if not 0.0 <= con.excitation <= 1.0:
        return "controller.excitation", f"must be in [0, 1] (got {con.excitation:g})"
    return tables.check(con.start, biped)


class ConstantGroup:
    """`constant.excitation`: the excitation level."""
    levels = ("field",)
    on = ConstantExcitation

    def index(self, con):
        return {"constant.excitation": ("excitation", con.excitation)}

    def apply(self, con, changes):
        return dataclasses.replace(con, **dict(changes))


def logged_level(params, data):
    """The excitation the family gives at data.t, (B,): the `excitation_level` channel."""
    level = params.control.excitation
    return {"excitation_level": level if data.t >= ON_AT - 1e-9 else np.zeros_like(level)}


LEVEL = channels.Channel("excitation_level", (), "f4", "", "the excitation every muscle is given")

# --8<-- [start:register]
register_controller(ConstantRecord, SimpleNamespace(start=_start, forward=_forward, advance=_advance,
                                                    phase=_phase, turn=_turn))
controllers.register(ConstantExcitation, ConstantFamily())
toml_io.register_controller_kind(ConstantFamily.name, ConstantExcitation,
                                 lambda table, tables: tables.read(ConstantExcitation, table),
                                 lambda con, tables: tables.write(ConstantExcitation, con), _check)
optimize.params.register_group("constant", ConstantGroup(), "a constant-excitation controller")
channels.register_group("constant_excitation", (LEVEL,), family=ConstantFamily.name,
                        read=logged_level, muscles=True)
# --8<-- [end:register]
