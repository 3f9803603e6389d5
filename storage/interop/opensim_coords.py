"""A biped's OpenSim coordinates: names, axes and ranges, and the maps between our q and them.

Each joint becomes an OpenSim CustomJoint between frames at the joint's position in the parent
and child CoM frames, axes aligned with those bodies' axes. Its coordinates c_1..c_n rotate
the child about axes u_1..u_n fixed in the parent joint frame, applied in order as an intrinsic
sequence: R_rel = R(u_1, c_1) R(u_2, c_2) ... (OpenSim's SpatialTransform rotation1..3). Our
joints map onto that exactly:
    ball       three coordinates about the joint's (swing1, swing1 x twist, twist) axes: the
               Euler angles of its quaternion in that order (singular at |c_2| = 90 deg);
    universal  q_rel = R_b(beta) R_a(alpha): first about b (parent-fixed), then a (child-fixed);
    hinge      one coordinate about its axis;
    free root  rotations tilt, list, rotation (about right, forward, up), then translations
               tx, ty, tz along world forward, up, right (OpenSim's pelvis convention).
A coordinate may run along the negated axis (coordinate = -our angle) so that the SimBiCon
joints get OpenSim's anatomical names and signs (hip_flexion_l > 0 is flexion, `ANATOMY`);
other joints get generic names (<joint>_swing1|swing2|twist, <joint>_beta|alpha, <joint>_angle).
Our frame: x left, y up, z forward; OpenSim's x forward, y up, z right is (z, y, -x) here.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import Biped, breadth_first
from simkit import spatial

LEFT, UP, FORWARD = np.eye(3)
RIGHT, BACK = -LEFT, -FORWARD

# anatomical coordinates of the left (or a midline) joint: stem -> (name, axis) per DOF, our frame
ANATOMY = {
    "lumbar": (("lumbar_extension", RIGHT), ("lumbar_bending", FORWARD), ("lumbar_rotation", UP)),
    "neck": (("neck_extension", RIGHT), ("neck_bending", FORWARD), ("neck_rotation", UP)),
    "hip": (("hip_flexion", RIGHT), ("hip_adduction", BACK), ("hip_rotation", -UP)),
    "knee": (("knee_angle", LEFT),),
    "ankle": (("subtalar_angle", BACK), ("ankle_angle", RIGHT)),
    "mtp": (("mtp_angle", RIGHT),),
    "talocrural": (("ankle_angle", RIGHT),),        # gait2392's ankle and subtalar: two hinges
    "subtalar": (("subtalar_angle", BACK),),
    "shoulder": (("arm_add", BACK), ("arm_flex", -UP), ("arm_rot", LEFT)),
    "elbow": (("elbow_flex", -UP),),
}
# the SimBiCon joint names -> (anatomy stem, side suffix)
ROLES = {"pelvis_torso": ("lumbar", ""), "torso_head": ("neck", ""),
         **{f"{s}{j}": (stem, f"_{s}") for s in "lr" for j, stem in (
             ("Hip", "hip"), ("Knee", "knee"), ("Ankle", "ankle"), ("ToeJoint", "mtp"),
             ("Shoulder", "shoulder"), ("Elbow", "elbow"))}}
# an imported gait2392-family model's joint names -> (anatomy stem, side suffix); their axes are
# the model's own, some oblique (the ankle 12 deg off the lateral axis, the subtalar 38 deg and
# the mtp 35 deg off theirs), so a DOF takes the name of the anatomical axis within 45 deg of it
OSIM_ROLES = {"back": ("lumbar", ""),
              **{f"{j}_{s}": (stem, f"_{s}") for s in "lr" for j, stem in (
                  ("hip", "hip"), ("knee", "knee"), ("ankle", "talocrural"),
                  ("subtalar", "subtalar"), ("mtp", "mtp"))}}
OBLIQUE = math.cos(math.radians(45.0))
ROOT_ROTATIONS = (("tilt", RIGHT), ("list", FORWARD), ("rotation", UP))
ROOT_RANGES = ((-math.pi, math.pi), (-math.pi / 2, math.pi / 2), (-math.pi, math.pi))   # Euler
ROOT_TRANSLATIONS = (("tx", FORWARD), ("ty", UP), ("tz", RIGHT))
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*\Z")     # safe as an OpenSim name and a .mot column
PARALLEL = 1.0 - 1e-9
ROTATION_RANGE = (-math.pi, math.pi)                  # for joints without limits
TRANSLATION_RANGE = (-100.0, 100.0)


def mirrored(axis: np.ndarray) -> np.ndarray:
    """The right-side twin of a left-side rotation axis: an axial vector under x -> -x."""
    return np.array([axis[0], -axis[1], -axis[2]])


@dataclass(frozen=True)
class Coordinate:
    name: str
    axis: tuple[float, float, float]       # unit, in the parent's joint frame (= its body axes)
    range: tuple[float, float]             # rad, or m for translations
    translation: bool = False
    default: float = 0.0


@dataclass(frozen=True)
class JointCoordinates:
    """One joint as OpenSim sees it. type: 'free' (the root) | 'ball' | 'hinge' | 'universal';
    parent None is the ground. `signs` (hinge, universal): coordinate = sign * our angle, in the
    order of `rotations`, which for a universal joint is (beta, alpha), the order of our q."""
    name: str
    type: str
    parent: str | None
    child: str
    parent_pos: tuple[float, float, float]
    child_pos: tuple[float, float, float]
    rotations: tuple[Coordinate, ...]
    translations: tuple[Coordinate, ...] = ()
    q_start: int = 0
    signs: tuple[float, ...] = ()

    @property
    def coordinates(self) -> tuple[Coordinate, ...]:
        return self.rotations + self.translations


@dataclass(frozen=True)
class Layout:
    """The root joint first, then our joints in breadth-first order (the order of our q)."""
    joints: tuple[JointCoordinates, ...]
    nq: int

    @property
    def coordinates(self) -> tuple[Coordinate, ...]:
        return tuple(c for j in self.joints for c in j.coordinates)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.coordinates]


def layout(biped: Biped) -> Layout:
    """The OpenSim coordinates of `biped`; MusclegaitError for a joint that OpenSim's named
    coordinates cannot represent (non-orthogonal ball axes, parallel universal axes, a name that
    is not a valid OpenSim name, two coordinates with one name)."""
    root = biped.root
    free = JointCoordinates(
        f"ground_{root}", "free", None, root, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
        tuple(Coordinate(f"{root}_{n}", _floats(a), r) for (n, a), r in zip(ROOT_ROTATIONS, ROOT_RANGES)),
        tuple(Coordinate(f"{root}_{n}", _floats(a), TRANSLATION_RANGE, True, float(p))
              for (n, a), p in zip(ROOT_TRANSLATIONS, _world_to_root_translation(biped.root_position))))
    joints, iq = [free], 7
    for j in breadth_first(root, biped.joints):
        axes, ranges = _dof_axes_and_ranges(j)
        names, signs = _names_and_signs(j, axes)
        rot = tuple(Coordinate(n, _floats(s * a), _signed_range(r, s))
                    for n, s, a, r in zip(names, signs, axes, ranges))
        joints.append(JointCoordinates(j.name, j.type, j.parent, j.child, tuple(j.parent_pos),
                                       tuple(j.child_pos), rot, q_start=iq,
                                       signs=tuple(signs) if j.type != "ball" else ()))
        iq += {"ball": 4, "hinge": 1, "universal": 2}[j.type]
    out = Layout(tuple(joints), iq)
    seen = set()
    for c in out.coordinates:
        if not NAME.match(c.name):
            raise MusclegaitError(f"coordinate {c.name!r} is not a valid OpenSim name "
                                  "(letters, digits, _ . - only)")
        if c.name in seen:
            raise MusclegaitError(f"two coordinates would be named {c.name!r}")
        seen.add(c.name)
    return out


def _floats(v) -> tuple[float, ...]:
    return tuple(float(x) + 0.0 for x in v)


def _world_to_root_translation(p) -> np.ndarray:
    """(tx, ty, tz) of a world position: forward, up, right."""
    p = np.asarray(p, float)
    return np.stack((p[..., 2], p[..., 1], -p[..., 0]), axis=-1)


def _unit(v, what) -> np.ndarray:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if n == 0:
        raise MusclegaitError(f"{what} has zero length")
    return v / n


def _dof_axes_and_ranges(j):
    """Our DOF axes in OpenSim's rotation order, and their (lo, hi) limits (None: unlimited)."""
    lim = list(j.limits)
    pairs = [tuple(lim[i:i + 2]) for i in range(0, len(lim), 2)]
    if j.type == "ball":
        swing1, twist = (_unit(a, f"joint {j.name!r}: an axis") for a in j.axes)
        if abs(swing1 @ twist) > 1e-9:
            raise MusclegaitError(f"joint {j.name!r}: ball axes not orthogonal, no Euler "
                                  "coordinates for it")
        return [swing1, np.cross(swing1, twist), twist], pairs or [None] * 3
    if j.type == "hinge":
        return [_unit(j.axes[0], f"joint {j.name!r}: the axis")], pairs or [None]
    a, b = (_unit(v, f"joint {j.name!r}: an axis") for v in j.axes)
    if abs(a @ b) > PARALLEL:
        raise MusclegaitError(f"joint {j.name!r}: universal axes are parallel")
    return [b, a], (pairs[::-1] if pairs else [None, None])     # limits (minA, maxA, minB, maxB)


