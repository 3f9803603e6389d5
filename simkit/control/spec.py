"""The controller's static structure, shared by a batch: ControlSpec (with one StateSpec per
FSM state), and the constants fixed in SimBiCon's code. Built by `simkit.control.structure`.
Reference: SimBiCon notes (docs/simbicon.md) §2.2, §4, §8."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.schema import STATE_STANCES
from simkit.control.splines import SplineTable

LEFT, RIGHT = 0, 1
STANCE_CODES = {rule: i for i, rule in enumerate(STATE_STANCES)}   # left 0, right 1 (= LEFT, RIGHT)
TRANSITIONS = ("footDown", "timeUp")

# Constants fixed in SimBiCon's code (SimBiCon notes §2.2, §4.7; mathLib.h).
MIN_PHASE_FOOT_DOWN = 0.5       # minPhiBeforeTransitionOnFootContact
MIN_SWING_FOOT_FORCE = 20.0     # minSwingFootForceForContact, N
FADE_H_MIN, FADE_H_MAX = 0.2, 0.4   # height fade on the pelvis CoM height, m
ZERO_TOL = 1e-10                # IS_ZERO
GRAVITY = 9.8                   # rootPredictiveTorque uses 9.8


@dataclass(frozen=True, eq=False)
class StateSpec:
    """Static structure of one FSM state. T trajectories, Nc components, Nf feedback terms.

    Rows: 0..nj-1 are joints (model order), nj is the root (pelvis world orientation)."""
    index: int
    duration_col: int
    next_state: int               # resolved (an out-of-range index means state 0, as SimBiCon)
    foot_down: bool               # transitionOn footDown (else timeUp)
    stance_rule: int              # STANCE_CODES
    traj_names: tuple[str, ...]
    n_traj: int
    theta_cols: np.ndarray        # (Cmax, T+1) spline-value column of each trajectory's components
                                  # (padding: the constant 0); trajectory T is the identity
    mono: np.ndarray              # (2^Cmax, 4, T+1, 1) q = sum over the products of one cos or sin
                                  # per component (mono[m]) of these quaternions (see structure)
    mono_pick: np.ndarray         # (Cmax, 2^Cmax) the factor of component c in monomial m: row
                                  # b_c(m)·Cmax + c of the (cos, sin) × components values
    strength_cols: np.ndarray     # (T+1,) spline-value columns of the strengths, then the constant 1
    fb_cols: np.ndarray           # (Nf,) value column of each component with feedback (its
                                  # feedback-adjusted value goes to column S + 2 + fb_slice)
    fb_axis: np.ndarray           # (3, 1, 1, Nf) unit feedbackProjectionAxis, component-first
    fb_slice: slice               # columns of the ControlParams.fb_* arrays
    fb_out: slice                 # value columns of the feedback-adjusted components
    fb_off: np.ndarray            # (3, 2) value columns of d0 and v0 (x, the 0, z), component-first
    row_map: np.ndarray           # (2, R) per stance: trajectory driving each row, T = none
    has_traj: np.ndarray          # (2, nj) bool: the joint has a trajectory (its strength updates)
    char_frame: np.ndarray        # (2, R) bool: target is in the character frame (root row False)


@dataclass(frozen=True, eq=False)
class ControlSpec:
    """Static controller structure shared by a batch (see module docstring)."""
    nj: int
    nb: int
    joint_names: tuple[str, ...]
    root_body: int
    hips: np.ndarray              # (2,) joint index of [lHip, rHip]
    hip_child: np.ndarray         # (2,) thigh body of [lHip, rHip]
    feet: np.ndarray              # (2,) body index of [lFoot, rFoot]
    root_children: np.ndarray     # joints whose parent is the root (pelvis_torso, lHip, rHip)
    joint_parent: np.ndarray      # (nj,)
    row_child: np.ndarray         # (R,) body driven by each row
    # per code = 2 state + stance (`code_of`):
    row_traj: np.ndarray          # (2 n_states, R) trajectory of each row among all states' (the
                                  # states' T+1 trajectories one after another)
    row_strength: np.ndarray      # (2 n_states, R + 1) value column of each row's strength (its
                                  # trajectory's, else the persisted one, the root row 1), then
                                  # the root trajectory's strength
    row_frame: np.ndarray         # (2 n_states, R) 4 × index into [bodies..., heading, root frame]:
                                  # the frame of the row's target (its first component)
    row_parent_w: np.ndarray      # (2 n_states, R) 1.0 where the target is relative to the parent
                                  # (the frame turns with the parent's angular velocity), else 0.0
    states: tuple[StateSpec, ...]
    next_state: np.ndarray        # (n_states,)
    foot_down: np.ndarray         # (n_states,) bool
    stance_rule: np.ndarray       # (n_states,)
    start_state: int
    starting_stance: int          # LEFT | RIGHT | -1 (keep what startAtState gave)
    splines: SplineTable
    spline_sign: np.ndarray       # (2, S + 2) per stance ±1 on every spline value: reverseTarget-
                                  # AngleOnStance, and x of d0, v0 negated in right stance
    n_values: int                 # W: columns of compute_torques' per-step values: the S splines,
                                  # 0, 1, the F feedback-adjusted components, the nj persisted strengths
    batch_tables: dict            # B -> index tables of `compute_torques` (built on first use)
    spline_order: np.ndarray      # (S,) canonical spline index (controller_splines) of each table column
    spline_labels: tuple[str, ...]
    fb_labels: tuple[str, ...]
    row_labels: tuple[str, ...]

    @property
    def R(self) -> int:
        return self.nj + 1

    @property
    def n_states(self) -> int:
        return len(self.states)

    def code_of(self, state: np.ndarray, stance: np.ndarray) -> np.ndarray:
        """(B,) index of the per-code tables: 2 state + stance."""
        return stance if len(self.states) == 1 else 2 * state + stance
