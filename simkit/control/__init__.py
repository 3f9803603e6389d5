"""The SimBiCon controller, batched over B bipeds (SimBiCon notes (docs/simbicon.md) §4).

Files: `spec` (ControlSpec: static structure, constants), `params` (ControlParams: per-biped
values; ControlState), `compile` (controllers -> spec by `structure`, params by `values`),
`splines` (Catmull-Rom trajectories), `rotations` (component-first quaternion math), `torques`
(compute_torques and the pipeline's control stage), `fsm` (init_control, advance_control and
the pipeline's phase stage).

    spec, params = compile_controllers(model, controllers)    # once per batch
    cstate = init_control(spec, params, B)
    every step:
        torque, targets = compute_torques(spec, params, cstate, kin)   # before the physics step
        ... physics step ...
        cstate, swapped = advance_control(spec, params, cstate, foot_force, dt)   # after it

What `compute_torques` does, in SimBiCon's order (SimBiCon notes §4.2–4.7):
1. Character frame q_h = heading of the pelvis (swing–twist about +y); d = q_h*(x_com −
   x_stanceFoot), v = q_h* v_com.
2. Every spline of the current FSM state at min(φ, 1) (`control_splines`).
3. Per trajectory, per component: θ = ±spline (reverseTargetAngleOnStance) + cd·clamp((d−d0)·a)
   + cv·clamp((v−v0)·a) (d0, v0 with x negated in right stance); q = q_N ⋯ q_1.
4. Targets resolved per stance (SWING_/STANCE_); character-frame trajectories, and always the
   swing hip, target the child's world orientation q_h·q; the root trajectory targets the pelvis
   world orientation rot(desiredHeading, y)·q (heading control) or q_h·q.
5. PD on quaternions for every joint and the root in one batch of R = nj + 1 rows: with the
   child's current and desired world orientations, q_err = q_child*·q_desired, τ = Kp·θ·axis·
   sgn(q_err.w) − Kd·ω, ω the child's angular velocity relative to the frame (the parent, or
   the world for character-frame rows), times the joint strength, scaled per axis and clamped
   to ±scale·maxTorque in the child frame. This equals SimBiCon's computePDTorque computed in
   parent coordinates (SimBiCon notes §4.4), with the opposite sign (see below).
6. Root make-up torque M = −τ_root − Σ τ_(children of the pelvis), split r·s_root·M on the stance
   hip and (1−r)·s_root·M on the swing hip, r = stance-foot share of the vertical ground force;
   stance-hip yaw damping; hips clamped in the thigh frame; everything times the height fade.

Sign convention: the returned torque τ_j (world frame) acts ON THE CHILD body of joint j; the
parent receives −τ_j. This is the negative of SimBiCon's stored torque (SimBiCon notes §4.4).

`compute_torques` also replaces `cstate.strength` by the updated persistent joint strengths
(SimBiCon notes §8.6) — the only field it touches; `compute_torques(..., targets=False)` skips the
recorded target quaternions (returns None for them). `advance_control` returns a new
ControlState.
"""
from simkit.control.compile import compile_controllers
from simkit.control.fsm import advance_control, init_control, phase_stage
from simkit.control.params import ControlParams, ControlState
from simkit.control.spec import LEFT, RIGHT, ControlSpec
from simkit.control.splines import catmull_rom
from simkit.control.torques import ControlInputs, compute_torques, stage

__all__ = ["ControlSpec", "ControlParams", "ControlState", "ControlInputs", "compile_controllers",
           "init_control", "compute_torques", "advance_control", "stage", "phase_stage",
           "catmull_rom", "LEFT", "RIGHT"]
