"""Data: every per-step array of a batch of B bipeds, one record with one `take(rows)`.

Stages (`simkit.pipeline`) replace fields, never write into the arrays they find there, so an
Observation or a recorder may keep references across steps. Shapes (leading axis B):

    t              float, simulated time (s)
    q (B, nq), qd (B, nv)      generalized coordinates and velocities (see `simkit.types.Model`)
    control        the controller's state (simkit.controllers: `stance`, `phase` (B,) and the
                   family's own; SimBiCon: ControlState with FSM state, strengths) or None
    muscle         the actuator state of the muscles (activations, delay buffers; its own
                   `take(rows)`), None without muscles
    kin            Kinematics of (q, qd);  com, com_vel (B, 3) whole-body CoM, world
    torque         (B, nj, 3) controller feedback torques on each joint's child, world frame
    excitation     (B, nm) neural excitations a controller gives the muscles directly, or None
    targets        (B, nj, 4) target joint orientations relative to the parent (recorded steps)
    qfrc_control   (B, nv) controller torques on the TORQUE-mode joints' DOFs
    qfrc_spring    (B, nv) spring–dampers of the PASSIVE-mode joints, None if none
    qfrc_passive   (B, nv) soft joint limits + joint damping
    f_contact      (B, nb, 6) ground forces on the bodies: spatial [moment at origin, force]
    f_applied      (B, nb, 6) scripted pushes, None when none is active
    push_start     (B, P) when each push starts (inf: a phase push not yet triggered), None
                   without phase pushes;  cycle_phase (B,) the gait-cycle phase of the last
                   push stage (simkit.forces.cycle_phase), which phase pushes trigger on
    f_muscle       (B, nb, 6) muscle forces at their via points, None without muscles
    muscle_out     simkit.muscle.MuscleOutputs of the last muscle stage (ã, u, a, F, l_MTU, ...)
    foot_force, foot_cop (B, 2, 3) ground force and centre of pressure of [left, right] foot
    qdd            (B, nv) accelerations of the last dynamics stage
    swapped        (B,) bool: the last phase advance changed the stance (one walking step)

After `pipeline.forward` every field describes time t; after `pipeline.advance`, t/q/qd/control
are the next step's and the rest still describe the step just taken (the controller reads that
step's foot forces, as SimBiCon does)."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from simkit import batch
from simkit.kinematics import Kinematics


@dataclass(slots=True, eq=False)
class Data:
    t: float
    q: np.ndarray
    qd: np.ndarray
    control: object | None = None
    muscle: object | None = None
    kin: Kinematics | None = None
    com: np.ndarray | None = None
    com_vel: np.ndarray | None = None
    torque: np.ndarray | None = None
    excitation: np.ndarray | None = None
    targets: np.ndarray | None = None
    qfrc_control: np.ndarray | None = None
    qfrc_spring: np.ndarray | None = None
    qfrc_passive: np.ndarray | None = None
    f_contact: np.ndarray | None = None
    f_applied: np.ndarray | None = None
    push_start: np.ndarray | None = None
    cycle_phase: np.ndarray | None = None
    f_muscle: np.ndarray | None = None
    muscle_out: object | None = None
    foot_force: np.ndarray | None = None
    foot_cop: np.ndarray | None = None
    qdd: np.ndarray | None = None
    swapped: np.ndarray | None = None

    @property
    def B(self) -> int:
        return self.q.shape[0]

    def take(self, rows) -> "Data":
        """The bipeds `rows` (an index array, mask or slice) as a new Data."""
        return batch.take(self, rows)


@dataclass(slots=True, eq=False)
class Window:
    """K consecutive observed instants of a batch of B bipeds (`simkit.engine.Sim.run_window`):
    Data's observed fields with a leading (K, B), for a rollout to hand its monitors and
    objective terms at once. t (K,); kin's R, quat, pos, V, omega, vel, joint_quat; stance,
    phase (K, B) of the controller; desired_heading (K, B) after the turns made by each instant;
    swaps (K, B) the stance swaps (walking steps) made since the instant before; torque,
    targets and muscle_out (simkit.muscle.MuscleOutputs) None where the batch has none."""
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    kin: Kinematics
    com: np.ndarray
    com_vel: np.ndarray
    foot_force: np.ndarray
    foot_cop: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    desired_heading: np.ndarray
    swaps: np.ndarray
    torque: np.ndarray | None = None
    targets: np.ndarray | None = None
    muscle_out: object | None = None


def stack_window(instants: list[Data], desired_heading: np.ndarray, swaps: np.ndarray) -> Window:
    """The Window of K consecutive instants (Data after a forward, with the controller's
    `stance` and `phase`), with their desired headings and stance swaps (K, B)."""
    stack = lambda name, of=lambda d: d: (None if getattr(of(instants[0]), name) is None
                                           else np.stack([getattr(of(d), name) for d in instants]))
    kin = Kinematics(**{f.name: stack(f.name, lambda d: d.kin) for f in fields(Kinematics)})
    m = instants[0].muscle_out
    muscle_out = None if m is None else type(m)(**{f.name: stack(f.name, lambda d: d.muscle_out)
                                                   for f in fields(m)})
    return Window(t=np.array([d.t for d in instants]), q=stack("q"), qd=stack("qd"), kin=kin,
                  com=stack("com"), com_vel=stack("com_vel"), foot_force=stack("foot_force"),
                  foot_cop=stack("foot_cop"), stance=stack("stance", lambda d: d.control),
                  phase=stack("phase", lambda d: d.control), desired_heading=desired_heading,
                  swaps=swaps, torque=stack("torque"), targets=stack("targets"), muscle_out=muscle_out)