def _names_and_signs(j, axes):
    """Anatomical names when every DOF axis lies along one of the role's axes (within 45 deg for
    an imported model's joints), else generic."""
    roles, near = (ROLES, PARALLEL) if j.name in ROLES else (OSIM_ROLES, OBLIQUE)
    if j.name in roles:
        stem, side = roles[j.name]
        table = [(n, mirrored(a) if side == "_r" else a) for n, a in ANATOMY[stem]]
        match = [[(n + side, float(np.sign(axis @ a))) for n, a in table if abs(axis @ a) > near]
                 for axis in axes]
        if all(len(m) == 1 for m in match) and len({m[0][0] for m in match}) == len(axes):
            return [m[0][0] for m in match], np.array([m[0][1] for m in match])
    generic = {"ball": ("swing1", "swing2", "twist"), "hinge": ("angle",),
               "universal": ("beta", "alpha")}[j.type]
    return [f"{j.name}_{g}" for g in generic], np.ones(len(axes))


def _signed_range(r, sign):
    if r is None:
        return ROTATION_RANGE
    lo, hi = sign * r[0], sign * r[1]
    return (float(min(lo, hi)) + 0.0, float(max(lo, hi)) + 0.0)      # + 0.0: no -0.0


# ------------------------------------------------------------------ rotations <-> angles

