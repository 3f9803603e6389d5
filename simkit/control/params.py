"""The controller's per-biped values (ControlParams) and evolving state (ControlState), arrays
with a leading axis B, each with `take(rows)`. Built by `simkit.control.values` and
`simkit.control.fsm.init_control`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit import batch


@dataclass(eq=False)
class ControlParams:
    """Per-biped values, leading axis B. PD rows: joints in model order, then the root (row nj).
    Knot arrays are padded per `ControlSpec.splines` (labels in `spec.spline_labels`)."""
    kp: np.ndarray                # (B, R)
    kd: np.ndarray                # (B, R)
    max_torque: np.ndarray        # (B, R)
    scale: np.ndarray             # (B, R, 3) per axis, child body frame
    knot_t: np.ndarray            # (B, S, K) knot phases
    knot_v: np.ndarray            # (B, S, K) knot values (angles, strengths, d0/v0)
    fb_cd: np.ndarray             # (B, F)
    fb_cv: np.ndarray             # (B, F)
    fb_d_min: np.ndarray          # (B, F)
    fb_d_max: np.ndarray          # (B, F)
    fb_v_min: np.ndarray          # (B, F)
    fb_v_max: np.ndarray          # (B, F)
    duration: np.ndarray          # (B, n_states) state time T (phase = t / T)
    stance_hip_damping: np.ndarray        # (B,) <= 0: off
    stance_hip_max_velocity: np.ndarray   # (B,)
    root_predictive_torque_scale: np.ndarray  # (B,)
    desired_heading: np.ndarray   # (B,) rad about +y (SimGlobals::desiredHeading, default 0)
    heading_control: np.ndarray   # (B,) bool (SimGlobals::forceHeadingControl, default on)

    def __post_init__(self):
        # `compute_torques` keeps tables built from these (`derived`): they must not change in
        # place (make a new ControlParams, e.g. dataclasses.replace, to change them)
        for a in (self.kp, self.max_torque, self.scale, self.knot_t, self.knot_v, self.fb_cd, self.fb_cv,
                  self.fb_d_min, self.fb_d_max, self.fb_v_min, self.fb_v_max, self.duration,
                  self.stance_hip_damping, self.stance_hip_max_velocity,
                  self.root_predictive_torque_scale):
            a.flags.writeable = False

    @property
    def B(self) -> int:
        return self.kp.shape[0]

    def derived(self, build):
        """build(self), made on the first call and kept (per ControlParams: `take` and
        dataclasses.replace make new ones)."""
        d = self.__dict__.get("_derived")
        if d is None:
            d = self.__dict__["_derived"] = build(self)
        return d

    def take(self, rows) -> "ControlParams":
        """The bipeds `rows` (an index array, mask or slice) as a new ControlParams."""
        return batch.take(self, rows)


@dataclass(eq=False)
class ControlState:
    """Per-biped controller state. `strength` is SimBiCon's persistent joint strength: it is
    recomputed by `compute_torques` for joints that have a trajectory in the current state and
    kept otherwise (SimBiCon notes §8.6). compute_torques assigns a new array to `strength`; successive
    states may share arrays, so replace fields rather than writing into them."""
    state: np.ndarray             # (B,) int FSM state index
    phase: np.ndarray             # (B,) φ = time / T (may exceed 1 until the transition)
    stance: np.ndarray            # (B,) int 0 left, 1 right
    time: np.ndarray              # (B,) seconds in the current state
    strength: np.ndarray          # (B, nj)

    def take(self, rows) -> "ControlState":
        return batch.take(self, rows)

    def copy(self) -> "ControlState":
        return ControlState(self.state.copy(), self.phase.copy(), self.stance.copy(),
                            self.time.copy(), self.strength.copy())
