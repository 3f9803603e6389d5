"""The data model of bipeds and SimBiCon controllers: plain frozen dataclasses.

Conventions (SimBiCon's, see SimBiCon notes (docs/simbicon.md) §0): SI units, world y up,
z forward, x lateral (+x is the character's left). Quaternions are (w, x, y, z), Hamilton
product, mapping local to world. Every body frame sits at its centre of mass with axes along
the principal axes of inertia; in the reference pose every orientation is the identity.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from gaits.errors import MusclegaitError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Knot = tuple[float, float]          # (phase, value)

JOINT_TYPES = ("ball", "hinge", "universal")
SHAPE_KINDS = ("sphere", "capsule", "box")
STANCES = ("left", "right")
STATE_STANCES = STANCES + ("reverse", "same")      # an FSM state's stance rule (SimBiCon's stateStance)


@dataclass(frozen=True)
class Shape:
    """A collision/display primitive in its body's frame.

    sphere: centre (a) and radius; capsule: cap centres a, b and radius; box: opposite
    corners a, b (radius unused, 0).
    """
    kind: str
    a: Vec3
    b: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.0


@dataclass(frozen=True)
class Body:
    name: str
    mass: float
    inertia: Vec3                    # principal moments about the CoM (Ixx, Iyy, Izz)
    shapes: tuple[Shape, ...] = ()
    friction: float = 0.8
    restitution: float = 0.35


@dataclass(frozen=True)
class Joint:
    """A joint between parent and child body.

    axes: ball -> (swing1, twist) as in `ballInSocketJoint`; hinge -> (axis,);
    universal -> (a, b): a is attached to the child (foot), b to the parent (shank), so
    q_rel = R_b(beta) * R_a(alpha) (ODE's attachment, SimBiCon notes §8.2).
    limits: ball -> (minSwing1, maxSwing1, minSwing2, maxSwing2, minTwist, maxTwist);
    hinge -> (min, max); universal -> (minA, maxA, minB, maxB).
    """
    name: str
    type: str
    parent: str
    child: str
    parent_pos: Vec3                 # joint position in the parent's CoM frame
    child_pos: Vec3                  # joint position in the child's CoM frame
    axes: tuple[Vec3, ...]
    limits: tuple[float, ...] = ()


FEET = ("lFoot", "rFoot")            # the foot bodies SimBiController requires (SimBiCon notes §2.2)


@dataclass(frozen=True)
class Biped:
    """An articulated figure. `joints` is in breadth-first order from the root (the order of
    `.rs` files); `bodies` lists the root first."""
    name: str
    root: str
    root_position: Vec3
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    # rotor inertia (kg m^2) added to every joint DOF's diagonal; SimBiCon's bipV2 has none
    armature: float = 0.0
    # the [left, right] foot bodies (their box shapes carry the contact spheres)
    feet: tuple[str, str] = FEET

    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(f"biped {self.name!r} has no body {name!r}")

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"biped {self.name!r} has no joint {name!r}")

    @property
    def total_mass(self) -> float:
        return sum(b.mass for b in self.bodies)


def breadth_first(root: str, joints) -> list:
    """`joints` in breadth-first order from body `root`: each body's child joints keep their
    given order (SimBiCon's `ArticulatedFigure::addJointsToList`, the order of `.rs` files).
    Joints not reachable from `root` are left out."""
    order, bodies = [], [root]
    for body in bodies:                      # `bodies` grows as the tree is walked
        for j in joints:
            if j.parent == body and j.child not in bodies:
                order.append(j)
                bodies.append(j.child)
    return order


def body_order(biped: "Biped") -> tuple[str, ...]:
    """The bodies root first, then each joint's child in breadth-first joint order: body i >= 1
    is the child of joint i - 1 (the simulator's order, and the run files')."""
    return (biped.root,) + tuple(j.child for j in breadth_first(biped.root, biped.joints))


def foot_bodies(biped: "Biped") -> tuple[tuple[str, str], tuple[str, str]]:
    """[left, right] (foot, toes) body names: the biped's `feet` (SimBiCon's lFoot and rFoot
    unless it names others), each with the child of its first joint as its toes (the foot itself
    when it has none)."""
    names = {b.name for b in biped.bodies}
    for foot in biped.feet:
        if foot not in names:
            raise MusclegaitError(f"biped {biped.name!r}: it needs the foot bodies "
                                  f"{' and '.join(biped.feet)} (no {foot!r})")
    return tuple((foot, next((j.child for j in biped.joints if j.parent == foot), foot))
                 for foot in biped.feet)


def resolve_joint(name: str, stance: str) -> str:
    """The joint a trajectory name targets in `stance`: SWING_X -> rX in left stance, lX in right;
    STANCE_X -> lX in left, rX in right; 'root' and exact joint names stay as they are. The case
    of X tells the naming: SimBiCon's capitalized roles take the side first (SWING_Hip -> rHip),
    OpenSim's lower-case ones take it last (SWING_hip -> hip_r, an imported model's joints)."""
    for prefix, side in (("SWING_", "rl"), ("STANCE_", "lr")):
        if name.startswith(prefix):
            role, s = name[len(prefix):], side[STANCES.index(stance)]
            return f"{role}_{s}" if role[:1].islower() else s + role
    return name


@dataclass(frozen=True)
class JointState:
    quat: Quat                       # relative orientation q_parent* q_child
    omega: Vec3                      # relative angular velocity, parent coordinates


@dataclass(frozen=True)
class GaitState:
    """A `.rs` reduced state: root pose and velocities in world, joints by name."""
    heading: float
    root_pos: Vec3
    root_quat: Quat                  # stored with zero heading (the heading is applied on load)
    root_vel: Vec3
    root_omega: Vec3                 # world frame
    joints: tuple[tuple[str, JointState], ...]   # in the biped's joint order


@dataclass(frozen=True)
class Feedback:
    """Linear balance feedback: cd*clamp((d-d0).axis, dmin, dmax) + cv*clamp((v-v0).axis, vmin, vmax)."""
    axis: Vec3
    cd: float = 0.0
    cv: float = 0.0
    d_min: float = -1000.0
    d_max: float = 1000.0
    v_min: float = -1000.0
    v_max: float = 1000.0


@dataclass(frozen=True)
class Component:
    axis: Vec3
    knots: tuple[Knot, ...] = ()     # sorted by phase; empty = angle 0
    reverse_on: str | None = None    # 'left' | 'right': negate the spline angle in that stance
    feedback: Feedback | None = None


@dataclass(frozen=True)
class Trajectory:
    """Target of one joint: 'root', 'SWING_<X>', 'STANCE_<X>' or an exact joint name."""
    joint: str
    components: tuple[Component, ...] = ()
    character_frame: bool = False
    strength: tuple[Knot, ...] = ()  # empty = strength 1


@dataclass(frozen=True)
class PDGain:
    joint: str                       # a joint name or 'root'
    kp: float
    kd: float
    max_torque: float = 10000.0
    scale: Vec3 = (1.0, 1.0, 1.0)    # per axis, child body frame


@dataclass(frozen=True)
class ConState:
    index: int
    duration: float                  # T; phase = t / T
    next_state: int = -1
    transition: str = "footDown"     # 'footDown' | 'timeUp'
    stance: str = "reverse"          # 'left' | 'right' | 'reverse' | 'same'
    description: str = ""
    d_traj_x: tuple[Knot, ...] = ()
    d_traj_z: tuple[Knot, ...] = ()
    v_traj_x: tuple[Knot, ...] = ()
    v_traj_z: tuple[Knot, ...] = ()
    trajectories: tuple[Trajectory, ...] = ()


@dataclass(frozen=True)
class Controller:
    """A SimBiCon controller (`.sbc`)."""
    name: str
    pd: tuple[PDGain, ...]
    states: tuple[ConState, ...]
    stance_hip_damping: float = -1.0     # <= 0 means off
    stance_hip_max_velocity: float = 4.0
    root_predictive_torque_scale: float = 0.0
    start_state: int = 0
    starting_stance: str = "left"
    start: GaitState | None = None       # the `loadCharacterState` state

    def gain(self, joint: str) -> PDGain | None:
        for g in self.pd:
            if g.joint == joint:
                return g
        return None


@dataclass(frozen=True)
class Gait:
    """A biped together with one of its controllers: what `simulate GAIT` runs. actuation: what
    drove the joints when it was calibrated, and what every command runs it on unless told
    otherwise (--actuation): torque, a built-in muscle set (gaits.muscles.MUSCLE_SETS) or a
    muscle-set TOML file (in a gait file: relative to that file)."""
    name: str
    biped: Biped
    controller: Controller
    actuation: str = "torque"
    meta: dict = field(default_factory=dict, compare=False)


# ------------------------------------------------------------------ muscles (report §4–5)

ACTUATION_MODES = ("torque", "muscle", "passive")
BIARTICULAR_MODES = ("mean", "positive", "clip")   # report §7.3: signed mean, positive terms only, negatives -> 0
# report §4.1.1 (Thelen-style switch) | rigid tendon (both with Lee et al. 2014's curves, no
# pennation) | Millard et al. 2013's damped equilibrium muscle (its curves, pennation) with an
# elastic tendon (the fibre length its state) | with an inextensible one (OpenSim's
# ignore_tendon_compliance: short tendons, where an elastic one would be stiff beyond the step)
TENDON_MODELS = ("switching", "rigid", "elastic", "inextensible")
MILLARD_TENDONS = ("elastic", "inextensible")
DISTRIBUTIONS = ("report", "static")   # how desired torques become desired muscle forces


# s: the longest neural delay a muscle may have. A person's longest loop while walking, the
# transcortical reflex, takes about 0.1 s (the shipped sets: 5-20 ms); and each muscle keeps a
# ring buffer of delay/dt excitations per biped (0.1 s: 200 rows at dt 0.5 ms; 1e6 s: 2e9 rows)
MAX_MUSCLE_DELAY = 0.1


@dataclass(frozen=True)
class ViaPoint:
    body: str
    pos: Vec3                        # in the body's CoM frame


@dataclass(frozen=True)
class Muscle:
    """A Hill-type muscle–tendon unit along a via-point path (report §4).

    delay: neural delay in seconds; None = by attachment (Geijtenbeek et al. 2013): 20 ms if a via point
    lies on a foot or toes, 10 ms on a lower leg, 5 ms otherwise.
    fast_twitch: fraction of fast-twitch fibres (metabolic models), None = the model's default.
    tendon: its TENDON_MODELS entry, None = the set's. pennation_deg: the fibres' angle to the
    tendon at l_opt, degrees, in [0, 90) (constant thickness); only the MILLARD_TENDONS have
    pennation (0 elsewhere)."""
    name: str
    via: tuple[ViaPoint, ...]
    fmax: float                      # maximum isometric force, N
    l_opt: float                     # optimal fibre length, m
    l_slack: float                   # tendon slack length, m
    delay: float | None = None
    fast_twitch: float | None = None
    tendon: str | None = None
    pennation_deg: float = 0.0


@dataclass(frozen=True)
class JointActuation:
    """How one joint is driven: `torque` (the controller's torque, as without muscles),
    `muscle` (only the muscles crossing it, plus a passive viscosity `damping`) or `passive` (a
    spring–damper, no controller torque: tau = -stiffness (theta - rest) - damping omega per DOF;
    rest per DOF, empty = 0). A torque-driven joint with damping > 0 gets that passive viscosity
    too (a joint keeps its tissue whatever drives it)."""
    joint: str
    mode: str
    stiffness: float = 0.0           # N m/rad
    damping: float = 0.0             # N m s/rad
    rest: tuple[float, ...] = ()     # rad per DOF (ball: rotation vector)
    torque_dofs: tuple[int, ...] = ()  # muscle mode: DOFs (0-based, the joint's qd order) that keep
                                       # the controller's torque (Wang 2012 muscles drive only the
                                       # sagittal DOFs of hips and ankles)


@dataclass(frozen=True)
class MuscleSet:
    """Muscles on a biped and each joint's actuation; joints not listed are `default` driven."""
    name: str
    muscles: tuple[Muscle, ...]
    actuation: tuple[JointActuation, ...] = ()
    default: str = "torque"          # mode of the joints `actuation` does not list
    biarticular: str = "mean"        # BIARTICULAR_MODES
    distribution: str = "report"     # DISTRIBUTIONS: "report" (§5.1: each muscle asks for the
                                     # torque along its own arm, combined over its joints by
                                     # `biarticular`; muscles of a group add up, §7.4) or "static"
                                     # (the smallest forces F >= 0, sum F^2, whose torques on the
                                     # muscle-driven DOFs are the controller's: static optimization)
    tendon: str = "switching"        # TENDON_MODELS
    joint_damping: float = 0.0       # N m s/rad: passive viscosity of every DOF of the muscle-driven
                                     # joints (tissue and ligaments: it acts with no neural delay);
                                     # an actuation entry's own damping > 0 replaces it

    def mode(self, joint: str) -> str:
        for a in self.actuation:
            if a.joint == joint:
                return a.mode
        return self.default

    def muscle(self, name: str) -> Muscle:
        for m in self.muscles:
            if m.name == name:
                return m
        raise KeyError(f"muscle set {self.name!r} has no muscle {name!r}")

    def tendon_of(self, m: Muscle) -> str:
        """The TENDON_MODELS entry muscle `m` uses: its own, else the set's."""
        return self.tendon if m.tendon is None else m.tendon