def rotation(axes, angles) -> np.ndarray:
    """(..., 3, 3) R(u_1, c_1) R(u_2, c_2) ... for unit axes (n, 3) and angles (..., n)."""
    angles = np.asarray(angles, float)
    q = np.zeros(angles.shape[:-1] + (4,))
    q[..., 0] = 1.0
    for k, axis in enumerate(np.asarray(axes, float)):
        q = spatial.quat_mul(q, spatial.axis_angle_quat(axis, angles[..., k]))
    return spatial.quat_to_mat(q)


def euler_angles(R: np.ndarray, axes) -> np.ndarray:
    """(..., 3) angles c with R = R(u_1, c_1) R(u_2, c_2) R(u_3, c_3) for orthonormal axes
    (3, 3) rows; |c_2| <= pi/2. R (..., 3, 3)."""
    u = np.asarray(axes, float)
    flip = np.sign(np.linalg.det(u))             # a left-handed triple: use -u_3 (and -c_3)
    P = np.stack((u[0], u[1], flip * u[2]), axis=1)
    Rp = P.T @ R @ P                             # = Rx(c1) Ry(c2) Rz(flip c3)
    c1 = np.arctan2(-Rp[..., 1, 2], Rp[..., 2, 2])
    c2 = np.arctan2(Rp[..., 0, 2], np.hypot(Rp[..., 1, 2], Rp[..., 2, 2]))
    c3 = np.arctan2(-Rp[..., 0, 1], Rp[..., 0, 0])
    return np.stack((c1, c2, flip * c3), axis=-1)


