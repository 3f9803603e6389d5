"""Model (static structure, built once) and State (batched arrays with a leading axis B)."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import ACTUATION_MODES, JOINT_TYPES, Biped

JOINT_CODES = {kind: i for i, kind in enumerate(JOINT_TYPES)}     # gaits.schema's names, in order
BALL, HINGE, UNIVERSAL = (JOINT_CODES[k] for k in ("ball", "hinge", "universal"))
NQ_OF = {BALL: 4, HINGE: 1, UNIVERSAL: 2}     # coordinates: ball quaternion, hinge/universal angles
NV_OF = {BALL: 3, HINGE: 1, UNIVERSAL: 2}     # velocities
ROOT_NQ, ROOT_NV = 7, 6                       # free root: position + quaternion; linear + angular velocity


def coordinate_sizes(joint_types) -> tuple[int, int]:
    """(nq, nv) of a free root and joints of the given type names ("ball", "hinge", "universal")."""
    codes = [JOINT_CODES[t] for t in joint_types]
    return ROOT_NQ + sum(NQ_OF[c] for c in codes), ROOT_NV + sum(NV_OF[c] for c in codes)
ENGINES = ("compiled", "numpy")            # what runs a model's rollouts (simkit.engine)
DEFAULT_ENGINE = "compiled"


def check_engine(name: str) -> str:
    """name if it is an engine, else a MusclegaitError naming the engines."""
    if name not in ENGINES:
        raise MusclegaitError(f"unknown engine {name!r} (engines: {', '.join(ENGINES)})")
    return name


ACTUATION_CODES = {mode: i for i, mode in enumerate(ACTUATION_MODES)}   # joint actuation modes
TORQUE, MUSCLE, PASSIVE = (ACTUATION_CODES[m] for m in ("torque", "muscle", "passive"))


@dataclass(frozen=True, eq=False)
class JointSprings:
    """Spring–dampers of the passive-mode joints (gaits.schema.JointActuation), per DOF:
    tau = -k (theta - rest) - b theta_dot on hinge/universal angles; on a ball joint
    tau = -k rotvec(q_rest* q_rel) - b omega (child frame). n_s scalar DOFs, n_p ball joints."""
    scalar: np.ndarray            # (n_s,) indices into the model's scalar DOF tables (scalar_q, ...)
    scalar_k: np.ndarray          # (n_s,) stiffness, N m/rad
    scalar_b: np.ndarray          # (n_s,) damping, N m s/rad
    scalar_rest: np.ndarray       # (n_s,) rest angle, rad
    ball: np.ndarray              # (n_p,) indices into model.ball_joint
    ball_k: np.ndarray            # (n_p,)
    ball_b: np.ndarray            # (n_p,)
    ball_rest: np.ndarray         # (n_p, 4) rest orientation relative to the parent


@dataclass(frozen=True, eq=False)
class Model:
    """Static arrays of one biped. Bodies are in breadth-first order, the root (free pelvis)
    first; body i >= 1 is the child of joint i-1, so every tree level is a contiguous slice.

    Coordinates: q = [root pos (3), root quat (4), per joint: ball quat (4) | hinge angle (1) |
    universal angles (b, a) (2)]; qd = [root world linear velocity (3), root local angular
    velocity (3), per joint: ball local angular velocity (3) | hinge rate | universal rates (b, a)].
    Every non-root joint is padded to 3 DOF in the dynamics (`dof_index` = -1 marks padding).
    """
    biped: Biped
    dt: float
    body_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    joint_type: np.ndarray        # (nj,) BALL | HINGE | UNIVERSAL
    body_parent: np.ndarray       # (nb,) parent body, -1 for the root
    joint_parent: np.ndarray      # (nj,) parent body of each joint
    joint_child: np.ndarray       # (nj,) child body (= j + 1)
    levels: tuple[tuple[int, int], ...]   # (start, stop) body slices of depth 1, 2, ...
    ancestors: np.ndarray         # (nb, nb) 1 where column body is on the path root..row body
    body_mass: np.ndarray         # (nb,)
    body_inertia: np.ndarray      # (nb, 3) principal moments about the CoM
    parent_pos: np.ndarray        # (nj, 3) joint position in the parent frame
    child_pos: np.ndarray         # (nj, 3) joint position in the child frame
    axes_child: np.ndarray        # (nj, 3, 3) DOF axes (columns) fixed in the child frame, else 0
    axes_parent: np.ndarray       # (nj, 3, 3) DOF axes (columns) fixed in the parent frame, else 0
    dof_index: np.ndarray         # (nj, 3) index into qd of each padded DOF, -1 = padding
    q_index: tuple[slice, ...]    # per joint, its slice of q
    ball_q: np.ndarray            # (n_ball,) start index in q of each ball quaternion
    ball_v: np.ndarray            # (n_ball,) start index in qd of each ball velocity
    scalar_q: np.ndarray          # (n_scalar,) q index of each hinge/universal angle
    scalar_v: np.ndarray          # (n_scalar,) qd index of the same DOF
    scalar_joint: np.ndarray      # (n_scalar,) joint of each scalar DOF
    scalar_slot: np.ndarray       # (n_scalar,) padded slot (0..2) of each scalar DOF
    scalar_axis: np.ndarray       # (n_scalar, 3) local axis of each scalar DOF
    ball_joint: np.ndarray        # (n_ball,) joint index of each ball
    hinge_joint: np.ndarray       # (n_hinge,) joint index of each hinge
    hinge_scalar: np.ndarray      # (n_hinge,) its scalar DOF
    univ_joint: np.ndarray        # (n_univ,) joint index of each universal joint
    univ_b: np.ndarray            # (n_univ,) scalar DOF of its parent-fixed axis b
    univ_a: np.ndarray            # (n_univ,) scalar DOF of its child-fixed axis a
    armature: np.ndarray          # (nv,) rotor inertia added to the ABA diagonal
    damping: np.ndarray           # (nv,) joint damping, implicit in the step
    limit_lo: np.ndarray          # (nj, 3) soft limit per padded DOF (rad), -inf if none
    limit_hi: np.ndarray          # (nj, 3)
    limit_axes: np.ndarray        # (nj, 3, 3) local (child-frame) axes the ball limits act on
    limit_stiffness: float
    limit_damping: float
    sphere_body: np.ndarray       # (ns,) body of each contact sphere
    sphere_pos: np.ndarray        # (ns, 3) centre in the body frame
    sphere_radius: np.ndarray     # (ns,)
    sphere_foot: np.ndarray       # (ns,) 0 left, 1 right, -1 not a foot
    foot_bodies: np.ndarray       # (2, 2) [left, right] x [foot, toes] body indices
    sphere_to_body: np.ndarray    # (nb, ns) one-hot: sums sphere forces into their bodies
    sphere_to_foot: np.ndarray    # (2, ns) one-hot: sums sphere forces into each foot
    probe_body: np.ndarray = None  # (np,) body of each shape probe point (ground-touch test)
    probe_pos: np.ndarray = None   # (np, 3) probe point in the body frame
    probe_radius: np.ndarray = None  # (np,) clearance of the probe (sphere/capsule radius)
    contact: dict = field(default_factory=dict)   # contact law constants (simkit.contact)
    gravity: float = 9.8
    q_ref: np.ndarray = None      # (nq,) reference pose (identity rotations)
    joint_mode: np.ndarray = None  # (nj,) TORQUE | MUSCLE | PASSIVE actuation of each joint
    springs: JointSprings | None = None   # the passive-mode joints' spring–dampers, None if none
    muscles: object | None = None  # the muscle sub-record (simkit.muscle.MuscleModel), or None
    torque_kept_v: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # qd indices of
                                   # muscle-driven joints' DOFs that keep the controller's torque
    engine: str = "numpy"         # what runs its rollouts (simkit.engine.ENGINES)

    @cached_property
    def level_parent_sum(self) -> tuple[np.ndarray, ...]:
        """Per level, the (n_parents, n_level) one-hot that sums children into their parents
        (the parents form a contiguous slice of the level above)."""
        out = []
        for s, e in self.levels:
            par = self.body_parent[s:e]
            out.append((par[None, :] == np.arange(par.min(), par.max() + 1)[:, None]).astype(float))
        return tuple(out)

    @cached_property
    def ball_q4(self) -> np.ndarray:
        """(n_ball, 4) q indices of each ball joint's quaternion."""
        return self.ball_q[:, None] + np.arange(4)

    @cached_property
    def ball_v3(self) -> np.ndarray:
        """(n_ball, 3) qd indices of each ball joint's angular velocity."""
        return self.ball_v[:, None] + np.arange(3)

    @cached_property
    def implicit_armature(self) -> np.ndarray:
        """(nj, 3, 3) diagonal added to each joint's D in the ABA: armature + h damping (implicit
        damping), 1 on padded DOFs."""
        arm = np.append(self.armature + self.dt * self.damping, 1.0)[self.dof_index]
        return np.where(self.dof_index >= 0, arm, 1.0)[..., None] * np.eye(3)

    @cached_property
    def torque_free_v(self) -> np.ndarray:
        """(n,) qd indices of the DOFs of joints not in TORQUE mode (no controller torque)."""
        dof = self.dof_index[self.joint_mode != TORQUE]
        return np.setdiff1d(dof[dof >= 0], self.torque_kept_v)

    @cached_property
    def probe_to_body(self) -> np.ndarray:
        """(np, nb) one-hot: which body each shape probe belongs to."""
        return (self.probe_body[:, None] == np.arange(self.nb)[None, :]).astype(float)

    @cached_property
    def body_mass_block(self) -> np.ndarray:
        """(nb, 3, 3) m 1: the lower-right block of each spatial inertia."""
        return self.body_mass[:, None, None] * np.eye(3)

    @property
    def nb(self) -> int:
        return len(self.body_names)

    @property
    def nj(self) -> int:
        return len(self.joint_names)

    @property
    def nq(self) -> int:
        return self.q_ref.shape[0]

    @property
    def nv(self) -> int:
        return self.armature.shape[0]

    @property
    def total_mass(self) -> float:
        return float(self.body_mass.sum())

    def body_index(self, name: str) -> int:
        return self.body_names.index(name)

    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)


@dataclass
class State:
    """Per-step batched arrays. q (B, nq), qd (B, nv), t scalar time."""
    q: np.ndarray
    qd: np.ndarray
    t: float = 0.0

    @property
    def B(self) -> int:
        return self.q.shape[0]
