"""SimBiCon's finite-state machine, batched: the start state, and after each physics step the
phase advance and the footDown/timeUp transition with its stance swap (SimBiCon notes §4.1, §8.5)."""
from __future__ import annotations

import numpy as np

from simkit.control.derived import values_of
from simkit.control.params import ControlParams, ControlState
from simkit.control.spec import LEFT, MIN_PHASE_FOOT_DOWN, MIN_SWING_FOOT_FORCE, STANCE_CODES, ControlSpec

_STANCE_REVERSE, _STANCE_SAME = STANCE_CODES["reverse"], STANCE_CODES["same"]


def _state_stance(rule: np.ndarray, old: np.ndarray) -> np.ndarray:
    """SimBiConState::getStateStance, vectorized: rule (B,) codes, old (B,) stance."""
    return np.where(rule == _STANCE_REVERSE, 1 - old,
                    np.where(rule == _STANCE_SAME, old, rule))


def init_control(spec: ControlSpec, params: ControlParams, B: int | None = None) -> ControlState:
    """The start state (SimBiCon notes §8.5): stance left, then `startAtState` (FSM ← start state, its
    stateStance applied to the stance, φ = 0), then `startingStance` if given."""
    if B is None:
        B = params.B
    if B != params.B:
        raise ValueError(f"init_control: B = {B} but params hold {params.B} bipeds")
    state = np.full(B, spec.start_state, dtype=np.int64)
    stance = _state_stance(spec.stance_rule[state], np.full(B, LEFT, dtype=np.int64))
    if spec.starting_stance >= 0:
        stance = np.full(B, spec.starting_stance, dtype=np.int64)
    return ControlState(state=state, phase=np.zeros(B), stance=stance.astype(np.int64),
                        time=np.zeros(B), strength=np.ones((B, spec.nj)))


def advance_control(spec: ControlSpec, params: ControlParams, cstate: ControlState,
                    foot_force: np.ndarray, dt: float) -> tuple[ControlState, np.ndarray]:
    """After a physics step: φ += dt/T, then the transition test (SimBiCon notes §4.1).

    foot_force: (B, 2, 3) ground force on [left, right] foot+toes. footDown: (φ > 0.5 and
    |F_swing·y| > 20 N) or φ >= 1; timeUp: φ >= 1. On a transition: FSM ← nextState, stance
    from the new state's stateStance, φ = 0. Returns (new ControlState, swapped (B,) bool: the
    stance changed this step — one walking step)."""
    B = cstate.phase.shape[0]
    st = cstate.state
    stance = cstate.stance
    rate = values_of(spec, params).rate
    inc = rate.get(dt)
    if inc is None:                          # T = 0: an infinite rate, a transition at once
        with np.errstate(divide="ignore"):
            inc = rate[dt] = np.ascontiguousarray((dt / params.duration).T)   # (n_states, B)
    one = spec.n_states == 1
    phase = cstate.phase + (inc[0] if one else inc[st, np.arange(B)])
    time = cstate.time + dt
    at_end = phase >= 1.0
    if one and not spec.foot_down[0]:
        trans = at_end
    else:
        fy = foot_force[:, :, 1]
        swing_down = np.abs(np.where(stance == LEFT, fy[:, 1], fy[:, 0])) > MIN_SWING_FOOT_FORCE
        foot_down = (phase > MIN_PHASE_FOOT_DOWN) & swing_down | at_end
        trans = foot_down if one else np.where(spec.foot_down[st], foot_down, at_end)
    # strength is shared, not copied: compute_torques replaces the array, never writes into it
    if not trans.any():
        return ControlState(st, phase, stance, time, cstate.strength), np.zeros(B, dtype=bool)
    new_st = np.where(trans, spec.next_state[st], st)
    new_stance = np.where(trans, _state_stance(spec.stance_rule[new_st], stance), stance)
    out = ControlState(new_st, np.where(trans, 0.0, phase), new_stance,
                       np.where(trans, 0.0, time), cstate.strength)
    return out, new_stance != stance


def phase_stage(model, params, data):
    """Pipeline stage, after the physics: the FSM phase advance and transition on the new foot
    forces -> data.control, data.swapped (B,) bool (the stance changed: one walking step)."""
    if params.control is not None:
        data.control, data.swapped = advance_control(params.control_spec, params.control,
                                                     data.control, data.foot_force, model.dt)
    return data