# ------------------------------------------------------------------ q <-> coordinates

def coordinates(lay: Layout, q: np.ndarray) -> np.ndarray:
    """(T, ncoord) coordinate values (rad; m for translations) of our q (T, nq)."""
    q = np.asarray(q, float)
    cols = []
    for j in lay.joints:
        axes = [c.axis for c in j.rotations]
        if j.type == "free":
            cols.append(euler_angles(spatial.quat_to_mat(_unit_quat(q[:, 3:7])), axes))
            cols.append(_world_to_root_translation(q[:, :3]))
        elif j.type == "ball":
            cols.append(euler_angles(spatial.quat_to_mat(_unit_quat(q[:, j.q_start:j.q_start + 4])), axes))
        else:
            n = len(j.rotations)
            cols.append(q[:, j.q_start:j.q_start + n] * np.array(j.signs))
    return np.concatenate(cols, axis=1)


def q_of(lay: Layout, coords: np.ndarray) -> np.ndarray:
    """Our q (T, nq) of coordinate values (T, ncoord)."""
    coords = np.asarray(coords, float)
    q = np.zeros((coords.shape[0], lay.nq))
    i = 0
    for j in lay.joints:
        n = len(j.rotations)
        c = coords[:, i:i + n]
        axes = [cc.axis for cc in j.rotations]
        if j.type == "free":
            q[:, 3:7] = spatial.mat_to_quat(rotation(axes, c))
            tx, ty, tz = coords[:, i + 3:i + 6].T
            q[:, :3] = np.stack((-tz, ty, tx), axis=-1)
            n += 3
        elif j.type == "ball":
            q[:, j.q_start:j.q_start + 4] = spatial.mat_to_quat(rotation(axes, c))
        else:
            q[:, j.q_start:j.q_start + n] = c * np.array(j.signs)
        i += n
    return q


def q_from_poses(lay: Layout, body_names, body_pos: np.ndarray, body_quat: np.ndarray) -> np.ndarray:
    """Our q (T, nq) from body CoM positions (T, nb, 3) and orientations (T, nb, 4), bodies in
    `body_names` order: joint orientations q_parent* q_child, hinge and universal angles read
    from them as `simkit.state.from_gait_state` reads a `.rs` state (exact for orthogonal
    universal axes, as there)."""
    index = {n: i for i, n in enumerate(body_names)}
    quat = _unit_quat(np.asarray(body_quat, float))
    q = np.zeros((quat.shape[0], lay.nq))
    for j in lay.joints:
        child = quat[:, index[j.child]]
        if j.type == "free":
            q[:, :3] = np.asarray(body_pos, float)[:, index[j.child]]
            q[:, 3:7] = child
            continue
        rel = spatial.quat_mul(spatial.quat_conj(quat[:, index[j.parent]]), child)
        s = j.q_start
        axes = [np.array(c.axis) * sign for c, sign in zip(j.rotations, j.signs)]   # our axes
        if j.type == "ball":
            q[:, s:s + 4] = rel
        elif j.type == "hinge":
            q[:, s] = 2.0 * np.arctan2(rel[:, 1:] @ axes[0], rel[:, 0])
        else:                                           # q_rel = R_b(beta) R_a(alpha)
            b, a = axes
            R = spatial.quat_to_mat(rel)
            Ra = R @ a
            beta = np.arctan2(Ra @ np.cross(b, a), Ra @ a)
            M = spatial.quat_to_mat(spatial.axis_angle_quat(b, -beta)) @ R
            Mb = M @ b
            q[:, s], q[:, s + 1] = beta, np.arctan2(Mb @ np.cross(a, b), Mb @ b)
    return q


def _unit_quat(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
